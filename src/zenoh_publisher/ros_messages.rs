//! The ROS 2 messages locd publishes, CDR-encoded from one pose snapshot (pure: the stamp is passed in).
//!
//! Frames (REP-105): `odom` is the estimator's local frame (dead reckoning: smooth, drifts), `map` its global frame
//! (anchored to GPS: the datum's frame, x east and y north when the datum's +y points north), `base_link` the
//! robot, x forward. locd's heading theta is 0 facing +y, so the ROS yaw about +z is theta + 90 degrees; positions
//! are the estimator's own, unchanged. A planar covariance over (x, y, theta) fills the x, y and yaw rows and
//! columns of a 6x6 one; z, roll and pitch are fixed by the ground and stay 0, as 2D localizers publish them. The
//! twist's covariance is not estimated and is 0.
//!
//! | topic | type | what |
//! |---|---|---|
//! | `odom` | `nav_msgs/msg/Odometry` | the local pose `odom` -> `base_link`, its covariance, speed and yaw rate |
//! | `pose` | `geometry_msgs/msg/PoseWithCovarianceStamped` | the global pose in `map` (once there is one) |
//! | `fix` | `sensor_msgs/msg/NavSatFix` | the global pose in WGS-84, east-north-up covariance; status FIX while GPS anchors it, NO_FIX while dead reckoning carries it |
//! | `tf` | `tf2_msgs/msg/TFMessage` | `map` -> `odom` (once there is a global pose) and `odom` -> `base_link` |
//! | `diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | each device's state, rate, frames, rejects, losses and reconnects; the estimator's sources |
//!
//! Each message is written into a [`CdrWriter`] the caller passes, so that the publisher writes every tick's
//! messages into the storage of the tick before (`cdr`); text is formatted straight into the message.

use super::cdr::CdrWriter;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::pose::{HeadingSource, PlanarPose, PoseSource};
use crate::protocol::snapshot::PoseSnapshot;
use std::time::{SystemTime, UNIX_EPOCH};

pub const ODOM_FRAME: &str = "odom";
pub const MAP_FRAME: &str = "map";
pub const BASE_FRAME: &str = "base_link";

/// `builtin_interfaces/msg/Time`: UTC seconds and nanoseconds since the Unix epoch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Stamp {
    pub sec: i32,
    pub nanosec: u32,
}

impl Stamp {
    /// `time` as a ROS stamp; the epoch for a time before it (never from a sane clock).
    pub fn of(time: SystemTime) -> Stamp {
        let since = time.duration_since(UNIX_EPOCH).unwrap_or_default();
        Stamp {
            sec: i32::try_from(since.as_secs()).unwrap_or(i32::MAX),
            nanosec: since.subsec_nanos(),
        }
    }

    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

fn header(w: &mut CdrWriter, stamp: Stamp, frame: &str) {
    w.i32(stamp.sec).u32(stamp.nanosec).string(frame);
}

/// The ROS yaw of locd's heading theta.
pub fn yaw_of(theta: f64) -> f64 {
    theta + std::f64::consts::FRAC_PI_2
}

/// A yaw about +z as a quaternion's x, y, z, w.
fn quaternion(yaw: f64) -> [f64; 4] {
    let (s, c) = (yaw / 2.0).sin_cos();
    [0.0, 0.0, s, c]
}

/// A planar (x, y, theta) covariance as a row-major 6x6 one over (x, y, z, roll, pitch, yaw).
pub fn covariance_6x6(cov: &[f64; 9]) -> [f64; 36] {
    const AXIS: [usize; 3] = [0, 1, 5];
    let mut out = [0.0; 36];
    for (i, &row) in AXIS.iter().enumerate() {
        for (j, &column) in AXIS.iter().enumerate() {
            out[row * 6 + column] = cov[i * 3 + j];
        }
    }
    out
}

/// `geometry_msgs/msg/Pose` of a planar pose.
fn pose(w: &mut CdrWriter, p: &PlanarPose) {
    w.f64_array(&[p.x, p.y, 0.0]).f64_array(&quaternion(yaw_of(p.theta)));
}

/// `nav_msgs/msg/Odometry`: the local pose, `odom` to `base_link`, with the speed and yaw rate in `base_link`.
pub fn odometry(w: &mut CdrWriter, snapshot: &PoseSnapshot, stamp: Stamp) {
    let p = &snapshot.pose;
    header(w, stamp, ODOM_FRAME);
    w.string(BASE_FRAME);
    pose(w, &p.local);
    w.f64_array(&covariance_6x6(&p.local.cov));
    w.f64_array(&[p.speed, 0.0, 0.0]).f64_array(&[0.0, 0.0, p.yaw_rate]);
    w.f64_array(&[0.0; 36]);
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`: the global pose in `map`. Writes nothing and returns false before
/// there is one.
pub fn global_pose(w: &mut CdrWriter, snapshot: &PoseSnapshot, stamp: Stamp) -> bool {
    let Some(global) = snapshot.pose.global.as_ref() else {
        return false;
    };
    header(w, stamp, MAP_FRAME);
    pose(w, &global.pose);
    w.f64_array(&covariance_6x6(&global.pose.cov));
    true
}

/// `sensor_msgs/msg/NavSatStatus` values.
const STATUS_NO_FIX: i8 = -1;
const STATUS_FIX: i8 = 0;
const SERVICE_GPS: u16 = 1;
/// `sensor_msgs/msg/NavSatFix` COVARIANCE_TYPE_APPROXIMATED: the up variance is not estimated.
const COVARIANCE_TYPE_APPROXIMATED: u8 = 1;

/// `sensor_msgs/msg/NavSatFix`: the global pose in WGS-84 (frame `map`). Writes nothing and returns false before
/// there is one.
pub fn nav_sat_fix(w: &mut CdrWriter, snapshot: &PoseSnapshot, stamp: Stamp) -> bool {
    let Some(global) = snapshot.pose.global.as_ref() else {
        return false;
    };
    let bearing = snapshot.datum.map_or(0.0, |d| d.y_axis_bearing_deg);
    let status = match snapshot.pose.source {
        PoseSource::Gps => STATUS_FIX,
        PoseSource::DeadReckoning => STATUS_NO_FIX,
    };
    header(w, stamp, MAP_FRAME);
    w.i8(status).u16(SERVICE_GPS);
    w.f64(global.lat).f64(global.lon).f64(global.height.unwrap_or(f64::NAN));
    w.f64_array(&crate::geodesy::east_north_covariance(&global.pose.cov, bearing));
    w.u8(COVARIANCE_TYPE_APPROXIMATED);
    true
}

/// A planar rigid transform: yaw, then translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Transform2 {
    fn of(p: &PlanarPose) -> Transform2 {
        Transform2 {
            x: p.x,
            y: p.y,
            yaw: yaw_of(p.theta),
        }
    }
}

/// `map` -> `odom`: the transform that takes the local pose onto the global one (map_T_base * inverse(odom_T_base)).
pub fn map_to_odom(global: &PlanarPose, local: &PlanarPose) -> Transform2 {
    let (g, l) = (Transform2::of(global), Transform2::of(local));
    let yaw = g.yaw - l.yaw;
    let (s, c) = yaw.sin_cos();
    Transform2 {
        x: g.x - (c * l.x - s * l.y),
        y: g.y - (s * l.x + c * l.y),
        yaw,
    }
}

fn transform_stamped(w: &mut CdrWriter, stamp: Stamp, parent: &str, child: &str, t: Transform2) {
    header(w, stamp, parent);
    w.string(child);
    w.f64_array(&[t.x, t.y, 0.0]).f64_array(&quaternion(t.yaw));
}

/// `tf2_msgs/msg/TFMessage`: `map` -> `odom` once there is a global pose, and `odom` -> `base_link`.
pub fn tf(w: &mut CdrWriter, snapshot: &PoseSnapshot, stamp: Stamp) {
    let p = &snapshot.pose;
    w.sequence_length(if p.global.is_some() { 2 } else { 1 });
    if let Some(global) = &p.global {
        transform_stamped(w, stamp, MAP_FRAME, ODOM_FRAME, map_to_odom(&global.pose, &p.local));
    }
    transform_stamped(w, stamp, ODOM_FRAME, BASE_FRAME, Transform2::of(&p.local));
}

/// `diagnostic_msgs/msg/DiagnosticStatus` levels.
pub const LEVEL_OK: u8 = 0;
pub const LEVEL_WARN: u8 = 1;
pub const LEVEL_ERROR: u8 = 2;

/// The word the socket uses for a state (`connected`, `lost`, ...: its serde name).
pub fn state_word(state: DeviceState) -> &'static str {
    match state {
        DeviceState::Disabled => "disabled",
        DeviceState::Absent => "absent",
        DeviceState::Connecting => "connecting",
        DeviceState::Connected => "connected",
        DeviceState::Lost => "lost",
    }
}

/// The word the socket uses for a pose source (its serde name).
pub fn source_word(source: PoseSource) -> &'static str {
    match source {
        PoseSource::Gps => "gps",
        PoseSource::DeadReckoning => "dead_reckoning",
    }
}

/// The word the socket uses for a heading source (its serde name).
pub fn heading_source_word(source: HeadingSource) -> &'static str {
    match source {
        HeadingSource::Gyro => "gyro",
        HeadingSource::GyroBiasPending => "gyro_bias_pending",
        HeadingSource::Odometry => "odometry",
    }
}

/// A device's diagnostic level: delivering or not configured is OK, not yet delivering a warning, lost an error.
pub fn device_level(state: DeviceState) -> u8 {
    match state {
        DeviceState::Connected | DeviceState::Disabled => LEVEL_OK,
        DeviceState::Absent | DeviceState::Connecting => LEVEL_WARN,
        DeviceState::Lost => LEVEL_ERROR,
    }
}

/// One `diagnostic_msgs/msg/KeyValue`.
fn key_value(w: &mut CdrWriter, key: &str, value: std::fmt::Arguments) {
    w.string(key).string_fmt(value);
}

/// `diagnostic_msgs/msg/DiagnosticArray`: one status per device (`locd: robot`, ...) and one for the estimator. The
/// devices are taken one at a time (`devices` may hand out borrows of their watch channels, each held only while
/// its status is written).
pub fn diagnostics<D: std::ops::Deref<Target = DeviceStatus>>(
    w: &mut CdrWriter,
    devices: impl ExactSizeIterator<Item = D>,
    snapshot: &PoseSnapshot,
    stamp: Stamp,
) {
    header(w, stamp, "");
    w.sequence_length(devices.len() + 1);
    for d in devices {
        let state = state_word(d.state);
        w.u8(device_level(d.state))
            .string_fmt(format_args!("locd: {}", d.device));
        match &d.message {
            Some(m) => w.string_fmt(format_args!("{state}: {m}")),
            None => w.string(state),
        };
        w.string(&d.path).sequence_length(6 + d.identity.len());
        key_value(w, "state", format_args!("{state}"));
        key_value(w, "frames", format_args!("{}", d.frames));
        key_value(w, "rejects", format_args!("{}", d.rejects));
        key_value(w, "lost", format_args!("{}", d.lost));
        key_value(w, "reconnects", format_args!("{}", d.reconnects));
        key_value(w, "rate_hz", format_args!("{:.2}", d.rate_hz));
        for (key, value) in &d.identity {
            w.string(key).string(value);
        }
    }
    let p = &snapshot.pose;
    let source = source_word(p.source);
    let degraded = crate::protocol::reply::is_degraded(&snapshot.devices);
    w.u8(if degraded { LEVEL_WARN } else { LEVEL_OK })
        .string("locd: estimator")
        .string_fmt(format_args!("global pose from {source}"))
        .string("")
        .sequence_length(4);
    w.string("source").string(source);
    w.string("heading_source").string(heading_source_word(p.heading_source));
    key_value(w, "distance_m", format_args!("{:.3}", p.distance));
    key_value(w, "degraded", format_args!("{degraded}"));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device_kind::DeviceKind;
    use crate::pose::{GlobalPose, Pose};
    use std::collections::BTreeMap;
    use std::f64::consts::FRAC_PI_2;

    /// A message written by `write` into a new writer.
    fn message(write: impl FnOnce(&mut CdrWriter)) -> Vec<u8> {
        let mut w = CdrWriter::new();
        write(&mut w);
        w.finish()
    }

    /// A message that `write` may decline to write (then it must have written nothing).
    fn optional(write: impl FnOnce(&mut CdrWriter) -> bool) -> Option<Vec<u8>> {
        let mut w = CdrWriter::new();
        let written = write(&mut w);
        let bytes = w.finish();
        if !written {
            assert_eq!(bytes, [0, 1, 0, 0], "declined, yet wrote");
        }
        written.then_some(bytes)
    }

    /// Reads back what [`CdrWriter`] wrote, by the same alignment rules, for the tests.
    struct Reader<'a> {
        bytes: &'a [u8],
        at: usize,
    }

    impl<'a> Reader<'a> {
        fn new(bytes: &'a [u8]) -> Reader<'a> {
            assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
            Reader { bytes, at: 4 }
        }
        fn take(&mut self, n: usize) -> &'a [u8] {
            let body = self.at - 4;
            self.at += (n - body % n) % n;
            let out = &self.bytes[self.at..self.at + n];
            self.at += n;
            out
        }
        fn f64(&mut self) -> f64 {
            f64::from_le_bytes(self.take(8).try_into().unwrap())
        }
        fn u32(&mut self) -> u32 {
            u32::from_le_bytes(self.take(4).try_into().unwrap())
        }
        fn string(&mut self) -> String {
            let len = self.u32() as usize;
            let s = &self.bytes[self.at..self.at + len - 1];
            self.at += len;
            String::from_utf8(s.to_vec()).unwrap()
        }
        fn header(&mut self) -> (u32, u32, String) {
            (self.u32(), self.u32(), self.string())
        }
        fn done(&self) {
            assert_eq!(self.at, self.bytes.len());
        }
    }

    fn snapshot(global: bool) -> PoseSnapshot {
        let cov = [0.04, 0.01, 0.002, 0.01, 0.09, 0.003, 0.002, 0.003, 0.0025];
        let pose = Pose {
            t: 12.0,
            local: PlanarPose {
                x: 3.0,
                y: 4.0,
                theta: 0.25,
                cov,
            },
            global: global.then_some(GlobalPose {
                pose: PlanarPose {
                    x: 13.0,
                    y: -6.0,
                    theta: 0.75,
                    cov,
                },
                lat: 34.02,
                lon: -118.28,
                height: Some(71.5),
            }),
            source: PoseSource::Gps,
            speed: 0.6,
            yaw_rate: -0.1,
            ..Pose::default()
        };
        PoseSnapshot::new(4, pose, BTreeMap::new(), None, None)
    }

    const STAMP: Stamp = Stamp {
        sec: 1_766_000_000,
        nanosec: 123_456_789,
    };

    #[test]
    fn odometry_is_the_local_pose_in_odom_with_its_covariance_and_twist() {
        let bytes = message(|w| odometry(w, &snapshot(false), STAMP));
        let mut r = Reader::new(&bytes);
        assert_eq!(r.header(), (1_766_000_000, 123_456_789, "odom".into()));
        assert_eq!(r.string(), "base_link");
        assert_eq!([r.f64(), r.f64(), r.f64()], [3.0, 4.0, 0.0]);
        let q = [r.f64(), r.f64(), r.f64(), r.f64()];
        assert!((2.0 * q[2].atan2(q[3]) - (0.25 + FRAC_PI_2)).abs() < 1e-12, "{q:?}");
        let cov: Vec<f64> = (0..36).map(|_| r.f64()).collect();
        assert_eq!(
            (cov[0], cov[1], cov[5], cov[6], cov[7], cov[35]),
            (0.04, 0.01, 0.002, 0.01, 0.09, 0.0025)
        );
        assert_eq!((cov[30], cov[31], cov[14], cov[21]), (0.002, 0.003, 0.0, 0.0));
        assert_eq!(
            [r.f64(), r.f64(), r.f64(), r.f64(), r.f64(), r.f64()],
            [0.6, 0.0, 0.0, 0.0, 0.0, -0.1]
        );
        (0..36).for_each(|_| assert_eq!(r.f64(), 0.0));
        r.done();
    }

    #[test]
    fn the_global_messages_wait_for_a_global_pose() {
        let s = snapshot(false);
        assert!(optional(|w| global_pose(w, &s, STAMP)).is_none());
        assert!(optional(|w| nav_sat_fix(w, &s, STAMP)).is_none());
        let bytes = message(|w| tf(w, &s, STAMP));
        let mut r = Reader::new(&bytes);
        assert_eq!(r.u32(), 1);
        assert_eq!(r.header().2, "odom");
        assert_eq!(r.string(), "base_link");

        let s = snapshot(true);
        let bytes = optional(|w| nav_sat_fix(w, &s, STAMP)).unwrap();
        let mut r = Reader::new(&bytes);
        assert_eq!(r.header().2, "map");
        assert_eq!(r.take(1), &[0]);
        assert_eq!(r.take(2), &[1, 0]);
        assert_eq!([r.f64(), r.f64(), r.f64()], [34.02, -118.28, 71.5]);
        let cov: Vec<f64> = (0..9).map(|_| r.f64()).collect();
        // The height's variance is not estimated: it is the larger horizontal one.
        assert_eq!([cov[0], cov[1], cov[4], cov[8]], [0.04, 0.01, 0.09, 0.09]);
        assert_eq!(r.take(1), &[COVARIANCE_TYPE_APPROXIMATED]);
        r.done();
    }

    #[test]
    fn map_to_odom_composed_with_the_local_pose_is_the_global_pose() {
        let s = snapshot(true);
        let (g, l) = (&s.pose.global.unwrap().pose, &s.pose.local);
        let t = map_to_odom(g, l);
        let (sn, cs) = t.yaw.sin_cos();
        let local_yaw = yaw_of(l.theta);
        let x = t.x + cs * l.x - sn * l.y;
        let y = t.y + sn * l.x + cs * l.y;
        assert!((x - g.x).abs() < 1e-12 && (y - g.y).abs() < 1e-12, "{x} {y}");
        assert!((t.yaw + local_yaw - yaw_of(g.theta)).abs() < 1e-12);
        let bytes = message(|w| tf(w, &s, STAMP));
        let mut r = Reader::new(&bytes);
        assert_eq!(r.u32(), 2);
        assert_eq!((r.header().2, r.string()), ("map".into(), "odom".into()));
        assert_eq!([r.f64(), r.f64()], [t.x, t.y]);
    }

    #[test]
    fn diagnostics_name_each_device_with_its_level_and_counters() {
        let mut robot = DeviceStatus::new(DeviceKind::Robot, "/dev/ttyS0");
        robot.state = DeviceState::Connected;
        robot.frames = 120;
        robot.rejects = 3;
        let mut gps = DeviceStatus::new(DeviceKind::Gps, "/dev/ttyUSB1");
        gps.state = DeviceState::Lost;
        gps.message = Some("silent for 2 s".into());
        gps.rate_hz = 9.996;
        gps.identity.insert("receiver".into(), "OEM4".into());
        let mut s = snapshot(true);
        s.pose.distance = 12.3456;
        s.devices.insert(DeviceKind::Gps, DeviceState::Lost);
        let bytes = message(|w| diagnostics(w, [robot, gps].iter(), &s, STAMP));
        let mut r = Reader::new(&bytes);
        assert_eq!(r.header(), (1_766_000_000, 123_456_789, String::new()));
        assert_eq!(r.u32(), 3);
        let pairs =
            |r: &mut Reader| -> Vec<(String, String)> { (0..r.u32()).map(|_| (r.string(), r.string())).collect() };
        let owned = |pairs: &[(&str, &str)]| -> Vec<(String, String)> {
            pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
        };
        assert_eq!(r.take(1), &[LEVEL_OK]);
        assert_eq!(
            (r.string(), r.string(), r.string()),
            ("locd: robot".into(), "connected".into(), "/dev/ttyS0".into())
        );
        assert_eq!(
            pairs(&mut r),
            owned(&[
                ("state", "connected"),
                ("frames", "120"),
                ("rejects", "3"),
                ("lost", "0"),
                ("reconnects", "0"),
                ("rate_hz", "0.00")
            ])
        );
        assert_eq!(r.take(1), &[LEVEL_ERROR]);
        assert_eq!(
            (r.string(), r.string(), r.string()),
            ("locd: gps".into(), "lost: silent for 2 s".into(), "/dev/ttyUSB1".into())
        );
        let values = pairs(&mut r);
        assert_eq!(values[0], ("state".into(), "lost".into()));
        assert_eq!(values[5..], owned(&[("rate_hz", "10.00"), ("receiver", "OEM4")]));
        assert_eq!(r.take(1), &[LEVEL_WARN]);
        assert_eq!(
            (r.string(), r.string(), r.string()),
            ("locd: estimator".into(), "global pose from gps".into(), String::new())
        );
        assert_eq!(
            pairs(&mut r),
            owned(&[
                ("source", "gps"),
                ("heading_source", "odometry"),
                ("distance_m", "12.346"),
                ("degraded", "true")
            ])
        );
        r.done();
    }

    #[test]
    fn the_words_are_the_sockets_own() {
        let serde_word = |v: serde_json::Value| v.as_str().unwrap().to_string();
        for state in [
            DeviceState::Disabled,
            DeviceState::Absent,
            DeviceState::Connecting,
            DeviceState::Connected,
            DeviceState::Lost,
        ] {
            assert_eq!(state_word(state), serde_word(serde_json::to_value(state).unwrap()));
        }
        for source in [PoseSource::Gps, PoseSource::DeadReckoning] {
            assert_eq!(source_word(source), serde_word(serde_json::to_value(source).unwrap()));
        }
        for source in [
            HeadingSource::Gyro,
            HeadingSource::GyroBiasPending,
            HeadingSource::Odometry,
        ] {
            assert_eq!(
                heading_source_word(source),
                serde_word(serde_json::to_value(source).unwrap())
            );
        }
    }

    #[test]
    fn a_stamp_is_utc_seconds_and_nanoseconds() {
        let t = UNIX_EPOCH + std::time::Duration::new(1_766_000_000, 123_456_789);
        assert_eq!(Stamp::of(t), STAMP);
        assert_eq!(STAMP.as_nanos(), 1_766_000_000_123_456_789);
    }
}
