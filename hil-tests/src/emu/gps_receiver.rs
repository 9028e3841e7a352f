//! The emulated NovAtel receiver as a sans-IO state machine: command bytes in, response bytes out
//! ([`GpsReceiver::receive`]); the world's truth and the time in, due logs out ([`GpsReceiver::poll`]).
//!
//! It behaves as the receivers the `novatel` crate decodes:
//! - OEM4+ mode (an OEMV ProPak by default): `UNLOGALL`, `LOG [port] <msg>[A|B] ONTIME <period>` / `ONCE` and
//!   `UNLOG` are answered `<OK` or `<ERROR:reason` followed by the `[COM1]` prompt, and honoured. Logs: BESTPOS and
//!   BESTVEL in binary (`B`), ASCII (`A`) or abbreviated ASCII (no suffix); NMEA GPGGA, GPRMC, GPGST, GPVTG.
//! - OEM3 mode (the paper's 3111RE generation): lower-case commands, answered with the `Com1>` prompt (an error
//!   text line first); logs POSB (binary, XOR checksum), POSA and the same NMEA sentences. OEM4 names are refused
//!   in OEM3 mode and OEM3 names in OEM4 mode, as the real receivers do.
//! - Rates from 1 to 20 Hz (periods 0.05 s and longer), epochs aligned on the GPS time grid, all logs of one epoch
//!   carrying the same measurement and header time.
//! - NMEA through the `novatel` crate's encoders, as a NovAtel prints it (talker GP, quality 1 or 0).
//! - Position through [`crate::sensors::gps`]'s error model and [`crate::geodesy_ref`]'s conversion; zones degrade
//!   or remove the fix. GPS time runs from a configurable start, UTC is 18 s behind.

use novatel::bestpos::BestPos;
use novatel::bestvel::BestVel;
use novatel::command::{Command, Trigger};
use novatel::encode;
use novatel::enums::{Datum as DatumId, PositionType, SolutionStatus};
use novatel::header::{LogFormat, LogHeader};
use novatel::nmea_sentences::{Gga, Gst, Rmc, Vtg};
use novatel::oem3_pos::Oem3Pos;
use novatel::solution_tail::SolutionTail;
use serde::{Deserialize, Serialize};

use crate::geo_frame::GpsZone;
use crate::geodesy_ref::{local_bearing, local_to_geodetic};
use crate::sensors::gps::{GpsErrorModel, GpsErrorSettings, GpsObservation, GpsRegime};
use locd_types::civil::civil_from_days;
use locd_types::{Datum, Truth};

/// GPS minus UTC, seconds (since 2017).
pub const LEAP_SECONDS: f64 = 18.0;
const SECONDS_PER_WEEK: f64 = 604_800.0;
/// Shortest log period accepted: 20 Hz.
pub const MIN_PERIOD: f64 = 0.05;

/// Which generation the receiver is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReceiverGeneration {
    #[default]
    Oem4,
    Oem3,
}

/// The receiver's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReceiverSettings {
    pub generation: ReceiverGeneration,
    /// Name of the port the host is on, as the receiver prints it.
    pub port_name: String,
    /// GPS week and seconds of the week at world time 0.
    pub start_week: u16,
    pub start_seconds: f64,
    /// Geoid undulation (geoid minus ellipsoid) reported, metres.
    pub undulation_m: f64,
    /// Commands the receiver runs at power-up (its saved configuration), e.g. `LOG COM1 BESTPOSB ONTIME 0.1`.
    pub startup_commands: Vec<String>,
    /// 1-sigma noise of the reported speed, m/s.
    pub speed_noise: f64,
    pub errors: GpsErrorSettings,
}

impl Default for ReceiverSettings {
    fn default() -> Self {
        ReceiverSettings {
            generation: ReceiverGeneration::Oem4,
            port_name: "COM1".into(),
            start_week: 2400,
            start_seconds: 302_400.0,
            undulation_m: -35.0,
            startup_commands: Vec::new(),
            speed_noise: 0.02,
            errors: GpsErrorSettings::default(),
        }
    }
}

/// A log the receiver knows how to produce, with its format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReceiverLog {
    BestPos(LogFormat),
    BestVel(LogFormat),
    Gga,
    Rmc,
    Gst,
    Vtg,
    Posb,
    Posa,
}

impl ReceiverLog {
    fn parse(name: &str, generation: ReceiverGeneration) -> Option<ReceiverLog> {
        use ReceiverGeneration::*;
        Some(match (name, generation) {
            ("BESTPOSB", Oem4) => ReceiverLog::BestPos(LogFormat::Binary),
            ("BESTPOSA", Oem4) => ReceiverLog::BestPos(LogFormat::Ascii),
            ("BESTPOS", Oem4) => ReceiverLog::BestPos(LogFormat::Abbreviated),
            ("BESTVELB", Oem4) => ReceiverLog::BestVel(LogFormat::Binary),
            ("BESTVELA", Oem4) => ReceiverLog::BestVel(LogFormat::Ascii),
            ("BESTVEL", Oem4) => ReceiverLog::BestVel(LogFormat::Abbreviated),
            ("POSB", Oem3) => ReceiverLog::Posb,
            ("POSA", Oem3) => ReceiverLog::Posa,
            ("GPGGA", _) => ReceiverLog::Gga,
            ("GPRMC", _) => ReceiverLog::Rmc,
            ("GPGST", _) => ReceiverLog::Gst,
            ("GPVTG", _) => ReceiverLog::Vtg,
            _ => return None,
        })
    }
}

#[derive(Clone, Debug)]
struct ActiveLog {
    log: ReceiverLog,
    /// Milliseconds; None: once, at the next poll.
    period_ms: Option<u64>,
    /// GPS time (milliseconds since the GPS epoch) of the next output.
    next_ms: u64,
}

/// The receiver. See the module documentation.
pub struct GpsReceiver {
    settings: ReceiverSettings,
    datum: Datum,
    zones: Vec<GpsZone>,
    errors: GpsErrorModel,
    speed_rng: rand::rngs::StdRng,
    logs: Vec<ActiveLog>,
    line: Vec<u8>,
    now_ms: u64,
    last_observation: Option<(u64, GpsObservation)>,
}

impl GpsReceiver {
    /// A receiver at `datum` with GPS `zones`, its errors seeded with `seed`; its start-up commands already run.
    pub fn new(settings: ReceiverSettings, datum: Datum, zones: Vec<GpsZone>, seed: u64) -> Self {
        use rand::SeedableRng;
        let mut r = GpsReceiver {
            errors: GpsErrorModel::new(settings.errors.clone(), seed),
            speed_rng: rand::rngs::StdRng::seed_from_u64(seed ^ 0x5eed),
            now_ms: gps_ms_at(&settings, 0.0),
            settings,
            datum,
            zones,
            logs: Vec::new(),
            line: Vec::new(),
            last_observation: None,
        };
        for c in r.settings.startup_commands.clone() {
            let _ = r.execute(&c);
        }
        r
    }

    /// The logs currently scheduled.
    pub fn active_logs(&self) -> Vec<(ReceiverLog, Option<f64>)> {
        self.logs
            .iter()
            .map(|l| (l.log, l.period_ms.map(|p| p as f64 / 1000.0)))
            .collect()
    }

    /// Replace the GPS zones (a scenario may change them).
    pub fn set_zones(&mut self, zones: Vec<GpsZone>) {
        self.zones = zones;
    }

    /// Bytes from the host; returns the receiver's answers to every complete command line.
    pub fn receive(&mut self, bytes: &[u8]) -> Vec<u8> {
        const MAX_LINE: usize = 512;
        let mut out = Vec::new();
        for &b in bytes {
            if b == b'\r' || b == b'\n' {
                let line = String::from_utf8_lossy(&self.line).trim().to_string();
                self.line.clear();
                if !line.is_empty() {
                    let answer = self.execute(&line);
                    out.extend(self.answer_bytes(answer));
                }
            } else if self.line.len() < MAX_LINE {
                self.line.push(b);
            }
        }
        out
    }

    fn answer_bytes(&self, answer: Result<(), String>) -> Vec<u8> {
        let port = &self.settings.port_name;
        match (self.settings.generation, answer) {
            (ReceiverGeneration::Oem4, Ok(())) => format!("\r\n<OK\r\n[{port}]").into_bytes(),
            (ReceiverGeneration::Oem4, Err(e)) => format!("\r\n<ERROR:{e}\r\n[{port}]").into_bytes(),
            (ReceiverGeneration::Oem3, Ok(())) => format!("\r\n{}>", oem3_port(port)).into_bytes(),
            (ReceiverGeneration::Oem3, Err(e)) => format!("\r\n{e}\r\n{}>", oem3_port(port)).into_bytes(),
        }
    }

    fn addressed_to_us(&self, port: &Option<String>) -> bool {
        match port.as_deref() {
            None | Some("THISPORT") => true,
            Some(p) => p.eq_ignore_ascii_case(&self.settings.port_name),
        }
    }

    fn execute(&mut self, line: &str) -> Result<(), String> {
        match Command::parse(line)? {
            Command::UnlogAll { port } => {
                if self.addressed_to_us(&port) {
                    self.logs.clear();
                }
                Ok(())
            }
            Command::Unlog { port, message } => {
                let log = ReceiverLog::parse(&message, self.settings.generation)
                    .ok_or_else(|| format!("Invalid Message. Field = {message}"))?;
                let before = self.logs.len();
                if self.addressed_to_us(&port) {
                    self.logs.retain(|l| l.log != log);
                }
                if self.logs.len() == before {
                    return Err("Message not logged".into());
                }
                Ok(())
            }
            Command::Log { port, message, trigger } => {
                let log = ReceiverLog::parse(&message, self.settings.generation)
                    .ok_or_else(|| format!("Invalid Message. Field = {message}"))?;
                let period = match trigger {
                    Trigger::OnTime(p) if p + 1e-9 < MIN_PERIOD => return Err("Parameter 4 out of range".into()),
                    Trigger::OnTime(p) => Some(p),
                    Trigger::Once => None,
                    Trigger::OnNew | Trigger::OnChanged => Some(1.0),
                };
                if !self.addressed_to_us(&port) {
                    return Ok(());
                }
                let period_ms = period.map(|p| (p * 1000.0).round().max(1.0) as u64);
                let next_ms = match period_ms {
                    Some(p) => (self.now_ms / p + 1) * p,
                    None => self.now_ms,
                };
                self.logs.retain(|l| l.log != log);
                self.logs.push(ActiveLog {
                    log,
                    period_ms,
                    next_ms,
                });
                Ok(())
            }
        }
    }

    /// GPS time (seconds since the GPS epoch) at world time `t`.
    pub fn gps_time(&self, t: f64) -> f64 {
        self.settings.start_week as f64 * SECONDS_PER_WEEK + self.settings.start_seconds + t
    }

    /// The logs due by world time `t`, made from `truth` (the world's state now), as bytes for the port.
    pub fn poll(&mut self, t: f64, truth: &Truth) -> Vec<u8> {
        self.now_ms = gps_ms_at(&self.settings, t);
        let now = self.now_ms;
        let mut due: Vec<(u64, usize, ReceiverLog)> = Vec::new();
        for (i, l) in self.logs.iter_mut().enumerate() {
            if let Some(p) = l.period_ms {
                // After a long stall, resume on the grid instead of bursting every missed epoch.
                if now > l.next_ms + 1000 {
                    l.next_ms = now / p * p;
                }
            }
            while l.next_ms <= now {
                due.push((l.next_ms, i, l.log));
                match l.period_ms {
                    Some(p) => l.next_ms += p,
                    None => l.next_ms = u64::MAX,
                }
            }
        }
        self.logs.retain(|l| l.next_ms != u64::MAX);
        // By epoch, then in the order the logs were requested.
        due.sort_by_key(|(ms, i, _)| (*ms, *i));
        let mut out = Vec::new();
        for (ms, _, log) in due {
            let obs = self.observation(ms, truth);
            out.extend(self.render(log, ms, &obs, truth));
        }
        out
    }

    /// When the next log is due, in world time (None if nothing is scheduled).
    pub fn next_due(&self) -> Option<f64> {
        let start = gps_ms_at(&self.settings, 0.0);
        self.logs
            .iter()
            .map(|l| l.next_ms.saturating_sub(start) as f64 / 1000.0)
            .reduce(f64::min)
    }

    fn observation(&mut self, ms: u64, truth: &Truth) -> GpsObservation {
        match self.last_observation {
            Some((m, o)) if m == ms => o,
            _ => {
                let o = self.errors.observe(ms as f64 / 1000.0, truth.x, truth.y, &self.zones);
                self.last_observation = Some((ms, o));
                o
            }
        }
    }

    fn render(&mut self, log: ReceiverLog, gps_ms: u64, obs: &GpsObservation, truth: &Truth) -> Vec<u8> {
        let week = (gps_ms / 604_800_000) as u16;
        let ms = (gps_ms % 604_800_000) as u32;
        let fix = self.fix_values(obs, truth);
        match log {
            ReceiverLog::BestPos(format) => {
                let body = self.bestpos(obs, &fix);
                let mut h = LogHeader::new(BestPos::ID, format, week, ms);
                h.reserved = 0x6145;
                h.software_version = 3153;
                h.port = novatel::enums::port_address(&self.settings.port_name).unwrap_or(0x20);
                write_log(&h, format, &body.to_binary(), &body.to_ascii())
            }
            ReceiverLog::BestVel(format) => {
                let body = self.bestvel(obs, &fix);
                let mut h = LogHeader::new(BestVel::ID, format, week, ms);
                h.reserved = 0x827b;
                h.software_version = 3153;
                h.port = novatel::enums::port_address(&self.settings.port_name).unwrap_or(0x20);
                write_log(&h, format, &body.to_binary(), &body.to_ascii())
            }
            ReceiverLog::Posb => self.oem3_pos(obs, &fix, week, ms).to_posb(),
            ReceiverLog::Posa => format!("{}\r\n", self.oem3_pos(obs, &fix, week, ms).to_posa()).into_bytes(),
            ReceiverLog::Gga => format!("{}\r\n", gga(obs, &fix, utc_of(gps_ms))).into_bytes(),
            ReceiverLog::Rmc => format!("{}\r\n", rmc(obs, &fix, utc_of(gps_ms))).into_bytes(),
            ReceiverLog::Gst => format!("{}\r\n", gst(obs, utc_of(gps_ms))).into_bytes(),
            ReceiverLog::Vtg => format!("{}\r\n", vtg(obs, &fix)).into_bytes(),
        }
    }

    fn fix_values(&mut self, obs: &GpsObservation, truth: &Truth) -> FixValues {
        use rand_distr::{Distribution, StandardNormal};
        let (lat, lon, h) = local_to_geodetic(&self.datum, obs.x, obs.y, obs.up_error);
        let noise: f64 = StandardNormal.sample(&mut self.speed_rng);
        let speed = (truth.speed.abs() + self.settings.speed_noise * noise).max(0.0);
        // Forward is (-sin theta, cos theta) in the local frame; backwards driving reverses the track.
        let dir = truth.speed.signum();
        let track = local_bearing(&self.datum, -truth.theta.sin() * dir, truth.theta.cos() * dir);
        FixValues {
            lat,
            lon,
            height_msl: h - self.settings.undulation_m,
            undulation: self.settings.undulation_m,
            speed,
            track,
        }
    }

    fn bestpos(&self, obs: &GpsObservation, f: &FixValues) -> BestPos {
        let ok = obs.regime != GpsRegime::Outage;
        BestPos {
            solution_status: if ok {
                SolutionStatus::SOL_COMPUTED
            } else {
                SolutionStatus::INSUFFICIENT_OBS
            },
            position_type: if ok { PositionType::SINGLE } else { PositionType::NONE },
            lat: if ok { f.lat } else { 0.0 },
            lon: if ok { f.lon } else { 0.0 },
            height_msl: if ok { f.height_msl } else { 0.0 },
            undulation: f.undulation as f32,
            datum: DatumId::WGS84,
            lat_sigma: obs.reported_sigma as f32,
            lon_sigma: obs.reported_sigma as f32,
            height_sigma: obs.reported_height_sigma as f32,
            tail: SolutionTail {
                station_id: [0; 4],
                diff_age: 0.0,
                solution_age: 0.0,
                satellites_tracked: obs.satellites_tracked,
                satellites_in_solution: obs.satellites_used,
                satellites_l1: obs.satellites_used,
                satellites_multi: 0,
                reserved: 0,
                extended_status: 0,
                galileo_beidou_mask: 0,
                gps_glonass_mask: 0x01,
            },
        }
    }

    fn bestvel(&self, obs: &GpsObservation, f: &FixValues) -> BestVel {
        let ok = obs.regime != GpsRegime::Outage;
        BestVel {
            solution_status: if ok {
                SolutionStatus::SOL_COMPUTED
            } else {
                SolutionStatus::INSUFFICIENT_OBS
            },
            velocity_type: if ok {
                PositionType::DOPPLER_VELOCITY
            } else {
                PositionType::NONE
            },
            latency: 0.0,
            diff_age: 0.0,
            horizontal_speed: if ok { f.speed } else { 0.0 },
            track: if ok { f.track } else { 0.0 },
            vertical_speed: 0.0,
            reserved: 0.0,
        }
    }

    fn oem3_pos(&self, obs: &GpsObservation, f: &FixValues, week: u16, ms: u32) -> Oem3Pos {
        let ok = obs.regime != GpsRegime::Outage;
        Oem3Pos {
            week: week as i32,
            seconds: ms as f64 / 1000.0,
            lat: if ok { f.lat } else { 0.0 },
            lon: if ok { f.lon } else { 0.0 },
            height_msl: if ok { f.height_msl } else { 0.0 },
            undulation: f.undulation,
            datum: DatumId::WGS84,
            lat_sigma: obs.reported_sigma,
            lon_sigma: obs.reported_sigma,
            height_sigma: obs.reported_height_sigma,
            solution_status: if ok {
                SolutionStatus::SOL_COMPUTED
            } else {
                SolutionStatus::INSUFFICIENT_OBS
            },
        }
    }
}

/// GPS milliseconds since the GPS epoch at world time `t`.
fn gps_ms_at(settings: &ReceiverSettings, t: f64) -> u64 {
    let start = settings.start_week as f64 * SECONDS_PER_WEEK + settings.start_seconds;
    ((start + t.max(0.0)) * 1000.0).round() as u64
}

fn oem3_port(port: &str) -> String {
    // OEM3 prompts spell the port "Com1".
    let mut s = port.to_ascii_lowercase();
    if let Some(first) = s.get_mut(0..1) {
        first.make_ascii_uppercase();
    }
    s
}

fn write_log(h: &LogHeader, format: LogFormat, binary: &[u8], ascii: &str) -> Vec<u8> {
    match format {
        LogFormat::Binary => encode::binary_log(h, binary),
        LogFormat::Ascii => encode::ascii_log(h, ascii).into_bytes(),
        LogFormat::Abbreviated => encode::abbreviated_log(h, ascii).into_bytes(),
    }
}

struct FixValues {
    lat: f64,
    lon: f64,
    height_msl: f64,
    undulation: f64,
    speed: f64,
    track: f64,
}

/// UTC civil time of a GPS time in milliseconds since the GPS epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UtcTime {
    pub year: i64,
    pub month: u32,
    pub day: u32,
    /// Seconds of the day.
    pub seconds: f64,
}

/// Convert GPS milliseconds (since 1980-01-06) to UTC, with [`LEAP_SECONDS`].
pub fn utc_of(gps_ms: u64) -> UtcTime {
    // 1980-01-06 is day 3657 after 1970-01-01.
    let utc_ms = gps_ms as i64 - (LEAP_SECONDS * 1000.0) as i64 + 3657 * 86_400_000;
    let days = utc_ms.div_euclid(86_400_000);
    let ms_of_day = utc_ms.rem_euclid(86_400_000);
    let (year, month, day) = civil_from_days(days);
    UtcTime {
        year,
        month,
        day,
        seconds: ms_of_day as f64 / 1000.0,
    }
}

fn gga(obs: &GpsObservation, f: &FixValues, utc: UtcTime) -> String {
    let ok = obs.regime != GpsRegime::Outage;
    Gga {
        time: Some(utc.seconds),
        lat: ok.then_some(f.lat),
        lon: ok.then_some(f.lon),
        quality: if ok { 1 } else { 0 },
        satellites: Some(obs.satellites_used as u32),
        // HDOP as if the user range error were 1 m.
        hdop: ok.then_some(obs.reported_sigma.max(0.5)),
        altitude_msl: ok.then_some(f.height_msl),
        geoid_separation: ok.then_some(f.undulation),
        diff_age: None,
    }
    .to_sentence("GP")
}

fn rmc(obs: &GpsObservation, f: &FixValues, utc: UtcTime) -> String {
    let ok = obs.regime != GpsRegime::Outage;
    Rmc {
        time: Some(utc.seconds),
        date: Some((utc.year as i32, utc.month, utc.day)),
        valid: ok,
        lat: ok.then_some(f.lat),
        lon: ok.then_some(f.lon),
        speed_knots: ok.then_some(f.speed / novatel::fix::KNOT),
        track: ok.then_some(f.track),
    }
    .to_sentence("GP")
}

fn gst(obs: &GpsObservation, utc: UtcTime) -> String {
    let s = obs.reported_sigma;
    Gst {
        time: Some(utc.seconds),
        rms: Some(s * std::f64::consts::SQRT_2),
        semi_major: Some(s),
        semi_minor: Some(s),
        orientation: Some(0.0),
        lat_sigma: Some(s),
        lon_sigma: Some(s),
        alt_sigma: Some(obs.reported_height_sigma),
    }
    .to_sentence("GP")
}

fn vtg(obs: &GpsObservation, f: &FixValues) -> String {
    let ok = obs.regime != GpsRegime::Outage;
    Vtg {
        track: ok.then_some(f.track),
        speed_knots: ok.then_some(f.speed / novatel::fix::KNOT),
    }
    .to_sentence("GP")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo_frame::GpsZoneKind;
    use crate::geodesy_ref::geodetic_to_local;
    use novatel::{decode_frame, Fix, FixAssembler, Frame, Framer, Message, Response};

    fn receiver(generation: ReceiverGeneration) -> GpsReceiver {
        let settings = ReceiverSettings {
            generation,
            ..ReceiverSettings::default()
        };
        GpsReceiver::new(settings, Datum::default(), Vec::new(), 3)
    }

    fn frames(bytes: &[u8]) -> Vec<Frame> {
        let mut f = Framer::new();
        let mut v = f.feed(bytes);
        v.extend(f.finish());
        assert_eq!(f.stats().rejects(), 0, "{:?}", f.stats());
        v
    }

    fn run(r: &mut GpsReceiver, seconds: f64, truth: impl Fn(f64) -> Truth) -> Vec<u8> {
        let mut out = Vec::new();
        for i in 0..=(seconds * 100.0).round() as u64 {
            let t = i as f64 * 0.01;
            out.extend(r.poll(t, &truth(t)));
        }
        out
    }

    #[test]
    fn answers_commands_and_honours_them() {
        let mut r = receiver(ReceiverGeneration::Oem4);
        let out = r.receive(b"UNLOGALL\r\nLOG COM1 BESTPOSB ONTIME 0.1\r\nLOG COM1 POSB ONTIME 1\r\nlog bestvela ontime 0.5\r\nLOG GPGGA ONTIME 0.01\r\n");
        let answers: Vec<Frame> = frames(&out)
            .into_iter()
            .filter(|f| matches!(f, Frame::Response(_)))
            .collect();
        assert_eq!(
            answers,
            vec![
                Frame::Response(Response::Ok),
                Frame::Response(Response::Ok),
                Frame::Response(Response::Error("Invalid Message. Field = POSB".into())),
                Frame::Response(Response::Ok),
                Frame::Response(Response::Error("Parameter 4 out of range".into())),
            ]
        );
        let bytes = run(&mut r, 1.99, |_| Truth::default());
        let msgs: Vec<Message> = frames(&bytes).iter().map(|f| decode_frame(f).unwrap()).collect();
        let pos = msgs
            .iter()
            .filter(|m| matches!(m, Message::BestPos(h, _) if h.format == LogFormat::Binary))
            .count();
        let vel = msgs
            .iter()
            .filter(|m| matches!(m, Message::BestVel(h, _) if h.format == LogFormat::Ascii))
            .count();
        assert_eq!((pos, vel), (19, 3));
        // UNLOGALL stops everything.
        r.receive(b"UNLOGALL\r\n");
        assert!(r.poll(3.0, &Truth::default()).is_empty());
    }

    #[test]
    fn oem4_fixes_match_truth_within_the_error_model() {
        let mut r = receiver(ReceiverGeneration::Oem4);
        r.receive(b"LOG BESTPOSB ONTIME 0.1\r\nLOG BESTVELB ONTIME 0.1\r\n");
        let truth = |t: f64| Truth {
            t,
            y: 0.5 * t,
            speed: 0.5,
            ..Truth::default()
        };
        let bytes = run(&mut r, 60.0, truth);
        let mut a = FixAssembler::new();
        let fixes: Vec<Fix> = frames(&bytes)
            .iter()
            .flat_map(|f| a.push(&decode_frame(f).unwrap(), 0.0))
            .collect();
        assert!(fixes.len() >= 599, "{}", fixes.len());
        let start = r.gps_time(0.0);
        let mut sq = 0.0;
        for f in &fixes {
            let t = f.gps_week.unwrap() as f64 * SECONDS_PER_WEEK + f.gps_seconds.unwrap() - start;
            let (x, y, _) = geodetic_to_local(&Datum::default(), f.lat.unwrap(), f.lon.unwrap(), 25.0);
            sq += x * x + (y - 0.5 * t).powi(2);
            assert!((f.speed.unwrap() - 0.5).abs() < 0.1);
            assert!(
                f.track.unwrap() < 1.0 || f.track.unwrap() > 359.0,
                "north: {:?}",
                f.track
            );
            assert_eq!(f.horizontal_sigma(), Some(0.8));
        }
        let rms = (sq / (2.0 * fixes.len() as f64)).sqrt();
        assert!(rms > 0.1 && rms < 2.5, "per-axis rms {rms}");
    }

    #[test]
    fn outage_zone_gives_no_fix_in_every_format() {
        let zone = GpsZone {
            kind: GpsZoneKind::Outage,
            polygon: vec![[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]],
        };
        let mut r = GpsReceiver::new(ReceiverSettings::default(), Datum::default(), vec![zone], 1);
        r.receive(b"LOG BESTPOSA ONTIME 1\r\nLOG GPGGA ONTIME 1\r\nLOG GPRMC ONTIME 1\r\n");
        let bytes = run(&mut r, 3.0, |_| Truth::default());
        let mut a = FixAssembler::new();
        let mut fixes = Vec::new();
        for (i, f) in frames(&bytes).iter().enumerate() {
            fixes.extend(a.push(&decode_frame(f).unwrap(), i as f64 * 10.0));
        }
        assert!(fixes.len() >= 3);
        assert!(fixes.iter().all(|f| !f.valid && f.lat.is_none()), "{fixes:?}");
    }

    #[test]
    fn oem3_mode_speaks_posb_posa_and_nmea() {
        let mut r = receiver(ReceiverGeneration::Oem3);
        let out = r.receive(b"log com1 posb ontime 0.2\r\nlog com1 posa ontime 1\r\nlog com1 bestposb ontime 1\r\n");
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "\r\nCom1>\r\nCom1>\r\nInvalid Message. Field = BESTPOSB\r\nCom1>"
        );
        r.receive(b"log com1 gpgga ontime 1\r\nlog com1 gprmc ontime 1\r\nlog com1 gpgst ontime 1\r\nlog com1 gpvtg ontime 1\r\n");
        let bytes = run(&mut r, 2.0, |_| Truth::default());
        let msgs: Vec<Message> = frames(&bytes).iter().map(|f| decode_frame(f).unwrap()).collect();
        let posb = msgs.iter().filter(|m| matches!(m, Message::Oem3Pos(_))).count();
        assert_eq!(posb, 10 + 2);
        let nmea = msgs.iter().filter(|m| matches!(m, Message::Nmea(_))).count();
        assert_eq!(nmea, 8);
        let mut a = FixAssembler::new();
        let mut nmea_fixes: Vec<Fix> = msgs
            .iter()
            .filter(|m| matches!(m, Message::Nmea(_)))
            .flat_map(|m| a.push(m, 0.0))
            .collect();
        nmea_fixes.extend(a.finish());
        assert_eq!(nmea_fixes.len(), 2);
        let f = &nmea_fixes[0];
        assert_eq!(f.gga_quality, Some(1));
        assert!(f.lat_sigma.is_some() && f.utc_date.is_some() && f.speed.is_some());
        let (x, y, _) = geodetic_to_local(&Datum::default(), f.lat.unwrap(), f.lon.unwrap(), 25.0);
        assert!(x.hypot(y) < 5.0);
    }

    #[test]
    fn utc_of_gps_time() {
        // GPS week 2400 starts 2026-01-04 00:00:00 GPS = 2026-01-03 23:59:42 UTC.
        let u = utc_of(2400 * 604_800_000);
        assert_eq!((u.year, u.month, u.day), (2026, 1, 3));
        assert_eq!(u.seconds, 86_400.0 - 18.0);
    }
}
