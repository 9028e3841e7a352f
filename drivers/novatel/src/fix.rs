//! The one fix record every source fills (OEM4+ BESTPOS/BESTVEL or INSPVAX, OEM3 POSB/POSA, NMEA
//! GGA/RMC/GST/VTG/GSA/ZDA), and the assembler that merges the messages of one epoch into it.
//!
//! Epochs are keyed by the receiver's own time (GPS week and milliseconds for OEM logs; the UTC time of day for
//! NMEA). An epoch is handed out as soon as every kind of message the previous epoch carried has arrived, so a
//! steady stream costs no latency; otherwise when the next epoch begins. When OEM logs and NMEA arrive together
//! (the default set-up asks for both), the OEM fix wins and NMEA fixes are held back until OEM positions have been
//! absent for [`FixAssembler::OEM_PREFERENCE`] seconds of the caller's clock. BESTPOS and INSPVAX each report a
//! position: the epoch waits for both and keeps the better (a valid one, then the smaller sigma), so an INS that is
//! still aligning never hides the receiver's fix.

use crate::enums::{InsStatus, PositionType, SolutionStatus};
use crate::fields::decimal_f64;
use crate::header::LogHeader;
use crate::message::Message;
use crate::nmea_sentences::NmeaMessage;

/// What BESTPOS and INSPVAX both report of an epoch's position.
struct OemPosition {
    /// Whether the receiver computed a position (the coordinates are kept only then).
    valid: bool,
    /// BESTPOS's solution status; INSPVAX reports none.
    solution_status: Option<SolutionStatus>,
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
        Some(horizontal_rms(self.lat_sigma?, self.lon_sigma?))
    }

    /// Ellipsoidal height, metres.
    pub fn height_ellipsoid(&self) -> Option<f64> {
        Some(self.height_msl? + self.undulation.unwrap_or(0.0))
    }
}

/// The RMS of a latitude and a longitude sigma.
fn horizontal_rms(lat_sigma: f64, lon_sigma: f64) -> f64 {
    ((lat_sigma * lat_sigma + lon_sigma * lon_sigma) / 2.0).sqrt()
}

const PART_POSITION: u8 = 1;
const PART_VELOCITY: u8 = 2;
const PART_SIGMA: u8 = 4;
const PART_DATE: u8 = 8;
const PART_DOP: u8 = 16;
const PART_RMC: u8 = 32;
const PART_VTG: u8 = 64;
/// INSPVAX: a position of its own, beside BESTPOS's, so that an epoch waits for both.
const PART_INS_POSITION: u8 = 128;
/// Either kind of position: an epoch is a fix once it has one.
const ANY_POSITION: u8 = PART_POSITION | PART_INS_POSITION;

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
        if complete && !self.emitted && self.parts & ANY_POSITION != 0 {
            self.emitted = true;
            out.push(self.fix.clone());
        }
        out
    }

    fn finish(&mut self) -> Option<Fix> {
        let had_position = self.parts & ANY_POSITION != 0;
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
                    solution_status: Some(p.solution_status),
                    lat: p.lat,
                    lon: p.lon,
                    height_msl: p.height_msl,
                    undulation: p.undulation,
                    sigmas: [p.lat_sigma, p.lon_sigma, p.height_sigma],
                    position_type: p.position_type,
                };
                // The satellites and ages describe the receiver's tracking, whichever solution the epoch keeps.
                self.push_oem_position(h, t, PART_POSITION, position, |f| {
                    f.satellites_used = Some(p.tail.satellites_in_solution as u32);
                    f.satellites_tracked = Some(p.tail.satellites_tracked as u32);
                    f.diff_age = Some(decimal_f64(p.tail.diff_age));
                    f.solution_age = Some(decimal_f64(p.tail.solution_age));
                })
            }
            Message::InsPvaX(h, p) => {
                // While aligning (or inactive) the INS reports placeholder coordinates (latitude -90) with
                // position type NONE or a stale one: only a navigating INS has a position.
                let navigating = matches!(
                    p.status,
                    InsStatus::INS_SOLUTION_GOOD
                        | InsStatus::INS_HIGH_VARIANCE
                        | InsStatus::INS_SOLUTION_FREE
                        | InsStatus::INS_ALIGNMENT_COMPLETE
                );
                let valid = navigating && p.position_type != PositionType::NONE;
                let position = OemPosition {
                    valid,
                    solution_status: None,
                    lat: p.lat,
                    lon: p.lon,
                    height_msl: p.height_msl,
                    undulation: p.undulation,
                    sigmas: [p.sigmas[0], p.sigmas[1], p.sigmas[2]],
                    position_type: p.position_type,
                };
                let m = &p.motion;
                self.push_oem_position(h, t, PART_INS_POSITION, position, |f| {
                    if valid {
                        f.speed = Some(m.north_velocity.hypot(m.east_velocity));
                        f.track = Some(m.east_velocity.atan2(m.north_velocity).to_degrees().rem_euclid(360.0));
                        f.vertical_speed = Some(m.up_velocity);
                    }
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

    /// An OEM4+ position log (`part`) with header `h`, seen at `t`. The epoch keeps its best solution: a valid one
    /// over one without a position, the smaller horizontal sigma of two valid ones, so a receiver that sends an
    /// aligning INS's INSPVAX beside its BESTPOS still gives BESTPOS's fix. `more` adds what the log reports beside
    /// its position.
    fn push_oem_position(
        &mut self,
        h: &LogHeader,
        t: f64,
        part: u8,
        position: OemPosition,
        more: impl FnOnce(&mut Fix),
    ) -> Vec<Fix> {
        self.last_oem_position = Some(t);
        self.oem.add(Some(EpochKey::Gps(h.week, h.milliseconds)), part, |f| {
            let [lat_sigma, lon_sigma, height_sigma] = position.sigmas.map(decimal_f64);
            let sigma = horizontal_rms(lat_sigma, lon_sigma);
            let replaces = match (f.valid, position.valid) {
                (false, _) => true,
                (true, false) => false,
                (true, true) => f.horizontal_sigma().is_none_or(|kept| sigma < kept),
            };
            if replaces {
                let valid = position.valid;
                f.source = Some(FixSource::Oem4);
                f.gps_week = Some(h.week);
                f.gps_seconds = Some(h.seconds());
                f.valid = valid;
                f.lat = valid.then_some(position.lat);
                f.lon = valid.then_some(position.lon);
                f.height_msl = valid.then_some(position.height_msl);
                f.undulation = Some(decimal_f64(position.undulation));
                f.lat_sigma = Some(lat_sigma);
                f.lon_sigma = Some(lon_sigma);
                f.height_sigma = Some(height_sigma);
                f.position_type = Some(position.position_type);
                f.solution_status = position.solution_status;
            }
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
                    f.height_msl = g.altitude_msl;
                    f.undulation = g.geoid_separation;
                    f.satellites_used = g.satellites;
                    f.hdop = g.hdop;
                    f.diff_age = g.diff_age;
                }),
                None => Vec::new(),
            },
            NmeaMessage::Rmc(r) => match key(r.time) {
                Some(k) => self.nmea.add(Some(k), PART_RMC | PART_DATE, |f| {
                    f.source = Some(FixSource::Nmea);
                    f.utc_time = r.time;
                    f.utc_date = r.date;
                    if r.valid {
                        f.speed = r.speed_knots.map(|k| k * KNOT);
                        f.track = r.track;
                    }
                }),
                None => Vec::new(),
            },
            NmeaMessage::Gst(g) => match key(g.time) {
                Some(k) => self.nmea.add(Some(k), PART_SIGMA, |f| {
                    f.lat_sigma = g.lat_sigma;
                    f.lon_sigma = g.lon_sigma;
                    f.height_sigma = g.alt_sigma;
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
                    f.speed = v.speed_knots.map(|k| k * KNOT);
                    f.track = v.track;
                }
            }),
            NmeaMessage::Gsa(g) => self.nmea.add(None, PART_DOP, |f| {
                f.hdop = f.hdop.or(g.hdop);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bestpos::BestPos;
    use crate::enums::Datum;
    use crate::header::{LogFormat, LogHeader};
    use crate::inspva::{InsMotion, InsPvaX};
    use crate::solution_tail::SolutionTail;

    fn header(id: u16, milliseconds: u32) -> LogHeader {
        LogHeader::new(id, LogFormat::Binary, 2200, milliseconds)
    }

    fn bestpos(status: SolutionStatus, lat: f64, sigma: f32) -> BestPos {
        BestPos {
            solution_status: status,
            position_type: PositionType::SINGLE,
            lat,
            lon: 10.0,
            height_msl: 100.0,
            undulation: 0.0,
            datum: Datum::WGS84,
            lat_sigma: sigma,
            lon_sigma: sigma,
            height_sigma: sigma,
            tail: SolutionTail::default(),
        }
    }

    fn inspvax(status: InsStatus, position_type: PositionType, lat: f64, sigma: f32) -> InsPvaX {
        InsPvaX {
            status,
            position_type,
            lat,
            lon: 10.0,
            height_msl: 100.0,
            undulation: 0.0,
            motion: InsMotion {
                north_velocity: 1.0,
                east_velocity: 0.0,
                up_velocity: 0.0,
                roll: 0.0,
                pitch: 0.0,
                azimuth: 0.0,
            },
            sigmas: [sigma, sigma, sigma, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            extended_status: 0,
            time_since_update: 0,
        }
    }

    /// Three epochs of `ins` then `best`, 1 s apart; the fixes of the last two (the first teaches the assembler
    /// what an epoch holds).
    fn epochs(ins: InsPvaX, best: BestPos, ins_first: bool) -> Vec<Fix> {
        let mut assembler = FixAssembler::new();
        let mut fixes = vec![];
        for ms in [1000, 2000, 3000] {
            let ins = Message::InsPvaX(header(InsPvaX::ID, ms), ins.clone());
            let best = Message::BestPos(header(BestPos::ID, ms), best.clone());
            let (a, b) = if ins_first { (ins, best) } else { (best, ins) };
            fixes.extend(assembler.push(&a, ms as f64 / 1000.0));
            fixes.extend(assembler.push(&b, ms as f64 / 1000.0));
        }
        fixes.extend(assembler.finish());
        fixes.split_off(1)
    }

    #[test]
    fn an_ins_without_a_solution_never_replaces_a_valid_bestpos() {
        for (status, position_type) in [
            (InsStatus::INS_ALIGNING, PositionType::NONE),
            (InsStatus::INS_INACTIVE, PositionType::INS_PSRSP),
            (InsStatus::INS_SOLUTION_GOOD, PositionType::NONE),
        ] {
            for ins_first in [true, false] {
                let fixes = epochs(
                    inspvax(status, position_type, -90.0, 0.0),
                    bestpos(SolutionStatus::SOL_COMPUTED, 45.0, 1.5),
                    ins_first,
                );
                assert_eq!(fixes.len(), 2, "one fix per epoch: {fixes:?}");
                for fix in fixes {
                    assert!(fix.valid, "{status:?} {position_type:?}");
                    assert_eq!((fix.lat, fix.lat_sigma), (Some(45.0), Some(1.5)));
                    assert_eq!(fix.position_type, Some(PositionType::SINGLE));
                    assert_eq!(fix.speed, None, "the aligning INS's velocity is not used");
                }
            }
        }
    }

    #[test]
    fn of_two_valid_solutions_the_smaller_sigma_is_kept() {
        let navigating = inspvax(InsStatus::INS_SOLUTION_GOOD, PositionType::INS_PSRSP, 45.001, 0.5);
        for ins_first in [true, false] {
            let fixes = epochs(
                navigating.clone(),
                bestpos(SolutionStatus::SOL_COMPUTED, 45.0, 1.5),
                ins_first,
            );
            assert_eq!(fixes.len(), 2);
            for fix in &fixes {
                assert_eq!((fix.lat, fix.lat_sigma), (Some(45.001), Some(0.5)), "{fix:?}");
                assert_eq!(fix.position_type, Some(PositionType::INS_PSRSP));
                assert_eq!(fix.solution_status, None);
            }
            let fixes = epochs(
                navigating.clone(),
                bestpos(SolutionStatus::SOL_COMPUTED, 45.0, 0.2),
                ins_first,
            );
            assert!(fixes.iter().all(|f| f.lat == Some(45.0)), "{fixes:?}");
        }
        // Through an outage the navigating INS is the fix, not BESTPOS's refusal.
        let fixes = epochs(navigating, bestpos(SolutionStatus::INSUFFICIENT_OBS, 0.0, 0.0), false);
        assert!(fixes.iter().all(|f| f.valid && f.lat == Some(45.001)), "{fixes:?}");
    }
}
