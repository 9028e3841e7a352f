//! The dead-reckoned pose and its covariance: equations 1-3 integrated step by step, with the covariance carried
//! through the same steps.
//!
//! The filter's P describes the rates over one step and says little about the pose error, which after calibration
//! is dominated by what calibration left (alpha and beta residuals, gyro bias residual). That is modelled as random
//! walks: along-track variance grows with distance, heading variance with time (gyro) or with distance and angle
//! turned (odometry only); position variance across the track then grows through the heading, by the Jacobian of
//! equations 1-2. The densities are per second or per metre, so the result does not depend on the step rate.

use super::config::PoseNoiseConfig;
use super::odometry::{kinematic_step, Pose2};
use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector3};

/// How the heading of a step was obtained, which sets how much heading variance it adds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepHeading {
    Gyro,
    Odometry,
    /// Standing still: the heading is held, nothing is added.
    Still,
}

/// One integration step: distance along the track (m), heading change (rad), duration (s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub distance: f64,
    pub turn: f64,
    pub dt: f64,
    pub heading: StepHeading,
    /// Variance of the gyro bias during the step, (rad/s)^2 (0 without the gyro).
    pub bias_var: f64,
}

/// Heading variance one step adds, rad^2, for a heading whose covariance with the bias error is `gyro_time` times
/// the step's bias variance (`CovariantPose::gyro_time`): the random walk of the step's heading source, plus, with
/// the gyro, the bias error acting on it. A bias error held over T seconds puts var(bias) T^2 on the heading, so a
/// step of dt adds var(bias) ((T + dt)^2 - T^2), that is 2 cov(heading, bias) dt + var(bias) dt^2.
pub fn turn_variance(step: &Step, noise: &PoseNoiseConfig, gyro_time: f64) -> f64 {
    let d = step.distance;
    match step.heading {
        StepHeading::Gyro => {
            let held_bias = step.bias_var * ((gyro_time + step.dt).powi(2) - gyro_time * gyro_time);
            noise.gyro_heading_sigma_per_sqrt_s.powi(2) * step.dt.abs() + held_bias
        }
        StepHeading::Odometry => {
            noise.odometry_heading_sigma_per_sqrt_m.powi(2) * d.abs()
                + noise.odometry_heading_sigma_per_sqrt_rad.powi(2) * step.turn.abs()
        }
        StepHeading::Still => 0.0,
    }
}

/// A pose with its covariance over (x m, y m, theta rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CovariantPose {
    pub pose: Pose2,
    pub cov: Matrix3<f64>,
    /// The covariance of the heading's error with the gyro bias's error over the bias's variance (`bias_var`), s:
    /// the seconds a bias error of today's variance has been acting on the heading since it was last observed.
    /// While the bias is only updated, it is the gyro time since then (an update scales both alike); the bias's
    /// random walk adds variance the heading has not integrated yet, so as the walk grows the variance this time
    /// shrinks by the ratio (otherwise the walk of the last second would count as held over the whole run:
    /// 2/3 sigma_walk^2 T^3 on the heading instead of the 1/3 a walk integrates to).
    pub gyro_time: f64,
    /// The bias variance of the last gyro step, (rad/s)^2 (0 before the first).
    pub bias_var: f64,
    /// Covariance of (x, y, theta) with the slip both wheel pairs share now (`pose_noise.slip_sigma`; its own
    /// variance is the stationary sigma^2): the slip is not estimated, but its correlation over time is what
    /// makes the along-track error of a stretch grow with its length.
    pub slip_cov: Vector3<f64>,
}

impl Default for CovariantPose {
    fn default() -> Self {
        CovariantPose {
            pose: Pose2::default(),
            cov: Matrix3::zeros(),
            gyro_time: 0.0,
            bias_var: 0.0,
            slip_cov: Vector3::zeros(),
        }
    }
}

impl CovariantPose {
    /// Advances the pose by one step of equations 1-3 and the covariance by its Jacobians plus the step's noise.
    pub fn advance(&mut self, step: &Step, noise: &PoseNoiseConfig) {
        let next = kinematic_step(self.pose, step.distance, step.turn);
        let (s, c) = next.theta.sin_cos();
        let d = step.distance;
        // x' = x - d sin(theta + turn), y' = y + d cos(theta + turn), theta' = theta + turn.
        let f = Matrix3::new(1.0, 0.0, -d * c, 0.0, 1.0, -d * s, 0.0, 0.0, 1.0);
        // Jacobian with respect to (distance, turn).
        let g = Matrix3x2::new(-s, -d * c, c, -d * s, 0.0, 1.0);
        let var_distance = noise.distance_sigma_per_sqrt_m.powi(2) * d.abs();
        if step.heading == StepHeading::Gyro {
            self.hold_bias_var(step.bias_var);
        }
        let var_turn = turn_variance(step, noise, self.gyro_time);
        let n = Matrix2::new(var_distance, 0.0, 0.0, var_turn);
        let mut cov = f * self.cov * f.transpose() + g * n * g.transpose();
        let slip_var = noise.slip_sigma.powi(2);
        if slip_var > 0.0 {
            // The state augmented by the shared slip: the step's distance is d (1 + slip), so d x' / d slip is the
            // step's displacement; the slip decays as a first-order Gauss-Markov process and keeps its variance.
            let moved = Vector3::new(-d * s, d * c, 0.0);
            let carried = f * self.slip_cov;
            cov += carried * moved.transpose() + moved * carried.transpose() + moved * moved.transpose() * slip_var;
            let decay = (-step.dt.max(0.0) / noise.slip_correlation_s).exp();
            self.slip_cov = (carried + moved * slip_var) * decay;
        }
        self.cov = (cov + cov.transpose()) * 0.5;
        self.pose = next;
        if step.heading == StepHeading::Gyro {
            self.gyro_time += step.dt;
        }
    }

    /// The bias's variance is `bias_var` from now: grown by its walk, whose new part is independent of the heading's
    /// error, so the held time shrinks to keep the covariance; lowered by an update, which scales the covariance
    /// with the variance, so the time stays.
    pub fn hold_bias_var(&mut self, bias_var: f64) {
        if self.bias_var > 0.0 && bias_var > self.bias_var {
            self.gyro_time *= self.bias_var / bias_var;
        }
        self.bias_var = bias_var;
    }

    /// A bias error acts on the heading afresh from now: the heading was just observed (its variance set from the
    /// observation), or integrated again with a bias a rest just measured.
    pub fn restart_bias_time(&mut self) {
        self.gyro_time = 0.0;
    }

    /// Row-major covariance, as published.
    pub fn cov_array(&self) -> [f64; 9] {
        let m = &self.cov;
        [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_grows_with_distance_and_does_not_depend_on_the_step_rate() {
        let noise = PoseNoiseConfig::default();
        let run = |steps: usize| {
            let mut p = CovariantPose::default();
            let total = 20.0;
            for _ in 0..steps {
                let step = Step {
                    distance: total / steps as f64,
                    turn: 0.0,
                    dt: 50.0 / steps as f64,
                    heading: StepHeading::Gyro,
                    bias_var: 0.0,
                };
                p.advance(&step, &noise);
            }
            p
        };
        let coarse = run(100);
        let fine = run(10_000);
        assert!((coarse.pose.y - 20.0).abs() < 1e-9 && (fine.pose.y - 20.0).abs() < 1e-9);
        // Along track: 0.02^2 * 20 m.
        assert!((fine.cov[(1, 1)] - 0.008).abs() < 1e-12);
        // Across track: heading random walk integrated over the path, sigma^2 * v^2 * T^3 / 3 in the limit.
        let expected = 0.002f64.powi(2) * 50.0 * 20.0f64.powi(2) / 3.0;
        assert!(
            (fine.cov[(0, 0)] - expected).abs() / expected < 1e-3,
            "{} vs {expected}",
            fine.cov[(0, 0)]
        );
        assert!((coarse.cov[(0, 0)] - expected).abs() / expected < 0.05);
        assert!(fine.cov.cholesky().is_some());
    }

    #[test]
    fn shared_slip_grows_the_along_track_variance_as_an_integrated_gauss_markov_process() {
        let (sigma, tau) = (0.025, 10.0);
        let noise = PoseNoiseConfig {
            distance_sigma_per_sqrt_m: 0.0,
            slip_sigma: sigma,
            slip_correlation_s: tau,
            ..PoseNoiseConfig::default()
        };
        let drive = |seconds: f64, noise: &PoseNoiseConfig| {
            let mut p = CovariantPose::default();
            let step = Step {
                distance: 0.004,
                turn: 0.0,
                dt: 0.01,
                heading: StepHeading::Gyro,
                bias_var: 0.0,
            };
            for _ in 0..(seconds / 0.01).round() as usize {
                p.advance(&step, noise);
            }
            p
        };
        // At 0.4 m/s: 2 sigma^2 tau^2 (T/tau - 1 + exp(-T/tau)) v^2; over 5 s nearly (sigma v T)^2, growing with
        // the square of the distance, over 60 s nearly 2 sigma^2 tau v d, with the distance.
        for t in [5.0f64, 60.0] {
            let expected = 2.0 * sigma * sigma * tau * tau * (t / tau - 1.0 + (-t / tau).exp()) * 0.16;
            let along = drive(t, &noise).cov[(1, 1)];
            assert!(
                (along - expected).abs() < 0.01 * expected,
                "{t} s: {along} vs {expected}"
            );
        }
        // Not modelled: the random walk alone, and nothing carried.
        let without = drive(60.0, &PoseNoiseConfig::default());
        assert!((without.cov[(1, 1)] - 0.02f64.powi(2) * 24.0).abs() < 1e-9);
        assert_eq!(without.slip_cov, Vector3::zeros());
    }

    #[test]
    fn a_walking_bias_puts_a_third_of_its_walk_times_t_cubed_on_the_heading() {
        // The bias known to s0 at the start, walking by w per root second: the heading's error, the bias error
        // integrated, has variance s0^2 T^2 + w^2 T^3 / 3, where holding today's variance over the whole time
        // gave 2/3 for the walk.
        let noise = PoseNoiseConfig {
            gyro_heading_sigma_per_sqrt_s: 0.0,
            ..PoseNoiseConfig::default()
        };
        let (s0, w, t) = (1e-4f64, 2e-5f64, 300.0f64);
        let mut p = CovariantPose::default();
        let n = 30_000;
        for k in 1..=n {
            let dt = t / n as f64;
            p.advance(
                &Step {
                    distance: 0.0,
                    turn: 0.0,
                    dt,
                    heading: StepHeading::Gyro,
                    bias_var: s0 * s0 + w * w * dt * k as f64,
                },
                &noise,
            );
        }
        let expected = s0 * s0 * t * t + w * w * t.powi(3) / 3.0;
        let got = p.cov[(2, 2)];
        assert!((got - expected).abs() < 0.01 * expected, "{got} vs {expected}");
        // An update that halves the bias's variance halves its covariance with the heading: the time stays.
        let held = p.gyro_time;
        p.hold_bias_var(p.bias_var * 0.5);
        assert_eq!(p.gyro_time, held);
    }

    #[test]
    fn standing_still_adds_nothing() {
        let mut p = CovariantPose {
            cov: Matrix3::identity() * 0.1,
            ..Default::default()
        };
        p.advance(
            &Step {
                distance: 0.0,
                turn: 0.0,
                dt: 10.0,
                heading: StepHeading::Still,
                bias_var: 0.0,
            },
            &PoseNoiseConfig::default(),
        );
        assert_eq!(p.cov, Matrix3::identity() * 0.1);
    }
}
