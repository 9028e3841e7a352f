//! When the gpsd stream sends a TPV. gpsd reports once per receiver epoch; locd publishes a pose on every
//! measurement (100 Hz with the gyro), so by default a TPV goes out with the first pose after each receiver epoch.
//! Without epochs (no receiver, or one that has fallen silent) the dead-reckoned position still goes out once a
//! second, so a gpsd client keeps seeing where the robot is.
//!
//! Pure: the caller reports each receiver epoch the estimator takes in and each pose it publishes, with its time.
//! The fusion task keeps one cadence for every client, so all of them get the same TPVs.

/// Counts the poses that carry a TPV; a client sends a TPV when the count of the snapshot it takes has changed.
#[derive(Clone, Debug, Default)]
pub struct TpvCadence {
    due: u64,
    /// Receiver epochs since the last pose.
    new_epochs: u64,
    last_epoch: Option<f64>,
    last_due: Option<f64>,
}

impl TpvCadence {
    /// A receiver silent this long (seconds of pose time) no longer sets the cadence: longer than any receiver's
    /// epoch period, so late epochs never add a TPV of their own.
    pub const EPOCH_SILENCE_S: f64 = 2.0;
    /// The period of TPVs without receiver epochs, seconds.
    pub const DEAD_RECKONING_PERIOD_S: f64 = 1.0;

    /// A receiver epoch (a GPS measurement, whatever its quality) reached the estimator.
    pub fn epoch(&mut self) {
        self.new_epochs += 1;
    }

    /// The pose published at `t`; returns the count of TPV-bearing poses so far (this pose bears one if the count
    /// grew).
    pub fn pose(&mut self, t: f64) -> u64 {
        if !t.is_finite() {
            return self.due;
        }
        if std::mem::take(&mut self.new_epochs) > 0 {
            self.last_epoch = Some(t);
            self.mark(t);
            return self.due;
        }
        let receiver_silent = self.last_epoch.is_none_or(|e| t - e >= Self::EPOCH_SILENCE_S);
        let period_over = self.last_due.is_none_or(|d| t - d >= Self::DEAD_RECKONING_PERIOD_S);
        if receiver_silent && period_over {
            self.mark(t);
        }
        self.due
    }

    fn mark(&mut self, t: f64) {
        self.due += 1;
        self.last_due = Some(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The poses of `seconds` of a 100 Hz gyro and, every `epoch_period` seconds, a receiver epoch; the times of
    /// the poses that bear a TPV.
    fn tpv_times(seconds: f64, epoch_period: Option<f64>, silent_after: f64) -> Vec<f64> {
        let mut cadence = TpvCadence::default();
        let mut last = cadence.pose(0.0);
        let mut due = vec![0.0];
        let mut next_epoch = epoch_period;
        for i in 1..=(seconds * 100.0) as u64 {
            let t = i as f64 / 100.0;
            if let Some(e) = next_epoch.filter(|&e| t + 1e-9 >= e && t < silent_after) {
                cadence.epoch();
                next_epoch = Some(e + epoch_period.unwrap_or(0.0));
            }
            let count = cadence.pose(t);
            if count != last {
                assert_eq!(count, last + 1);
                due.push(t);
                last = count;
            }
        }
        due
    }

    #[test]
    fn one_tpv_per_receiver_epoch() {
        let due = tpv_times(10.0, Some(0.2), f64::INFINITY);
        // The first pose, then one per epoch: 5 Hz over 10 s.
        assert_eq!(due.len(), 1 + 50);
        for pair in due[1..].windows(2) {
            assert!((pair[1] - pair[0] - 0.2).abs() < 1e-6, "{pair:?}");
        }
        let one_hz = tpv_times(10.0, Some(1.0), f64::INFINITY);
        assert_eq!(one_hz.len(), 1 + 10, "{one_hz:?}");
    }

    #[test]
    fn without_a_receiver_once_a_second() {
        let due = tpv_times(10.0, None, f64::INFINITY);
        assert_eq!(due.len(), 11, "{due:?}");
        for pair in due.windows(2) {
            assert!((pair[1] - pair[0] - 1.0).abs() < 1e-6, "{pair:?}");
        }
    }

    #[test]
    fn a_receiver_that_falls_silent_hands_over_to_dead_reckoning_after_two_seconds() {
        let due = tpv_times(10.0, Some(0.1), 5.0);
        let after: Vec<f64> = due.iter().copied().filter(|&t| t >= 5.0).collect();
        // The last epoch at 4.9 s; dead reckoning TPVs from 6.9 s, then every second.
        assert_eq!(after.len(), 4, "{after:?}");
        assert!((after[0] - 6.9).abs() < 1e-6, "{after:?}");
        assert!((after[3] - 9.9).abs() < 1e-6, "{after:?}");
    }

    #[test]
    fn a_pose_without_a_time_bears_no_tpv() {
        let mut cadence = TpvCadence::default();
        cadence.epoch();
        assert_eq!(cadence.pose(f64::NAN), 0);
        assert_eq!(cadence.pose(1.0), 1);
    }
}
