//! The GPS driver's decoding, as a pure struct: chunks of port bytes and their arrival times in, GPS fixes with a
//! quality verdict and the receiver's answers to commands out. The live task and the replay of raw recordings both use it, so a
//! recording decodes exactly as it did live.

use novatel::enums::{PositionType, SolutionStatus};
use novatel::fix::{Fix, FixAssembler, FixSource};
use novatel::framer::{FrameKind, Framer};
use novatel::message::{decode_frame_ref, Message};
use std::collections::BTreeMap;

use crate::measurement::{GpsFix, GpsQuality, GpsReport, Seconds};

/// Thresholds of the quality verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct QualityThresholds {
    /// Fewer satellites in the solution than this and the fix is at best degraded.
    pub min_satellites: u32,
    /// Largest horizontal 1-sigma (metres) of a good fix.
    pub max_sigma_good: f64,
    /// Largest horizontal 1-sigma (metres) of a degraded fix; beyond it the fix counts as none.
    pub max_sigma_degraded: f64,
    /// Metres of 1-sigma per unit of HDOP, for fixes that carry no sigma (NMEA without GST).
    pub sigma_per_hdop: f64,
}

/// Something the decoder found worth telling its task.
#[derive(Clone, Debug, PartialEq)]
pub enum GpsEvent {
    Fix(GpsFix),
    /// A command answer or prompt, for the set-up ([`novatel::setup::Setup::handle_message`]).
    Answer(Message),
}

/// The decoder. See the module documentation.
#[derive(Debug)]
pub struct GpsIngest {
    thresholds: QualityThresholds,
    framer: Framer,
    assembler: FixAssembler,
    decode_errors: BTreeMap<&'static str, u64>,
    /// Generation and formats seen, for the device's identity.
    identity: BTreeMap<String, String>,
    fixes: u64,
    last_frame: Option<Seconds>,
}

impl GpsIngest {
    pub fn new(thresholds: QualityThresholds) -> Self {
        GpsIngest {
            thresholds,
            framer: Framer::new(),
            assembler: FixAssembler::new(),
            decode_errors: BTreeMap::new(),
            identity: BTreeMap::new(),
            fixes: 0,
            last_frame: None,
        }
    }

    /// Decode one chunk read at `t`.
    pub fn push(&mut self, t: Seconds, bytes: &[u8]) -> Vec<GpsEvent> {
        let mut events = Vec::new();
        self.framer.push(bytes);
        // NMEA sentences are decoded in place, borrowed from the framer's buffer.
        while let Some(frame) = self.framer.next_frame_ref() {
            self.last_frame = Some(t);
            let kind = frame.kind();
            let message = match decode_frame_ref(&frame) {
                Ok(m) => m,
                Err(_) => {
                    *self.decode_errors.entry(kind.name()).or_default() += 1;
                    continue;
                }
            };
            self.note_identity(&message);
            if matches!(message, Message::Response(..) | Message::Prompt(_)) {
                events.push(GpsEvent::Answer(message.clone()));
            }
            for fix in self.assembler.push(&message, t) {
                self.fixes += 1;
                events.push(GpsEvent::Fix(self.measurement(&fix, t)));
            }
        }
        events
    }

    fn note_identity(&mut self, message: &Message) {
        let (generation, format) = match message {
            Message::Oem3Pos(_) | Message::OtherOem3(_) => ("OEM3", None),
            Message::Nmea(_) => {
                if !self.identity.contains_key("generation") {
                    self.identity.insert("generation".into(), "NMEA only".into());
                }
                return;
            }
            Message::Prompt(p) if p.starts_with("Com") => ("OEM3", None),
            m => match m.header() {
                Some(h) if h.software_version != 0 => {
                    self.identity
                        .insert("software_version".into(), h.software_version.to_string());
                    ("OEM4+", Some(h.format))
                }
                Some(h) => ("OEM4+", Some(h.format)),
                None => return,
            },
        };
        self.identity.insert("generation".into(), generation.into());
        if let Some(f) = format {
            self.identity
                .insert("log_format".into(), format!("{f:?}").to_ascii_lowercase());
        }
    }

    /// Receiver identity as seen on the wire (generation, log format, firmware build).
    pub fn identity(&self) -> &BTreeMap<String, String> {
        &self.identity
    }

    /// Frames accepted, of every kind.
    pub fn frames(&self) -> u64 {
        self.framer.stats().total_frames()
    }

    /// Frames rejected by the framer plus frames whose content did not decode.
    pub fn rejects(&self) -> u64 {
        self.framer.stats().rejects() + self.decode_errors.values().sum::<u64>()
    }

    /// Fixes handed out.
    pub fn fixes(&self) -> u64 {
        self.fixes
    }

    /// When the last accepted frame arrived.
    pub fn last_frame(&self) -> Option<Seconds> {
        self.last_frame
    }

    /// Per-kind counters: `<kind>` frames, `<kind>_bad_checksum`, `<kind>_malformed`, `<kind>_undecodable`,
    /// `junk_bytes`, `resync_bytes` (of frames that failed their checksum, rescanned), `fixes`.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        let mut out = BTreeMap::new();
        self.each_count(|name, suffix, n| {
            out.insert(format!("{name}{suffix}"), n);
        });
        out
    }

    /// Makes `into` equal to [`Self::counts`], in place: the status is refreshed after every read, and once the
    /// counters' names are there this allocates nothing.
    pub fn update_counts(&self, into: &mut BTreeMap<String, u64>) {
        let mut key = String::new();
        let mut present = 0;
        self.each_count(|name, suffix, n| {
            present += 1;
            key.clear();
            key.push_str(name);
            key.push_str(suffix);
            match into.get_mut(key.as_str()) {
                Some(v) => *v = n,
                None => {
                    into.insert(key.clone(), n);
                }
            }
        });
        // Names of an earlier session's counters that this one has not counted yet.
        if into.len() != present {
            *into = self.counts();
        }
    }

    /// Every counter of [`Self::counts`] as its name's two parts and its value.
    fn each_count(&self, mut count: impl FnMut(&str, &str, u64)) {
        let s = self.framer.stats();
        for kind in FrameKind::ALL {
            let name = kind.name();
            for (suffix, n) in [
                ("", s.frames(kind)),
                ("_bad_checksum", s.bad_checksum(kind)),
                ("_malformed", s.malformed(kind)),
            ] {
                if n > 0 {
                    count(name, suffix, n);
                }
            }
        }
        for (k, n) in &self.decode_errors {
            count(k, "_undecodable", *n);
        }
        for (name, n) in [("junk_bytes", s.junk_bytes), ("resync_bytes", s.resync_bytes)] {
            if n > 0 {
                count(name, "", n);
            }
        }
        count("fixes", "", self.fixes);
    }

    fn measurement(&self, fix: &Fix, t: Seconds) -> GpsFix {
        let (quality, sigma) = verdict(fix, &self.thresholds);
        GpsFix {
            t,
            lat: fix.lat.unwrap_or(0.0),
            lon: fix.lon.unwrap_or(0.0),
            sigma,
            quality,
            height: fix.height_ellipsoid().filter(|_| fix.valid),
            satellites: fix.satellites_used.map(|n| n.min(255) as u8),
            speed: fix.speed,
            track: fix.track,
            gps_time: fix.gps_seconds,
            receiver: Some(Box::new(GpsReport {
                solution_status: fix.solution_status.map(|s| s.to_string()),
                position_type: fix
                    .position_type
                    .map(|p| p.to_string())
                    .or(fix.gga_quality.map(|q| format!("gga-{q}"))),
                lat_sigma: fix.lat_sigma,
                lon_sigma: fix.lon_sigma,
                height_sigma: fix.height_sigma,
                hdop: fix.hdop,
                satellites_tracked: fix.satellites_tracked.map(|n| n.min(255) as u8),
                source: fix.source.map(|s| {
                    match s {
                        FixSource::Oem4 => "oem4",
                        FixSource::Oem3 => "oem3",
                        FixSource::Nmea => "nmea",
                    }
                    .to_string()
                }),
            })),
        }
    }
}

/// The quality verdict and the horizontal 1-sigma (metres) the estimator should use. A fix without a sigma of its
/// own takes HDOP times `sigma_per_hdop`; with neither it is degraded at the degraded limit.
pub fn verdict(fix: &Fix, th: &QualityThresholds) -> (GpsQuality, f64) {
    let sigma = fix
        .horizontal_sigma()
        .or(fix.hdop.map(|h| h * th.sigma_per_hdop))
        .filter(|s| s.is_finite() && *s >= 0.0);
    if !fix.valid || fix.lat.is_none() || fix.lon.is_none() {
        return (GpsQuality::None, sigma.unwrap_or(th.max_sigma_degraded));
    }
    let Some(sigma) = sigma else {
        return (GpsQuality::Degraded, th.max_sigma_degraded);
    };
    if sigma > th.max_sigma_degraded || fix.solution_status.is_some_and(|s| s != SolutionStatus::SOL_COMPUTED) {
        return (GpsQuality::None, sigma);
    }
    let few_satellites = fix.satellites_used.is_some_and(|n| n < th.min_satellites);
    // A propagated solution, or GGA's "estimated" (dead reckoning), is the receiver coasting, not measuring.
    let coasting = fix.position_type == Some(PositionType::PROPAGATED) || fix.gga_quality == Some(6);
    if sigma <= th.max_sigma_good && !few_satellites && !coasting {
        (GpsQuality::Good, sigma)
    } else {
        (GpsQuality::Degraded, sigma)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn th() -> QualityThresholds {
        QualityThresholds {
            min_satellites: 5,
            max_sigma_good: 2.0,
            max_sigma_degraded: 10.0,
            sigma_per_hdop: 1.0,
        }
    }

    fn fix(sigma: f64, sats: u32) -> Fix {
        Fix {
            valid: true,
            lat: Some(34.0),
            lon: Some(-118.0),
            lat_sigma: Some(sigma),
            lon_sigma: Some(sigma),
            satellites_used: Some(sats),
            solution_status: Some(SolutionStatus::SOL_COMPUTED),
            position_type: Some(PositionType::SINGLE),
            ..Fix::default()
        }
    }

    #[test]
    fn verdicts_follow_the_thresholds() {
        assert_eq!(verdict(&fix(0.8, 9), &th()), (GpsQuality::Good, 0.8));
        assert_eq!(verdict(&fix(0.8, 4), &th()).0, GpsQuality::Degraded);
        assert_eq!(verdict(&fix(5.0, 9), &th()).0, GpsQuality::Degraded);
        assert_eq!(verdict(&fix(12.0, 9), &th()).0, GpsQuality::None);
        let no_solution = Fix {
            valid: false,
            lat: None,
            ..fix(0.8, 0)
        };
        assert_eq!(verdict(&no_solution, &th()).0, GpsQuality::None);
        let propagated = Fix {
            position_type: Some(PositionType::PROPAGATED),
            ..fix(0.8, 9)
        };
        assert_eq!(verdict(&propagated, &th()).0, GpsQuality::Degraded);
        let nmea_hdop_only = Fix {
            lat_sigma: None,
            lon_sigma: None,
            hdop: Some(1.2),
            solution_status: None,
            ..fix(0.0, 9)
        };
        assert_eq!(verdict(&nmea_hdop_only, &th()), (GpsQuality::Good, 1.2));
    }

    #[test]
    fn counts_updated_in_place_equal_counts_built_afresh() {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/drivers/novatel/tests/data/gavlab/ParsingData.GPS"
        ))
        .unwrap();
        let mut ingest = GpsIngest::new(th());
        let mut counts = BTreeMap::new();
        for (i, chunk) in bytes.chunks(333).enumerate() {
            ingest.push(i as f64 * 0.01, chunk);
            // Junk between the chunks: rejects and junk bytes appear as new names along the way.
            if i % 7 == 3 {
                ingest.push(i as f64 * 0.01, b"\xff\x00junk$GPGGA,bad*00\r\n");
            }
            ingest.update_counts(&mut counts);
            assert_eq!(counts, ingest.counts(), "after chunk {i}");
        }
        assert!(counts.len() > 3, "{counts:?}");
        // A new session counts afresh: the names only the old one had go.
        let fresh = GpsIngest::new(th());
        fresh.update_counts(&mut counts);
        assert_eq!(counts, fresh.counts());
    }

    #[test]
    fn real_capture_in_chunks_gives_fixes_with_daemon_times() {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/drivers/novatel/tests/data/gavlab/ParsingData.GPS"
        ))
        .unwrap();
        let mut ingest = GpsIngest::new(th());
        let mut fixes = Vec::new();
        for (i, chunk) in bytes.chunks(333).enumerate() {
            for e in ingest.push(i as f64 * 0.01, chunk) {
                if let GpsEvent::Fix(f) = e {
                    fixes.push(f);
                }
            }
        }
        // 84 epochs; the last one is handed out when its successor would begin, i.e. never in a finite capture
        // that lacks BESTVEL for it: at least 83.
        assert!(fixes.len() >= 83, "{}", fixes.len());
        assert!(fixes
            .iter()
            .all(|f| f.quality == GpsQuality::Good && (f.lat - 32.5953).abs() < 1e-3));
        assert_eq!(ingest.rejects(), 0);
        assert_eq!(ingest.identity().get("generation").map(String::as_str), Some("OEM4+"));
        assert_eq!(
            ingest.identity().get("software_version").map(String::as_str),
            Some("3153")
        );
        assert!(ingest.counts()["binary"] > 84);
    }
}
