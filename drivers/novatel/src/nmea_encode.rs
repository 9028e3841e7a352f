//! Writing NMEA sentences from the decoded types, for the receiver emulator: GGA, RMC, GST and VTG as a NovAtel
//! prints them (latitude `ddmm.mmmmm`, longitude `dddmm.mmmmm`, time `hhmmss.ss`), with their checksum. Each
//! round-trips through [`crate::nmea_sentences::decode`].

use crate::nmea_sentences::{with_checksum, Gga, Gst, Rmc, Vtg};

fn opt<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
    v.map(f).unwrap_or_default()
}

/// `hhmmss.ss` of UTC seconds of the day.
pub fn nmea_time(seconds: f64) -> String {
    let cs = (seconds * 100.0).round() as u64;
    let (h, m, s) = (cs / 360_000 % 24, cs / 6000 % 60, cs % 6000);
    format!("{h:02}{m:02}{:02}.{:02}", s / 100, s % 100)
}

/// `ddmm.mmmmm,N` (or `dddmm.mmmmm,E` with three degree digits).
pub fn nmea_angle(value: f64, degree_digits: usize, positive: char, negative: char) -> String {
    let hemisphere = if value < 0.0 { negative } else { positive };
    let v = value.abs();
    let mut degrees = v.floor();
    let mut minutes = ((v - degrees) * 60.0 * 100_000.0).round() / 100_000.0;
    if minutes >= 60.0 {
        degrees += 1.0;
        minutes -= 60.0;
    }
    format!("{:0w$}{:08.5},{hemisphere}", degrees as u32, minutes, w = degree_digits)
}

fn position(lat: Option<f64>, lon: Option<f64>) -> String {
    match (lat, lon) {
        (Some(lat), Some(lon)) => format!("{},{}", nmea_angle(lat, 2, 'N', 'S'), nmea_angle(lon, 3, 'E', 'W')),
        _ => ",,,".into(),
    }
}

impl Gga {
    /// `$<talker>GGA,...*hh`.
    pub fn to_sentence(&self, talker: &str) -> String {
        with_checksum(&format!(
            "{talker}GGA,{},{},{},{},{},{},M,{},M,{},",
            opt(self.time, nmea_time),
            position(self.lat, self.lon),
            self.quality,
            opt(self.satellites, |n| format!("{n:02}")),
            opt(self.hdop, |h| format!("{h:.1}")),
            opt(self.altitude_msl, |a| format!("{a:.2}")),
            opt(self.geoid_separation, |g| format!("{g:.2}")),
            opt(self.diff_age, |a| format!("{a:.1}")),
        ))
    }
}

impl Rmc {
    /// `$<talker>RMC,...*hh`; the FAA mode is A when valid, N otherwise.
    pub fn to_sentence(&self, talker: &str) -> String {
        with_checksum(&format!(
            "{talker}RMC,{},{},{},{},{},{},,,{}",
            opt(self.time, nmea_time),
            if self.valid { 'A' } else { 'V' },
            position(self.lat, self.lon),
            opt(self.speed_knots, |s| format!("{s:.3}")),
            opt(self.track, |t| format!("{t:.1}")),
            opt(self.date, |(y, m, d)| format!("{d:02}{m:02}{:02}", y.rem_euclid(100))),
            if self.valid { 'A' } else { 'N' },
        ))
    }
}

impl Gst {
    /// `$<talker>GST,...*hh`.
    pub fn to_sentence(&self, talker: &str) -> String {
        let f = |v: Option<f64>| opt(v, |x| format!("{x:.2}"));
        with_checksum(&format!(
            "{talker}GST,{},{},{},{},{},{},{},{}",
            opt(self.time, nmea_time),
            f(self.rms),
            f(self.semi_major),
            f(self.semi_minor),
            opt(self.orientation, |o| format!("{o:.1}")),
            f(self.lat_sigma),
            f(self.lon_sigma),
            f(self.alt_sigma),
        ))
    }
}

impl Vtg {
    /// `$<talker>VTG,...*hh`; mode A when a speed is given, N otherwise.
    pub fn to_sentence(&self, talker: &str) -> String {
        let knots = self.speed_knots;
        with_checksum(&format!(
            "{talker}VTG,{},T,,M,{},N,{},K,{}",
            opt(self.track, |t| format!("{t:.1}")),
            opt(knots, |k| format!("{k:.3}")),
            opt(knots, |k| format!("{:.3}", k * 1.852)),
            if knots.is_some() { 'A' } else { 'N' },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nmea_sentences::{decode, NmeaMessage};

    #[test]
    fn sentences_round_trip_through_the_decoder() {
        let gga = Gga {
            time: Some(43_200.5),
            lat: Some(34.018552),
            lon: Some(-118.289507),
            quality: 1,
            satellites: Some(9),
            hdop: Some(0.8),
            altitude_msl: Some(95.25),
            geoid_separation: Some(-35.0),
            diff_age: None,
        };
        match decode(&gga.to_sentence("GP")).unwrap() {
            NmeaMessage::Gga(g) => {
                assert!((g.lat.unwrap() - 34.018552).abs() < 1e-7 && (g.lon.unwrap() + 118.289507).abs() < 1e-7);
                assert_eq!(
                    (g.time, g.quality, g.satellites, g.altitude_msl),
                    (gga.time, 1, Some(9), Some(95.25))
                );
            }
            other => panic!("{other:?}"),
        }
        let rmc = Rmc {
            time: Some(43_200.5),
            date: Some((2026, 1, 7)),
            valid: true,
            lat: Some(-33.5),
            lon: Some(151.25),
            speed_knots: Some(1.5),
            track: Some(270.5),
        };
        assert_eq!(decode(&rmc.to_sentence("GP")).unwrap(), NmeaMessage::Rmc(rmc.clone()));
        let gst = Gst {
            time: Some(10.0),
            rms: Some(1.13),
            semi_major: Some(0.8),
            semi_minor: Some(0.8),
            orientation: Some(0.0),
            lat_sigma: Some(0.8),
            lon_sigma: Some(0.8),
            alt_sigma: Some(1.5),
        };
        assert_eq!(decode(&gst.to_sentence("GP")).unwrap(), NmeaMessage::Gst(gst.clone()));
        let vtg = Vtg {
            track: Some(12.5),
            speed_knots: Some(0.25),
        };
        assert_eq!(decode(&vtg.to_sentence("GP")).unwrap(), NmeaMessage::Vtg(vtg.clone()));
        let no_fix = Gga {
            time: Some(1.0),
            lat: None,
            lon: None,
            quality: 0,
            satellites: Some(0),
            hdop: None,
            altitude_msl: None,
            geoid_separation: None,
            diff_age: None,
        };
        match decode(&no_fix.to_sentence("GP")).unwrap() {
            NmeaMessage::Gga(g) => assert_eq!((g.quality, g.lat), (0, None)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn time_and_angles_are_formatted_as_novatel_does() {
        assert_eq!(nmea_time(3723.5), "010203.50");
        assert_eq!(nmea_angle(-118.5, 3, 'E', 'W'), "11830.00000,W");
        assert_eq!(nmea_angle(51.999999999, 2, 'N', 'S'), "5200.00000,N");
    }
}
