//! Every object the server sends. Serialized with `#[serde(tag = "class")]`, so each line names its class first.
//!
//! Every optional or float field is an `Option` skipped when `None`, and floats pass through [`finite`], so no reply
//! can contain `null` (gpsd's rule, which its clients rely on).

use super::{finite, GPSD_PROTO_MAJOR, GPSD_PROTO_MINOR, PROTO_MAJOR, PROTO_MINOR};
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::DeviceKind;
use crate::landmarks::Landmark;
use crate::pose::{FixAge, GlobalPose, HeadingSource, PlanarPose, Pose, PoseSource};
use crate::recorder::RecordingStatus;
use bytes::Bytes;
use serde::Serialize;
use std::collections::BTreeMap;

/// One line from the server. Built once per line and serialized at once, so variant sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "class", rename_all = "UPPERCASE")]
pub enum Reply {
    Version(VersionReply),
    Pose(PoseReply),
    Watch(WatchReply),
    Status(StatusReply),
    Devices(DevicesReply),
    Mark(MarkReply),
    Marks(MarksReply),
    Tpv(super::tpv::TpvReply),
    /// `?NAV;`, a motion request's answer, and the navigator's status while watching
    Nav(super::nav::NavReply),
    /// A navigation event while watching (class NAV, with an `event` key)
    #[serde(rename = "NAV")]
    NavEvent(super::nav::NavEventReply),
    Error(ErrorReply),
}

impl Reply {
    /// The reply as one wire line, JSON then CR LF.
    pub fn to_line(&self) -> Bytes {
        match serde_json::to_vec(self) {
            Ok(mut line) => {
                line.extend_from_slice(b"\r\n");
                Bytes::from(line)
            }
            // Only maps with non-string keys can fail to serialize, and no reply has one; still, never panic.
            Err(e) => Reply::error(format!("internal error serializing a reply: {e}")).to_line_unchecked(),
        }
    }

    fn to_line_unchecked(&self) -> Bytes {
        let mut line =
            serde_json::to_vec(self).unwrap_or_else(|_| br#"{"class":"ERROR","message":"internal"}"#.to_vec());
        line.extend_from_slice(b"\r\n");
        Bytes::from(line)
    }

    pub fn error(message: impl Into<String>) -> Reply {
        Reply::Error(ErrorReply {
            message: message.into(),
        })
    }

    /// locd's VERSION, on the Unix socket.
    pub fn version() -> Reply {
        Reply::Version(VersionReply {
            release: env!("CARGO_PKG_VERSION").to_string(),
            rev: None,
            proto_major: PROTO_MAJOR,
            proto_minor: PROTO_MINOR,
        })
    }

    /// The VERSION of the gpsd-compatible listener: gpsd's protocol version, `release` the gpsd release whose
    /// protocol it speaks (cgps compares it with its own), and `rev`, gpsd's free-form revision, naming locd.
    pub fn gpsd_version(release: &str) -> Reply {
        Reply::Version(VersionReply {
            release: release.to_string(),
            rev: Some(concat!("locd ", env!("CARGO_PKG_VERSION")).to_string()),
            proto_major: GPSD_PROTO_MAJOR,
            proto_minor: GPSD_PROTO_MINOR,
        })
    }
}

/// Sent once on connect.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VersionReply {
    /// locd's version; on the gpsd-compatible listener, the gpsd release it follows.
    pub release: String,
    /// On the gpsd-compatible listener: locd and its version.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rev: Option<String>,
    pub proto_major: u32,
    pub proto_minor: u32,
}

/// A request failed; the connection stays up unless the message says otherwise.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorReply {
    pub message: String,
}

/// A planar pose in the local metric frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanarReport {
    /// metres
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x: Option<f64>,
    /// metres
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y: Option<f64>,
    /// radians, counter-clockwise, 0 facing the local +y axis
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta: Option<f64>,
    /// Row-major 3x3 covariance of (x m, y m, theta rad); absent if any entry is not finite.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cov: Option<[f64; 9]>,
}

impl From<&PlanarPose> for PlanarReport {
    fn from(p: &PlanarPose) -> Self {
        PlanarReport {
            x: finite(p.x),
            y: finite(p.y),
            theta: finite(p.theta),
            cov: p.cov.iter().all(|c| c.is_finite()).then_some(p.cov),
        }
    }
}

/// The GPS-anchored pose in both frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GlobalReport {
    #[serde(flatten)]
    pub local: PlanarReport,
    /// WGS-84 degrees
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lat: Option<f64>,
    /// WGS-84 degrees
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lon: Option<f64>,
    /// metres above the WGS-84 ellipsoid
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<f64>,
}

impl From<&GlobalPose> for GlobalReport {
    fn from(g: &GlobalPose) -> Self {
        GlobalReport {
            local: PlanarReport::from(&g.pose),
            lat: finite(g.lat),
            lon: finite(g.lon),
            height: g.height.and_then(finite),
        }
    }
}

/// Time and distance since the last good GPS fix.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FixAgeReport {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metres: Option<f64>,
}

impl From<&FixAge> for FixAgeReport {
    fn from(a: &FixAge) -> Self {
        FixAgeReport {
            seconds: finite(a.seconds),
            metres: finite(a.metres),
        }
    }
}

/// The latest pose (`?POSE;` and the WATCH stream).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseReply {
    /// Daemon monotonic time of the newest measurement in the pose, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// The same instant on the UTC wall clock, ISO 8601.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// Dead reckoning only: smooth, never jumps, drifts.
    pub local: PlanarReport,
    /// Anchored to GPS; absent until a datum exists.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub global: Option<GlobalReport>,
    pub source: PoseSource,
    pub heading_source: HeadingSource,
    /// Absent if there never was a good fix.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub since_good_fix: Option<FixAgeReport>,
    /// Forward speed, m/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// Yaw rate, rad/s, counter-clockwise positive.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw_rate: Option<f64>,
    /// Metres travelled since start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    /// State of each device of this run.
    pub devices: BTreeMap<DeviceKind, DeviceState>,
    /// True while any configured device is not delivering (absent, connecting or lost).
    pub degraded: bool,
}

impl PoseReply {
    /// `time` is the wall-clock rendering of `pose.t`, computed by the caller (the protocol reads no clock).
    pub fn new(pose: &Pose, time: Option<String>, devices: &BTreeMap<DeviceKind, DeviceState>) -> Self {
        PoseReply {
            t: finite(pose.t),
            time,
            local: PlanarReport::from(&pose.local),
            global: pose.global.as_ref().map(GlobalReport::from),
            source: pose.source,
            heading_source: pose.heading_source,
            since_good_fix: pose.since_good_fix.as_ref().map(FixAgeReport::from),
            speed: finite(pose.speed),
            yaw_rate: finite(pose.yaw_rate),
            distance: finite(pose.distance),
            devices: devices.clone(),
            degraded: is_degraded(devices),
        }
    }
}

/// True while any configured device is not connected.
pub fn is_degraded(devices: &BTreeMap<DeviceKind, DeviceState>) -> bool {
    devices
        .values()
        .any(|s| !matches!(s, DeviceState::Disabled | DeviceState::Connected))
}

/// The client's watch state after a `?WATCH`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WatchReply {
    pub enable: bool,
    /// POSE objects streamed.
    pub pose: bool,
    /// gpsd TPV objects streamed.
    pub json: bool,
    /// NAV status and events streamed.
    pub nav: bool,
    /// At most this many objects per second; absent means every update.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// Which poses bear a TPV (present while TPVs are streamed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tpv: Option<crate::protocol::request::TpvEvery>,
}

/// One device in `?STATUS;`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceReport {
    pub device: DeviceKind,
    #[serde(skip_serializing_if = "String::is_empty")]
    pub path: String,
    pub state: DeviceState,
    /// What the device said it is (robot name and model, board id, receiver type).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub identity: BTreeMap<String, String>,
    pub frames: u64,
    pub rejects: u64,
    pub lost: u64,
    pub reconnects: u64,
    /// Daemon time of the last accepted frame, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_frame: Option<f64>,
    /// Hz, over the last few seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

impl From<&DeviceStatus> for DeviceReport {
    fn from(s: &DeviceStatus) -> Self {
        DeviceReport {
            device: s.device,
            path: s.path.clone(),
            state: s.state,
            identity: s.identity.clone(),
            frames: s.frames,
            rejects: s.rejects,
            lost: s.lost,
            reconnects: s.reconnects,
            last_frame: s.last_frame.and_then(finite),
            rate_hz: finite(s.rate_hz),
            message: s.message.clone(),
        }
    }
}

/// What the estimator reports about itself in `?STATUS;`.
#[derive(Clone, Debug, PartialEq, Serialize, Default)]
pub struct EstimatorReport {
    pub source: PoseSource,
    pub heading_source: HeadingSource,
    /// Current gyro bias estimate, deg/s; absent while unknown.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gyro_bias: Option<f64>,
    /// GPS state as the estimator sees it (for example `good`, `degraded`, `lost`, `none`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gps: Option<String>,
    /// Metres travelled since start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub since_good_fix: Option<FixAgeReport>,
    /// Measurements handled since start.
    pub measurements: u64,
    /// Anything else the estimator reports, by name (numbers and words).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub details: BTreeMap<String, serde_json::Value>,
}

/// `?STATUS;`: every device and the estimator.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatusReply {
    pub devices: Vec<DeviceReport>,
    pub estimator: EstimatorReport,
    /// Clients connected right now, this one included.
    pub clients: u64,
    /// Clients cut off since the start for falling behind, a write time-out or a request flood.
    pub clients_dropped: u64,
    /// `?MARK`s refused since the start for exceeding `[server] max_marks_per_second`.
    pub marks_refused: u64,
    /// Seconds since the daemon started.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub uptime: Option<f64>,
    /// `locd run --record`: recording, failed (with why) or off; the file and the bytes written.
    pub recording: RecordingStatus,
}

/// One entry of `?DEVICES;`, shaped like gpsd's DEVICE object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceSummary {
    pub class: &'static str,
    pub device: DeviceKind,
    #[serde(skip_serializing_if = "String::is_empty")]
    pub path: String,
    pub state: DeviceState,
    /// gpsd's meaning: the device is open and delivering.
    pub activated: bool,
}

impl From<&DeviceStatus> for DeviceSummary {
    fn from(s: &DeviceStatus) -> Self {
        DeviceSummary {
            class: "DEVICE",
            device: s.device,
            path: s.path.clone(),
            state: s.state,
            activated: s.state == DeviceState::Connected,
        }
    }
}

/// `?DEVICES;`
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DevicesReply {
    pub devices: Vec<DeviceSummary>,
}

/// A landmark: the pose at the moment it was marked, in both representations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MarkReport {
    pub label: String,
    /// Daemon time of the pose that was marked, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// Wall-clock time of the mark, ISO 8601 UTC (known for marks made in this run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// The dead-reckoned pose in the local frame.
    pub local: PlanarReport,
    /// The GPS-anchored pose (local coordinates and WGS-84), when a datum existed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub global: Option<GlobalReport>,
    /// Where the global position came from when it was marked.
    pub source: PoseSource,
}

impl From<&Landmark> for MarkReport {
    fn from(m: &Landmark) -> Self {
        MarkReport {
            label: m.label.clone(),
            t: finite(m.t),
            time: m.time.clone(),
            local: PlanarReport::from(&m.local),
            global: m.global.as_ref().map(GlobalReport::from),
            source: m.source,
        }
    }
}

/// `?MARK={...}`: the mark just stored.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MarkReply {
    pub mark: MarkReport,
}

/// `?MARKS;`: every stored mark, oldest first.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MarksReply {
    pub marks: Vec<MarkReport>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::GlobalPose;

    fn poisoned_pose() -> Pose {
        Pose {
            t: f64::NAN,
            local: PlanarPose {
                x: f64::INFINITY,
                y: 2.0,
                theta: f64::NAN,
                cov: [f64::NAN; 9],
            },
            global: Some(GlobalPose {
                pose: PlanarPose::default(),
                lat: f64::NAN,
                lon: 10.0,
                height: Some(f64::NEG_INFINITY),
            }),
            since_good_fix: Some(FixAge {
                seconds: f64::NAN,
                metres: 3.0,
            }),
            speed: f64::NAN,
            ..Pose::default()
        }
    }

    #[test]
    fn non_finite_numbers_are_absent_never_null() {
        let devices = BTreeMap::from([(DeviceKind::Robot, DeviceState::Connected)]);
        let line = Reply::Pose(PoseReply::new(&poisoned_pose(), None, &devices)).to_line();
        let text = std::str::from_utf8(&line).unwrap();
        assert!(!text.contains("null"), "{text}");
        let v: serde_json::Value = serde_json::from_str(text.trim_end()).unwrap();
        assert_eq!(v["class"], "POSE");
        assert_eq!(v["local"]["y"], 2.0);
        assert!(v["local"].get("x").is_none());
        assert!(v["local"].get("cov").is_none());
        assert!(v.get("t").is_none());
        assert_eq!(v["global"]["lon"], 10.0);
        assert!(v["global"].get("lat").is_none());
        assert!(v["global"].get("height").is_none());
        assert_eq!(v["since_good_fix"]["metres"], 3.0);
        assert_eq!(v["devices"]["robot"], "connected");
        assert_eq!(v["degraded"], false);
        assert!(text.ends_with("}\r\n"));
    }

    #[test]
    fn degraded_when_a_configured_device_is_not_connected() {
        let mut devices = BTreeMap::from([
            (DeviceKind::Robot, DeviceState::Connected),
            (DeviceKind::Gps, DeviceState::Disabled),
        ]);
        assert!(!is_degraded(&devices));
        devices.insert(DeviceKind::Gyro, DeviceState::Lost);
        assert!(is_degraded(&devices));
    }

    #[test]
    fn device_reports_skip_unknowns() {
        let mut s = DeviceStatus::new(DeviceKind::Gps, "/dev/ttyUSB1");
        s.rate_hz = f64::NAN;
        let line = Reply::Status(StatusReply {
            devices: vec![
                DeviceReport::from(&s),
                DeviceReport::from(&DeviceStatus::disabled(DeviceKind::Gyro)),
            ],
            estimator: EstimatorReport::default(),
            clients: 1,
            clients_dropped: 2,
            marks_refused: 3,
            uptime: Some(1.5),
            recording: RecordingStatus::default(),
        })
        .to_line();
        let text = std::str::from_utf8(&line).unwrap();
        assert!(!text.contains("null"), "{text}");
        let v: serde_json::Value = serde_json::from_str(text.trim_end()).unwrap();
        assert_eq!(v["class"], "STATUS");
        assert_eq!(v["devices"][0]["state"], "absent");
        assert_eq!(v["devices"][0]["path"], "/dev/ttyUSB1");
        assert!(v["devices"][1].get("path").is_none());
        assert_eq!(v["devices"][1]["state"], "disabled");
        assert_eq!(v["estimator"]["heading_source"], "odometry");
        assert_eq!(v["recording"]["state"], "off");
        assert_eq!(
            (v["clients_dropped"].as_u64(), v["marks_refused"].as_u64()),
            (Some(2), Some(3))
        );
    }

    #[test]
    fn version_and_error_shapes() {
        let v: serde_json::Value = serde_json::from_slice(&Reply::version().to_line()).unwrap();
        assert_eq!(v["class"], "VERSION");
        assert_eq!(v["proto_major"], PROTO_MAJOR);
        assert_eq!(v["release"], env!("CARGO_PKG_VERSION"));
        let e: serde_json::Value = serde_json::from_slice(&Reply::error("bad").to_line()).unwrap();
        assert_eq!(e, serde_json::json!({"class":"ERROR","message":"bad"}));
    }
}
