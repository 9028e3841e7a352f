//! The SIP's sonar readings as ranges from discs with known poses, kept per disc for the navigation task.
//!
//! The firmware fires one disc at a time and a SIP carries only the discs that fired since the previous one, so
//! the ring keeps each disc's newest reading with the number of the SIP it came in; a reader that remembers the
//! last number it took gets exactly the readings that are new to it, however its updates fall against the SIPs.

use crate::navigation::{DiscPose, SonarReading};
use p2os::ModelParams;

/// One disc's newest reading and the SIP it arrived in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiscReading {
    /// Counts SIPs with sonar readings from 1; see [`SonarRing::sip`].
    pub sip: u64,
    pub reading: SonarReading,
}

/// The newest reading of every disc that has reported.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SonarRing {
    /// The number of the latest SIP that carried readings (0: none yet).
    pub sip: u64,
    /// By disc number; `None` for a disc that has not reported.
    pub discs: Vec<Option<DiscReading>>,
    /// Readings naming a disc the model does not have.
    pub unknown_discs: u64,
}

impl SonarRing {
    /// Takes one SIP's readings, converting ranges with the model's RangeConvFactor and placing each on its disc.
    pub fn update(&mut self, readings: &[p2os::SonarReading], model: &ModelParams) {
        if readings.is_empty() {
            return;
        }
        self.sip += 1;
        if self.discs.len() != model.sonar.len() {
            self.discs = vec![None; model.sonar.len()];
        }
        for r in readings {
            let Some(pose) = model.sonar.get(usize::from(r.disc)) else {
                self.unknown_discs += 1;
                tracing::debug!(
                    disc = r.disc,
                    model = model.subclass,
                    "robot: sonar reading from an unknown disc"
                );
                continue;
            };
            let disc = DiscPose {
                x_m: pose.x_mm / 1000.0,
                y_m: pose.y_mm / 1000.0,
                theta_rad: pose.heading_deg.to_radians(),
            };
            let range_m = f64::from(r.range) * model.range_conv / 1000.0;
            self.discs[usize::from(r.disc)] = Some(DiscReading {
                sip: self.sip,
                reading: SonarReading { range_m, disc },
            });
        }
    }

    /// The readings that arrived after SIP number `after`.
    pub fn since(&self, after: u64) -> impl Iterator<Item = SonarReading> + '_ {
        self.discs
            .iter()
            .flatten()
            .filter(move |d| d.sip > after)
            .map(|d| d.reading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(disc: u8, range: u16) -> p2os::SonarReading {
        p2os::SonarReading { disc, range }
    }

    #[test]
    fn ranges_are_converted_and_placed_on_their_discs() {
        let p2at = ModelParams::lookup("p2at").unwrap();
        let mut ring = SonarRing::default();
        ring.update(&[reading(3, 1000), reading(12, 5000)], &p2at);
        assert_eq!(ring.sip, 1);
        let got: Vec<_> = ring.since(0).collect();
        assert_eq!(got.len(), 2);
        assert!((got[0].range_m - 0.268).abs() < 1e-9);
        assert_eq!(got[0].disc.x_m, 0.245);
        assert_eq!(got[0].disc.y_m, 0.027);
        assert!((got[0].disc.theta_rad - 10f64.to_radians()).abs() < 1e-12);
        assert!((got[1].range_m - 1.34).abs() < 1e-9);
        assert!((got[1].disc.theta_rad - 170f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn a_reader_gets_only_what_is_new_to_it() {
        let p2at = ModelParams::lookup("p2at").unwrap();
        let mut ring = SonarRing::default();
        ring.update(&[reading(0, 100)], &p2at);
        ring.update(&[], &p2at);
        assert_eq!(ring.sip, 1, "a SIP without readings is not counted");
        ring.update(&[reading(1, 200), reading(0, 300)], &p2at);
        let new: Vec<_> = ring.since(1).map(|r| (r.range_m * 1000.0 / 0.268).round()).collect();
        assert_eq!(new, vec![300.0, 200.0]);
        assert_eq!(ring.since(2).count(), 0);
    }

    #[test]
    fn a_disc_the_model_lacks_is_counted_not_stored() {
        let pionat = ModelParams::lookup("pionat").unwrap();
        let mut ring = SonarRing::default();
        ring.update(&[reading(7, 100), reading(6, 100)], &pionat);
        assert_eq!(ring.unknown_discs, 1);
        assert_eq!(ring.discs.len(), 7);
        assert_eq!(ring.since(0).count(), 1);
    }
}
