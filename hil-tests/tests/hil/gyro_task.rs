//! The daemon's gyro task against the emulated ADC board on a real pty, in real time: set-up, 100 Hz samples with
//! none lost, faults counted exactly, unplug and replug, STOP at shutdown; a minute at rest beside the robot task
//! with the estimator's bias estimate judged against the emulator's truth; and the Pioneer's GYROpac reading the
//! same world's turn as the ADC board.

use std::time::Duration;

use std::sync::{Arc, Mutex};

use crate::support::{device_context, Scratch, TaskEnds};
use hil_tests::emu::gyro_board::GyroBoardParams;
use hil_tests::emu::gyro_pty::{GyroEmulator, GyroEmulatorHandle};
use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorSettings, GYROPAC_DEG_S_PER_COUNT};
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use locd::clock::Clock;
use locd::devices::gyro::{run, GyroConfig};
use locd::devices::robot::{self, MotionCommand, RobotConfig};
use locd::devices::status::{DeviceState, DeviceStatus};
use locd::devices::DeviceKind;
use locd::fusion::{Estimator, EstimatorConfig, GyroBiasState, GyroBiasStatus};
use locd::measurement::{GyroRate, GyroSource, Measurement};
use locd_types::Truth;
use p2os::gyropac::GYRO_SAMPLE_PERIOD;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

const DEADLINE: Duration = Duration::from_secs(15);

async fn samples(rx: &mut mpsc::Receiver<Measurement>, n: usize) -> Vec<GyroRate> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        match tokio::time::timeout(DEADLINE, rx.recv()).await {
            Ok(Some(Measurement::Gyro(g))) => out.push(g),
            Ok(Some(other)) => panic!("not a gyro sample: {other:?}"),
            Ok(None) => panic!("gyro task ended"),
            Err(_) => panic!("only {} of {n} samples within {DEADLINE:?}", out.len()),
        }
    }
    out
}

async fn wait_status(status: &mut watch::Receiver<DeviceStatus>, what: &str, f: impl FnMut(&DeviceStatus) -> bool) {
    crate::support::wait_status(status, what, DEADLINE, f).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gyro_driver_against_the_emulated_board_on_a_pty() {
    let scratch = Scratch::new("gyro");
    let world = SharedWorld::new(World::commanded(RobotSettings::default(), 7));
    let world_clock = world.spawn_realtime();
    let device = PtyDevice::create(&scratch.dir, "gyro").unwrap();
    let link = device.link_path().to_path_buf();
    let (emulator, emulator_task) = GyroEmulator::new(GyroBoardParams::default(), world, device).spawn();

    let (ctx, ends) = device_context(DeviceKind::Gyro, &link);
    let (mut rx, mut status, cancel) = (ends.measurements, ends.status, ends.cancel);
    let config = GyroConfig {
        path: link.clone(),
        ..GyroConfig::default()
    };
    let task = tokio::spawn(run(config, ctx));

    // Three seconds of samples at 100 Hz, none lost, at rest reading the emulated bias.
    let first = samples(&mut rx, 300).await;
    {
        let s = status.borrow().clone();
        assert_eq!(s.state, DeviceState::Connected);
        assert_eq!(s.path, link.display().to_string());
        assert_eq!(
            s.identity.get("model").map(String::as_str),
            Some("locd-emu QRS14 ADC12")
        );
        assert_eq!((s.lost, s.rejects), (0, 0), "{s:?}");
    }
    let mut spacing: Vec<f64> = first.windows(2).map(|w| w[1].t - w[0].t).collect();
    spacing.sort_by(f64::total_cmp);
    let median = spacing[spacing.len() / 2];
    assert!((median - 0.01).abs() < 20e-6, "median spacing {median}");
    let mean_rate = first.iter().map(|g| g.rate).sum::<f64>() / first.len() as f64;
    assert!(
        (mean_rate - emulator.true_bias_dps()).abs() < 0.02,
        "mean rate {mean_rate}"
    );

    // Faults on demand: every dropped or corrupted frame is one lost frame, and the stream carries on.
    emulator.set_faults(|f| {
        f.drop_next = 3;
        f.corrupt_next = 5;
    });
    wait_status(&mut status, "8 frames lost", |s| s.lost >= 8).await;
    samples(&mut rx, 100).await;
    {
        let s = status.borrow().clone();
        assert_eq!(s.lost, 8, "{s:?}");
        assert!((1..=6).contains(&s.rejects), "{s:?}");
        assert_eq!(s.state, DeviceState::Connected);
    }

    // Unplug: the driver sees the port close and reports the board lost; replug: it is back on its own.
    emulator.line().unplug().await;
    wait_status(&mut status, "lost", |s| s.state == DeviceState::Lost).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    emulator.line().replug().await.unwrap();
    let replugged = tokio::time::Instant::now();
    wait_status(&mut status, "reconnected", |s| {
        s.state == DeviceState::Connected && s.reconnects == 1
    })
    .await;
    let back = replugged.elapsed();
    assert!(back < Duration::from_secs(3), "back after {back:?}");
    let resumed = samples(&mut rx, 100).await;
    assert!(resumed.windows(2).all(|w| w[1].t > w[0].t));

    // Shutdown: the driver leaves the board stopped.
    cancel.cancel();
    tokio::time::timeout(DEADLINE, task)
        .await
        .expect("task ends at cancel")
        .unwrap();
    let stop_deadline = tokio::time::Instant::now() + DEADLINE;
    while emulator.is_streaming() {
        assert!(
            tokio::time::Instant::now() < stop_deadline,
            "board still streaming after shutdown"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    emulator_task.abort();
    world_clock.abort();
}

/// The ADC board and the Pioneer on ptys in one world, each served by the daemon's own task, both tasks stamping
/// with one clock as in the daemon; and the world's truth sampled on that clock.
struct Rig {
    _scratch: Scratch,
    world: SharedWorld,
    clock: Clock,
    board: GyroEmulatorHandle,
    gyro: TaskEnds,
    robot: TaskEnds,
    commands: mpsc::Sender<MotionCommand>,
    truth: Arc<Mutex<Vec<(f64, Truth)>>>,
    background: Vec<JoinHandle<()>>,
}

impl Rig {
    async fn start(name: &str, seed: u64, gyropac: bool) -> Rig {
        let scratch = Scratch::new(name);
        let world = SharedWorld::new(World::commanded(RobotSettings::default(), seed));
        let mut background = vec![world.spawn_realtime()];

        let gyro_dev = PtyDevice::create(&scratch.dir, "gyro").unwrap();
        let gyro_link = gyro_dev.link_path().to_path_buf();
        let (board, board_task) = GyroEmulator::new(GyroBoardParams::default(), world.clone(), gyro_dev).spawn();
        let robot_dev = PtyDevice::create(&scratch.dir, "robot").unwrap();
        let robot_link = robot_dev.link_path().to_path_buf();
        let settings = RobotEmulatorSettings {
            seed,
            ..RobotEmulatorSettings::default()
        };
        let (_robot_emu, robot_emu_task) = RobotEmulator::new(settings, world.clone(), robot_dev).spawn();
        background.extend([board_task, robot_emu_task]);

        let (gyro_ctx, gyro) = device_context(DeviceKind::Gyro, &gyro_link);
        let (mut robot_ctx, mut robot) = device_context(DeviceKind::Robot, &robot_link);
        robot_ctx.clock = gyro_ctx.clock;
        let clock = gyro_ctx.clock;
        let (commands, command_rx) = mpsc::channel(16);
        let gyro_config = GyroConfig {
            path: gyro_link,
            ..GyroConfig::default()
        };
        let robot_config = RobotConfig {
            path: robot_link,
            gyropac,
            ..RobotConfig::default()
        };
        background.push(tokio::spawn(run(gyro_config, gyro_ctx)));
        background.push(tokio::spawn(robot::run(
            robot_config,
            robot_ctx,
            robot::RobotChannels::new(command_rx).0,
        )));

        let truth = Arc::new(Mutex::new(Vec::new()));
        let sampled = truth.clone();
        let w = world.clone();
        background.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(5));
            loop {
                tick.tick().await;
                let t = w.truth();
                sampled.lock().unwrap().push((clock.now(), t));
            }
        }));
        crate::support::wait_status(&mut robot.status, "robot connected", DEADLINE, |s| {
            s.state == DeviceState::Connected
        })
        .await;
        Rig {
            _scratch: scratch,
            world,
            clock,
            board,
            gyro,
            robot,
            commands,
            truth,
            background,
        }
    }

    /// The next measurement from either task, in arrival order.
    async fn next(&mut self) -> Measurement {
        let next = tokio::time::timeout(DEADLINE, async {
            tokio::select! {
                m = self.gyro.measurements.recv() => m,
                m = self.robot.measurements.recv() => m,
            }
        })
        .await;
        match next {
            Ok(Some(m)) => m,
            Ok(None) => panic!("a device task ended"),
            Err(_) => panic!("no measurement within {DEADLINE:?}"),
        }
    }

    /// The world's yaw (radians, unwrapped) at time t of the daemon's clock, from the nearest truth sample.
    fn theta_at(&self, t: f64) -> f64 {
        let truth = self.truth.lock().unwrap();
        let i = truth.partition_point(|(tc, _)| *tc < t).min(truth.len() - 1);
        truth[i].1.theta
    }

    /// Mean true yaw rate (deg/s) over [a, b) of the daemon's clock, and its spread (max - min).
    fn true_rate(&self, a: f64, b: f64) -> (f64, f64) {
        let truth = self.truth.lock().unwrap();
        let rates: Vec<f64> = truth
            .iter()
            .filter(|(t, _)| (a..b).contains(t))
            .map(|(_, s)| s.yaw_rate.to_degrees())
            .collect();
        let (lo, hi) = rates
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), &r| (lo.min(r), hi.max(r)));
        (rates.iter().sum::<f64>() / rates.len() as f64, hi - lo)
    }

    async fn shutdown(self) {
        self.gyro.cancel.cancel();
        self.robot.cancel.cancel();
        // Let the tasks say goodbye (STOP, CLOSE) before the emulators go.
        tokio::time::sleep(Duration::from_millis(200)).await;
        for task in self.background {
            task.abort();
        }
    }
}

fn bias_status(e: &Estimator) -> GyroBiasStatus {
    e.status().gyro_bias
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_minute_at_rest_none_lost_and_the_bias_within_a_hundredth() {
    let mut rig = Rig::start("gyro-minute", 21, false).await;
    let mut estimator = Estimator::new(EstimatorConfig::default());
    let mut adc: Vec<GyroRate> = Vec::new();
    let mut first_still_sip = None;
    let mut known: Option<(f64, f64, f64)> = None;
    let mut sips = 0;
    // A minute of 100 Hz samples, by the samples' own timestamps.
    while adc.len() < 2 || adc.last().unwrap().t - adc[0].t < 60.0 {
        let m = rig.next().await;
        match &m {
            Measurement::Wheels(w) => {
                assert_eq!((w.left, w.right), (0.0, 0.0), "the robot is at rest");
                first_still_sip.get_or_insert(w.t);
                sips += 1;
            }
            Measurement::Gyro(g) => {
                assert_eq!(g.source, GyroSource::Adc);
                adc.push(g.clone());
            }
            Measurement::Gps(_) => unreachable!(),
        }
        estimator.handle(&m);
        let b = bias_status(&estimator);
        if known.is_none() && b.state == GyroBiasState::Known {
            known = Some((m.t(), b.bias_deg_s.unwrap(), rig.board.true_bias_dps()));
        }
    }
    let status = rig.gyro.status.borrow().clone();
    let board = rig.board.stats();

    // None lost: not by the driver's sequence check, not by the samples' times, not at the emulator.
    let span = adc.last().unwrap().t - adc[0].t;
    let largest_gap = adc.windows(2).map(|w| w[1].t - w[0].t).fold(0.0, f64::max);
    eprintln!(
        "minute at rest: {} samples over {span:.3} s ({:.3} Hz), largest gap {:.2} ms, {sips} SIPs; driver {status:?}; board {board:?}; pty dropped {} bytes",
        adc.len(),
        (adc.len() - 1) as f64 / span,
        largest_gap * 1e3,
        rig.board.dropped_bytes()
    );
    assert_eq!((status.lost, status.rejects), (0, 0), "{status:?}");
    // By the timestamps, 100 Hz. (The host times come from the board clock as the driver maps it, its rate
    // estimated online, so the span is good to a few hundred ppm: the exact count is the sequence check above.)
    let stamped_hz = (adc.len() - 1) as f64 / span;
    assert!((99.5..100.5).contains(&stamped_hz), "{stamped_hz} Hz");
    assert!(largest_gap < 0.015, "a {largest_gap:.4} s gap");
    // The board's count runs ahead of what arrived by at most the frames on the wire.
    assert!(board.frames_sent.abs_diff(adc.len() as u64) <= 3, "{board:?}");
    assert_eq!(
        (board.frames_dropped, board.frames_corrupted, board.overruns),
        (0, 0, 0)
    );
    assert_eq!(rig.board.dropped_bytes(), 0, "the driver kept up with the pty");
    assert!((580..=610).contains(&sips), "{sips} SIPs");

    // The start-up window: 5 s of standing still after the settle time, then the bias is known.
    let (t_known, bias, truth) = known.expect("bias known");
    let after = t_known - first_still_sip.unwrap();
    eprintln!(
        "bias known {after:.2} s after the first still SIP: {bias:.4} deg/s, emulator's truth {truth:.4} deg/s, error {:+.4}",
        bias - truth
    );
    assert!((5.0..6.5).contains(&after), "bias known after {after:.2} s");
    assert!((bias - truth).abs() < 0.01, "bias {bias} vs truth {truth}");

    // Standing still for the rest of the minute, zero-velocity updates follow the bias (it wanders slowly).
    let end = bias_status(&estimator);
    let truth_end = rig.board.true_bias_dps();
    let bias_end = end.bias_deg_s.unwrap();
    eprintln!(
        "after a minute: bias {bias_end:.4} deg/s, truth {truth_end:.4} (error {:+.4}), {} zero-velocity updates, {} restarts",
        bias_end - truth_end,
        end.zupt_updates,
        end.restarts
    );
    assert!(
        (bias_end - truth_end).abs() < 0.01,
        "bias {bias_end} vs truth {truth_end}"
    );
    assert!(end.zupt_updates >= 20, "{end:?}");
    assert_eq!(end.restarts, 0);

    // A fault burst: frames dropped, bits flipped, noise between frames, for 2 s; then clean again. Every
    // dropped or corrupted frame is exactly one lost frame, noise costs none, and the stream carries on.
    rig.board.set_faults(|f| {
        f.drop_probability = 0.05;
        f.corrupt_probability = 0.1;
    });
    let line0 = rig.board.line().stats();
    rig.board.line().set_faults(|f| f.garbage_probability = 0.1);
    let drain = |rig: &mut Rig| {
        while let Ok(m) = rig.gyro.measurements.try_recv() {
            assert!(matches!(m, Measurement::Gyro(_)));
        }
    };
    let burst_end = tokio::time::Instant::now() + Duration::from_secs(2);
    while tokio::time::Instant::now() < burst_end {
        drain(&mut rig);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    rig.board.set_faults(|f| {
        f.drop_probability = 0.0;
        f.corrupt_probability = 0.0;
    });
    rig.board.line().set_faults(|f| f.garbage_probability = 0.0);
    let b = rig.board.stats();
    let noise_bursts = rig.board.line().stats().garbage_bursts - line0.garbage_bursts;
    let expected = b.frames_dropped + b.frames_corrupted;
    let mut status_rx = rig.gyro.status.clone();
    crate::support::wait_status(&mut status_rx, "every fault counted", DEADLINE, |s| s.lost >= expected).await;
    let after_burst = tokio::time::Instant::now() + Duration::from_millis(500);
    while tokio::time::Instant::now() < after_burst {
        drain(&mut rig);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let s = rig.gyro.status.borrow().clone();
    eprintln!(
        "fault burst: {} dropped, {} corrupted, {} noise bursts; driver lost {}, rejects {}",
        b.frames_dropped, b.frames_corrupted, noise_bursts, s.lost, s.rejects
    );
    assert!(
        b.frames_dropped >= 3 && b.frames_corrupted >= 8 && noise_bursts >= 8,
        "{b:?}"
    );
    assert_eq!(s.lost, expected, "{s:?} {b:?}");
    assert!(s.rejects > b.frames_corrupted / 2, "{s:?} {b:?}");
    assert!(s.rejects <= b.frames_corrupted + noise_bursts / 10 + 1, "{s:?} {b:?}");
    assert_eq!(s.state, DeviceState::Connected);
    samples(&mut rig.gyro.measurements, 50).await;
    rig.shutdown().await;
}

/// Bias-corrected samples of one source in [a, b).
fn corrected(samples: &[GyroRate], bias: f64, a: f64, b: f64) -> Vec<(f64, f64)> {
    samples
        .iter()
        .filter(|g| (a..b).contains(&g.t))
        .map(|g| (g.t, g.rate - bias))
        .collect()
}

fn mean(v: &[(f64, f64)]) -> f64 {
    v.iter().map(|(_, r)| r).sum::<f64>() / v.len() as f64
}

/// Heading change, degrees, integrated from the samples, each held until the next (the last for `period`): by their
/// timestamps rather than a nominal rate, so a reading delayed on a loaded machine is not miscounted.
fn integrated(v: &[(f64, f64)], period: f64) -> f64 {
    let held = v.windows(2).map(|w| w[0].1 * (w[1].0 - w[0].0)).sum::<f64>();
    held + v.last().map_or(0.0, |(_, r)| r * period)
}

/// One estimator per gyro source, each also fed the robot's wheels, so each finds its own gyro's bias at rest; and
/// each source's raw samples.
struct PerSource {
    by_adc: Estimator,
    by_pac: Estimator,
    adc: Vec<GyroRate>,
    pac: Vec<GyroRate>,
}

impl PerSource {
    fn new() -> PerSource {
        PerSource {
            by_adc: Estimator::new(EstimatorConfig::default()),
            by_pac: Estimator::new(EstimatorConfig::default()),
            adc: Vec::new(),
            pac: Vec::new(),
        }
    }

    fn feed(&mut self, m: &Measurement) {
        match m {
            Measurement::Gyro(g) if g.source == GyroSource::Adc => {
                self.adc.push(g.clone());
                self.by_adc.handle(m);
            }
            Measurement::Gyro(g) => {
                self.pac.push(g.clone());
                self.by_pac.handle(m);
            }
            Measurement::Wheels(_) => {
                self.by_adc.handle(m);
                self.by_pac.handle(m);
            }
            Measurement::Gps(_) => unreachable!("no GPS in this rig"),
        }
    }

    fn both_known(&self) -> bool {
        [&self.by_adc, &self.by_pac]
            .iter()
            .all(|e| bias_status(e).state == GyroBiasState::Known)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gyropac_and_the_adc_board_read_the_same_turn() {
    let mut rig = Rig::start("gyropac", 33, true).await;
    let mut sources = PerSource::new();
    let started = tokio::time::Instant::now();
    while !sources.both_known() {
        let m = rig.next().await;
        sources.feed(&m);
        assert!(
            started.elapsed() < Duration::from_secs(15),
            "biases not known after 15 s"
        );
    }
    let bias_adc = bias_status(&sources.by_adc).bias_deg_s.unwrap();
    let bias_pac = bias_status(&sources.by_pac).bias_deg_s.unwrap();
    let pac_truth = RobotEmulatorSettings::default().gyropac.bias_deg_s;
    eprintln!(
        "biases at rest: ADC {bias_adc:.4} deg/s (truth {:.4}), GYROpac {bias_pac:.4} deg/s (emulated {pac_truth})",
        rig.board.true_bias_dps()
    );
    assert!((bias_adc - rig.board.true_bias_dps()).abs() < 0.01);
    // 0.3 deg/s of noise over 5 s of 40 Hz readings, on a 0.954 deg/s step.
    assert!((bias_pac - pac_truth).abs() < 0.25, "GYROpac bias {bias_pac}");

    // A turn on the spot at 45 deg/s for 3 s, then stop and stand until both wheels have been still for 1 s.
    let t0 = rig.clock.now();
    let theta0 = rig.world.truth().theta;
    rig.commands
        .send(MotionCommand::Velocity { mm_s: 0.0, deg_s: 45.0 })
        .await
        .unwrap();
    let turn_end = t0 + 3.0;
    let mut still_since = None;
    loop {
        let m = rig.next().await;
        sources.feed(&m);
        let now = rig.clock.now();
        if now >= turn_end && still_since.is_none() {
            rig.commands.send(MotionCommand::Stop).await.unwrap();
            still_since = Some(f64::MAX);
        }
        if let (Measurement::Wheels(w), Some(since)) = (&m, still_since.as_mut()) {
            if w.left != 0.0 || w.right != 0.0 {
                *since = f64::MAX;
            } else if *since == f64::MAX {
                *since = w.t;
            }
            if w.t - *since >= 1.0 {
                break;
            }
        }
        assert!(now - t0 < 15.0, "the turn did not end");
    }
    let t1 = rig.clock.now() - 0.1;
    let turned_true = (rig.theta_at(t1) - theta0).to_degrees();

    // Rates over the turn, in 0.5 s bins where the true rate is steady: both sources agree with each other and
    // with the world's truth within one GYROpac count.
    let (adc, pac) = (&sources.adc, &sources.pac);
    let mut steady_bins = 0;
    let mut worst: (f64, f64) = (0.0, 0.0);
    let mut a = t0;
    while a + 0.5 <= t1 {
        let b = a + 0.5;
        // Steady with a margin either side: a GYROpac reading is stamped from its packet's arrival, up to a SIP
        // period late on a loaded machine, so readings from the ramp must not fall into a steady bin.
        let (truth, spread) = rig.true_rate(a - 0.25, b + 0.25);
        if truth.abs() > 10.0 && spread < 0.5 {
            let r_adc = mean(&corrected(adc, bias_adc, a, b));
            let r_pac = mean(&corrected(pac, bias_pac, a, b));
            eprintln!(
                "  [{:.1}, {:.1}) s: truth {truth:.3} deg/s, ADC {r_adc:.3}, GYROpac {r_pac:.3}",
                a - t0,
                b - t0
            );
            worst.0 = worst.0.max((r_adc - truth).abs());
            worst.1 = worst.1.max((r_pac - truth).abs().max((r_pac - r_adc).abs()));
            steady_bins += 1;
        }
        a = b;
    }
    let turned_adc = integrated(&corrected(adc, bias_adc, t0, t1), 0.01);
    let turned_pac = integrated(&corrected(pac, bias_pac, t0, t1), GYRO_SAMPLE_PERIOD);
    eprintln!(
        "turn: truth {turned_true:.2} deg, ADC {turned_adc:.2} deg, GYROpac {turned_pac:.2} deg; {steady_bins} steady bins, worst ADC error {:.3} deg/s, worst GYROpac disagreement {:.3} deg/s (one count {GYROPAC_DEG_S_PER_COUNT:.3})",
        worst.0, worst.1
    );
    assert!(steady_bins >= 3, "{steady_bins} steady bins");
    // The QRS14's scale error (0.2 %) and its noise stay well inside a GYROpac count.
    assert!(worst.0 < 0.2, "ADC off the truth by {} deg/s", worst.0);
    assert!(worst.1 < GYROPAC_DEG_S_PER_COUNT, "GYROpac off by {} deg/s", worst.1);
    assert!((100.0..170.0).contains(&turned_true), "turned {turned_true} deg");
    assert!((turned_adc - turned_true).abs() < 0.5, "ADC turned {turned_adc} deg");
    // Within a count of rate error held over the 3 s turn (its readings' stamps are as good as their packets'
    // arrival times, which a loaded machine spreads).
    assert!(
        (turned_pac - turned_true).abs() < 3.0 * GYROPAC_DEG_S_PER_COUNT,
        "GYROpac turned {turned_pac} deg"
    );
    rig.shutdown().await;
}
