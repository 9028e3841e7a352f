//! The paper's three techniques side by side on one input, scored by Table 1's metric (final position error over
//! distance travelled), with the error over time and the tracks the figures (`crate::plot`) draw: what `locd eval` and `locd demo`
//! print and the accuracy tests assert on.
//!
//! The techniques differ only in configuration: simple odometry has alpha = beta = 1 and no gyro, calibrated
//! odometry has the configured alpha and beta and no gyro, the Kalman filter is the configuration as given in
//! `mode = "switch"` (the paper's), the fused one the same in `mode = "fuse"`. All see the same wheels and GPS; only
//! the last two see the gyro. Each is scored on its global pose where a datum
//! exists (the truth is in the datum's frame), else on its local pose.
//!
//! Beside them the *oracle*: the calibrated wheel distance integrated along the true heading. No estimator that
//! takes its distance from the wheels can do better on average, since the heading is perfect and only wheel slip
//! and speed quantisation are left; an estimator's ratio to it says how far from that floor it is.
//!
//! Each run also says whether its reported covariance is honest: the NEES of its position error against the
//! reported position covariance (`Nees`), for the scored pose and for the local one.

use crate::fusion::odometry::{kinematic_step, CalibratedOdometry, Pose2};
use crate::fusion::{Estimator, EstimatorConfig, EstimatorMode};
use crate::measurement::Measurement;
use crate::pose::{PlanarPose, Pose, PoseSource};
use locd_types::Truth;
use p2os::odometry::wrap_angle;
use std::fmt::Write as _;
use thiserror::Error;

/// Why an input cannot be scored.
#[derive(Debug, Error, PartialEq)]
pub enum EvalError {
    #[error("no ground truth")]
    NoTruth,
    #[error("no measurements")]
    NoMeasurements,
    #[error("interval must be > 0")]
    Interval,
    #[error("the ground truth shows no travel by the last measurement: Table 1's metric divides by the distance")]
    NoTravel,
}

/// The three techniques of Table 1, and the fused mode beside them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Technique {
    SimpleOdometry,
    CalibratedOdometry,
    /// the paper's filter with GPS switched in time (`estimator.mode = "switch"`)
    KalmanFilter,
    /// the same local pose, the global one from the fused EKF (`estimator.mode = "fuse"`)
    Fused,
}

impl Technique {
    pub const ALL: [Technique; 4] = [
        Technique::SimpleOdometry,
        Technique::CalibratedOdometry,
        Technique::KalmanFilter,
        Technique::Fused,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Technique::SimpleOdometry => "simple odometry",
            Technique::CalibratedOdometry => "calibrated odometry",
            Technique::KalmanFilter => "Kalman filter (gyro + calibrated odometry)",
            Technique::Fused => "fused EKF (filter, fixes as measurements)",
        }
    }

    /// A one-word name for columns and machine-readable output.
    pub fn key(self) -> &'static str {
        match self {
            Technique::SimpleOdometry => "simple",
            Technique::CalibratedOdometry => "calibrated",
            Technique::KalmanFilter => "kalman",
            Technique::Fused => "fuse",
        }
    }

    /// The configuration of this technique derived from the full one.
    pub fn config(self, full: &EstimatorConfig) -> EstimatorConfig {
        let mut c = full.clone();
        match self {
            Technique::SimpleOdometry => {
                c.odometry.alpha_left = 1.0;
                c.odometry.alpha_right = 1.0;
                c.odometry.beta = 1.0;
                c.gyro.enabled = false;
            }
            Technique::CalibratedOdometry => c.gyro.enabled = false,
            Technique::KalmanFilter => c.mode = EstimatorMode::Switch,
            Technique::Fused => c.mode = EstimatorMode::Fuse,
        }
        c
    }
}

/// One technique's run.
#[derive(Clone, Debug)]
pub struct Run {
    pub technique: Technique,
    /// (t, x, y) of the scored pose, at most every 0.1 s
    pub track: Vec<(f64, f64, f64)>,
    /// (t, position error m)
    pub errors: Vec<(f64, f64)>,
    pub final_error: f64,
    /// the error's other figures and the final heading error
    pub score: RunScore,
    /// where the pose's source switched: (t, x, y, now from GPS)
    pub switches: Vec<(f64, f64, f64, bool)>,
    /// the error against the true distance travelled, with the reported uncertainty, at the track's times
    pub error_band: Vec<ErrorSample>,
}

/// A run's figures besides Table 1's final error.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunScore {
    /// largest position error on the way, metres
    pub max_error: f64,
    /// root-mean-square position error over every pose, metres
    pub rms_error: f64,
    /// final heading minus the true heading, radians in (-pi, pi]: a heading a whole turn off is the right one
    pub final_heading_error: f64,
    /// largest 1-sigma the scored pose's covariance reported for its position (semi-major axis), metres
    pub max_position_sigma: f64,
    /// the scored pose's reported heading 1-sigma at the end, radians
    pub final_heading_sigma: f64,
    /// consistency of the scored pose's reported position covariance with its error
    pub nees: Nees,
    /// the same for the local (dead-reckoned) pose, which starts at the truth's origin facing its +y
    pub nees_local: Nees,
}

impl RunScore {
    fn of(score: &TrackScore, final_heading_error: f64) -> Self {
        RunScore {
            max_error: score.max_error,
            rms_error: score.rms_error(),
            final_heading_error: wrap_angle(final_heading_error),
            ..RunScore::default()
        }
    }
}

/// The two-degree-of-freedom chi-square distribution's 2.5 % and 97.5 % points: a position error whose covariance
/// is the reported one has its NEES inside this band 95 % of the time.
pub const NEES_BAND_2DOF: (f64, f64) = (0.050636, 7.377759);

/// The normalised estimation error squared of a position track, e' P^-1 e with P the reported 2x2 position
/// covariance, over the poses sampled: a consistent covariance gives 2 on average and 95 % of the samples inside
/// [`NEES_BAND_2DOF`]. Samples whose covariance is not positive definite (the start, before anything grew) are not
/// counted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Nees {
    sum: f64,
    above: usize,
    below: usize,
    /// samples counted
    pub samples: usize,
    /// the last sample's NEES
    pub last: f64,
}

impl Nees {
    /// Adds one sample: error (ex, ey) and the reported row-major 3x3 pose covariance.
    pub fn add(&mut self, ex: f64, ey: f64, cov: &[f64; 9]) {
        let (a, b, c) = (cov[0], 0.5 * (cov[1] + cov[3]), cov[4]);
        let det = a * c - b * b;
        if !(a > 0.0 && det > 0.0 && det.is_finite()) {
            return;
        }
        let nees = (c * ex * ex - 2.0 * b * ex * ey + a * ey * ey) / det;
        self.sum += nees;
        self.samples += 1;
        self.last = nees;
        if nees > NEES_BAND_2DOF.1 {
            self.above += 1;
        } else if nees < NEES_BAND_2DOF.0 {
            self.below += 1;
        }
    }

    /// Mean NEES over the samples (NaN with none).
    pub fn mean(&self) -> f64 {
        self.sum / self.samples as f64
    }

    /// Share of the samples above the band's top (an overconfident covariance), 0 to 1.
    pub fn above_band(&self) -> f64 {
        self.above as f64 / self.samples as f64
    }

    /// Share of the samples below the band's bottom (an overcautious covariance), 0 to 1.
    pub fn below_band(&self) -> f64 {
        self.below as f64 / self.samples as f64
    }

    fn json(&self) -> serde_json::Value {
        let finite = |v: f64| {
            if v.is_finite() {
                serde_json::json!(v)
            } else {
                serde_json::Value::Null
            }
        };
        serde_json::json!({
            "mean": finite(self.mean()),
            "last": finite(if self.samples > 0 { self.last } else { f64::NAN }),
            "above_band": finite(self.above_band()),
            "below_band": finite(self.below_band()),
            "samples": self.samples,
        })
    }
}

/// The oracle's run: the calibrated wheel distance along the true heading (see the module's documentation).
#[derive(Clone, Debug, Default)]
pub struct OracleRun {
    /// (t, x, y), one per wheels sample
    pub track: Vec<(f64, f64, f64)>,
    /// (t, position error m), every `interval`
    pub errors: Vec<(f64, f64)>,
    pub final_error: f64,
    pub score: RunScore,
}

impl OracleRun {
    /// Table 1's metric: final position error over distance travelled.
    pub fn relative_error(&self, distance: f64) -> f64 {
        self.final_error / distance
    }
}

/// One point of a technique's error against distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorSample {
    /// true distance travelled, metres
    pub distance: f64,
    /// position error, metres
    pub error: f64,
    /// twice the reported horizontal uncertainty, 2 sqrt(var x + var y) of the scored pose's covariance, metres
    pub two_sigma: f64,
}

/// The evaluation of one input.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub runs: Vec<Run>,
    /// the floor the runs are measured against
    pub oracle: OracleRun,
    /// true distance travelled, metres
    pub distance: f64,
    pub truth: Vec<Truth>,
    pub interval: f64,
}

impl Evaluation {
    /// The runs a figure draws: all but a fused run that is the Kalman filter's pose for pose (no good fix, so the
    /// fused filter never started), which would only hide the Kalman filter's line under its own.
    pub fn distinct_runs(&self) -> impl Iterator<Item = &Run> {
        let kalman = self.runs.iter().find(|r| r.technique == Technique::KalmanFilter);
        self.runs
            .iter()
            .filter(move |r| !(r.technique == Technique::Fused && kalman.is_some_and(|k| k.track == r.track)))
    }
}

impl Run {
    /// Table 1's metric: final position error over distance travelled.
    pub fn relative_error(&self, distance: f64) -> f64 {
        self.final_error / distance
    }
}

/// A track's position error against the ground truth, accumulated pose by pose: Table 1's final error, and the
/// largest and root-mean-square error on the way. `locd eval`, `locd demo` and the end-to-end accuracy tests score
/// with it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackScore {
    /// Error of the latest position added, metres.
    pub final_error: f64,
    /// Largest error of any position added, metres.
    pub max_error: f64,
    sum_squares: f64,
    /// Positions added.
    pub samples: usize,
}

impl TrackScore {
    /// Scores the position (x, y) at time `t` against `truth` (sorted by time, `t` on the truth's clock); returns
    /// its error in metres.
    pub fn add(&mut self, truth: &[Truth], t: f64, x: f64, y: f64) -> f64 {
        let (tx, ty) = truth_at(truth, t);
        let error = (x - tx).hypot(y - ty);
        self.final_error = error;
        self.max_error = self.max_error.max(error);
        self.sum_squares += error * error;
        self.samples += 1;
        error
    }

    /// Root-mean-square error over the positions added, metres (0 with none).
    pub fn rms_error(&self) -> f64 {
        if self.samples == 0 {
            return 0.0;
        }
        (self.sum_squares / self.samples as f64).sqrt()
    }
}

/// The true distance travelled by time `t` (the last record at or before it), metres; `truth` sorted by time.
pub fn distance_at(truth: &[Truth], t: f64) -> f64 {
    truth[truth.partition_point(|s| s.t <= t).saturating_sub(1)].distance
}

/// The true heading at time `t` (unwrapped), interpolated like [`truth_at`]; `truth` sorted by time, not empty.
pub fn heading_at(truth: &[Truth], t: f64) -> f64 {
    let i = truth.partition_point(|s| s.t < t);
    if i == 0 {
        return truth[0].theta;
    }
    if i == truth.len() {
        return truth[truth.len() - 1].theta;
    }
    let (a, b) = (truth[i - 1], truth[i]);
    let w = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 1.0 };
    a.theta + w * (b.theta - a.theta)
}

/// The true position at time `t`, interpolated between the records around it; `truth` sorted by time, not empty.
pub fn truth_at(truth: &[Truth], t: f64) -> (f64, f64) {
    let i = truth.partition_point(|s| s.t < t);
    if i == 0 {
        return (truth[0].x, truth[0].y);
    }
    if i == truth.len() {
        let s = truth[truth.len() - 1];
        return (s.x, s.y);
    }
    let (a, b) = (truth[i - 1], truth[i]);
    let w = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 1.0 };
    (a.x + w * (b.x - a.x), a.y + w * (b.y - a.y))
}

/// Which of a pose's two positions is compared with the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ScoredFrame {
    /// The global pose once it exists, else the local: right when the truth is in the datum's frame.
    #[default]
    GlobalWhereKnown,
    /// Always the dead-reckoned local pose, which starts at the truth's origin facing its +y.
    Local,
}

fn scored_xy(p: &Pose, frame: ScoredFrame) -> (f64, f64) {
    let s = scored(p, frame);
    (s.x, s.y)
}

fn scored(p: &Pose, frame: ScoredFrame) -> &PlanarPose {
    match (&p.global, frame) {
        (Some(g), ScoredFrame::GlobalWhereKnown) => &g.pose,
        _ => &p.local,
    }
}

/// Why the truth's frame and the poses' cannot be compared.
#[derive(Debug, Error, PartialEq)]
#[error(
    "the input has good GPS fixes but the configuration has no datum ([estimator.datum]): the global poses would be in a \
     frame fixed by the first fix and the GPS track, while the truth is in the robot's start frame, so the errors \
     would measure the frames' offset. Configure the datum the truth uses, or score the local (dead-reckoned) pose \
     with --frame local"
)]
pub struct FrameMismatch;

/// Refuses to score global poses against local-frame truth: with good GPS and no datum the estimator makes its own
/// frame from the first fix, which the truth does not share.
pub fn check_frames(
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    frame: ScoredFrame,
) -> Result<(), FrameMismatch> {
    let good_fix = measurements
        .iter()
        .any(|m| matches!(m, Measurement::Gps(f) if f.quality == locd_types::measurement::GpsQuality::Good));
    if frame == ScoredFrame::GlobalWhereKnown && cfg.datum.is_none() && good_fix {
        return Err(FrameMismatch);
    }
    Ok(())
}

/// Runs the three techniques over the same measurements, each scored on its global pose where it has one.
pub fn evaluate(
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    truth: Vec<Truth>,
    interval: f64,
) -> Result<Evaluation, EvalError> {
    evaluate_in(cfg, measurements, truth, interval, ScoredFrame::GlobalWhereKnown)
}

/// [`evaluate`], scoring the position `frame` names.
pub fn evaluate_in(
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    mut truth: Vec<Truth>,
    interval: f64,
    frame: ScoredFrame,
) -> Result<Evaluation, EvalError> {
    if truth.is_empty() {
        return Err(EvalError::NoTruth);
    }
    if measurements.is_empty() {
        return Err(EvalError::NoMeasurements);
    }
    if interval.is_nan() || interval <= 0.0 {
        return Err(EvalError::Interval);
    }
    truth.sort_by(|a, b| a.t.total_cmp(&b.t));
    let t_end = measurements
        .iter()
        .map(Measurement::t)
        .fold(f64::NEG_INFINITY, f64::max);
    let distance = distance_at(&truth, t_end);
    if distance.is_nan() || distance <= 0.0 {
        return Err(EvalError::NoTravel);
    }
    // The fused filter starts on a good fix; without one its run is the Kalman filter's, pose for pose, and is not
    // computed twice.
    let good_fix = measurements
        .iter()
        .any(|m| matches!(m, Measurement::Gps(f) if f.quality == locd_types::measurement::GpsQuality::Good));
    let mut runs: Vec<Run> = Vec::with_capacity(Technique::ALL.len());
    for technique in Technique::ALL {
        let run = match (technique, runs.last()) {
            (Technique::Fused, Some(kalman)) if !good_fix && kalman.technique == Technique::KalmanFilter => Run {
                technique,
                ..kalman.clone()
            },
            _ => estimated_run(technique, cfg, measurements, &truth, interval, frame),
        };
        runs.push(run);
    }
    let oracle = oracle_run(cfg, measurements, &truth, interval);
    Ok(Evaluation {
        runs,
        oracle,
        distance,
        truth,
        interval,
    })
}

/// One technique of the estimator over the measurements.
fn estimated_run(
    technique: Technique,
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    truth: &[Truth],
    interval: f64,
    frame: ScoredFrame,
) -> Run {
    let mut est = Estimator::new(technique.config(cfg));
    let mut run = Run {
        technique,
        track: Vec::new(),
        errors: Vec::new(),
        final_error: 0.0,
        score: RunScore::default(),
        switches: Vec::new(),
        error_band: Vec::new(),
    };
    let (mut next_track, mut next_error) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut source = PoseSource::DeadReckoning;
    let mut score = TrackScore::default();
    let (mut nees, mut nees_local, mut max_sigma) = (Nees::default(), Nees::default(), 0.0f64);
    for m in measurements {
        est.handle(m);
        let p = est.pose();
        let (x, y) = scored_xy(&p, frame);
        let error = score.add(truth, p.t, x, y);
        if p.t >= next_track {
            run.track.push((p.t, x, y));
            let cov = scored(&p, frame).cov;
            run.error_band.push(ErrorSample {
                distance: distance_at(truth, p.t),
                error,
                two_sigma: 2.0 * (cov[0] + cov[4]).max(0.0).sqrt(),
            });
            let (tx, ty) = truth_at(truth, p.t);
            nees.add(x - tx, y - ty, &cov);
            nees_local.add(p.local.x - tx, p.local.y - ty, &p.local.cov);
            max_sigma = max_sigma.max(position_sigma(&cov));
            next_track = p.t + 0.1;
        }
        if p.t >= next_error {
            run.errors.push((p.t, error));
            next_error = p.t + interval;
        }
        if p.source != source {
            run.switches.push((p.t, x, y, p.source == PoseSource::Gps));
            source = p.source;
        }
    }
    let p = est.pose();
    let (x, y) = scored_xy(&p, frame);
    run.final_error = score.final_error;
    run.score = RunScore {
        max_position_sigma: max_sigma,
        final_heading_sigma: scored(&p, frame).cov[8].max(0.0).sqrt(),
        nees,
        nees_local,
        ..RunScore::of(&score, scored(&p, frame).theta - heading_at(truth, p.t))
    };
    run.track.push((p.t, x, y));
    run
}

/// The 1-sigma semi-major axis of a row-major pose covariance's position ellipse, metres.
fn position_sigma(cov: &[f64; 9]) -> f64 {
    let (a, b, c) = (cov[0], 0.5 * (cov[1] + cov[3]), cov[4]);
    (0.5 * (a + c) + (0.25 * (a - c).powi(2) + b * b).sqrt())
        .max(0.0)
        .sqrt()
}

/// The oracle: from the true pose at the first measurement, each wheels sample's calibrated distance (its speeds
/// are the mean over the interval ending at it) along the true heading at the middle of that interval. The
/// intervals are capped at `odometry.max_gap_s`, as the estimator caps them.
fn oracle_run(cfg: &EstimatorConfig, measurements: &[Measurement], truth: &[Truth], interval: f64) -> OracleRun {
    let odometry = CalibratedOdometry::new(&cfg.odometry);
    let mut run = OracleRun::default();
    let mut score = TrackScore::default();
    let mut next_error = f64::NEG_INFINITY;
    let t_start = measurements[0].t();
    let (x0, y0) = truth_at(truth, t_start);
    let mut pose = Pose2 {
        x: x0,
        y: y0,
        theta: heading_at(truth, t_start),
    };
    let mut t_wheels = t_start;
    for m in measurements {
        let Measurement::Wheels(w) = m else { continue };
        let dt = (w.t - t_wheels).clamp(0.0, cfg.odometry.max_gap_s);
        t_wheels = t_wheels.max(w.t);
        let theta = heading_at(truth, w.t - 0.5 * dt);
        let distance = odometry.rates(w.left, w.right).v_total() * 1e-3 * dt;
        pose = kinematic_step(Pose2 { theta, ..pose }, distance, 0.0);
        let error = score.add(truth, w.t, pose.x, pose.y);
        run.track.push((w.t, pose.x, pose.y));
        if w.t >= next_error {
            run.errors.push((w.t, error));
            next_error = w.t + interval;
        }
    }
    run.final_error = score.final_error;
    run.score = RunScore::of(&score, 0.0);
    run
}

impl Evaluation {
    /// The rows of the table: each technique's key, name, final error, and figures; the oracle last.
    fn rows(&self) -> Vec<(&'static str, &'static str, f64, RunScore)> {
        let mut rows: Vec<_> = self
            .runs
            .iter()
            .map(|r| (r.technique.key(), r.technique.name(), r.final_error, r.score))
            .collect();
        rows.push((
            "oracle",
            "oracle (true heading, calibrated wheels)",
            self.oracle.final_error,
            self.oracle.score,
        ));
        rows
    }

    /// Table 1 and the error over time, as printed.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "distance travelled (truth): {:.2} m", self.distance);
        let _ = writeln!(
            s,
            "{:<44} {:>14} {:>10} {:>10} {:>10} {:>14} {:>8} {:>12} {:>8} {:>12}",
            "technique",
            "final error m",
            "error %",
            "max m",
            "rms m",
            "heading deg",
            "NEES",
            "above band",
            "local",
            "above band"
        );
        let nees = |n: &Nees| {
            if n.samples == 0 {
                format!("{:>8} {:>12}", "-", "-")
            } else {
                format!("{:>8.2} {:>11.1}%", n.mean(), 100.0 * n.above_band())
            }
        };
        for (_, name, final_error, score) in self.rows() {
            let _ = writeln!(
                s,
                "{:<44} {:>14.3} {:>9.2}% {:>10.3} {:>10.3} {:>14.2} {} {}",
                name,
                final_error,
                100.0 * final_error / self.distance,
                score.max_error,
                score.rms_error,
                score.final_heading_error.to_degrees(),
                nees(&score.nees),
                nees(&score.nees_local)
            );
        }
        let _ = writeln!(
            s,
            "NEES: mean normalised estimation error squared of the position against its reported covariance (2 when \
             consistent; {:.1} % of samples above {:.2} is the 95 % chi-square band's share), scored and local pose",
            2.5, NEES_BAND_2DOF.1
        );
        let _ = writeln!(s, "\nerror over time (m), every {} s", self.interval);
        let _ = write!(s, "{:>8}", "t s");
        for (key, ..) in self.rows() {
            let _ = write!(s, " {key:>10}");
        }
        s.push('\n');
        let columns: Vec<&[(f64, f64)]> = self
            .runs
            .iter()
            .map(|r| r.errors.as_slice())
            .chain([self.oracle.errors.as_slice()])
            .collect();
        let n = columns.iter().map(|c| c.len()).min().unwrap_or(0);
        for i in 0..n {
            let _ = write!(s, "{:>8.1}", columns[0][i].0);
            for c in &columns {
                let _ = write!(s, " {:>10.3}", c[i].1);
            }
            s.push('\n');
        }
        s
    }

    /// One JSON object per technique, one per line, the oracle last: the figures of [`Evaluation::table`] for
    /// scripts.
    pub fn json_lines(&self) -> String {
        let mut s = String::new();
        for (key, _, final_error, score) in self.rows() {
            let mut line = serde_json::json!({
                "technique": key,
                "distance_m": self.distance,
                "final_error_m": final_error,
                "final_error_pct": 100.0 * final_error / self.distance,
                "max_error_m": score.max_error,
                "rms_error_m": score.rms_error,
                "final_heading_error_deg": score.final_heading_error.to_degrees(),
            });
            if key != "oracle" {
                line["max_position_sigma_m"] = serde_json::json!(score.max_position_sigma);
                line["final_heading_sigma_deg"] = serde_json::json!(score.final_heading_sigma.to_degrees());
                line["nees"] = score.nees.json();
                line["nees_local"] = score.nees_local.json();
            }
            let _ = writeln!(s, "{line}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::WheelSpeeds;
    use locd_types::measurement::{GpsFix, GpsQuality};
    use locd_types::Datum;

    fn fix(quality: GpsQuality) -> Measurement {
        Measurement::Gps(GpsFix::position(1.0, 34.0, -118.0, 0.8, quality))
    }

    #[test]
    fn global_poses_without_a_datum_are_not_scored_against_local_truth() {
        let cfg = EstimatorConfig::default();
        let good = [fix(GpsQuality::Good)];
        assert_eq!(
            check_frames(&cfg, &good, ScoredFrame::GlobalWhereKnown),
            Err(FrameMismatch)
        );
        assert!(FrameMismatch.to_string().contains("[estimator.datum]"));
        assert!(FrameMismatch.to_string().contains("--frame local"));
        assert_eq!(check_frames(&cfg, &good, ScoredFrame::Local), Ok(()));
        assert_eq!(
            check_frames(&cfg, &[fix(GpsQuality::Degraded)], ScoredFrame::GlobalWhereKnown),
            Ok(())
        );
        assert_eq!(check_frames(&cfg, &[], ScoredFrame::GlobalWhereKnown), Ok(()));
        let with_datum = EstimatorConfig {
            datum: Some(Datum {
                lat: 34.0,
                lon: -118.0,
                height: 0.0,
                y_axis_bearing_deg: Some(0.0),
            }),
            ..EstimatorConfig::default()
        };
        assert_eq!(check_frames(&with_datum, &good, ScoredFrame::GlobalWhereKnown), Ok(()));
    }

    /// A robot driving a quarter circle of radius 5 m at 0.5 m/s, its encoders reading 1/1.1 of the true speed and
    /// both pairs equal (so the wheels see no turn at all: only the true heading can follow the arc).
    fn quarter_circle() -> (Vec<Measurement>, Vec<Truth>) {
        let (speed, radius) = (0.5, 5.0);
        let yaw_rate = speed / radius;
        let duration = std::f64::consts::FRAC_PI_2 / yaw_rate;
        let truth: Vec<Truth> = (0..=(duration * 100.0) as usize)
            .map(|k| {
                let t = k as f64 * 0.01;
                let theta = yaw_rate * t;
                Truth {
                    t,
                    x: radius * (theta.cos() - 1.0),
                    y: radius * theta.sin(),
                    theta,
                    v_left: speed,
                    v_right: speed,
                    speed,
                    yaw_rate,
                    distance: speed * t,
                }
            })
            .collect();
        let measurements = (0..=(duration * 10.0) as usize)
            .map(|k| {
                Measurement::Wheels(WheelSpeeds {
                    t: k as f64 * 0.1,
                    left: 500.0 / 1.1,
                    right: 500.0 / 1.1,
                    odometry: None,
                })
            })
            .collect();
        (measurements, truth)
    }

    #[test]
    fn the_oracle_follows_the_true_heading_with_the_calibrated_distance() {
        let (measurements, truth) = quarter_circle();
        let mut cfg = EstimatorConfig::default();
        cfg.odometry.alpha_left = 1.1;
        cfg.odometry.alpha_right = 1.1;
        let ev = evaluate(&cfg, &measurements, truth, 1.0).unwrap();
        let oracle = &ev.oracle;
        // Midpoint headings on a circle: the chord error of 0.1 s steps, well under a millimetre.
        assert!(oracle.score.max_error < 1e-3, "{}", oracle.score.max_error);
        // Calibrated odometry with equal wheels goes straight on: metres off at the end of the arc, its heading
        // short by the whole quarter turn.
        let calibrated = &ev.runs[1];
        assert!(calibrated.final_error > 1.0, "{}", calibrated.final_error);
        assert!((calibrated.score.final_heading_error + std::f64::consts::FRAC_PI_2).abs() < 0.02);
        // Uncalibrated, the oracle's distance comes out 1/1.1 short.
        let ev = evaluate(&EstimatorConfig::default(), &measurements, ev.truth, 1.0).unwrap();
        let short = &ev.oracle;
        assert!(
            short.final_error > 0.5 && short.final_error < 0.8,
            "{}",
            short.final_error
        );
    }

    #[test]
    fn nees_weighs_the_error_by_the_reported_covariance_and_counts_the_band() {
        let mut n = Nees::default();
        let cov = |a: f64, b: f64, c: f64| [a, b, 0.0, b, c, 0.0, 0.0, 0.0, 0.1];
        n.add(1.0, 0.0, &cov(1.0, 0.0, 4.0));
        n.add(0.0, 2.0, &cov(1.0, 0.0, 4.0));
        // Correlated: e' P^-1 e with P = [[2, 1], [1, 2]], e = (1, 1): 2/3.
        n.add(1.0, 1.0, &cov(2.0, 1.0, 2.0));
        // Not positive definite: not counted.
        n.add(1.0, 1.0, &cov(0.0, 0.0, 0.0));
        n.add(1.0, 1.0, &cov(1.0, 1.0, 1.0));
        assert_eq!(n.samples, 3);
        assert!((n.mean() - (1.0 + 1.0 + 2.0 / 3.0) / 3.0).abs() < 1e-12, "{}", n.mean());
        assert!((n.last - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!((n.above_band(), n.below_band()), (0.0, 0.0));
        // 3 sigma along one axis is above the band's 7.38; a hundredth of a sigma below its 0.05.
        n.add(3.0, 0.0, &cov(1.0, 0.0, 1.0));
        n.add(0.01, 0.0, &cov(1.0, 0.0, 1.0));
        assert_eq!((n.above_band(), n.below_band()), (0.2, 0.2));
    }

    #[test]
    fn eval_reports_nees_of_the_scored_and_the_local_pose() {
        let (measurements, truth) = quarter_circle();
        let ev = evaluate(&EstimatorConfig::default(), &measurements, truth, 1.0).unwrap();
        // Calibrated odometry drives straight on while the truth turns: metres off against centimetres of
        // reported uncertainty, far above the band.
        let calibrated = &ev.runs[1].score;
        assert!(
            calibrated.nees.samples > 10 && calibrated.nees.mean() > 100.0,
            "{:?}",
            calibrated.nees
        );
        assert_eq!(
            calibrated.nees, calibrated.nees_local,
            "no datum: the scored pose is the local one"
        );
        assert!(calibrated.max_position_sigma > 0.0);
        let table = ev.table();
        assert!(table.contains("NEES"), "{table}");
        let line: serde_json::Value = serde_json::from_str(ev.json_lines().lines().nth(1).unwrap()).unwrap();
        assert_eq!(line["nees"]["mean"].as_f64(), Some(calibrated.nees.mean()));
        assert_eq!(
            line["nees_local"]["samples"].as_u64(),
            Some(calibrated.nees.samples as u64)
        );
    }

    #[test]
    fn json_lines_carry_one_object_per_technique_with_the_tables_figures() {
        let (measurements, truth) = quarter_circle();
        let ev = evaluate(&EstimatorConfig::default(), &measurements, truth, 1.0).unwrap();
        let lines: Vec<serde_json::Value> = ev
            .json_lines()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let keys: Vec<&str> = lines.iter().map(|l| l["technique"].as_str().unwrap()).collect();
        assert_eq!(keys, ["simple", "calibrated", "kalman", "fuse", "oracle"]);
        // No good fix: the fused mode's run is the Kalman filter's.
        assert_eq!(ev.runs[3].technique, Technique::Fused);
        assert_eq!(ev.runs[3].track, ev.runs[2].track);
        assert_eq!(ev.runs[3].score, ev.runs[2].score);
        // ... so the figures leave it out rather than draw it over the Kalman filter's line.
        let drawn: Vec<Technique> = ev.distinct_runs().map(|r| r.technique).collect();
        assert_eq!(
            drawn,
            [
                Technique::SimpleOdometry,
                Technique::CalibratedOdometry,
                Technique::KalmanFilter
            ]
        );
        let runs = ev.runs.iter().map(|r| (r.final_error, r.score));
        for (line, (final_error, score)) in lines.iter().zip(runs.chain([(ev.oracle.final_error, ev.oracle.score)])) {
            assert_eq!(line["final_error_m"].as_f64(), Some(final_error));
            assert_eq!(line["max_error_m"].as_f64(), Some(score.max_error));
            assert_eq!(line["rms_error_m"].as_f64(), Some(score.rms_error));
            let pct = line["final_error_pct"].as_f64().unwrap();
            assert!((pct - 100.0 * final_error / ev.distance).abs() < 1e-12);
        }
    }
}
