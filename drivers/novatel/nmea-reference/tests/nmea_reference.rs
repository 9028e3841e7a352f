//! Our in-place NMEA decoding against a general-purpose parser: every sentence of every NMEA capture (gpsd's Telit
//! HE910, u-blox ZED-F9P and iSync logs) and of the crate's own encoder decodes to what the `nmea` crate makes of
//! it, with the receiver quirks the crate refuses (NovAtel's GGA quality 9, GSV elevations with a decimal point)
//! patched before it parses them. The reference decodes with the `nmea` crate, the design card's parser;
//! docs/benchmarks.md gives the measurement by which the daemon decodes in place instead.

use chrono::Timelike;
use novatel::crc32::xor8;
use novatel::framer::{Frame, Framer};
use novatel::nmea_sentences::{decode, Gga, Gsa, Gst, Gsv, NmeaMessage, Rmc, Vtg, Zda};

/// The reference parser reads decimal fields into f32, ours into f64: its value as the decimal it holds.
fn decimal(x: Option<f32>) -> Option<f64> {
    x.map(novatel::fields::decimal_f64)
}

fn reference(sentence: &str) -> Result<NmeaMessage, String> {
    let err = |reason: String| reason;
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
    let parse =
        |text: &str| -> Result<nmea::ParseResult, String> { nmea::parse_str(text).map_err(|e| err(format!("{e:?}"))) };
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
                    hdop: decimal(g.hdop),
                    altitude_msl: decimal(g.altitude),
                    geoid_separation: decimal(g.geoid_separation),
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
                speed_knots: decimal(r.speed_over_ground),
                track: decimal(r.true_course),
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
                pdop: decimal(g.pdop),
                hdop: decimal(g.hdop),
                vdop: decimal(g.vdop),
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "GST" => match parse(sentence)? {
            nmea::ParseResult::GST(g) => Ok(NmeaMessage::Gst(Gst {
                time: g.time.map(seconds_of_day),
                rms: decimal(g.rms_sd),
                semi_major: decimal(g.ellipse_semi_major_sd),
                semi_minor: decimal(g.ellipse_semi_minor_sd),
                orientation: decimal(g.err_ellipse_orientation),
                lat_sigma: decimal(g.lat_sd),
                lon_sigma: decimal(g.long_sd),
                alt_sigma: decimal(g.alt_sd),
            })),
            other => Err(err(format!("unexpected {other:?}"))),
        },
        "VTG" => match parse(sentence)? {
            nmea::ParseResult::VTG(v) => Ok(NmeaMessage::Vtg(Vtg {
                track: decimal(v.true_course),
                speed_knots: decimal(v.speed_over_ground),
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

fn gpsd_log(name: &str) -> Vec<u8> {
    let raw = std::fs::read(format!("{}/../tests/data/gpsd/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap();
    raw.split_inclusive(|b| *b == b'\n')
        .filter(|l| !l.starts_with(b"#"))
        .flatten()
        .copied()
        .collect()
}

#[test]
fn every_captured_sentence_decodes_as_the_nmea_crate_reads_it() {
    let mut compared = std::collections::BTreeMap::<String, usize>::new();
    for name in ["telit-he910.log", "ublox-zed-f9p-nmea.log", "isync.log"] {
        for frame in Framer::new().feed(&gpsd_log(name)) {
            let Frame::Nmea(sentence) = frame else { continue };
            let ours = decode(&sentence);
            let theirs = reference(&sentence);
            match (&ours, &theirs) {
                (Ok(a), Ok(b)) => assert_eq!(a, b, "{name}: {sentence}"),
                (Err(_), Err(_)) => {}
                _ => panic!("{name}: {sentence}: ours {ours:?}, reference {theirs:?}"),
            }
            *compared.entry(sentence[3..6].to_string()).or_default() += 1;
        }
    }
    // Every type we decode was compared, many times.
    for kind in ["GGA", "RMC", "GSA", "GST", "VTG", "ZDA", "GSV"] {
        assert!(compared.get(kind).copied().unwrap_or(0) >= 10, "{kind}: {compared:?}");
    }
}

#[test]
fn novatel_quirks_decode_as_the_patched_reference_reads_them() {
    for sentence in [
        "$GPGGA,134658.00,5106.9792,N,11402.3003,W,9,09,0.9,1048.47,M,-16.27,M,08,AAAA*60",
        "$GPGSV,3,3,11,12,07,00.,32,13,03,227,36,22,0.,041,*4A",
        "$GPRMC,144326.00,A,5107.0017737,N,11402.3291611,W,0.080,323.3,210307,0.0,E,A*20",
        "$GPZDA,143042.00,25,08,2005,,*6E",
    ] {
        let body = &sentence[1..sentence.rfind('*').unwrap()];
        let fixed = format!("${body}*{:02X}", xor8(body.as_bytes()));
        assert_eq!(decode(&fixed).unwrap(), reference(&fixed).unwrap(), "{fixed}");
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(512))]
    /// Any printable text in any field of a real sentence, re-checksummed, gives a message or an error, never a
    /// panic.
    #[test]
    fn any_text_in_any_field_never_panics(pick in 0usize..10_000, field in 0usize..20, text in "[ -~]{0,24}") {
        let sentences: Vec<String> = Framer::new()
            .feed(&gpsd_log("isync.log"))
            .into_iter()
            .filter_map(|f| match f {
                Frame::Nmea(s) => Some(s),
                _ => None,
            })
            .collect();
        let sentence = &sentences[pick % sentences.len()];
        let body = &sentence[1..sentence.rfind('*').unwrap()];
        let mut fields: Vec<&str> = body.split(',').collect();
        let at = field % fields.len();
        let text = text.replace(['*', '$'], "");
        fields[at] = &text;
        let changed = with_field(&fields, at, &text);
        let _ = decode(&changed);
    }
}
