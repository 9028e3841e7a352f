//! NovAtel enumerations as they travel: a number in binary logs, a word in ASCII logs. Each is a newtype over the
//! number so values this crate does not name (newer firmware) still round-trip; the word of an unnamed value is its
//! decimal number.

macro_rules! novatel_enum {
    ($(#[$doc:meta])* $name:ident($repr:ty) { $($(#[$vdoc:meta])* $const_name:ident = $value:expr, $word:expr;)* }) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub struct $name(pub $repr);

        impl $name {
            $($(#[$vdoc])* #[doc = concat!("`", $word, "` (", stringify!($value), ")")] pub const $const_name: $name = $name($value);)*

            /// The word NovAtel prints for this value in ASCII logs, if it is one this crate knows.
            pub fn name(self) -> Option<&'static str> {
                match self.0 {
                    $($value => Some($word),)*
                    _ => None,
                }
            }

            /// Parse an ASCII log's word (or a decimal number, for values this crate does not name).
            pub fn from_word(word: &str) -> Option<$name> {
                match word {
                    $($word => Some($name($value)),)*
                    _ => word.parse::<$repr>().ok().map($name),
                }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                match self.name() {
                    Some(w) => f.write_str(w),
                    None => write!(f, "{}", self.0),
                }
            }
        }
    };
}

novatel_enum! {
    /// Solution status of BESTPOS, BESTVEL and friends.
    SolutionStatus(u32) {
        SOL_COMPUTED = 0, "SOL_COMPUTED";
        INSUFFICIENT_OBS = 1, "INSUFFICIENT_OBS";
        NO_CONVERGENCE = 2, "NO_CONVERGENCE";
        SINGULARITY = 3, "SINGULARITY";
        COV_TRACE = 4, "COV_TRACE";
        TEST_DIST = 5, "TEST_DIST";
        COLD_START = 6, "COLD_START";
        V_H_LIMIT = 7, "V_H_LIMIT";
        VARIANCE = 8, "VARIANCE";
        RESIDUALS = 9, "RESIDUALS";
        INTEGRITY_WARNING = 13, "INTEGRITY_WARNING";
        PENDING = 18, "PENDING";
        INVALID_FIX = 19, "INVALID_FIX";
        UNAUTHORIZED = 20, "UNAUTHORIZED";
        INVALID_RATE = 22, "INVALID_RATE";
    }
}

novatel_enum! {
    /// Position or velocity type: how the solution was computed.
    PositionType(u32) {
        NONE = 0, "NONE";
        FIXEDPOS = 1, "FIXEDPOS";
        FIXEDHEIGHT = 2, "FIXEDHEIGHT";
        FLOATCONV = 4, "FLOATCONV";
        WIDELANE = 5, "WIDELANE";
        NARROWLANE = 6, "NARROWLANE";
        DOPPLER_VELOCITY = 8, "DOPPLER_VELOCITY";
        SINGLE = 16, "SINGLE";
        PSRDIFF = 17, "PSRDIFF";
        WAAS = 18, "WAAS";
        PROPAGATED = 19, "PROPAGATED";
        L1_FLOAT = 32, "L1_FLOAT";
        IONOFREE_FLOAT = 33, "IONOFREE_FLOAT";
        NARROW_FLOAT = 34, "NARROW_FLOAT";
        L1_INT = 48, "L1_INT";
        WIDE_INT = 49, "WIDE_INT";
        NARROW_INT = 50, "NARROW_INT";
        RTK_DIRECT_INS = 51, "RTK_DIRECT_INS";
        INS_SBAS = 52, "INS_SBAS";
        INS_PSRSP = 53, "INS_PSRSP";
        INS_PSRDIFF = 54, "INS_PSRDIFF";
        INS_RTKFLOAT = 55, "INS_RTKFLOAT";
        INS_RTKFIXED = 56, "INS_RTKFIXED";
        PPP_CONVERGING = 68, "PPP_CONVERGING";
        PPP = 69, "PPP";
        OPERATIONAL = 70, "OPERATIONAL";
        WARNING = 71, "WARNING";
        OUT_OF_BOUNDS = 72, "OUT_OF_BOUNDS";
        INS_PPP_CONVERGING = 73, "INS_PPP_CONVERGING";
        INS_PPP = 74, "INS_PPP";
    }
}

novatel_enum! {
    /// GPS reference time status of a log header (how far the receiver trusts its clock).
    TimeStatus(u8) {
        UNKNOWN = 20, "UNKNOWN";
        APPROXIMATE = 60, "APPROXIMATE";
        COARSEADJUSTING = 80, "COARSEADJUSTING";
        COARSE = 100, "COARSE";
        COARSESTEERING = 120, "COARSESTEERING";
        FREEWHEELING = 130, "FREEWHEELING";
        FINEADJUSTING = 140, "FINEADJUSTING";
        FINE = 160, "FINE";
        FINEBACKUPSTEERING = 170, "FINEBACKUPSTEERING";
        FINESTEERING = 180, "FINESTEERING";
        SATTIME = 200, "SATTIME";
    }
}

novatel_enum! {
    /// Datum of a position (only WGS-84 matters to us; others are carried through by number).
    Datum(u32) {
        WGS84 = 61, "WGS84";
        USER = 63, "USER";
    }
}

novatel_enum! {
    /// Status of the inertial solution in INSPVA(X).
    InsStatus(u32) {
        INS_INACTIVE = 0, "INS_INACTIVE";
        INS_ALIGNING = 1, "INS_ALIGNING";
        INS_HIGH_VARIANCE = 2, "INS_HIGH_VARIANCE";
        INS_SOLUTION_GOOD = 3, "INS_SOLUTION_GOOD";
        INS_SOLUTION_FREE = 6, "INS_SOLUTION_FREE";
        INS_ALIGNMENT_COMPLETE = 7, "INS_ALIGNMENT_COMPLETE";
        DETERMINING_ORIENTATION = 8, "DETERMINING_ORIENTATION";
        WAITING_INITIALPOS = 9, "WAITING_INITIALPOS";
        WAITING_AZIMUTH = 10, "WAITING_AZIMUTH";
        INITIALIZING_BIASES = 11, "INITIALIZING_BIASES";
        MOTION_DETECT = 12, "MOTION_DETECT";
    }
}

novatel_enum! {
    /// Clock model status in the TIME log.
    ClockModelStatus(u32) {
        VALID = 0, "VALID";
        CONVERGING = 1, "CONVERGING";
        ITERATING = 2, "ITERATING";
        INVALID = 3, "INVALID";
        ERROR = 4, "ERROR";
    }
}

novatel_enum! {
    /// Whether the UTC offset in the TIME log is known.
    UtcStatus(u32) {
        UTC_INVALID = 0, "INVALID";
        UTC_VALID = 1, "VALID";
        UTC_WARNING = 2, "WARNING";
    }
}

/// The one-byte port address of a binary header for a port name of an ASCII header. Names NovAtel encodes with more
/// than 8 bits (USB, ICOM, ...) all collapse to 0xA0 in a binary header, as the receiver itself does.
pub fn port_address(name: &str) -> Option<u8> {
    let (base, sub) = match name.split_once('_') {
        Some((b, s)) => (b, s.parse::<u8>().ok().filter(|n| *n < 32)?),
        None => (name, 0),
    };
    let base_addr = match base {
        "NO_PORTS" => 0x00,
        "COM1" => 0x20,
        "COM2" => 0x40,
        "COM3" => 0x60,
        "THISPORT" => 0xC0,
        "FILE" => 0xE0,
        b if b.starts_with("USB") || b.starts_with("ICOM") || b.starts_with("NCOM") || b.starts_with("COM") => 0xA0,
        _ => return None,
    };
    Some(base_addr + sub)
}

/// The port name an ASCII header prints for a binary header's port address (0xA0-0xBF are ambiguous; shown as USB1).
pub fn port_name(address: u8) -> String {
    let (base, sub) = match address & 0xE0 {
        0x00 => ("NO_PORTS", 0),
        0x20 => ("COM1", address & 0x1F),
        0x40 => ("COM2", address & 0x1F),
        0x60 => ("COM3", address & 0x1F),
        0xA0 => ("USB1", 0),
        0xC0 => ("THISPORT", address & 0x1F),
        0xE0 => ("FILE", address & 0x1F),
        _ => ("RESERVED", address & 0x1F),
    };
    if sub == 0 {
        base.to_string()
    } else {
        format!("{base}_{sub}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_and_numbers_round_trip() {
        assert_eq!(
            SolutionStatus::from_word("SOL_COMPUTED"),
            Some(SolutionStatus::SOL_COMPUTED)
        );
        assert_eq!(PositionType::from_word("WAAS").map(|p| p.0), Some(18));
        assert_eq!(PositionType(99).to_string(), "99");
        assert_eq!(PositionType::from_word("99"), Some(PositionType(99)));
        assert_eq!(TimeStatus::FINESTEERING.to_string(), "FINESTEERING");
        assert_eq!(PositionType::from_word("BOGUS"), None);
    }

    #[test]
    fn port_addresses_match_real_headers() {
        assert_eq!(port_address("COM1_30"), Some(0x3E));
        assert_eq!(port_address("USB1"), Some(0xA0));
        assert_eq!(port_address("COM2"), Some(0x40));
        assert_eq!(port_name(0x3E), "COM1_30");
        assert_eq!(port_name(0x20), "COM1");
    }
}
