//! An offline generator of measurement files and ground truth from the emulated world (hil-tests' `World`, its
//! encoder and QRS14 models), with a simple GPS model of our own: the scenarios of the paper's experiments run here
//! without ptys or real time.

use hil_tests::sensors::encoders::wheel_speeds;
use hil_tests::sensors::gyro::{GyroSensor, GyroSensorParams};
use hil_tests::trajectory::{ProfileLimits, Segment, Trajectory};
use hil_tests::world::{RobotSettings, World};
use locd::geodesy::{Datum, Geodetic, LocalFrame};
use locd::measurement::{GpsFix, GpsQuality, GyroRate, GyroSource, Measurement, WheelSpeeds};
use locd_types::Truth;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// The GPS receiver of the outdoor run: fixes of the true position plus white noise, lost in time windows.
#[derive(Clone, Debug)]
pub struct GpsSim {
    pub datum: Datum,
    /// 1-sigma per axis, metres (the paper's receiver: 0.8 m)
    pub sigma: f64,
    pub period: f64,
    /// (start, end) seconds during which the receiver reports no fix
    pub outages: Vec<(f64, f64)>,
}

#[derive(Clone, Debug)]
pub struct Scenario {
    pub robot: RobotSettings,
    pub segments: Vec<Segment>,
    pub gyro: GyroSensorParams,
    pub gps: Option<GpsSim>,
    pub seed: u64,
}

/// The robot errors of the indoor runs (docs/experiments.md): encoders reading about 12 % slow, the left 0.7 %
/// slower than the right (the paper calibrated one alpha for both sides); an effective axle that makes a 200 deg
/// encoder turn a real 180 deg one; per-side slip of 1 % and turn slip of 12 %, correlated over 3 s.
pub fn paper_robot() -> RobotSettings {
    RobotSettings {
        axle_m: 0.6,
        alpha_left: 1.124,
        alpha_right: 1.116,
        beta: 200.0 / 180.0,
        quantization_mm_s: 2.5332,
        slip_sigma: 0.01,
        slip_tau: 3.0,
        turn_slip_sigma: 0.12,
        ..RobotSettings::default()
    }
}

pub fn straight(d: f64) -> Segment {
    Segment::Straight {
        distance: d,
        speed: 0.4,
    }
}
pub fn turn(deg: f64) -> Segment {
    Segment::Turn { angle: deg, rate: 30.0 }
}
pub fn wait(s: f64) -> Segment {
    Segment::Wait { seconds: s }
}

/// The four indoor runs of the paper's Figure 4, each after 6 s at rest for the gyro bias.
pub fn indoor_runs() -> Vec<(&'static str, Vec<Segment>)> {
    let diag = 32f64.sqrt();
    vec![
        // Starts facing +y, ends facing +x.
        (
            "1 triangle",
            vec![
                wait(6.0),
                straight(4.0),
                turn(-135.0),
                straight(diag),
                turn(-135.0),
                straight(4.0),
                turn(180.0),
            ],
        ),
        (
            "2 closed loop",
            vec![
                wait(6.0),
                straight(6.0),
                turn(90.0),
                straight(4.0),
                turn(90.0),
                straight(6.0),
                turn(90.0),
                straight(3.6),
            ],
        ),
        (
            "3 line out and back",
            vec![wait(6.0), straight(10.0), turn(180.0), straight(9.8)],
        ),
        (
            "4 corridors, 100 m",
            vec![
                wait(6.0),
                straight(20.0),
                turn(90.0),
                straight(12.0),
                turn(90.0),
                straight(8.0),
                turn(-90.0),
                straight(6.0),
                turn(90.0),
                straight(12.0),
                turn(90.0),
                straight(18.0),
                turn(90.0),
                straight(23.0),
            ],
        ),
    ]
}

pub fn indoor(segments: Vec<Segment>, seed: u64) -> Scenario {
    indoor_with(paper_robot(), segments, seed)
}

/// An indoor run (no GPS) of the given robot, the gyro's noise drawn from the same seed as the world's.
pub fn indoor_with(robot: RobotSettings, segments: Vec<Segment>, seed: u64) -> Scenario {
    Scenario {
        robot,
        segments,
        gyro: GyroSensorParams {
            seed,
            ..Default::default()
        },
        gps: None,
        seed,
    }
}

/// Runs the world to the end of the trajectory plus one second; returns the measurements in arrival order and the
/// truth at 100 Hz.
pub fn generate(s: &Scenario) -> (Vec<Measurement>, Vec<Truth>) {
    let trajectory = Trajectory {
        segments: s.segments.clone(),
        limits: ProfileLimits::default(),
    };
    let end = trajectory.duration() + 1.0;
    let mut world = World::scripted(s.robot, trajectory, s.seed);
    let mut gyro = GyroSensor::new(s.gyro.clone());
    let conversion = s.gyro.electrical;
    let mut rng = StdRng::seed_from_u64(s.seed ^ 0x6e55);
    let frame = s.gps.as_ref().map(|g| LocalFrame::new(g.datum));
    let (mut out, mut truth) = (Vec::new(), vec![world.truth()]);
    let mut last_snapshot = world.encoder_snapshot();
    let mut k: u64 = 0;
    while world.time() < end {
        world.advance_to((k + 1) as f64 * 0.01, 0.001);
        k += 1;
        let t = world.time();
        let now = world.truth();
        truth.push(now);
        if k.is_multiple_of(10) {
            let snap = world.encoder_snapshot();
            let r = wheel_speeds(&last_snapshot, &snap, s.robot.quantization_mm_s);
            last_snapshot = snap;
            out.push(Measurement::Wheels(WheelSpeeds {
                t,
                left: r.left,
                right: r.right,
                odometry: None,
            }));
        }
        let counts = gyro.sample(t, now.yaw_rate);
        let reading = conversion.reading(counts);
        out.push(Measurement::Gyro(GyroRate {
            t,
            rate: reading.dps,
            saturated: reading.saturated,
            source: GyroSource::Adc,
        }));
        if let (Some(g), Some(frame)) = (&s.gps, &frame) {
            let period_k = (g.period / 0.01).round() as u64;
            if k % period_k == 5 % period_k {
                let lost = g.outages.iter().any(|&(a, b)| t >= a && t < b);
                let nx: f64 = StandardNormal.sample(&mut rng);
                let ny: f64 = StandardNormal.sample(&mut rng);
                let p: Geodetic = frame.to_geodetic_at_datum_height(now.x + g.sigma * nx, now.y + g.sigma * ny);
                out.push(Measurement::Gps(GpsFix {
                    t,
                    lat: p.lat,
                    lon: p.lon,
                    sigma: if lost { 50.0 } else { g.sigma },
                    quality: if lost { GpsQuality::None } else { GpsQuality::Good },
                    height: Some(p.height),
                    satellites: Some(if lost { 2 } else { 8 }),
                    speed: None,
                    track: None,
                    gps_time: None,
                    receiver: None,
                }));
            }
        }
    }
    (out, truth)
}

/// Point o of the paper's Table 2, local +y due north.
pub fn usc_datum() -> Datum {
    Datum {
        origin: Geodetic {
            lat: 34.018552,
            lon: -118.289507,
            height: 60.0,
        },
        y_axis_bearing_deg: 0.0,
    }
}

/// Runs the estimator over `ms` and fails if the global pose moves by a centimetre or more at any switch from GPS
/// to dead reckoning: the bridge must start where the GPS track left off.
pub fn assert_no_jump_into_dead_reckoning(cfg: locd::fusion::EstimatorConfig, ms: &[Measurement]) {
    let mut est = locd::fusion::Estimator::new(cfg);
    let mut prev: Option<locd::pose::Pose> = None;
    for m in ms {
        est.handle(m);
        let p = est.pose();
        if let Some(q) = &prev {
            if q.source == locd::pose::PoseSource::Gps && p.source == locd::pose::PoseSource::DeadReckoning {
                let (a, b) = (q.global.unwrap().pose, p.global.unwrap().pose);
                assert!((a.x - b.x).hypot(a.y - b.y) < 0.01, "jump at {}", p.t);
            }
        }
        prev = Some(p);
    }
}
