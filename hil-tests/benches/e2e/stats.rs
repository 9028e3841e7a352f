//! Percentiles of latency samples.

/// p50, p99 and max of a set of durations in seconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct Summary {
    pub count: usize,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl Summary {
    pub fn of(samples: &mut [f64]) -> Summary {
        if samples.is_empty() {
            return Summary::default();
        }
        samples.sort_by(f64::total_cmp);
        let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
        Summary {
            count: samples.len(),
            p50: at(0.50),
            p99: at(0.99),
            max: samples[samples.len() - 1],
        }
    }

    /// `p50 / p99 / max` in milliseconds.
    pub fn ms(&self) -> String {
        if self.count == 0 {
            return "no samples".into();
        }
        format!(
            "{:.3} / {:.3} / {:.3} ms",
            self.p50 * 1e3,
            self.p99 * 1e3,
            self.max * 1e3
        )
    }
}
