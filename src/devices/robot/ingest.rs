//! Robot bytes to measurements: the pure half of the robot task, shared with `locd replay`.
//!
//! It decodes the robot-to-client byte stream on its own (independently of the connection state machine), so a
//! raw recording replays to exactly the measurements the live task emitted. A session counts as open from the SYNC2
//! reply (which also names the model) until the next SYNC echo; SIPs outside a session (a stale session streaming
//! into a new handshake) are not measurements.

use super::sonar::SonarRing;
use super::{GyropacConstants, RobotConfig};
use crate::measurement::{GyroRate, GyroSource, Measurement, Seconds, WheelOdometry, WheelSpeeds};
use p2os::gyropac::{GyroPacket, GYRO_SAMPLE_PERIOD, GYRO_TYPE};
use p2os::identity::IDENTITY_TYPE;
use p2os::packet::{Decoder, DecoderStats, Frame};
use p2os::{Identity, ModelOverrides, ModelParams, Odometry, StandardSip};

/// Turns chunks of robot bytes, with their arrival times, into measurements.
#[derive(Clone, Debug)]
pub struct RobotIngest {
    forced_model: Option<ModelParams>,
    overrides: ModelOverrides,
    gyropac: Option<GyropacConstants>,
    model: ModelParams,
    odometry: Odometry,
    decoder: Decoder,
    last_t: Option<Seconds>,
    identity: Option<Identity>,
    session_open: bool,
    malformed: u64,
    sips: u64,
    /// Present when the sonar is on.
    sonar: Option<SonarRing>,
}

/// A GYROpac reading as a yaw rate, deg/s, counter-clockwise positive, relative to the nominal centre.
pub fn gyropac_rate(reading: u16, c: &GyropacConstants) -> f64 {
    -(f64::from(reading) - c.centre) * c.volts_per_count * c.deg_s_per_volt * c.scaler
}

impl RobotIngest {
    pub fn new(config: &RobotConfig) -> Self {
        let forced_model = config.model.as_deref().and_then(ModelParams::lookup);
        let overrides = config.factors;
        let model = overrides.apply(forced_model.unwrap_or(p2os::model::GENERIC));
        RobotIngest {
            forced_model,
            overrides,
            gyropac: config.gyropac.then_some(config.gyropac_constants),
            model,
            odometry: Odometry::new(&model),
            decoder: Decoder::new(),
            last_t: None,
            identity: None,
            session_open: false,
            malformed: 0,
            sips: 0,
            sonar: config.sonar.then(SonarRing::default),
        }
    }

    /// Bytes read from the robot at time `t`; measurements they complete are appended to `out`.
    pub fn push(&mut self, t: Seconds, bytes: &[u8], out: &mut Vec<Measurement>) {
        // A frame that stalled mid-way is given up on, as the client does; the frames behind it arrived by `last_t`.
        let behind_stall = self
            .decoder
            .push_at(bytes, std::time::Duration::from_secs_f64(t.max(0.0)));
        let last = self.last_t.unwrap_or(t);
        for frame in behind_stall {
            self.frame(last, &frame, out);
        }
        self.last_t = Some(t);
        while let Some(frame) = self.decoder.next_frame() {
            self.frame(t, &frame, out);
        }
    }

    fn frame(&mut self, t: Seconds, frame: &Frame, out: &mut Vec<Measurement>) {
        match frame.kind {
            0 | 1 if frame.payload.is_empty() => self.session_open = false,
            IDENTITY_TYPE => match Identity::decode(frame) {
                Ok(id) => self.identified(id),
                Err(e) => {
                    self.malformed += 1;
                    tracing::debug!("robot: unreadable SYNC2 reply: {e}");
                }
            },
            k if StandardSip::is_sip_type(k) && self.session_open => match StandardSip::decode(frame) {
                Ok(sip) => {
                    if let Some(ring) = &mut self.sonar {
                        ring.update(&sip.sonar, &self.model);
                    }
                    out.push(Measurement::Wheels(self.wheels(t, &sip)))
                }
                Err(e) => {
                    self.malformed += 1;
                    tracing::debug!("robot: unreadable SIP: {e}");
                }
            },
            GYRO_TYPE if self.session_open => {
                let Some(constants) = self.gyropac else { return };
                match GyroPacket::decode(frame) {
                    Ok(packet) => Self::gyro(t, &packet, &constants, out),
                    Err(e) => {
                        self.malformed += 1;
                        tracing::debug!("robot: unreadable GYROpac: {e}");
                    }
                }
            }
            _ => {}
        }
    }

    fn identified(&mut self, id: Identity) {
        let reported = ModelParams::lookup(&id.subclass);
        if reported.is_none() && self.forced_model.is_none() {
            tracing::warn!(subclass = %id.subclass, "robot: unknown model, using generic conversion factors");
        }
        let base = self.forced_model.or(reported).unwrap_or(p2os::model::GENERIC);
        self.model = self.overrides.apply(base);
        self.odometry = Odometry::new(&self.model);
        self.identity = Some(id);
        self.session_open = true;
    }

    fn wheels(&mut self, t: Seconds, sip: &StandardSip) -> WheelSpeeds {
        self.sips += 1;
        let pose = self.odometry.update(sip.x, sip.y, sip.th);
        WheelSpeeds {
            t,
            left: f64::from(sip.left_vel) * self.model.vel_conv,
            right: f64::from(sip.right_vel) * self.model.vel_conv,
            odometry: Some(WheelOdometry {
                x: pose.x / 1000.0,
                y: pose.y / 1000.0,
                theta: pose.theta,
            }),
        }
    }

    /// One measurement per reading, 25 ms apart, the last at the packet's arrival.
    fn gyro(t: Seconds, packet: &GyroPacket, c: &GyropacConstants, out: &mut Vec<Measurement>) {
        let n = packet.readings.len();
        for (i, r) in packet.readings.iter().enumerate() {
            out.push(Measurement::Gyro(GyroRate {
                t: t - (n - 1 - i) as f64 * GYRO_SAMPLE_PERIOD,
                rate: gyropac_rate(r.rate, c),
                saturated: r.rate == 0 || r.rate >= 1023,
                source: GyroSource::Gyropac,
            }));
        }
    }

    /// Who the robot said it is in the last SYNC2 reply.
    pub fn identity(&self) -> Option<&Identity> {
        self.identity.as_ref()
    }

    /// The conversion factors in use (the configured model or the robot's, with the configured overrides).
    /// Each disc's newest reading, when the sonar is on.
    pub fn sonar(&self) -> Option<&SonarRing> {
        self.sonar.as_ref()
    }

    pub fn model(&self) -> &ModelParams {
        &self.model
    }

    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// Frames with a valid checksum whose contents could not be read.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// SIPs turned into measurements.
    pub fn sips(&self) -> u64 {
        self.sips
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use p2os::GyroReading;

    fn session_bytes(subclass: &str) -> Vec<u8> {
        let mut b = p2os::Command::Sync0.encode();
        b.extend(p2os::Command::Sync1.encode());
        b.extend(Identity::new("r", "Pioneer", subclass).encode().unwrap());
        b
    }

    fn sip(x: u16, left: i16, right: i16) -> Vec<u8> {
        StandardSip {
            x,
            left_vel: left,
            right_vel: right,
            ..StandardSip::default()
        }
        .encode()
        .unwrap()
    }

    #[test]
    fn pionat_velocities_are_scaled_and_odometry_unwrapped() {
        let mut ingest = RobotIngest::new(&RobotConfig::default());
        let mut out = Vec::new();
        ingest.push(0.0, &sip(5, 1, 1), &mut out);
        assert!(
            out.is_empty(),
            "a SIP before the SYNC2 reply belongs to a stale session"
        );
        ingest.push(0.1, &session_bytes("PIONAT"), &mut out);
        ingest.push(0.2, &sip(32700, 100, -100), &mut out);
        ingest.push(0.3, &sip(50, 100, -100), &mut out);
        let Measurement::Wheels(w) = &out[1] else {
            panic!("{out:?}")
        };
        assert_eq!(w.t, 0.3);
        assert!((w.left - 253.32).abs() < 1e-9 && (w.right + 253.32).abs() < 1e-9);
        // 32700 → 50 is +118 units across the 15-bit wrap, 0.07 mm each.
        assert!((w.odometry.unwrap().x - 118.0 * 0.07 / 1000.0).abs() < 1e-12);
        assert_eq!(ingest.model().subclass, "pionat");
        assert_eq!(ingest.sips(), 2);
    }

    #[test]
    fn a_stalled_bogus_header_does_not_delay_the_sips_behind_it() {
        let mut ingest = RobotIngest::new(&RobotConfig::default());
        let mut out = Vec::new();
        ingest.push(0.0, &session_bytes("p2at"), &mut out);
        let mut chunk = vec![0xFA, 0xFB, 200, 0x32]; // a header whose count byte was corrupted upwards
        chunk.extend(sip(10, 1, 1));
        ingest.push(0.1, &chunk, &mut out);
        assert!(out.is_empty(), "waiting for 200 bytes");
        ingest.push(0.25, &sip(20, 2, 2), &mut out);
        let times: Vec<_> = out.iter().map(|m| m.t()).collect();
        assert_eq!(times, vec![0.1, 0.25], "the held SIP keeps its own arrival time");
        assert_eq!(ingest.decoder_stats().stalled, 1);
    }

    #[test]
    fn configured_model_and_factor_override_win() {
        let config = RobotConfig {
            model: Some("p2at".into()),
            factors: p2os::ModelOverrides {
                vel_conv: Some(2.0),
                ..Default::default()
            },
            ..RobotConfig::default()
        };
        let mut ingest = RobotIngest::new(&config);
        let mut out = Vec::new();
        ingest.push(0.0, &session_bytes("pionat"), &mut out);
        ingest.push(0.1, &sip(0, 10, 20), &mut out);
        let Measurement::Wheels(w) = &out[0] else { panic!() };
        assert_eq!((w.left, w.right), (20.0, 40.0));
        assert_eq!(ingest.model().dist_conv, 1.32);
    }

    #[test]
    fn gyropac_readings_are_spaced_back_from_arrival() {
        let config = RobotConfig {
            gyropac: true,
            ..RobotConfig::default()
        };
        let mut ingest = RobotIngest::new(&config);
        let mut out = Vec::new();
        ingest.push(0.0, &session_bytes("p2at"), &mut out);
        let readings = [500, 512, 524, 1023]
            .map(|rate| GyroReading { rate, temperature: 40 })
            .to_vec();
        ingest.push(1.0, &GyroPacket { readings }.encode().unwrap(), &mut out);
        let rates: Vec<_> = out
            .iter()
            .map(|m| match m {
                Measurement::Gyro(g) => (g.t, g.rate, g.saturated, g.source),
                other => panic!("{other:?}"),
            })
            .collect();
        let per_count: f64 = 5.0 / 1023.0 * 120.0 * 1.626;
        assert!((per_count - 0.9537).abs() < 1e-3);
        let want = [
            (0.925, 12.0 * per_count),
            (0.95, 0.0),
            (0.975, -12.0 * per_count),
            (1.0, -511.0 * per_count),
        ];
        for (got, want) in rates.iter().zip(want) {
            assert!(
                (got.0 - want.0).abs() < 1e-12 && (got.1 - want.1).abs() < 1e-9,
                "{got:?} vs {want:?}"
            );
            assert_eq!(got.3, GyroSource::Gyropac);
        }
        assert!(rates[3].2 && !rates[0].2, "1023 is saturated");
    }

    #[test]
    fn gyropac_is_ignored_unless_configured_and_a_new_handshake_closes_the_session() {
        let mut ingest = RobotIngest::new(&RobotConfig::default());
        let mut out = Vec::new();
        ingest.push(0.0, &session_bytes("p2at"), &mut out);
        let g = GyroPacket {
            readings: vec![GyroReading {
                rate: 512,
                temperature: 0,
            }],
        };
        ingest.push(0.1, &g.encode().unwrap(), &mut out);
        assert!(out.is_empty());
        ingest.push(0.2, &p2os::Command::Sync0.encode(), &mut out);
        ingest.push(0.3, &sip(0, 1, 1), &mut out);
        assert!(out.is_empty(), "no session after a SYNC echo");
    }
}
