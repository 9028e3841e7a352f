//! NMEA sentences from a NovAtel (or any) receiver: GGA, RMC, GSA, GST, VTG, ZDA and GSV decoded field by field
//! in place, without allocating (the sentence is split lazily and an error is built only when one is reported).
//! Real receiver output that general-purpose NMEA parsers refuse is read as the receiver meant it:
//!
//! - GGA fix quality 9 (NovAtel's value for an SBAS/WAAS fix) is kept as the raw digit.
//! - GSV elevation or azimuth written with a decimal point (`00.`, `0.`, NovAtel) does not cost the satellites:
//!   only the PRNs are read from a GSV.
//! - Proprietary sentences (`$P...`) and sentence types we do not use (GLL, GBS, TXT, ...) are named, not parsed,
//!   so their quirks cannot cost us.
//!
//! Epochs are merged in [`crate::fix`].

use crate::crc32::xor8;
use crate::fields::DecodeError;

/// GGA: position fix.
#[derive(Clone, Debug, PartialEq)]
pub struct Gga {
    /// UTC seconds of the day.
    pub time: Option<f64>,
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    /// The raw quality digit: 0 none, 1 single, 2 differential, 4 RTK fixed, 5 RTK float, 6 dead reckoning,
    /// 9 NovAtel SBAS.
    pub quality: u8,
    pub satellites: Option<u32>,
    pub hdop: Option<f64>,
    /// Height above mean sea level, metres.
    pub altitude_msl: Option<f64>,
    /// Geoid separation (geoid minus ellipsoid), metres.
    pub geoid_separation: Option<f64>,
    /// Age of differential corrections, seconds.
    pub diff_age: Option<f64>,
}

/// RMC: recommended minimum data.
#[derive(Clone, Debug, PartialEq)]
pub struct Rmc {
    pub time: Option<f64>,
    /// (year, month, day) in UTC.
    pub date: Option<(i32, u32, u32)>,
    /// Status A (valid) rather than V.
    pub valid: bool,
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    pub speed_knots: Option<f64>,
    /// Degrees clockwise from true north.
    pub track: Option<f64>,
}

/// GSA: DOPs and satellites used.
#[derive(Clone, Debug, PartialEq)]
pub struct Gsa {
    /// 1 no fix, 2 2D, 3 3D.
    pub fix_mode: u8,
    pub prns: Vec<u32>,
    pub pdop: Option<f64>,
    pub hdop: Option<f64>,
    pub vdop: Option<f64>,
}

/// GST: pseudorange error statistics (1-sigma, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Gst {
    pub time: Option<f64>,
    pub rms: Option<f64>,
    pub semi_major: Option<f64>,
    pub semi_minor: Option<f64>,
    pub orientation: Option<f64>,
    pub lat_sigma: Option<f64>,
    pub lon_sigma: Option<f64>,
    pub alt_sigma: Option<f64>,
}

/// VTG: track and ground speed.
#[derive(Clone, Debug, PartialEq)]
pub struct Vtg {
    pub track: Option<f64>,
    pub speed_knots: Option<f64>,
}

/// ZDA: UTC date and time.
#[derive(Clone, Debug, PartialEq)]
pub struct Zda {
    pub time: Option<f64>,
    pub day: Option<u8>,
    pub month: Option<u8>,
    pub year: Option<u16>,
}

/// GSV: satellites in view (one sentence of a group).
#[derive(Clone, Debug, PartialEq)]
pub struct Gsv {
    pub sentences: u16,
    pub sentence: u16,
    pub satellites_in_view: u16,
    /// PRNs reported in this sentence.
    pub prns: Vec<u32>,
}

/// One decoded sentence.
#[derive(Clone, Debug, PartialEq)]
pub enum NmeaMessage {
    Gga(Gga),
    Rmc(Rmc),
    Gsa(Gsa),
    Gst(Gst),
    Vtg(Vtg),
    Zda(Zda),
    Gsv(Gsv),
    /// A proprietary sentence (`$P...`), by name; not decoded.
    Proprietary(String),
    /// A standard sentence this crate does not use (GLL, GBS, TXT, ...), by type.
    Other(String),
}

/// Decode one checksum-checked sentence as the framer hands it out (`$GPGGA,...*hh`, no line end).
pub fn decode(sentence: &str) -> Result<NmeaMessage, DecodeError> {
    decode_fields(sentence).map_err(|problem| DecodeError::Nmea {
        sentence: sentence.chars().take(12).collect(),
        reason: problem.to_string(),
    })
}

/// What was wrong with a sentence; turned into a [`DecodeError`] only when reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Problem {
    /// No leading `$` or no `*` before the checksum.
    Envelope,
    /// The address is not two talker letters and three type letters.
    Address,
    /// A field of this name is not what the sentence type allows.
    Field(&'static str),
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Problem::Envelope => f.write_str("no $ or checksum"),
            Problem::Address => f.write_str("address is not talker and sentence type"),
            Problem::Field(name) => write!(f, "bad {name}"),
        }
    }
}

fn decode_fields(sentence: &str) -> Result<NmeaMessage, Problem> {
    let inner = sentence
        .strip_prefix('$')
        .and_then(|s| s.rsplit_once('*'))
        .map(|(i, _)| i)
        .ok_or(Problem::Envelope)?;
    let mut fields = Fields(inner.split(','));
    let address = fields.field();
    if address.starts_with('P') {
        return Ok(NmeaMessage::Proprietary(address.to_string()));
    }
    if address.len() != 5 || !address.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return Err(Problem::Address);
    }
    let f = &mut fields;
    Ok(match &address[2..] {
        "GGA" => NmeaMessage::Gga(Gga {
            time: f.time_of_day()?,
            lat: f.coordinate(2, 'N', 'S', "latitude")?,
            lon: f.coordinate(3, 'E', 'W', "longitude")?,
            quality: f
                .number::<u8>("fix quality")?
                .filter(|q| *q <= 9)
                .ok_or(Problem::Field("fix quality"))?,
            satellites: f.number("satellites")?,
            hdop: f.number("hdop")?,
            altitude_msl: f.number_then_unit("altitude")?,
            geoid_separation: f.number_then_unit("geoid separation")?,
            diff_age: f.field().parse().ok(),
        }),
        "RMC" => {
            let time = f.time_of_day()?;
            let valid = match f.field() {
                "A" | "D" => true,
                "V" => false,
                _ => return Err(Problem::Field("status")),
            };
            NmeaMessage::Rmc(Rmc {
                time,
                valid,
                lat: f.coordinate(2, 'N', 'S', "latitude")?,
                lon: f.coordinate(3, 'E', 'W', "longitude")?,
                speed_knots: f.number("speed")?,
                track: f.number("track")?,
                date: f.date()?,
            })
        }
        "GSA" => {
            if !matches!(f.field(), "M" | "A") {
                return Err(Problem::Field("selection mode"));
            }
            let fix_mode = match f.field() {
                "1" => 1,
                "2" => 2,
                "3" => 3,
                _ => return Err(Problem::Field("fix mode")),
            };
            let mut prns = Vec::new();
            for _ in 0..12 {
                prns.extend(f.number::<u32>("satellite")?);
            }
            NmeaMessage::Gsa(Gsa {
                fix_mode,
                prns,
                pdop: f.number("pdop")?,
                hdop: f.number("hdop")?,
                vdop: f.number("vdop")?,
            })
        }
        "GST" => NmeaMessage::Gst(Gst {
            time: f.time_of_day()?,
            rms: f.number("rms")?,
            semi_major: f.number("semi-major axis")?,
            semi_minor: f.number("semi-minor axis")?,
            orientation: f.number("orientation")?,
            lat_sigma: f.number("latitude sigma")?,
            lon_sigma: f.number("longitude sigma")?,
            alt_sigma: f.number("altitude sigma")?,
        }),
        "VTG" => {
            let track = f.number_then_unit("track")?;
            f.field();
            f.field();
            NmeaMessage::Vtg(Vtg {
                track,
                speed_knots: f.number("speed")?,
            })
        }
        "ZDA" => NmeaMessage::Zda(Zda {
            time: f.time_of_day()?,
            day: f.number("day")?,
            month: f.number("month")?,
            year: f.number("year")?,
        }),
        "GSV" => {
            let mut count = |name| f.number::<u16>(name)?.ok_or(Problem::Field(name));
            let sentences = count("sentence count")?;
            let sentence = count("sentence number")?;
            let satellites_in_view = count("satellites in view")?;
            // Up to four blocks of PRN, elevation, azimuth, SNR; a block needs all four fields (a lone field after
            // the last block is NMEA 4.10's signal ID) and ends the list when its PRN is empty.
            let mut prns = Vec::new();
            for _ in 0..4 {
                let prn = f.field();
                let rest = [f.field_opt(), f.field_opt(), f.field_opt()];
                match prn.parse::<u32>() {
                    Ok(prn_number) if digits(prn) && rest.iter().all(Option::is_some) => prns.push(prn_number),
                    _ => break,
                }
            }
            NmeaMessage::Gsv(Gsv {
                sentences,
                sentence,
                satellites_in_view,
                prns,
            })
        }
        kind => NmeaMessage::Other(kind.to_string()),
    })
}

/// The comma-separated fields of a sentence, taken one at a time; a missing field reads as empty.
struct Fields<'a>(std::str::Split<'a, char>);

impl<'a> Fields<'a> {
    fn field(&mut self) -> &'a str {
        self.0.next().unwrap_or("")
    }

    fn field_opt(&mut self) -> Option<&'a str> {
        self.0.next()
    }

    /// An optional number: empty is absent, anything else must parse.
    fn number<T: std::str::FromStr>(&mut self, name: &'static str) -> Result<Option<T>, Problem> {
        match self.field() {
            "" => Ok(None),
            text => text.parse().map(Some).map_err(|_| Problem::Field(name)),
        }
    }

    /// A number followed by its unit field (`M` for metres, `T` for true), which is skipped.
    fn number_then_unit<T: std::str::FromStr>(&mut self, name: &'static str) -> Result<Option<T>, Problem> {
        let value = self.number(name)?;
        self.field();
        Ok(value)
    }

    /// `hhmmss.sss` as UTC seconds of the day, rounded to the nanosecond.
    fn time_of_day(&mut self) -> Result<Option<f64>, Problem> {
        let text = self.field();
        if text.is_empty() {
            return Ok(None);
        }
        let bad = Problem::Field("time");
        let (Some(h), Some(m), Some(s)) = (text.get(..2), text.get(2..4), text.get(4..)) else {
            return Err(bad);
        };
        let (h, m): (u32, u32) = match (digits(h).then(|| h.parse()), digits(m).then(|| m.parse())) {
            (Some(Ok(h)), Some(Ok(m))) if h < 24 && m < 60 => (h, m),
            _ => return Err(bad),
        };
        let s: f64 = s.parse().map_err(|_| bad)?;
        if !(0.0..60.0).contains(&s) {
            return Err(bad);
        }
        let nanos = (s.fract() * 1e9).round();
        Ok(Some((h * 3600 + m * 60 + s.trunc() as u32) as f64 + nanos * 1e-9))
    }

    /// `ddmm.mmmm` (latitude, `degree_digits` 2) or `dddmm.mmmm` (longitude, 3) and its hemisphere field, as
    /// signed degrees; absent when both fields are empty.
    fn coordinate(
        &mut self,
        degree_digits: usize,
        positive: char,
        negative: char,
        name: &'static str,
    ) -> Result<Option<f64>, Problem> {
        let (text, hemisphere) = (self.field(), self.field());
        if text.is_empty() && hemisphere.is_empty() {
            return Ok(None);
        }
        let bad = Problem::Field(name);
        let (Some(d), Some(m)) = (text.get(..degree_digits), text.get(degree_digits..)) else {
            return Err(bad);
        };
        let degrees: u8 = digits(d).then(|| d.parse().ok()).flatten().ok_or(bad)?;
        let minutes: f64 = m.parse().map_err(|_| bad)?;
        let value = f64::from(degrees) + minutes / 60.0;
        let mut sign = hemisphere.chars();
        match (sign.next(), sign.next()) {
            (Some(c), None) if c == positive => Ok(Some(value)),
            (Some(c), None) if c == negative => Ok(Some(-value)),
            _ => Err(bad),
        }
    }

    /// `ddmmyy` as (year, month, day); two-digit years from 83 are 19xx (NMEA 0183 dates from 1983), others 20xx.
    fn date(&mut self) -> Result<Option<(i32, u32, u32)>, Problem> {
        let text = self.field();
        if text.is_empty() {
            return Ok(None);
        }
        let bad = Problem::Field("date");
        if text.len() != 6 || !digits(text) {
            return Err(bad);
        }
        let two = |at: usize| text[at..at + 2].parse::<u32>().map_err(|_| bad);
        let (day, month, yy) = (two(0)?, two(2)?, two(4)? as i32);
        let year = if yy >= 83 { 1900 + yy } else { 2000 + yy };
        let leap = year % 4 == 0 && (year % 100 != 0 || year % 400 == 0);
        let days = match month {
            2 if leap => 29,
            2 => 28,
            4 | 6 | 9 | 11 => 30,
            1..=12 => 31,
            _ => return Err(bad),
        };
        if !(1..=days).contains(&day) {
            return Err(bad);
        }
        Ok(Some((year, month, day)))
    }
}

/// One or more ASCII digits and nothing else (`str::parse` would also take a sign).
fn digits(text: &str) -> bool {
    !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit())
}

/// `$` + body + `*hh`: a sentence with its checksum, for the emulator's side.
pub fn with_checksum(body: &str) -> String {
    format!("${body}*{:02X}", xor8(body.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn novatel_gga_quality_9_is_kept() {
        let s = with_checksum("GPGGA,134658.00,5106.9792,N,11402.3003,W,9,09,0.9,1048.47,M,-16.27,M,08,AAAA");
        match decode(&s).unwrap() {
            NmeaMessage::Gga(g) => {
                assert_eq!(g.quality, 9);
                assert_eq!(g.satellites, Some(9));
                assert!((g.lat.unwrap() - 51.11632).abs() < 1e-5);
                assert!((g.lon.unwrap() + 114.038338).abs() < 1e-5);
                assert_eq!(g.diff_age, Some(8.0));
                assert_eq!(g.time, Some(13.0 * 3600.0 + 46.0 * 60.0 + 58.0));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn novatel_gsv_with_decimal_fields_keeps_its_satellites() {
        match decode("$GPGSV,3,3,11,12,07,00.,32,13,03,227,36,22,0.,041,*4A").unwrap() {
            NmeaMessage::Gsv(g) => {
                assert_eq!(g.satellites_in_view, 11);
                assert_eq!(g.prns, vec![12, 13, 22]);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn proprietary_and_unused_sentences_are_named_not_parsed() {
        assert_eq!(
            decode("$PSTI,030,1*00").unwrap(),
            NmeaMessage::Proprietary("PSTI".into())
        );
        assert_eq!(
            decode(&with_checksum("GNGBS,003956.00,2.3,3.5,4.0,,,,,,")).unwrap(),
            NmeaMessage::Other("GBS".into())
        );
    }

    #[test]
    fn gst_gives_sigmas() {
        match decode(&with_checksum("GPGST,141451.00,1.18,0.00,0.00,0.0000,0.00,0.00,0.00")).unwrap() {
            NmeaMessage::Gst(g) => assert_eq!(g.rms, Some(1.18)),
            other => panic!("{other:?}"),
        }
    }
}
