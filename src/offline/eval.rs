//! The paper's three techniques side by side on one input, scored by Table 1's metric (final position error over
//! distance travelled), with the error over time and a Figure 4 style plot: what `locd eval` and `locd demo` print
//! and the accuracy tests assert on.
//!
//! The techniques differ only in configuration: simple odometry has alpha = beta = 1 and no gyro, calibrated
//! odometry has the configured alpha and beta and no gyro, the Kalman filter is the configuration as given. All
//! three see the same wheels and GPS; only the filter sees the gyro. Each is scored on its global pose where a datum
//! exists (the truth is in the datum's frame), else on its local pose.
//!
//! Beside them the *oracle*: the calibrated wheel distance integrated along the true heading. No estimator that
//! takes its distance from the wheels can do better on average, since the heading is perfect and only wheel slip
//! and speed quantisation are left; an estimator's ratio to it says how far from that floor it is.

use crate::fusion::odometry::{kinematic_step, CalibratedOdometry, Pose2};
use crate::fusion::{Estimator, EstimatorConfig};
use crate::measurement::Measurement;
use crate::pose::{Pose, PoseSource};
use locd_types::Truth;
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

/// The three techniques of Table 1 and the oracle they are measured against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Technique {
    SimpleOdometry,
    CalibratedOdometry,
    KalmanFilter,
    /// The true heading with the calibrated wheel distance (not an estimator: it reads the truth).
    Oracle,
}

impl Technique {
    /// The techniques an estimator runs, in the order of Table 1.
    pub const ESTIMATORS: [Technique; 3] = [
        Technique::SimpleOdometry,
        Technique::CalibratedOdometry,
        Technique::KalmanFilter,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Technique::SimpleOdometry => "simple odometry",
            Technique::CalibratedOdometry => "calibrated odometry",
            Technique::KalmanFilter => "Kalman filter (gyro + calibrated odometry)",
            Technique::Oracle => "oracle (true heading, calibrated wheels)",
        }
    }

    /// A one-word name for columns and machine-readable output.
    pub fn key(self) -> &'static str {
        match self {
            Technique::SimpleOdometry => "simple",
            Technique::CalibratedOdometry => "calibrated",
            Technique::KalmanFilter => "kalman",
            Technique::Oracle => "oracle",
        }
    }

    /// The configuration of this technique derived from the full one (the oracle uses only its odometry).
    pub fn config(self, full: &EstimatorConfig) -> EstimatorConfig {
        let mut c = full.clone();
        match self {
            Technique::SimpleOdometry => {
                c.odometry.alpha_left = 1.0;
                c.odometry.alpha_right = 1.0;
                c.odometry.beta = 1.0;
                c.gyro.enabled = false;
            }
            Technique::CalibratedOdometry | Technique::Oracle => c.gyro.enabled = false,
            Technique::KalmanFilter => {}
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
    /// largest position error on the way, metres
    pub max_error: f64,
    /// root-mean-square position error over every pose, metres
    pub rms_error: f64,
    /// final heading minus the true heading, radians
    pub final_heading_error: f64,
    /// where the pose's source switched: (t, x, y, now from GPS)
    pub switches: Vec<(f64, f64, f64, bool)>,
}

/// The evaluation of one input.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub runs: Vec<Run>,
    /// true distance travelled, metres
    pub distance: f64,
    pub truth: Vec<Truth>,
    pub interval: f64,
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

fn scored_pose(p: &Pose) -> (f64, f64, f64) {
    match &p.global {
        Some(g) => (g.pose.x, g.pose.y, g.pose.theta),
        None => (p.local.x, p.local.y, p.local.theta),
    }
}

/// A track sampled for plotting: a point at most every 0.1 s, and an error every `interval`.
struct Sampler {
    interval: f64,
    next_track: f64,
    next_error: f64,
}

impl Sampler {
    fn new(interval: f64) -> Self {
        Sampler {
            interval,
            next_track: f64::NEG_INFINITY,
            next_error: f64::NEG_INFINITY,
        }
    }

    fn add(&mut self, run: &mut Run, t: f64, x: f64, y: f64, error: f64) {
        if t >= self.next_track {
            run.track.push((t, x, y));
            self.next_track = t + 0.1;
        }
        if t >= self.next_error {
            run.errors.push((t, error));
            self.next_error = t + self.interval;
        }
    }
}

impl Run {
    fn new(technique: Technique) -> Self {
        Run {
            technique,
            track: Vec::new(),
            errors: Vec::new(),
            final_error: 0.0,
            max_error: 0.0,
            rms_error: 0.0,
            final_heading_error: 0.0,
            switches: Vec::new(),
        }
    }

    fn finish(&mut self, score: &TrackScore, t: f64, x: f64, y: f64, heading_error: f64) {
        self.final_error = score.final_error;
        self.max_error = score.max_error;
        self.rms_error = score.rms_error();
        self.final_heading_error = heading_error;
        self.track.push((t, x, y));
    }
}

/// One technique of the estimator over the measurements.
fn estimated_run(
    technique: Technique,
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    truth: &[Truth],
    interval: f64,
) -> Run {
    let mut est = Estimator::new(technique.config(cfg));
    let mut run = Run::new(technique);
    let mut sampler = Sampler::new(interval);
    let mut source = PoseSource::DeadReckoning;
    let mut score = TrackScore::default();
    for m in measurements {
        est.handle(m);
        let p = est.pose();
        let (x, y, _) = scored_pose(&p);
        let error = score.add(truth, p.t, x, y);
        sampler.add(&mut run, p.t, x, y, error);
        if p.source != source {
            run.switches.push((p.t, x, y, p.source == PoseSource::Gps));
            source = p.source;
        }
    }
    let p = est.pose();
    let (x, y, theta) = scored_pose(&p);
    run.finish(&score, p.t, x, y, theta - heading_at(truth, p.t));
    run
}

/// The oracle: from the true pose at the first measurement, each wheels sample's calibrated distance (its speeds
/// are the mean over the interval ending at it) along the true heading at the middle of that interval. The
/// intervals are capped at `odometry.max_gap_s`, as the estimator caps them.
fn oracle_run(cfg: &EstimatorConfig, measurements: &[Measurement], truth: &[Truth], interval: f64) -> Run {
    let odometry = CalibratedOdometry::new(&cfg.odometry);
    let mut run = Run::new(Technique::Oracle);
    let mut sampler = Sampler::new(interval);
    let mut score = TrackScore::default();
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
        sampler.add(&mut run, w.t, pose.x, pose.y, error);
    }
    run.finish(&score, t_wheels, pose.x, pose.y, 0.0);
    run
}

/// Runs the three techniques over the same measurements.
pub fn evaluate(
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    mut truth: Vec<Truth>,
    interval: f64,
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
    let mut runs: Vec<Run> = Technique::ESTIMATORS
        .iter()
        .map(|&technique| estimated_run(technique, cfg, measurements, &truth, interval))
        .collect();
    runs.push(oracle_run(cfg, measurements, &truth, interval));
    Ok(Evaluation {
        runs,
        distance,
        truth,
        interval,
    })
}

impl Evaluation {
    /// Table 1 and the error over time, as printed.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "distance travelled (truth): {:.2} m", self.distance);
        let _ = writeln!(
            s,
            "{:<44} {:>14} {:>10} {:>10} {:>10} {:>14}",
            "technique", "final error m", "error %", "max m", "rms m", "heading deg"
        );
        for r in &self.runs {
            let _ = writeln!(
                s,
                "{:<44} {:>14.3} {:>9.2}% {:>10.3} {:>10.3} {:>14.2}",
                r.technique.name(),
                r.final_error,
                100.0 * r.relative_error(self.distance),
                r.max_error,
                r.rms_error,
                r.final_heading_error.to_degrees()
            );
        }
        let _ = writeln!(s, "\nerror over time (m), every {} s", self.interval);
        let _ = write!(s, "{:>8}", "t s");
        for r in &self.runs {
            let _ = write!(s, " {:>10}", r.technique.key());
        }
        s.push('\n');
        let n = self.runs.iter().map(|r| r.errors.len()).min().unwrap_or(0);
        for i in 0..n {
            let _ = write!(s, "{:>8.1}", self.runs[0].errors[i].0);
            for r in &self.runs {
                let _ = write!(s, " {:>10.3}", r.errors[i].1);
            }
            s.push('\n');
        }
        s
    }

    /// One JSON object per technique, one per line: the figures of [`Evaluation::table`] for scripts.
    pub fn json_lines(&self) -> String {
        let mut s = String::new();
        for r in &self.runs {
            let line = serde_json::json!({
                "technique": r.technique.key(),
                "distance_m": self.distance,
                "final_error_m": r.final_error,
                "final_error_pct": 100.0 * r.relative_error(self.distance),
                "max_error_m": r.max_error,
                "rms_error_m": r.rms_error,
                "final_heading_error_deg": r.final_heading_error.to_degrees(),
            });
            let _ = writeln!(s, "{line}");
        }
        s
    }

    /// The traces like the paper's Figure 4: simple odometry dashed, calibrated dash-dotted, Kalman filter solid,
    /// truth in grey; where the filter's global pose lost GPS a red cross, where it came back a green circle.
    pub fn svg(&self) -> String {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let pts = self.runs.iter().flat_map(|r| r.track.iter().map(|&(_, x, y)| (x, y)));
        for (x, y) in pts.chain(self.truth.iter().map(|t| (t.x, t.y))) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let span = (x1 - x0).max(y1 - y0).max(1.0) * 1.1;
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let size = 800.0;
        let margin = 60.0;
        let scale = (size - 2.0 * margin) / span;
        let px = |x: f64| margin + (x - cx + span / 2.0) * scale;
        let py = |y: f64| size - margin - (y - cy + span / 2.0) * scale;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" viewBox="0 0 {size} {size}" font-family="sans-serif" font-size="13">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        // Grid every 10^k metres, k chosen for 4 to 20 lines.
        let mut step = 10f64.powf(span.log10().floor() - 1.0);
        while span / step > 20.0 {
            step *= 2.0;
        }
        let mut g = ((cx - span / 2.0) / step).ceil() * step;
        while g <= cx + span / 2.0 {
            let _ = writeln!(
                s,
                r##"<line x1="{0:.1}" y1="{1:.1}" x2="{0:.1}" y2="{2:.1}" stroke="#eee"/><text x="{0:.1}" y="{3:.1}" text-anchor="middle" fill="#888">{4}</text>"##,
                px(g),
                py(cy - span / 2.0),
                py(cy + span / 2.0),
                size - margin + 16.0,
                g
            );
            g += step;
        }
        let mut g = ((cy - span / 2.0) / step).ceil() * step;
        while g <= cy + span / 2.0 {
            let _ = writeln!(
                s,
                r##"<line x1="{0:.1}" y1="{1:.1}" x2="{2:.1}" y2="{1:.1}" stroke="#eee"/><text x="{3:.1}" y="{1:.1}" text-anchor="end" fill="#888">{4}</text>"##,
                px(cx - span / 2.0),
                py(g),
                px(cx + span / 2.0),
                margin - 6.0,
                g
            );
            g += step;
        }
        let poly = |pts: &mut dyn Iterator<Item = (f64, f64)>| {
            pts.map(|(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let _ = writeln!(
            s,
            r##"<polyline fill="none" stroke="#999" stroke-width="4" points="{}"/>"##,
            poly(
                &mut self
                    .truth
                    .iter()
                    .step_by(10)
                    .chain(self.truth.last())
                    .map(|t| (t.x, t.y))
            )
        );
        let styles = [("#1f4e9c", "8 5"), ("#2a8a2a", "10 4 2 4"), ("#000", "none")];
        for (r, (colour, dash)) in self.runs.iter().zip(styles) {
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{colour}" stroke-width="1.6" stroke-dasharray="{dash}" points="{}"/>"#,
                poly(&mut r.track.iter().map(|&(_, x, y)| (x, y)))
            );
        }
        if let Some(kf) = self.runs.iter().find(|r| r.technique == Technique::KalmanFilter) {
            for &(_, x, y, gps) in &kf.switches {
                if gps {
                    let _ = writeln!(
                        s,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="6" fill="none" stroke="green" stroke-width="2"/>"#,
                        px(x),
                        py(y)
                    );
                } else {
                    let (a, b) = (px(x), py(y));
                    let _ = writeln!(
                        s,
                        r#"<path d="M{:.1},{:.1} l12,12 m0,-12 l-12,12" stroke="red" stroke-width="2.5"/>"#,
                        a - 6.0,
                        b - 6.0
                    );
                }
            }
        }
        let legend = [
            ("#999", "none", format!("ground truth, {:.1} m", self.distance)),
            (
                styles[0].0,
                styles[0].1,
                format!(
                    "{}: {:.1}%",
                    self.runs[0].technique.name(),
                    100.0 * self.runs[0].relative_error(self.distance)
                ),
            ),
            (
                styles[1].0,
                styles[1].1,
                format!(
                    "{}: {:.1}%",
                    self.runs[1].technique.name(),
                    100.0 * self.runs[1].relative_error(self.distance)
                ),
            ),
            (
                styles[2].0,
                styles[2].1,
                format!(
                    "{}: {:.1}%",
                    self.runs[2].technique.name(),
                    100.0 * self.runs[2].relative_error(self.distance)
                ),
            ),
        ];
        for (i, (colour, dash, text)) in legend.iter().enumerate() {
            let y = 20.0 + 18.0 * i as f64;
            let _ = writeln!(
                s,
                r#"<line x1="10" y1="{y}" x2="50" y2="{y}" stroke="{colour}" stroke-width="2" stroke-dasharray="{dash}"/><text x="56" y="{:.0}">{text}</text>"#,
                y + 4.0
            );
        }
        let _ = writeln!(
            s,
            r##"<text x="10" y="{:.0}" fill="red">x GPS lost</text><text x="100" y="{:.0}" fill="green">o GPS back</text><text x="{:.0}" y="{:.0}" text-anchor="end" fill="#888">metres (local frame)</text>"##,
            20.0 + 18.0 * 4.0 + 4.0,
            20.0 + 18.0 * 4.0 + 4.0,
            size - 10.0,
            size - 10.0
        );
        s.push_str("</svg>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::WheelSpeeds;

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
        let oracle = ev.runs.last().unwrap();
        assert_eq!(oracle.technique, Technique::Oracle);
        // Midpoint headings on a circle: the chord error of 0.1 s steps, well under a millimetre.
        assert!(oracle.max_error < 1e-3, "{}", oracle.max_error);
        // Calibrated odometry with equal wheels goes straight on: metres off at the end of the arc, its heading
        // short by the whole quarter turn.
        let calibrated = &ev.runs[1];
        assert!(calibrated.final_error > 1.0, "{}", calibrated.final_error);
        assert!((calibrated.final_heading_error + std::f64::consts::FRAC_PI_2).abs() < 0.02);
        // Uncalibrated, the oracle's distance comes out 1/1.1 short.
        let ev = evaluate(&EstimatorConfig::default(), &measurements, ev.truth, 1.0).unwrap();
        let short = ev.runs.last().unwrap();
        assert!(
            short.final_error > 0.5 && short.final_error < 0.8,
            "{}",
            short.final_error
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
        assert_eq!(keys, ["simple", "calibrated", "kalman", "oracle"]);
        for (line, run) in lines.iter().zip(&ev.runs) {
            assert_eq!(line["final_error_m"].as_f64(), Some(run.final_error));
            assert_eq!(line["max_error_m"].as_f64(), Some(run.max_error));
            assert_eq!(line["rms_error_m"].as_f64(), Some(run.rms_error));
            let pct = line["final_error_pct"].as_f64().unwrap();
            assert!((pct - 100.0 * run.final_error / ev.distance).abs() < 1e-12);
        }
    }
}
