//! The one fix record every source fills (OEM4+ BESTPOS/BESTVEL or INSPVAX, OEM3 POSB/POSA, NMEA
//! GGA/RMC/GST/VTG/GSA/ZDA), and the assembler that merges the messages of one epoch into it.
//!
//! Epochs are keyed by the receiver's own time (GPS week and milliseconds for OEM logs; the UTC time of day for
//! NMEA). An epoch is handed out as soon as every kind of message the previous epoch carried has arrived, so a
//! steady stream costs no latency; otherwise when the next epoch begins. When OEM logs and NMEA arrive together
//! (the default set-up asks for both), the OEM fix wins and NMEA fixes are held back until OEM positions have been
//! absent for [`FixAssembler::OEM_PREFERENCE`] seconds of the caller's clock.

use crate::enums::{PositionType, SolutionStatus};
use crate::header::LogHeader;
use crate::message::Message;
use crate::nmea_sentences::NmeaMessage;

/// What BESTPOS and INSPVAX both report of an epoch's position.
struct OemPosition {
    /// Whether the receiver computed a position (the coordinates are kept only then).
    valid: bool,
    lat: f64,
    lon: f64,
    height_msl: f64,
    undulation: f32,
    /// 1-sigma latitude, longitude and height errors, metres.
    sigmas: [f32; 3],
    position_type: PositionType,
}

/// Where a fix came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FixSource {
    /// OEM4+ BESTPOS (and BESTVEL) or INSPVAX.
    Oem4,
    /// OEM3 POSB or POSA.
    Oem3,
    /// NMEA sentences.
    Nmea,
}

/// One epoch's fix, with whatever the receiver reported about it. Absent means the receiver did not say.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Fix {
    pub source: Option<FixSource>,
    /// GPS week and seconds of the week (OEM logs).
    pub gps_week: Option<u16>,
    pub gps_seconds: Option<f64>,
    /// UTC seconds of the day (NMEA).
    pub utc_time: Option<f64>,
    /// UTC (year, month, day) where RMC or ZDA gave it.
    pub utc_date: Option<(i32, u32, u32)>,
    /// WGS-84 degrees; absent when the receiver has no position.
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    /// Height above mean sea level, metres.
    pub height_msl: Option<f64>,
    /// Geoid undulation (geoid minus ellipsoid), metres.
    pub undulation: Option<f64>,
    /// 1-sigma errors, metres.
    pub lat_sigma: Option<f64>,
    pub lon_sigma: Option<f64>,
    pub height_sigma: Option<f64>,
    /// OEM solution status (OEM3 and OEM4+).
    pub solution_status: Option<SolutionStatus>,
    /// OEM position type.
    pub position_type: Option<PositionType>,
    /// NMEA GGA fix quality digit (9 = NovAtel SBAS).
    pub gga_quality: Option<u8>,
    /// The receiver claims a position solution (solution computed, GGA quality > 0, RMC status A).
    pub valid: bool,
    pub satellites_used: Option<u32>,
    pub satellites_tracked: Option<u32>,
    pub hdop: Option<f64>,
    /// Horizontal speed, m/s.
    pub speed: Option<f64>,
    /// Track over ground, degrees clockwise from true north.
    pub track: Option<f64>,
    /// Vertical speed, m/s, up positive.
    pub vertical_speed: Option<f64>,
    /// Age of differential corrections, seconds.
    pub diff_age: Option<f64>,
    /// Solution age, seconds.
    pub solution_age: Option<f64>,
}

impl Fix {
    /// Horizontal 1-sigma in metres: the RMS of the latitude and longitude sigmas (so a receiver with 0.8 m on each
    /// axis reports 0.8 m), from BESTPOS, POSB or GST.
    pub fn horizontal_sigma(&self) -> Option<f64> {
        match (self.lat_sigma, self.lon_sigma) {
            (Some(a), Some(b)) => Some(((a * a + b * b) / 2.0).sqrt()),
            _ => None,
        }
    }

    /// Ellipsoidal height, metres.
    pub fn height_ellipsoid(&self) -> Option<f64> {
        Some(self.height_msl? + self.undulation.unwrap_or(0.0))
    }
}

const PART_POSITION: u8 = 1;
const PART_VELOCITY: u8 = 2;
const PART_SIGMA: u8 = 4;
const PART_DATE: u8 = 8;
const PART_DOP: u8 = 16;
const PART_RMC: u8 = 32;
const PART_VTG: u8 = 64;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum EpochKey {
    Gps(u16, u32),
    /// UTC time of day in milliseconds.
    Utc(u64),
}

#[derive(Debug, Default)]
struct EpochMerger {
    key: Option<EpochKey>,
    parts: u8,
    emitted: bool,
    fix: Fix,
    /// Parts the last finished epoch carried.
    expected: u8,
}

impl EpochMerger {
    /// Add a part. `key` None attaches it to the epoch under way (VTG and GSA carry no time).
    fn add(&mut self, key: Option<EpochKey>, part: u8, apply: impl FnOnce(&mut Fix)) -> Vec<Fix> {
        let mut out = Vec::new();
        if let Some(k) = key {
            if self.key != Some(k) {
                out.extend(self.finish());
                self.key = Some(k);
            }
        } else if self.key.is_none() {
            return out;
        }
        apply(&mut self.fix);
        self.parts |= part;
        let complete = self.expected != 0 && self.parts & self.expected == self.expected;
        if complete && !self.emitted && self.parts & PART_POSITION != 0 {
            self.emitted = true;
            out.push(self.fix.clone());
        }
        out
    }

    fn finish(&mut self) -> Option<Fix> {
        let had_position = self.parts & PART_POSITION != 0;
        if had_position {
            self.expected = self.parts;
        }
        let fix = std::mem::take(&mut self.fix);
        let emit = had_position && !self.emitted;
        self.parts = 0;
        self.emitted = false;
        self.key = None;
        emit.then_some(fix)
    }
}

/// Merges decoded messages into fixes. Sans-IO: the caller passes its clock reading with each message.
#[derive(Debug, Default)]
pub struct FixAssembler {
    oem: EpochMerger,
    nmea: EpochMerger,
    last_oem_position: Option<f64>,
}

impl FixAssembler {
    /// Seconds without an OEM position after which NMEA fixes are handed out again.
    pub const OEM_PREFERENCE: f64 = 2.0;

    /// A new instance.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed one message seen at caller time `t` (seconds); returns the fixes it completes (usually zero or one).
    pub fn push(&mut self, message: &Message, t: f64) -> Vec<Fix> {
        match message {
            Message::BestPos(h, p) => {
                let valid = p.solution_status == SolutionStatus::SOL_COMPUTED && p.position_type != PositionType::NONE;
                let position = OemPosition {
                    valid,
                    lat: p.lat,
                    lon: p.lon,
                    height_msl: p.height_msl,
                    undulation: p.undulation,
                    sigmas: [p.lat_sigma, p.lon_sigma, p.height_sigma],
                    position_type: p.position_type,
                };
                self.push_oem_position(h, t, position, |f| {
                    f.solution_status = Some(p.solution_status);
                    f.satellites_used = Some(p.tail.satellites_in_solution as u32);
                    f.satellites_tracked = Some(p.tail.satellites_tracked as u32);
                    f.diff_age = Some(p.tail.diff_age as f64);
                    f.solution_age = Some(p.tail.solution_age as f64);
                })
            }
            Message::InsPvaX(h, p) => {
                let position = OemPosition {
                    valid: p.position_type != PositionType::NONE,
                    lat: p.lat,
                    lon: p.lon,
                    height_msl: p.height_msl,
                    undulation: p.undulation,
                    sigmas: [p.sigmas[0], p.sigmas[1], p.sigmas[2]],
                    position_type: p.position_type,
                };
                let m = &p.motion;
                self.push_oem_position(h, t, position, |f| {
                    f.speed = Some(m.north_velocity.hypot(m.east_velocity));
                    f.track = Some(m.east_velocity.atan2(m.north_velocity).to_degrees().rem_euclid(360.0));
                    f.vertical_speed = Some(m.up_velocity);
                })
            }
            Message::BestVel(h, v) => self
                .oem
                .add(Some(EpochKey::Gps(h.week, h.milliseconds)), PART_VELOCITY, |f| {
                    if v.solution_status == SolutionStatus::SOL_COMPUTED {
                        f.speed = Some(v.horizontal_speed);
                        f.track = Some(v.track);
                        f.vertical_speed = Some(v.vertical_speed);
                    }
                }),
            Message::Oem3Pos(p) => {
                self.last_oem_position = Some(t);
                let valid = p.solution_status == SolutionStatus::SOL_COMPUTED;
                vec![Fix {
                    source: Some(FixSource::Oem3),
                    gps_week: u16::try_from(p.week).ok(),
                    gps_seconds: Some(p.seconds),
                    lat: valid.then_some(p.lat),
                    lon: valid.then_some(p.lon),
                    height_msl: valid.then_some(p.height_msl),
                    undulation: Some(p.undulation),
                    lat_sigma: Some(p.lat_sigma),
                    lon_sigma: Some(p.lon_sigma),
                    height_sigma: Some(p.height_sigma),
                    solution_status: Some(p.solution_status),
                    valid,
                    ..Fix::default()
                }]
            }
            Message::Nmea(n) => {
                let fixes = self.push_nmea(n);
                let oem_recent = self
                    .last_oem_position
                    .is_some_and(|last| t - last < Self::OEM_PREFERENCE);
                if oem_recent {
                    Vec::new()
                } else {
                    fixes
                }
            }
            _ => Vec::new(),
        }
    }

    /// An OEM4+ position log with header `h`, seen at `t`: the part every such log reports from `position`, the
    /// rest from `more`.
    fn push_oem_position(
        &mut self,
        h: &LogHeader,
        t: f64,
        position: OemPosition,
        more: impl FnOnce(&mut Fix),
    ) -> Vec<Fix> {
        self.last_oem_position = Some(t);
        self.oem
            .add(Some(EpochKey::Gps(h.week, h.milliseconds)), PART_POSITION, |f| {
                let valid = position.valid;
                f.source = Some(FixSource::Oem4);
                f.gps_week = Some(h.week);
                f.gps_seconds = Some(h.seconds());
                f.valid = valid;
                f.lat = valid.then_some(position.lat);
                f.lon = valid.then_some(position.lon);
                f.height_msl = valid.then_some(position.height_msl);
                f.undulation = Some(position.undulation as f64);
                let [lat_sigma, lon_sigma, height_sigma] = position.sigmas.map(f64::from);
                f.lat_sigma = Some(lat_sigma);
                f.lon_sigma = Some(lon_sigma);
                f.height_sigma = Some(height_sigma);
                f.position_type = Some(position.position_type);
                more(f);
            })
    }

    fn push_nmea(&mut self, n: &NmeaMessage) -> Vec<Fix> {
        let key = |time: Option<f64>| time.map(|s| EpochKey::Utc((s * 1000.0).round() as u64));
        match n {
            NmeaMessage::Gga(g) => match key(g.time) {
                Some(k) => self.nmea.add(Some(k), PART_POSITION, |f| {
                    f.source = Some(FixSource::Nmea);
                    f.utc_time = g.time;
                    f.gga_quality = Some(g.quality);
                    f.valid = g.quality != 0 && g.lat.is_some() && g.lon.is_some();
                    f.lat = g.lat.filter(|_| f.valid);
                    f.lon = g.lon.filter(|_| f.valid);
                    f.height_msl = g.altitude_msl.map(f64::from);
                    f.undulation = g.geoid_separation.map(f64::from);
                    f.satellites_used = g.satellites;
                    f.hdop = g.hdop.map(f64::from);
                    f.diff_age = g.diff_age.map(f64::from);
                }),
                None => Vec::new(),
            },
            NmeaMessage::Rmc(r) => match key(r.time) {
                Some(k) => self.nmea.add(Some(k), PART_RMC | PART_DATE, |f| {
                    f.source = Some(FixSource::Nmea);
                    f.utc_time = r.time;
                    f.utc_date = r.date;
                    if r.valid {
                        f.speed = r.speed_knots.map(|k| k as f64 * KNOT);
                        f.track = r.track.map(f64::from);
                    }
                }),
                None => Vec::new(),
            },
            NmeaMessage::Gst(g) => match key(g.time) {
                Some(k) => self.nmea.add(Some(k), PART_SIGMA, |f| {
                    f.lat_sigma = g.lat_sigma.map(f64::from);
                    f.lon_sigma = g.lon_sigma.map(f64::from);
                    f.height_sigma = g.alt_sigma.map(f64::from);
                }),
                None => Vec::new(),
            },
            NmeaMessage::Zda(z) => match key(z.time) {
                Some(k) => self.nmea.add(Some(k), PART_DATE, |f| {
                    if let (Some(y), Some(m), Some(d)) = (z.year, z.month, z.day) {
                        f.utc_date = Some((y as i32, m as u32, d as u32));
                    }
                }),
                None => Vec::new(),
            },
            NmeaMessage::Vtg(v) => self.nmea.add(None, PART_VTG, |f| {
                if f.speed.is_none() {
                    f.speed = v.speed_knots.map(|k| k as f64 * KNOT);
                    f.track = v.track.map(f64::from);
                }
            }),
            NmeaMessage::Gsa(g) => self.nmea.add(None, PART_DOP, |f| {
                f.hdop = f.hdop.or(g.hdop.map(f64::from));
                if f.satellites_used.is_none() && !g.prns.is_empty() {
                    f.satellites_used = Some(g.prns.len() as u32);
                }
            }),
            _ => Vec::new(),
        }
    }

    /// Fixes still waiting for the rest of their epoch, at the end of a stream.
    pub fn finish(&mut self) -> Vec<Fix> {
        self.oem.finish().into_iter().chain(self.nmea.finish()).collect()
    }
}

/// Metres per second in one knot.
pub const KNOT: f64 = 1852.0 / 3600.0;
