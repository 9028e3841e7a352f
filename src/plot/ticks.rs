//! Axis ticks on 1-2-5 steps, labelled with as many decimals as the step needs and no more.

/// Tick positions and their labels over one axis range.
#[derive(Clone, Debug, PartialEq)]
pub struct Ticks {
    pub step: f64,
    pub values: Vec<f64>,
    decimals: usize,
}

impl Ticks {
    /// About `target` ticks (at least 2) over `[lo, hi]`: the step is the 1, 2 or 5 times a power of ten whose
    /// count of intervals over the span is nearest `target` (the larger step on a tie).
    pub fn new(lo: f64, hi: f64, target: usize) -> Ticks {
        let span = (hi - lo).abs().max(1e-12);
        let target = target.max(2) as f64;
        let k = (span / target).log10().floor() as i32;
        let mut step = 10f64.powi(k);
        for power in [k - 1, k, k + 1] {
            for m in [1.0, 2.0, 5.0] {
                let s = m * 10f64.powi(power);
                if (span / s - target).abs() <= (span / step - target).abs() {
                    step = s;
                }
            }
        }
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        let (lo, hi) = (lo.min(hi), lo.max(hi));
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        // Multiples of the step, each computed from its integer index so no error accumulates.
        let values = (first..=last).map(|i| i as f64 * step).collect();
        Ticks { step, values, decimals }
    }

    /// A tick's label: fixed-point with the step's decimals, "-0" written as "0".
    pub fn label(&self, v: f64) -> String {
        let s = format!("{:.*}", self.decimals, v);
        match s.strip_prefix('-') {
            Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
            _ => s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_one_two_or_five_times_a_power_of_ten() {
        for (lo, hi, step) in [
            (0.0, 10.0, 2.0),
            (-1.6000001, 2.9999999997, 1.0),
            (0.0, 106.0, 20.0),
            (0.0, 0.9, 0.2),
            (-37.0, 12.0, 10.0),
            (0.0, 3.0e-3, 5.0e-4),
        ] {
            let t = Ticks::new(lo, hi, 6);
            assert!((t.step - step).abs() < 1e-12, "{lo}..{hi}: step {} not {step}", t.step);
        }
    }

    #[test]
    fn labels_carry_no_float_noise() {
        let t = Ticks::new(-1.6000001, 2.9999999997, 10);
        let labels: Vec<String> = t.values.iter().map(|&v| t.label(v)).collect();
        assert_eq!(
            labels,
            ["-1.5", "-1.0", "-0.5", "0.0", "0.5", "1.0", "1.5", "2.0", "2.5"]
        );
        let t = Ticks::new(0.0, 0.9, 5);
        let labels: Vec<String> = t.values.iter().map(|&v| t.label(v)).collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8"]);
        let t = Ticks::new(-30.0, 95.0, 6);
        let labels: Vec<String> = t.values.iter().map(|&v| t.label(v)).collect();
        assert_eq!(labels, ["-20", "0", "20", "40", "60", "80"]);
    }

    #[test]
    fn ticks_stay_inside_the_range() {
        let t = Ticks::new(0.05, 0.95, 4);
        assert_eq!(t.values.first(), Some(&0.2));
        assert!(t.values.iter().all(|v| (0.05..=0.95).contains(v)));
    }
}
