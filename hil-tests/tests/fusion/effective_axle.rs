//! The effective axle learned from the gyro while turning, in the emulated world: it recovers the world's axle, and
//! after the gyro is lost the odometry fallback's heading is better with it than with a wrong configured beta.

use super::support::{generate, indoor_with, straight, turn, wait};
use hil_tests::world::RobotSettings;
use locd::fusion::{Estimator, EstimatorConfig};
use locd::measurement::Measurement;
use locd::pose::HeadingSource;

/// The corridors scenario's robot (hil-tests/scenarios/corridors.toml): alpha 1.06, beta 200/180, 3.5 % per-side
/// slip over 10 s, 5 % turn slip over 1 s.
fn robot() -> RobotSettings {
    RobotSettings {
        axle_m: 0.6,
        alpha_left: 1.06,
        alpha_right: 1.06,
        beta: 200.0 / 180.0,
        quantization_mm_s: 2.5332,
        slip_sigma: 0.035,
        slip_tau: 10.0,
        turn_slip_sigma: 0.05,
        turn_slip_tau: 1.0,
        ..RobotSettings::default()
    }
}

/// Alpha calibrated, beta configured as `beta` (the true one is 200/180).
fn config(beta: f64, use_in_fallback: bool) -> EstimatorConfig {
    let mut cfg = EstimatorConfig::default();
    cfg.odometry.alpha_left = 1.06;
    cfg.odometry.alpha_right = 1.06;
    cfg.odometry.beta = beta;
    cfg.axle.use_in_fallback = use_in_fallback;
    cfg
}

/// Six 90 degree turns with the gyro, then the gyro lost for three more, all to the left (270 degrees of turning on
/// the wheels, whose errors would cancel between left and right turns).
fn run(seed: u64) -> (Vec<Measurement>, f64, f64) {
    let mut segments = vec![wait(6.0)];
    for _ in 0..9 {
        segments.push(straight(0.4));
        segments.push(turn(90.0));
    }
    segments.push(straight(0.4));
    let (ms, truth) = generate(&indoor_with(robot(), segments, seed));
    // The gyro falls silent once six turns are done: when the world has turned 535 degrees in all.
    let mut turned = 0.0;
    let turns_done = truth
        .windows(2)
        .find(|w| {
            turned += (w[1].theta - w[0].theta).abs();
            turned > 535f64.to_radians()
        })
        .map(|w| w[1].t)
        .unwrap();
    let lost_at = turns_done + 1.0;
    let kept = ms
        .into_iter()
        .filter(|m| !matches!(m, Measurement::Gyro(g) if g.t > lost_at))
        .collect();
    (kept, lost_at, truth.last().unwrap().theta)
}

fn final_heading_error(cfg: EstimatorConfig, ms: &[Measurement], truth_theta: f64) -> (f64, Estimator) {
    let mut est = Estimator::new(cfg);
    for m in ms {
        est.handle(m);
    }
    ((est.local_pose().theta - truth_theta).to_degrees(), est)
}

#[test]
fn the_learned_axle_recovers_the_worlds_and_carries_the_heading_after_the_gyro_is_lost() {
    let true_beta = 200.0 / 180.0;
    let mut lines = String::new();
    for seed in 1..=2 {
        let (ms, lost_at, truth_theta) = run(seed);
        // Configured beta 10 % low: the wheels' heading overturns every turn by 11 %.
        let (learned, est) = final_heading_error(config(1.0, true), &ms, truth_theta);
        let (configured, _) = final_heading_error(config(1.0, false), &ms, truth_theta);
        let (calibrated, _) = final_heading_error(config(true_beta, false), &ms, truth_theta);
        let s = est.status();
        let axle = s.effective_axle;
        lines += &format!(
            "seed {seed}: gyro lost at {lost_at:.1} s; beta {:.4} +- {:.4} from {} turns ({} refused); final heading \
             error learned {learned:+.2} deg, configured 1.0 {configured:+.2} deg, configured 200/180 {calibrated:+.2} deg\n",
            axle.beta, axle.beta_sigma, axle.turns, axle.rejected
        );
        assert_eq!(s.heading_source, HeadingSource::Odometry, "{lines}");
        assert!(axle.in_use && axle.turns >= 5, "{lines}");
        assert!((axle.beta - true_beta).abs() < 3.0 * axle.beta_sigma, "{lines}");
        assert!(axle.beta_sigma < 0.03, "{lines}");
        // Beta configured 10 % off against learned to about 2 %: the rest is the turns' slip, there either way.
        assert!(learned.abs() < configured.abs() / 2.0, "{lines}");
    }
    eprintln!("{lines}");
}
