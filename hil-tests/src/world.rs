//! The simulated Pioneer AT: skid-steer true motion, the paper's systematic odometry errors, slip, and the
//! single source of ground truth for every emulated device.
//!
//! # Error model (paper section 2)
//! - **alpha**: an encoder reads `true wheel speed / alpha` (per side). The paper's calibration multiplies encoder
//!   speeds by alpha to get true speeds.
//! - **beta**: the paper's eq. 6, on encoder speeds: the true yaw rate is `(vR_enc - vL_enc) / (beta * l)` where `l`
//!   is the nominal axle, so a turn the encoders (and the firmware) predict as 200 degrees is really 180 degrees when
//!   beta = 200/180. In terms of true wheel speeds the effective axle is `alpha_mean * beta * l`.
//! - **slip**: each side's ground speed differs from its wheel's surface speed by a random factor `1 + n`, with `n` a
//!   first-order Gauss-Markov process (`slip_sigma`, `slip_tau`); the effective axle varies the same way during
//!   turns (`turn_slip_sigma`, `turn_slip_tau`). Encoders see the wheels, truth follows the ground.
//! - **quantization**: the reported speeds are interval means rounded to `quantization_mm_s` (on a Pioneer 1 AT the
//!   SIP's velocity unit, 2.5332 mm/s).
//!
//! Motion is either commanded (the [`MotorController`] servos encoder speeds, as the firmware does) or scripted
//! (a [`Trajectory`] gives the true motion and the encoders follow from it). Time only moves in [`World::step`].
//!
//! # Obstacles
//! The world may hold structures and people ([`ObstacleField`]). Every step it checks the robot's footprint against
//! each of them: a contact that begins is one collision, counted and logged in [`WorldStats`] with where it happened
//! (the robot is not stopped by it: the count is what a navigation test asserts on). The nearest approach to any
//! obstacle, and to any person, is kept too.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::motor_control::{DriveCommand, MotionLimits, MotorController};
use crate::obstacles::{Footprint, ObstacleField};
use crate::sensors::encoders::{EncoderSnapshot, FirmwareOdometry};
use crate::trajectory::Trajectory;
use locd_types::Truth;

/// The robot's geometry and errors: the `[robot]` section of a scenario.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSettings {
    /// Nominal axle length `l` (the firmware's and the estimator's kinematic constant), metres.
    pub axle_m: f64,
    /// Encoder scale error of the left side: encoder = true / alpha_left.
    pub alpha_left: f64,
    /// Encoder scale error of the right side.
    pub alpha_right: f64,
    /// Effective-axle factor of the paper's eq. 6 (on encoder speeds).
    pub beta: f64,
    /// Reported wheel speeds are rounded to this, mm/s (0 = no rounding).
    pub quantization_mm_s: f64,
    /// Standard deviation of the per-side ground-speed slip factor (fraction, e.g. 0.01 = 1 %).
    pub slip_sigma: f64,
    /// Correlation time of the slip processes, seconds.
    pub slip_tau: f64,
    /// Standard deviation of the effective-axle variation during turns (fraction).
    pub turn_slip_sigma: f64,
    /// Correlation time of the effective-axle variation, seconds (short: it changes within a turn, with the floor
    /// under each wheel).
    pub turn_slip_tau: f64,
    /// The motor controller's defaults.
    pub limits: MotionLimits,
    /// The robot's body for collisions; absent: the emulated model's (see [`World::set_footprint`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub footprint: Option<Footprint>,
}

impl Default for RobotSettings {
    /// An ideal Pioneer 1 AT: no errors except the SIP's velocity quantum.
    fn default() -> Self {
        RobotSettings {
            axle_m: 0.6,
            alpha_left: 1.0,
            alpha_right: 1.0,
            beta: 1.0,
            quantization_mm_s: 2.5332,
            slip_sigma: 0.0,
            slip_tau: 1.0,
            turn_slip_sigma: 0.0,
            turn_slip_tau: 1.0,
            limits: MotionLimits::default(),
            footprint: None,
        }
    }
}

impl RobotSettings {
    /// Effective axle for true wheel speeds, metres.
    pub fn effective_axle_m(&self) -> f64 {
        (self.alpha_left + self.alpha_right) / 2.0 * self.beta * self.axle_m
    }
}

/// Where the true motion comes from.
#[derive(Clone, Debug)]
enum Motion {
    Commanded,
    Scripted(Trajectory),
}

/// A first-order Gauss-Markov process with unit-free standard deviation `sigma`.
#[derive(Clone, Copy, Debug, Default)]
struct GaussMarkov {
    value: f64,
}

impl GaussMarkov {
    fn step(&mut self, sigma: f64, tau: f64, dt: f64, rng: &mut StdRng) -> f64 {
        if sigma == 0.0 {
            self.value = 0.0;
            return 0.0;
        }
        let phi = (-dt / tau.max(1e-6)).exp();
        let w: f64 = StandardNormal.sample(rng);
        self.value = phi * self.value + sigma * (1.0 - phi * phi).sqrt() * w;
        self.value
    }
}

/// Interval of ground-truth records, seconds (100 Hz).
const TRUTH_INTERVAL: f64 = 0.01;

/// A contact between the robot's footprint and an obstacle that began.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Collision {
    /// World time, seconds.
    pub t: f64,
    /// The obstacle's label.
    pub obstacle: String,
    /// Where the robot's centre was, metres.
    pub x: f64,
    pub y: f64,
}

/// What happened between the robot and the obstacles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct WorldStats {
    /// World time of these stats, seconds.
    pub t: f64,
    /// Contacts that began.
    pub collisions: u64,
    /// Each of them (the first thousand).
    pub collision_log: Vec<Collision>,
    /// Labels of the obstacles the robot touches now.
    pub touching: Vec<String>,
    /// Smallest distance between the footprint and any obstacle so far, metres (None without obstacles).
    pub min_clearance_m: Option<f64>,
    /// Smallest distance between the footprint and any person so far, metres.
    pub min_person_clearance_m: Option<f64>,
}

/// Collisions kept in [`WorldStats::collision_log`].
const MAX_COLLISION_LOG: usize = 1000;

/// The simulated robot and its environment.
pub struct World {
    settings: RobotSettings,
    motion: Motion,
    /// World time at which the scripted trajectory's time 0 falls; None while the script is held at its start.
    script_start: Option<f64>,
    controller: MotorController,
    odometry: FirmwareOdometry,
    truth: Truth,
    /// Instantaneous encoder speeds, mm/s.
    encoder_speeds: (f64, f64),
    rng: StdRng,
    slip_left: GaussMarkov,
    slip_right: GaussMarkov,
    slip_turn: GaussMarkov,
    truth_sink: Option<BufWriter<File>>,
    next_truth_record: f64,
    obstacles: ObstacleField,
    footprint: Footprint,
    /// Whether the footprint touches each obstacle (in the field's numbering).
    touching: Vec<bool>,
    stats: WorldStats,
}

impl World {
    /// A world in which the robot only moves when commanded (through [`World::command`]).
    pub fn commanded(settings: RobotSettings, seed: u64) -> World {
        World::new(settings, Motion::Commanded, seed)
    }

    /// A world in which the robot follows `trajectory`; commands are ignored.
    pub fn scripted(settings: RobotSettings, trajectory: Trajectory, seed: u64) -> World {
        World::new(settings, Motion::Scripted(trajectory), seed)
    }

    fn new(settings: RobotSettings, motion: Motion, seed: u64) -> World {
        World {
            settings,
            motion,
            script_start: Some(0.0),
            controller: MotorController::new(settings.limits, settings.axle_m * 1000.0),
            odometry: FirmwareOdometry::new(settings.axle_m * 1000.0),
            truth: Truth::default(),
            encoder_speeds: (0.0, 0.0),
            rng: StdRng::seed_from_u64(seed),
            slip_left: GaussMarkov::default(),
            slip_right: GaussMarkov::default(),
            slip_turn: GaussMarkov::default(),
            truth_sink: None,
            next_truth_record: 0.0,
            obstacles: ObstacleField::default(),
            footprint: settings.footprint.unwrap_or_default(),
            touching: Vec::new(),
            stats: WorldStats::default(),
        }
    }

    /// Puts obstacles in the world (replacing any).
    pub fn set_obstacles(&mut self, obstacles: ObstacleField) {
        self.touching = vec![false; obstacles.len()];
        self.obstacles = obstacles;
        self.check_obstacles();
    }

    /// The obstacles and the people's walks.
    pub fn obstacles(&self) -> &ObstacleField {
        &self.obstacles
    }

    /// The robot's body, for collisions, unless the scenario's `[robot] footprint` gives one.
    pub fn set_footprint(&mut self, footprint: Footprint) {
        if self.settings.footprint.is_none() {
            self.footprint = footprint;
        }
    }

    pub fn footprint(&self) -> Footprint {
        self.footprint
    }

    /// Collisions and clearances so far.
    pub fn stats(&self) -> WorldStats {
        WorldStats {
            t: self.truth.t,
            ..self.stats.clone()
        }
    }

    fn check_obstacles(&mut self) {
        if self.obstacles.is_empty() {
            return;
        }
        let t = self.truth;
        self.obstacles.update(t.t, [t.x, t.y]);
        let corners = self.footprint.corners(t.x, t.y, t.theta);
        let people_from = self.obstacles.structures().len();
        for i in 0..self.obstacles.len() {
            let clearance = self.obstacles.clearance(i, &corners, t.t);
            let min = |m: &mut Option<f64>| *m = Some(m.map_or(clearance, |v: f64| v.min(clearance)));
            min(&mut self.stats.min_clearance_m);
            if i >= people_from {
                min(&mut self.stats.min_person_clearance_m);
            }
            let touching = clearance <= 0.0;
            if touching == self.touching[i] {
                continue;
            }
            self.touching[i] = touching;
            let label = self.obstacles.label(i).to_string();
            if touching {
                self.stats.collisions += 1;
                tracing::warn!(
                    "collision {}: the robot hit {label} at t {:.2} s, x {:.2} y {:.2} m",
                    self.stats.collisions,
                    t.t,
                    t.x,
                    t.y
                );
                if self.stats.collision_log.len() < MAX_COLLISION_LOG {
                    self.stats.collision_log.push(Collision {
                        t: t.t,
                        obstacle: label.clone(),
                        x: t.x,
                        y: t.y,
                    });
                }
                self.stats.touching.push(label);
            } else {
                self.stats.touching.retain(|l| *l != label);
            }
        }
    }

    /// The robot's settings.
    pub fn settings(&self) -> &RobotSettings {
        &self.settings
    }

    /// Seconds since the world started.
    pub fn time(&self) -> f64 {
        self.truth.t
    }

    /// The true state now.
    pub fn truth(&self) -> Truth {
        self.truth
    }

    /// The firmware's encoder odometry (what SIPs report).
    pub fn odometry(&self) -> &FirmwareOdometry {
        &self.odometry
    }

    /// SETO: the firmware's odometry origin moves to the current pose.
    pub fn reset_odometry(&mut self) {
        self.odometry.reset();
    }

    /// Cumulative encoder distances now, for wheel-speed reports.
    pub fn encoder_snapshot(&self) -> EncoderSnapshot {
        let (l, r) = self.odometry.distances();
        EncoderSnapshot {
            t: self.truth.t,
            left_mm: l,
            right_mm: r,
        }
    }

    /// Instantaneous encoder speeds (left, right), mm/s, unquantized.
    pub fn encoder_speeds(&self) -> (f64, f64) {
        self.encoder_speeds
    }

    /// The motor controller (setpoints, enable and watchdog state).
    pub fn controller(&self) -> &MotorController {
        &self.controller
    }

    /// Passes a motion command to the motor controller. Without effect on a scripted world.
    pub fn command(&mut self, cmd: DriveCommand) {
        self.controller.command(cmd);
    }

    /// The emulator's watchdog expired (true) or a packet arrived again (false).
    pub fn set_watchdog_stopped(&mut self, stopped: bool) {
        self.controller.set_watchdog_stopped(stopped);
    }

    /// Holds a scripted trajectory at its start (the robot at rest) while world time runs on, until
    /// [`World::start_script`]: a live scenario then begins when its robot has a client, so the client sees the whole
    /// opening rest (the gyro bias window) however long it took to connect.
    pub fn hold_script(&mut self) {
        self.script_start = None;
    }

    /// Starts a held scripted trajectory now (no effect if it is already running).
    pub fn start_script(&mut self) {
        if self.script_start.is_none() {
            self.script_start = Some(self.truth.t);
        }
    }

    /// Whether the scripted trajectory is over (always false for a commanded world).
    pub fn finished(&self) -> bool {
        match &self.motion {
            Motion::Scripted(t) => self
                .script_start
                .is_some_and(|start| self.truth.t - start >= t.duration()),
            Motion::Commanded => false,
        }
    }

    /// Starts writing ground truth to `path` as JSON lines of [`Truth`], one every 10 ms of world time.
    pub fn record_truth(&mut self, path: &Path) -> io::Result<()> {
        self.truth_sink = Some(BufWriter::new(File::create(path)?));
        self.next_truth_record = self.truth.t;
        self.write_due_truth()
    }

    /// Flushes the ground-truth file, if any.
    pub fn flush_truth(&mut self) -> io::Result<()> {
        match &mut self.truth_sink {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }

    fn write_due_truth(&mut self) -> io::Result<()> {
        if let Some(w) = &mut self.truth_sink {
            while self.truth.t + 1e-9 >= self.next_truth_record {
                serde_json::to_writer(&mut *w, &self.truth)?;
                w.write_all(b"\n")?;
                self.next_truth_record += TRUTH_INTERVAL;
            }
        }
        Ok(())
    }

    /// Advances the world by `dt` seconds (keep it at or below a few milliseconds).
    pub fn step(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let s = self.settings;
        let n_left = self.slip_left.step(s.slip_sigma, s.slip_tau, dt, &mut self.rng);
        let n_right = self.slip_right.step(s.slip_sigma, s.slip_tau, dt, &mut self.rng);
        let m = self
            .slip_turn
            .step(s.turn_slip_sigma, s.turn_slip_tau, dt, &mut self.rng);
        let axle = s.effective_axle_m() * (1.0 + m);
        let (v_left, v_right, speed, yaw_rate, enc_left, enc_right);
        match &self.motion {
            Motion::Scripted(traj) => {
                let (v, w) = match self.script_start {
                    Some(start) => traj.mean_rates(self.truth.t - start, self.truth.t + dt - start),
                    None => (0.0, 0.0),
                };
                v_left = v - w * axle / 2.0;
                v_right = v + w * axle / 2.0;
                speed = v;
                yaw_rate = w;
                enc_left = v_left * 1000.0 / (s.alpha_left * (1.0 + n_left));
                enc_right = v_right * 1000.0 / (s.alpha_right * (1.0 + n_right));
            }
            Motion::Commanded => {
                let (l, r) = self.controller.update(dt, self.odometry.heading());
                enc_left = l;
                enc_right = r;
                v_left = l / 1000.0 * s.alpha_left * (1.0 + n_left);
                v_right = r / 1000.0 * s.alpha_right * (1.0 + n_right);
                speed = (v_left + v_right) / 2.0;
                yaw_rate = (v_right - v_left) / axle;
            }
        }
        let t = &mut self.truth;
        let mid = t.theta + yaw_rate * dt / 2.0;
        t.x -= speed * dt * mid.sin();
        t.y += speed * dt * mid.cos();
        t.theta += yaw_rate * dt;
        t.distance += speed.abs() * dt;
        t.v_left = v_left;
        t.v_right = v_right;
        t.speed = speed;
        t.yaw_rate = yaw_rate;
        t.t += dt;
        self.encoder_speeds = (enc_left, enc_right);
        self.odometry.integrate(enc_left * dt, enc_right * dt);
        self.check_obstacles();
        if let Err(e) = self.write_due_truth() {
            tracing::warn!("ground truth file: {e}; no longer recording");
            self.truth_sink = None;
        }
    }

    /// Steps in increments of at most `max_dt` until the world's time reaches `t`.
    pub fn advance_to(&mut self, t: f64, max_dt: f64) {
        // A remainder below a millionth of a step is the rounding of summed steps, not time to simulate.
        while self.truth.t < t - max_dt * 1e-6 {
            let dt = (t - self.truth.t).min(max_dt);
            self.step(dt);
        }
    }
}

impl Drop for World {
    fn drop(&mut self) {
        let _ = self.flush_truth();
    }
}

/// The world shared between the real-time clock task and the live device emulators.
#[derive(Clone)]
pub struct SharedWorld(Arc<Mutex<World>>);

/// World step of the real-time clock, seconds (1 kHz).
pub const REALTIME_STEP: f64 = 0.001;

impl SharedWorld {
    /// Shares `world`.
    pub fn new(world: World) -> SharedWorld {
        SharedWorld(Arc::new(Mutex::new(world)))
    }

    /// Locks the world (keep the guard briefly: the clock task steps it every millisecond).
    pub fn lock(&self) -> MutexGuard<'_, World> {
        // A panic while holding the lock leaves a consistent world (every step completes or not at all).
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The true state now.
    pub fn truth(&self) -> Truth {
        self.lock().truth()
    }

    /// Collisions and clearances so far.
    pub fn stats(&self) -> WorldStats {
        self.lock().stats()
    }

    /// Runs the world in real time: every millisecond it is stepped up to the wall-clock time elapsed since this
    /// call (in whole 1 ms steps, so a late tick catches up instead of stretching time). Abort the task to stop it; the
    /// truth file is flushed every second.
    pub fn spawn_realtime(&self) -> tokio::task::JoinHandle<()> {
        let world = self.clone();
        tokio::spawn(async move {
            let start = tokio::time::Instant::now();
            let offset = world.lock().time();
            let mut tick = tokio::time::interval(Duration::from_millis(1));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let mut next_flush = 1.0;
            loop {
                tick.tick().await;
                let elapsed = start.elapsed().as_secs_f64();
                // Whole steps only, so world time (and the truth records) stays on the millisecond grid.
                let target = offset + (elapsed / REALTIME_STEP).floor() * REALTIME_STEP;
                let mut w = world.lock();
                w.advance_to(target, REALTIME_STEP);
                if elapsed >= next_flush {
                    next_flush = elapsed + 1.0;
                    if let Err(e) = w.flush_truth() {
                        tracing::warn!("flushing ground truth: {e}");
                    }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{ProfileLimits, Segment};

    fn paper_beta() -> RobotSettings {
        RobotSettings {
            beta: 200.0 / 180.0,
            quantization_mm_s: 0.0,
            ..RobotSettings::default()
        }
    }

    #[test]
    fn an_encoder_predicted_200_degree_turn_is_a_true_180() {
        let mut w = World::commanded(paper_beta(), 1);
        w.command(DriveCommand::Enable(true));
        w.command(DriveCommand::DHead(200.0));
        w.advance_to(10.0, 0.001);
        let predicted = w.odometry().heading().to_degrees();
        let truth = w.truth().theta.to_degrees();
        assert!((predicted - 200.0).abs() < 0.2, "predicted {predicted}");
        assert!((truth - predicted * 180.0 / 200.0).abs() < 1e-6, "true {truth}");
        assert!(w.truth().x.abs() < 1e-9 && w.truth().y.abs() < 1e-9, "turned in place");
    }

    #[test]
    fn alpha_scales_true_distance_against_the_encoders() {
        let s = RobotSettings {
            alpha_left: 1.05,
            alpha_right: 1.05,
            quantization_mm_s: 0.0,
            ..RobotSettings::default()
        };
        let mut w = World::commanded(s, 1);
        w.command(DriveCommand::Enable(true));
        w.command(DriveCommand::Vel(200.0));
        w.advance_to(5.0, 0.001);
        let (l, r) = w.odometry().distances();
        assert!((l - r).abs() < 1e-9);
        // True distance is alpha times what the encoders counted; the robot drives along +y (paper frame).
        assert!(
            (w.truth().y * 1000.0 - 1.05 * l).abs() < 1e-6,
            "{} vs {}",
            w.truth().y,
            l
        );
        assert!(w.truth().x.abs() < 1e-9);
        assert!((w.truth().distance - w.truth().y).abs() < 1e-9);
    }

    #[test]
    fn scripted_square_closes_and_encoders_see_the_beta_error() {
        let mut segs = Vec::new();
        for _ in 0..4 {
            segs.push(Segment::Straight {
                distance: 2.0,
                speed: 0.3,
            });
            segs.push(Segment::Turn {
                angle: 90.0,
                rate: 45.0,
            });
        }
        let traj = Trajectory {
            segments: segs,
            limits: ProfileLimits::default(),
        };
        let mut w = World::scripted(paper_beta(), traj, 7);
        let end = 60.0;
        w.advance_to(end, 0.001);
        assert!(w.finished());
        let t = w.truth();
        assert!(t.x.abs() < 1e-9 && t.y.abs() < 1e-9, "{t:?}");
        assert!((t.theta.to_degrees() - 360.0).abs() < 1e-9);
        assert!((t.distance - 8.0).abs() < 1e-9);
        assert!((w.odometry().heading().to_degrees() - 400.0).abs() < 1e-6);
    }

    #[test]
    fn a_held_script_waits_at_rest_then_plays_whole() {
        let traj = Trajectory {
            segments: vec![Segment::Straight {
                distance: 1.0,
                speed: 0.5,
            }],
            limits: ProfileLimits::default(),
        };
        let duration = traj.duration();
        let mut w = World::scripted(RobotSettings::default(), traj, 3);
        w.hold_script();
        w.advance_to(5.0, 0.001);
        assert_eq!((w.truth().distance, w.truth().speed), (0.0, 0.0), "held at rest");
        assert!(!w.finished());
        w.start_script();
        w.advance_to(5.0 + duration - 0.1, 0.001);
        assert!(!w.finished());
        w.advance_to(5.0 + duration + 0.01, 0.001);
        assert!(w.finished());
        assert!((w.truth().distance - 1.0).abs() < 1e-6, "{:?}", w.truth());
    }

    #[test]
    fn same_seed_same_world_and_slip_changes_it() {
        let s = RobotSettings {
            slip_sigma: 0.02,
            turn_slip_sigma: 0.05,
            ..RobotSettings::default()
        };
        let run = |seed| {
            let mut w = World::commanded(s, seed);
            w.command(DriveCommand::Enable(true));
            w.command(DriveCommand::Vel(300.0));
            w.command(DriveCommand::RotVel(10.0));
            w.advance_to(5.0, 0.001);
            w.truth()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn driving_into_a_wall_is_one_collision_and_clearances_are_kept() {
        use crate::obstacles::{Person, Structure, StructureKind, Walk};
        let mut w = World::commanded(RobotSettings::default(), 1);
        w.set_obstacles(ObstacleField::new(
            vec![Structure {
                label: "north wall".into(),
                kind: StructureKind::Wall,
                polygon: vec![[-5.0, 2.0], [5.0, 2.0], [5.0, 2.3], [-5.0, 2.3]],
            }],
            vec![Person {
                label: "bystander".into(),
                radius_m: 0.25,
                speed_m_s: 1.0,
                path: vec![[2.0, 0.0]],
                start_s: None,
                start_when_robot_within_m: None,
                walk: Walk::Once,
            }],
        ));
        assert!(
            (w.stats().min_clearance_m.unwrap() - 1.505).abs() < 1e-9,
            "the bystander is nearer than the wall"
        );
        w.command(DriveCommand::Enable(true));
        w.command(DriveCommand::Vel(300.0));
        // The front edge (0.25 m ahead of the centre) reaches the wall at y = 2 when the centre is at 1.75 m.
        w.advance_to(20.0, 0.001);
        let stats = w.stats();
        assert_eq!(stats.collisions, 1, "{stats:?}");
        let hit = &stats.collision_log[0];
        assert_eq!(hit.obstacle, "north wall");
        assert!((hit.y - 1.75).abs() < 0.001, "{hit:?}");
        // Start at 0: the 0.3 m/s after a 1 s ramp at 0.3 m/s^2 covers 1.75 m at t = 1.75 / 0.3 + 0.5.
        assert!((hit.t - (1.75 / 0.3 + 0.5)).abs() < 0.01, "{hit:?}");
        assert_eq!(stats.touching, Vec::<String>::new(), "driven through and out");
        assert_eq!(stats.min_clearance_m, Some(0.0));
        // The bystander 2 m to the right, the body's right edge at x = 0.245: 1.505 m from the disc's edge.
        assert!(
            (stats.min_person_clearance_m.unwrap() - 1.505).abs() < 1e-9,
            "{stats:?}"
        );
    }

    #[test]
    fn truth_file_has_100_records_per_second() {
        let dir = std::env::temp_dir().join(format!("hil-world-truth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("truth.jsonl");
        {
            let mut w = World::commanded(RobotSettings::default(), 1);
            w.record_truth(&path).unwrap();
            w.advance_to(2.0, 0.001);
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let rows: Vec<Truth> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(rows.len(), 201);
        assert!((rows[100].t - 1.0).abs() < 1e-6);
        std::fs::remove_dir_all(&dir).ok();
    }
}
