//! ADC counts to volts to yaw rate, with every constant of the sensor and the ADC as data.

/// The constants that turn a channel's counts into deg/s. Defaults are the spec's: a 12-bit ADC on a 5 V
/// reference and the QRS14 family's 2.5 V zero-rate level with +/-2.5 V for +/-64 deg/s.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct Conversion {
    /// ADC resolution, bits (1 to 16). Full scale is 2^bits - 1 counts.
    pub bits: u8,
    /// ADC reference: full scale in volts.
    pub vref_v: f64,
    /// Sensor output at zero rate, volts.
    pub zero_rate_v: f64,
    /// Sensor sensitivity, volts per deg/s (positive; the direction is `sign`).
    pub volts_per_dps: f64,
    /// +1 when a rising voltage means counter-clockwise (yaw increasing), -1 for a sensor mounted upside down.
    pub sign: f64,
    /// Sensor range, deg/s: readings at or beyond it are saturated.
    pub range_dps: f64,
}

impl Default for Conversion {
    fn default() -> Self {
        Conversion {
            bits: 12,
            vref_v: 5.0,
            zero_rate_v: 2.5,
            volts_per_dps: 0.039063,
            sign: 1.0,
            range_dps: 64.0,
        }
    }
}

/// A constant that makes no sense; the message names it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("gyro conversion: {0}")]
pub struct ConversionError(pub String);

/// One converted reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateReading {
    /// deg/s, counter-clockwise positive, bias not removed.
    pub dps: f64,
    /// At an ADC rail or at/beyond the sensor range: the true rate may be larger; do not trust it.
    pub saturated: bool,
}

impl Conversion {
    /// Checks the constants, so a bad configuration fails at start-up rather than producing wrong rates.
    pub fn validate(&self) -> Result<(), ConversionError> {
        let fail = |m: &str| Err(ConversionError(m.to_owned()));
        if !(1..=16).contains(&self.bits) {
            return fail("bits must be 1 to 16");
        }
        if !(self.vref_v.is_finite() && self.vref_v > 0.0) {
            return fail("vref_v must be a positive voltage");
        }
        if !self.zero_rate_v.is_finite() {
            return fail("zero_rate_v must be finite");
        }
        if !(self.volts_per_dps.is_finite() && self.volts_per_dps > 0.0) {
            return fail("volts_per_dps must be positive");
        }
        if self.sign != 1.0 && self.sign != -1.0 {
            return fail("sign must be 1 or -1");
        }
        if !(self.range_dps.is_finite() && self.range_dps > 0.0) {
            return fail("range_dps must be positive");
        }
        Ok(())
    }

    /// The largest count the ADC gives.
    pub fn full_scale_counts(&self) -> u16 {
        ((1u32 << self.bits) - 1) as u16
    }

    /// `v = counts * vref / (2^bits - 1)`
    pub fn counts_to_volts(&self, counts: u16) -> f64 {
        f64::from(counts) * self.vref_v / f64::from(self.full_scale_counts())
    }

    /// `rate = sign * (v - zero_rate_v) / volts_per_dps`
    pub fn volts_to_dps(&self, volts: f64) -> f64 {
        self.sign * (volts - self.zero_rate_v) / self.volts_per_dps
    }

    /// The inverse of the whole chain, unrounded: the counts that would read `dps` (used by the emulator).
    pub fn dps_to_counts_exact(&self, dps: f64) -> f64 {
        (self.sign * dps * self.volts_per_dps + self.zero_rate_v) * f64::from(self.full_scale_counts()) / self.vref_v
    }

    /// Counts to deg/s, with the saturation verdict.
    pub fn reading(&self, counts: u16) -> RateReading {
        let dps = self.volts_to_dps(self.counts_to_volts(counts));
        // Half a count of slack: with the defaults full scale reads 64.0001 deg/s and must count as the rail.
        let lsb_dps = self.vref_v / f64::from(self.full_scale_counts()) / self.volts_per_dps;
        let at_rail = counts == 0 || counts >= self.full_scale_counts();
        let saturated = at_rail || dps.abs() >= self.range_dps - 0.5 * lsb_dps;
        RateReading { dps, saturated }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_defaults() {
        let c = Conversion::default();
        c.validate().unwrap();
        assert_eq!(c.full_scale_counts(), 4095);
        assert!((c.counts_to_volts(4095) - 5.0).abs() < 1e-12);
        // Mid-scale 2048 counts is 2.50061 V, 0.0157 deg/s.
        let mid = c.reading(2048);
        assert!((mid.dps - 0.015_633).abs() < 1e-5, "{}", mid.dps);
        assert!(!mid.saturated);
        let top = c.reading(4095);
        assert!((top.dps - 63.999).abs() < 0.01 && top.saturated);
        let bottom = c.reading(0);
        assert!((bottom.dps + 63.999).abs() < 0.01 && bottom.saturated);
        assert!(!c.reading(4094).saturated);
        assert!(!c.reading(1).saturated);
    }

    #[test]
    fn sign_and_range() {
        let c = Conversion {
            sign: -1.0,
            range_dps: 10.0,
            ..Conversion::default()
        };
        let r = c.reading(2207);
        let expected = -((2207.0 * 5.0 / 4095.0) - 2.5) / 0.039063;
        assert!((r.dps - expected).abs() < 1e-12 && (r.dps + 4.9855).abs() < 1e-3 && !r.saturated);
        assert!(c.reading(2047 + 400).saturated);
        assert!(c.reading(2047 - 400).saturated);
    }

    #[test]
    fn inverse_round_trips() {
        let c = Conversion::default();
        for dps in [-60.0, -1.0, 0.0, 0.4, 33.3] {
            let counts = c.dps_to_counts_exact(dps);
            let back = c.volts_to_dps(counts * c.vref_v / 4095.0);
            assert!((back - dps).abs() < 1e-9);
        }
    }

    #[test]
    fn validate_names_the_bad_constant() {
        let bad = Conversion {
            sign: 0.5,
            ..Conversion::default()
        };
        assert!(bad.validate().unwrap_err().0.contains("sign"));
        let bad = Conversion {
            bits: 17,
            ..Conversion::default()
        };
        assert!(bad.validate().unwrap_err().0.contains("bits"));
        let bad = Conversion {
            volts_per_dps: 0.0,
            ..Conversion::default()
        };
        assert!(bad.validate().unwrap_err().0.contains("volts_per_dps"));
    }
}
