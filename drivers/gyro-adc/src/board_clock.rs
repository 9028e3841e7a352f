//! Host times for board samples: the board's wrapping microsecond clock mapped onto the host's monotonic seconds.
//!
//! A frame arrives some time after it was sampled: a fixed transport delay plus a jitter that is never negative
//! (UART buffering, USB adapter latency timers, the host scheduler). So over any stretch of time the *smallest*
//! difference `host - board` belongs to the frames that travelled fastest, and those minima lie on a straight line
//! whose intercept is the clock offset and whose slope is the rate difference of the two clocks. The mapper keeps
//! the minimum of each bucket (one second of board time by default) over a window (30 buckets), fits a line
//! through those minima, and maps each board time through it. The result is the time a frame taken at that board
//! time would have arrived with the least latency ever seen: jitter-free, with the true sample spacing, off the
//! true sampling instant only by the fixed part of the transport delay, which no receiver can observe.

use std::collections::VecDeque;

/// Tuning of the mapping; the defaults suit 10 to 1000 Hz frames and crystal clocks (tens of ppm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardClockConfig {
    /// Board seconds per bucket: the minimum latency is taken over each.
    pub bucket_s: f64,
    /// Buckets kept: the window over which offset and rate are fitted.
    pub buckets: usize,
    /// A mapped time later than the frame's receipt by more than this means the board clock jumped: start over.
    pub reset_threshold_s: f64,
    /// Largest rate difference of the two clocks believed, host seconds per board second minus one. Crystals are
    /// good to tens of ppm and NTP slews the host by at most 500 ppm: a steeper fit comes from late frames.
    pub max_rate_error: f64,
    /// A bucket's minimum this far above the lower hull of all minima is a bucket whose every frame came late
    /// (a host stall): it is left out of the rate fit. The minima of ordinary buckets lie within a millisecond of
    /// the hull even when receipts are quantised to USB frames.
    pub outlier_s: f64,
}

impl Default for BoardClockConfig {
    fn default() -> Self {
        BoardClockConfig {
            bucket_s: 1.0,
            buckets: 30,
            reset_threshold_s: 0.5,
            max_rate_error: 1e-3,
            outlier_s: 5e-3,
        }
    }
}

/// The fastest frame of one bucket: its board time (s since the epoch) and its `host - board`.
#[derive(Clone, Copy, Debug)]
struct Minimum {
    index: u64,
    board_s: f64,
    diff_s: f64,
}

/// `diff = intercept + slope * (board - pivot)`
#[derive(Clone, Copy, Debug)]
struct Line {
    pivot: f64,
    intercept: f64,
    slope: f64,
}

impl Line {
    fn at(&self, board_s: f64) -> f64 {
        self.intercept + self.slope * (board_s - self.pivot)
    }

    /// No estimate yet: the first observation lowers it onto itself.
    const FLAT: Line = Line {
        pivot: 0.0,
        intercept: f64::INFINITY,
        slope: 0.0,
    };
}

/// Online board-to-host clock mapping. Feed every frame's board time with its host receipt time, in arrival order.
#[derive(Clone, Debug)]
pub struct BoardClock {
    config: BoardClockConfig,
    /// Raw board time of the first frame since the last reset, and the last raw time, for unwrapping.
    epoch_raw: Option<u32>,
    last_raw: u32,
    since_epoch_us: u64,
    minima: VecDeque<Minimum>,
    fit: Line,
    resets: u64,
}

impl Default for BoardClock {
    fn default() -> Self {
        Self::new(BoardClockConfig::default())
    }
}

impl BoardClock {
    pub fn new(config: BoardClockConfig) -> Self {
        BoardClock {
            config,
            epoch_raw: None,
            last_raw: 0,
            since_epoch_us: 0,
            minima: VecDeque::new(),
            fit: Line::FLAT,
            resets: 0,
        }
    }

    /// Times the mapping started over because the board clock went backwards or jumped (not counting the start).
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// Host seconds per board second as currently estimated (1 + rate difference); 1 until two buckets are full.
    pub fn host_per_board(&self) -> f64 {
        1.0 + self.fit.slope
    }

    /// Forgets everything: the next frame starts a new epoch.
    pub fn reset(&mut self) {
        self.epoch_raw = None;
        self.since_epoch_us = 0;
        self.minima.clear();
        self.fit = Line::FLAT;
    }

    /// Records one frame and returns its host time. `host_receipt_s` is when its bytes were read.
    pub fn map(&mut self, board_time_us: u32, host_receipt_s: f64) -> f64 {
        if self.epoch_raw.is_some() {
            let step = board_time_us.wrapping_sub(self.last_raw);
            if step >= 1 << 31 {
                // Backwards: the board restarted (or this frame is stale); the old line is of no use.
                self.resets += 1;
                self.reset();
            } else {
                self.since_epoch_us += u64::from(step);
            }
        }
        if self.epoch_raw.is_none() {
            self.epoch_raw = Some(board_time_us);
        }
        self.last_raw = board_time_us;
        let board_s = self.since_epoch_us as f64 * 1e-6;
        // Frames arrive late, never early: one far ahead of the line means the board clock jumped forward.
        if self.fit.intercept.is_finite()
            && board_s + self.diff_at(board_s) - host_receipt_s > self.config.reset_threshold_s
        {
            self.resets += 1;
            self.reset();
            return self.map(board_time_us, host_receipt_s);
        }
        self.observe(board_s, host_receipt_s - board_s);
        // The line is kept under every frame of the window, this one included; the bound only guards rounding.
        (board_s + self.diff_at(board_s)).min(host_receipt_s)
    }

    fn observe(&mut self, board_s: f64, diff_s: f64) {
        let index = (board_s / self.config.bucket_s).floor() as u64;
        match self.minima.back_mut() {
            Some(last) if last.index == index => {
                if diff_s < last.diff_s {
                    *last = Minimum { index, board_s, diff_s };
                }
                // Only lowering can happen within a bucket: keep the line under the new point.
                let line = &mut self.fit;
                line.intercept = line.intercept.min(diff_s - line.slope * (board_s - line.pivot));
            }
            _ => {
                self.minima.push_back(Minimum { index, board_s, diff_s });
                let oldest = index.saturating_sub(self.config.buckets as u64);
                while self.minima.front().is_some_and(|m| m.index < oldest) {
                    self.minima.pop_front();
                }
                self.refit();
            }
        }
    }

    /// The rate from a least-squares fit through the minima of the complete buckets (all but the newest, still
    /// filling one), which averages their scatter, leaving out the minima well above the lower convex hull of them
    /// all: a bucket whose every frame came late (a host stall of most of a second, a loaded machine catching up)
    /// would tilt the fit, and its extrapolation would then stamp the next frames tens of milliseconds after they
    /// could have arrived. The rate is bounded by what clocks can do, for the first few buckets where a late one may
    /// be on the hull itself. Then the line is lowered until no minimum lies below it, so it follows the fastest
    /// frames rather than the typical ones; lowering also makes a frame that beats the line shift it at once,
    /// instead of standing out as one early sample.
    fn refit(&mut self) {
        let complete = self.minima.len().saturating_sub(1);
        let points: Vec<(f64, f64)> = self
            .minima
            .iter()
            .take(complete)
            .map(|m| (m.board_s, m.diff_s))
            .collect();
        let slope = match lower_hull_line(&points) {
            Some(hull) => {
                let inliers: Vec<(f64, f64)> = points
                    .iter()
                    .copied()
                    .filter(|&(x, y)| y - hull.at(x) <= self.config.outlier_s)
                    .collect();
                least_squares_slope(&inliers).unwrap_or(hull.slope)
            }
            // Too early for a rate: a pure offset.
            None => 0.0,
        };
        let slope = slope.clamp(-self.config.max_rate_error, self.config.max_rate_error);
        let pivot = match complete {
            0 => 0.0,
            n => points.iter().map(|p| p.0).sum::<f64>() / n as f64,
        };
        let intercept = self
            .minima
            .iter()
            .map(|m| m.diff_s - slope * (m.board_s - pivot))
            .fold(f64::INFINITY, f64::min);
        self.fit = Line {
            pivot,
            intercept,
            slope,
        };
    }

    fn diff_at(&self, board_s: f64) -> f64 {
        self.fit.at(board_s)
    }
}

/// The edge of the lower convex hull of `points` (in increasing x) over their mean x: of all lines under every
/// point, the one highest on average. `None` with fewer than two points.
fn lower_hull_line(points: &[(f64, f64)]) -> Option<Line> {
    if points.len() < 2 {
        return None;
    }
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(points.len());
    for &p in points {
        while let [.., a, b] = hull[..] {
            // b goes when it lies on or above the segment from a to p.
            if (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0) <= 0.0 {
                hull.pop();
            } else {
                break;
            }
        }
        hull.push(p);
    }
    let mean = points.iter().map(|p| p.0).sum::<f64>() / points.len() as f64;
    let edge = hull.windows(2).find(|w| w[1].0 >= mean).or(hull.windows(2).last())?;
    let (a, b) = (edge[0], edge[1]);
    let slope = if b.0 > a.0 { (b.1 - a.1) / (b.0 - a.0) } else { 0.0 };
    Some(Line {
        pivot: a.0,
        intercept: a.1,
        slope,
    })
}

/// The least-squares slope of `points`; `None` with fewer than two distinct x.
fn least_squares_slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for &(x, y) in points {
        sxx += (x - mx) * (x - mx);
        sxy += (x - mx) * (y - my);
    }
    (sxx > 0.0).then(|| sxy / sxx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Exp};

    /// A board whose clock runs `ppm` fast, starting `before_wrap_s` before its u32 wraps, sampled at 100 Hz;
    /// frames arrive after 0.3 ms plus exponential jitter (mean 2 ms) and, one time in five, behind a 16 ms USB
    /// latency timer. Returns (true sample host time, board time, receipt time).
    fn jittered_run(ppm: f64, seconds: f64, seed: u64) -> Vec<(f64, u32, f64)> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let jitter = Exp::new(1.0 / 0.002).unwrap();
        let host_offset = 1234.5;
        let start_raw: u64 = (1u64 << 32) - 20_000_000;
        (0..(seconds * 100.0) as u64)
            .map(|k| {
                let t_true = host_offset + k as f64 * 0.01;
                let board = (start_raw + ((t_true - host_offset) * 1e6 * (1.0 + ppm * 1e-6)).round() as u64) as u32;
                let mut receipt = t_true + 0.0003 + jitter.sample(&mut rng);
                if rng.random_bool(0.2) {
                    receipt = (receipt / 0.016).ceil() * 0.016;
                }
                (t_true, board, receipt)
            })
            .collect()
    }

    #[test]
    fn recovers_sample_times_through_jitter_drift_and_wrap() {
        let run = jittered_run(100.0, 120.0, 7);
        let mut clock = BoardClock::default();
        let (mut worst, mut sum_sq, mut n, mut worst_raw) = (0.0f64, 0.0, 0, 0.0f64);
        for (i, &(t_true, board, receipt)) in run.iter().enumerate() {
            let mapped = clock.map(board, receipt);
            // The fixed 0.3 ms transport delay is unobservable: compare with the earliest possible arrival.
            let err = mapped - (t_true + 0.0003);
            if i >= 300 {
                worst = worst.max(err.abs());
                worst_raw = worst_raw.max(receipt - (t_true + 0.0003));
                sum_sq += err * err;
                n += 1;
            }
        }
        let rms = (sum_sq / n as f64).sqrt();
        eprintln!(
            "board clock: worst {:.1} us, rms {:.1} us; receipt jitter up to {:.1} ms",
            worst * 1e6,
            rms * 1e6,
            worst_raw * 1e3
        );
        assert_eq!(clock.resets(), 0, "the wrap must not look like a restart");
        assert!(worst < 100e-6, "worst error {:.1} us", worst * 1e6);
        assert!(rms < 25e-6, "rms error {:.1} us", rms * 1e6);
        assert!(
            worst_raw > 10e-3,
            "the receipt jitter was meant to be large: {worst_raw}"
        );
        // The board runs 100 ppm fast, so the host sees 1/(1 + 100e-6) of a second per board second.
        let expected = 1.0 / (1.0 + 100e-6);
        assert!(
            (clock.host_per_board() - expected).abs() < 3e-6,
            "{}",
            clock.host_per_board()
        );
    }

    #[test]
    fn spacing_follows_the_board_not_the_receipts() {
        let run = jittered_run(-50.0, 40.0, 3);
        let mut clock = BoardClock::default();
        let mapped: Vec<f64> = run.iter().map(|&(_, b, r)| clock.map(b, r)).collect();
        let deviations: Vec<f64> = mapped[500..].windows(2).map(|w| (w[1] - w[0] - 0.01).abs()).collect();
        // Between refits the spacing is the board's to a fraction of a microsecond; a refit (once a second)
        // may shift the line by a few tens of microseconds.
        let steady = deviations.iter().filter(|&&d| d < 1e-6).count();
        let worst = deviations.iter().cloned().fold(0.0, f64::max);
        assert!(
            steady as f64 > 0.98 * deviations.len() as f64,
            "{steady} of {}",
            deviations.len()
        );
        assert!(worst < 60e-6, "worst spacing error {:.1} us", worst * 1e6);
    }

    #[test]
    fn receipts_quantised_to_usb_frames_give_no_spikes() {
        // Full-speed USB delivers in 1 ms frames: every receipt is rounded up to the next millisecond, so the
        // lowest latency follows a sawtooth as the board's sample phase drifts (100 ppm) across the frame grid.
        let mut clock = BoardClock::default();
        let mut worst: f64 = 0.0;
        let mut previous: Option<f64> = None;
        let mut worst_step: f64 = 0.0;
        for k in 0..12_000u64 {
            let t_true = 50.0 + k as f64 * 0.01;
            let board = (((t_true - 50.0) * 1e6 * (1.0 + 100e-6)).round() as u64) as u32;
            let receipt = ((t_true + 0.0012) / 0.001).ceil() * 0.001;
            let mapped = clock.map(board, receipt);
            assert!(mapped <= receipt);
            if k >= 300 {
                worst = worst.max((mapped - (t_true + 0.0012)).abs());
                if let Some(p) = previous {
                    worst_step = worst_step.max((mapped - p - 0.01 / (1.0 + 100e-6)).abs());
                }
            }
            previous = Some(mapped);
        }
        assert!(worst < 1e-3, "worst error {:.1} us", worst * 1e6);
        assert!(worst_step < 100e-6, "worst spacing error {:.1} us", worst_step * 1e6);
    }

    #[test]
    fn board_restart_starts_over() {
        let mut clock = BoardClock::default();
        for k in 0..500u32 {
            clock.map(50_000_000 + k * 10_000, 10.0 + f64::from(k) * 0.01 + 0.001);
        }
        // The board power-cycles: its clock restarts near zero while the host carries on.
        let t = clock.map(1_000, 16.0);
        assert_eq!(clock.resets(), 1);
        assert!((t - 16.0).abs() < 1e-9);
        let t2 = clock.map(11_000, 16.011);
        assert!((t2 - 16.01).abs() < 1e-6, "{t2}");
    }

    #[test]
    fn forward_jump_starts_over() {
        let mut clock = BoardClock::default();
        for k in 0..300u32 {
            clock.map(k * 10_000, 5.0 + f64::from(k) * 0.01);
        }
        // Board time leaps 10 s ahead while the host moved 10 ms: the old line would put it 10 s in the future.
        let t = clock.map(300 * 10_000 + 10_000_000, 8.0);
        assert_eq!(clock.resets(), 1);
        assert_eq!(t, 8.0);
        let t2 = clock.map(301 * 10_000 + 10_000_000, 8.012);
        assert!((t2 - 8.01).abs() < 1e-9, "{t2}");
    }
}

#[cfg(test)]
mod stall_tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Exp};

    /// 30 s of 100 Hz frames with a 680 ms host stall starting `stall_at` board seconds in (everything sampled
    /// meanwhile read at its end), then `lag_s` of a reader lagging 20 ms behind; returns the worst amount by which
    /// a mapped time was later than the frame's earliest possible arrival, and when.
    fn worst_ahead(stall_at: f64, lag_s: f64, seed: u64) -> (f64, f64) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let jitter = Exp::new(1.0 / 0.001).unwrap();
        let mut clock = BoardClock::default();
        let mut worst = (0.0, 0.0);
        for k in 0..3000u64 {
            let s = k as f64 * 0.01;
            let t_true = 100.0 + s;
            let board = (s * 1e6 * (1.0 + 40e-6)).round() as u32;
            let earliest = t_true + 0.0003;
            let mut receipt = earliest + jitter.sample(&mut rng);
            let resume = stall_at + 0.68;
            if (stall_at..resume).contains(&s) {
                receipt = receipt.max(100.0 + resume + 0.0005);
            } else if (resume..resume + lag_s).contains(&s) {
                receipt += 0.02;
            }
            let mapped = clock.map(board, receipt);
            if mapped - earliest > worst.0 {
                worst = (mapped - earliest, s);
            }
        }
        worst
    }

    /// The gyro task test flake: a 680 ms host stall plus a second of catching up left a whole bucket of late frames,
    /// whose minimum tilted the least-squares rate; samples were then stamped up to 11.6 ms (stall at 1.9 s) and
    /// 5.3 ms (at 3.4 s) after they could have arrived. Now at most the rate bound's worth in the first seconds,
    /// and nothing beyond the ordinary jitter once a few buckets are in.
    #[test]
    fn a_long_host_stall_never_stamps_samples_ahead() {
        let mut worst_early: f64 = 0.0;
        let mut worst_later: f64 = 0.0;
        for stall_at in [0.05, 0.5, 1.1, 1.9, 2.2, 3.4, 7.0, 12.5] {
            for lag in [0.0, 0.4, 1.0] {
                let (w, at) = worst_ahead(stall_at, lag, 11);
                if stall_at < 3.0 {
                    worst_early = worst_early.max(w);
                } else {
                    worst_later = worst_later.max(w);
                }
                eprintln!(
                    "stall at {stall_at} s, lag {lag} s: worst {:.3} ms ahead at {at:.2} s",
                    w * 1e3
                );
            }
        }
        assert!(worst_early < 2.5e-3, "{:.3} ms ahead", worst_early * 1e3);
        assert!(worst_later < 0.5e-3, "{:.3} ms ahead", worst_later * 1e3);
    }
}
