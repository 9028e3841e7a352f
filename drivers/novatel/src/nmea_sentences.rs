//! NMEA sentences from a NovAtel (or any) receiver, decoded through the `nmea` crate's stateless
//! [`nmea::parse_str`], with our own handling of the crate's known failures on real receiver output:
//!
//! - GGA fix quality 9 (NovAtel's value for an SBAS/WAAS fix) makes the crate reject the whole sentence: we keep
//!   the raw quality digit ourselves and hand the crate the sentence with quality 2 (differential), re-checksummed.
//! - GSV elevation or azimuth written with a decimal point (`00.`, `0.`) makes the crate drop all four satellites of
//!   the sentence: we cut the fraction before parsing.
//! - Proprietary sentences (`$P...`) give the crate a parse error instead of "unsupported": we never pass them.
//! - Sentence types we do not use (GLL, GBS, TXT, ...) are not parsed at all, so their failures cannot cost us.
//! - The crate's stateful `Nmea` parser panics past 58 satellites; it is never used. Epochs are merged in
//!   [`crate::fix`].

use crate::crc32::xor8;
use crate::fields::DecodeError;
use chrono::Timelike;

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
    pub hdop: Option<f32>,
    /// Height above mean sea level, metres.
    pub altitude_msl: Option<f32>,
    /// Geoid separation (geoid minus ellipsoid), metres.
    pub geoid_separation: Option<f32>,
    /// Age of differential corrections, seconds.
    pub diff_age: Option<f32>,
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
    pub speed_knots: Option<f32>,
    /// Degrees clockwise from true north.
    pub track: Option<f32>,
}

/// GSA: DOPs and satellites used.
#[derive(Clone, Debug, PartialEq)]
pub struct Gsa {
    /// 1 no fix, 2 2D, 3 3D.
    pub fix_mode: u8,
    pub prns: Vec<u32>,
    pub pdop: Option<f32>,
    pub hdop: Option<f32>,
    pub vdop: Option<f32>,
}

/// GST: pseudorange error statistics (1-sigma, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Gst {
    pub time: Option<f64>,
    pub rms: Option<f32>,
    pub semi_major: Option<f32>,
    pub semi_minor: Option<f32>,
    pub orientation: Option<f32>,
    pub lat_sigma: Option<f32>,
    pub lon_sigma: Option<f32>,
    pub alt_sigma: Option<f32>,
}

/// VTG: track and ground speed.
#[derive(Clone, Debug, PartialEq)]
pub struct Vtg {
    pub track: Option<f32>,
    pub speed_knots: Option<f32>,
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
    let err = |reason: String| DecodeError::Nmea {
        sentence: sentence.chars().take(12).collect(),
        reason,
    };
    let Some(inner) = sentence
        .strip_prefix('$')
        .and_then(|s| s.rsplit_once('*'))
        .map(|(i, _)| i)
    else {
        return Err(err("no $ or checksum".into()));
    };
    let address = inner.split(',').next().unwrap_or("");
    if address.starts_with('P') {
        return Ok(NmeaMessage::Proprietary(address.to_string()));
    }
    if address.len() != 5 || !address.is_ascii() {
        return Err(err(format!("address {address:?}")));
    }
    let kind = &address[2..];
    let fields: Vec<&str> = inner.split(',').collect();
    let parse = |text: &str| -> Result<nmea::ParseResult, DecodeError> {
        nmea::parse_str(text).map_err(|e| err(format!("{e:?}")))
    };
    match kind {
        "GGA" => {
            let quality = fields
                .get(6)
                .and_then(|q| q.parse::<u8>().ok())
                .filter(|q| *q <= 9)
                .ok_or_else(|| err("fix quality".into()))?;
            let diff_age = fields.get(13).and_then(|a| a.parse().ok());
            let text = if quality == 9 {
                with_field(&fields, 6, "2")
            } else {
                sentence.to_string()
            };
            match parse(&text)? {
                nmea::ParseResult::GGA(g) => Ok(NmeaMessage::Gga(Gga {
                    time: g.fix_time.map(seconds_of_day),
                    lat: g.latitude,
                    lon: g.longitude,
                    quality,
                    satellites: g.fix_satellites,
                    hdop: g.hdop,
                    altitude_msl: g.altitude,
                    geoid_separation: g.geoid_separation,
                    diff_age,
                })),
                other => Err(err(format!("unexpected {other:?}"))),
            }
        }
        "RMC" => match parse(sentence)? {
            nmea::ParseResult::RMC(r) => Ok(NmeaMessage::Rmc(Rmc {
                time: r.fix_time.map(seconds_of_day),
                date: r.fix_date.map(|d| {
                    use chrono::Datelike;
                    (d.year(), d.month(), d.day())
                }),
                valid: r.status_of_fix == nmea::sentences::rmc::RmcStatusOfFix::Autonomous
                    || r.status_of_fix == nmea::sentences::rmc::RmcStatusOfFix::Differential,
                lat: r.lat,
                lon: r.lon,
                speed_knots: r.speed_over_ground,
                track: r.true_course,
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "GSA" => match parse(sentence)? {
            nmea::ParseResult::GSA(g) => Ok(NmeaMessage::Gsa(Gsa {
                fix_mode: match g.mode2 {
                    nmea::sentences::gsa::GsaMode2::NoFix => 1,
                    nmea::sentences::gsa::GsaMode2::Fix2D => 2,
                    nmea::sentences::gsa::GsaMode2::Fix3D => 3,
                },
                prns: g.fix_sats_prn.iter().copied().collect(),
                pdop: g.pdop,
                hdop: g.hdop,
                vdop: g.vdop,
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "GST" => match parse(sentence)? {
            nmea::ParseResult::GST(g) => Ok(NmeaMessage::Gst(Gst {
                time: g.time.map(seconds_of_day),
                rms: g.rms_sd,
                semi_major: g.ellipse_semi_major_sd,
                semi_minor: g.ellipse_semi_minor_sd,
                orientation: g.err_ellipse_orientation,
                lat_sigma: g.lat_sd,
                lon_sigma: g.long_sd,
                alt_sigma: g.alt_sd,
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "VTG" => match parse(sentence)? {
            nmea::ParseResult::VTG(v) => Ok(NmeaMessage::Vtg(Vtg {
                track: v.true_course,
                speed_knots: v.speed_over_ground,
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "ZDA" => match parse(sentence)? {
            nmea::ParseResult::ZDA(z) => Ok(NmeaMessage::Zda(Zda {
                time: z.utc_time.map(seconds_of_day),
                day: z.day,
                month: z.month,
                year: z.year,
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "GSV" => {
            let mut patched: Vec<String> = fields.iter().map(|f| f.to_string()).collect();
            // Elevation and azimuth of each satellite block: fields 5, 6 then every 4th.
            for (i, f) in patched.iter_mut().enumerate().skip(4) {
                if (i - 4) % 4 == 1 || (i - 4) % 4 == 2 {
                    if let Some((whole, _)) = f.split_once('.') {
                        *f = if whole.is_empty() {
                            "0".into()
                        } else {
                            whole.to_string()
                        };
                    }
                }
            }
            let inner = patched.join(",");
            let text = format!("${inner}*{:02X}", xor8(inner.as_bytes()));
            match parse(&text)? {
                nmea::ParseResult::GSV(g) => Ok(NmeaMessage::Gsv(Gsv {
                    sentences: g.number_of_sentences,
                    sentence: g.sentence_num,
                    satellites_in_view: g.sats_in_view,
                    prns: g.sats_info.iter().flatten().map(|s| s.prn()).collect(),
                })),
                other => Err(err(format!("unexpected {other:?}"))),
            }
        }
        _ => Ok(NmeaMessage::Other(kind.to_string())),
    }
}

/// The sentence with one field replaced and its checksum recomputed.
fn with_field(fields: &[&str], index: usize, value: &str) -> String {
    let mut f: Vec<&str> = fields.to_vec();
    f[index] = value;
    let inner = f.join(",");
    format!("${inner}*{:02X}", xor8(inner.as_bytes()))
}

fn seconds_of_day(t: chrono::NaiveTime) -> f64 {
    t.num_seconds_from_midnight() as f64 + t.nanosecond() as f64 * 1e-9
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
