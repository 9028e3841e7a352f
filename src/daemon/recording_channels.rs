//! What the daemon writes to the recording's JSON channels (docs/recording.md), and the task that records device
//! status and navigation state.
//!
//! The fusion task queues every published pose (an `Arc`, no copy) and every stored mark; [`spawn_state_recorder`]
//! samples the device status and follows the navigation state. All of it is serialized by the recorder on the
//! blocking pool. The pose channel carries the very POSE line the socket streams, so a recording's poses and a
//! client's are the same bytes; the Foxglove channels carry the same pose in the shapes Foxglove's 3D and map
//! panels draw.

use crate::clock::Clock;
use crate::devices::status::DeviceStatus;
use crate::devices::DeviceKind;
use crate::measurement::Seconds;
use crate::navigation::NavStatus;
use crate::pose::{GLOBAL_FRAME, LOCAL_FRAME};
use crate::protocol::reply::{DeviceReport, MarkReport};
use crate::protocol::snapshot::PoseSnapshot;
use crate::recorder::json_channel::{JsonChannel, JsonMessage};
use crate::recorder::Recorder;
use serde::Serialize;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

pub static POSE: JsonChannel = JsonChannel {
    topic: "/locd/pose",
    schema_name: "locd.Pose",
    schema: include_str!("recording_channels/pose.schema.json"),
};

pub static LOCAL_POSE: JsonChannel = JsonChannel {
    topic: "/locd/pose/local",
    schema_name: "foxglove.PoseInFrame",
    schema: include_str!("recording_channels/pose_in_frame.schema.json"),
};

pub static GLOBAL_FIX: JsonChannel = JsonChannel {
    topic: "/locd/pose/global/fix",
    schema_name: "foxglove.LocationFix",
    schema: include_str!("recording_channels/location_fix.schema.json"),
};

const DEVICE_SCHEMA: &str = include_str!("recording_channels/device_status.schema.json");

pub static ROBOT_STATUS: JsonChannel = JsonChannel {
    topic: "/locd/status/robot",
    schema_name: "locd.DeviceStatus",
    schema: DEVICE_SCHEMA,
};

pub static GYRO_STATUS: JsonChannel = JsonChannel {
    topic: "/locd/status/gyro",
    schema_name: "locd.DeviceStatus",
    schema: DEVICE_SCHEMA,
};

pub static GPS_STATUS: JsonChannel = JsonChannel {
    topic: "/locd/status/gps",
    schema_name: "locd.DeviceStatus",
    schema: DEVICE_SCHEMA,
};

pub static NAVIGATION: JsonChannel = JsonChannel {
    topic: "/locd/navigation",
    schema_name: "locd.Navigation",
    schema: include_str!("recording_channels/navigation.schema.json"),
};

pub static MARKS: JsonChannel = JsonChannel {
    topic: "/locd/marks",
    schema_name: "locd.Mark",
    schema: include_str!("recording_channels/mark.schema.json"),
};

fn device_channel(device: DeviceKind) -> &'static JsonChannel {
    match device {
        DeviceKind::Robot => &ROBOT_STATUS,
        DeviceKind::Gyro => &GYRO_STATUS,
        DeviceKind::Gps => &GPS_STATUS,
    }
}

/// The POSE line of a published pose.
pub struct PoseMessage(pub Arc<PoseSnapshot>);

impl JsonMessage for PoseMessage {
    fn channel(&self) -> &'static JsonChannel {
        &POSE
    }

    fn t(&self) -> Seconds {
        self.0.pose.t
    }

    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        let line = self.0.pose_line();
        out.extend_from_slice(line.strip_suffix(b"\r\n").unwrap_or(&line));
        Ok(())
    }
}

#[derive(Serialize)]
struct Timestamp {
    sec: u64,
    nsec: u32,
}

impl Timestamp {
    fn of(t: Seconds) -> Timestamp {
        let d = Duration::try_from_secs_f64(t).unwrap_or_default();
        Timestamp {
            sec: d.as_secs(),
            nsec: d.subsec_nanos(),
        }
    }
}

#[derive(Serialize)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct FoxglovePose {
    position: Vector3,
    orientation: Quaternion,
}

#[derive(Serialize)]
struct PoseInFrame<'a> {
    timestamp: Timestamp,
    frame_id: &'a str,
    pose: FoxglovePose,
}

/// The local pose as `foxglove.PoseInFrame`: x forward, so the yaw about +z is theta + 90 degrees (theta is 0
/// facing +y).
pub struct LocalPoseMessage(pub Arc<PoseSnapshot>);

impl JsonMessage for LocalPoseMessage {
    fn channel(&self) -> &'static JsonChannel {
        &LOCAL_POSE
    }

    fn t(&self) -> Seconds {
        self.0.pose.t
    }

    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        let local = &self.0.pose.local;
        let half_yaw = (local.theta + std::f64::consts::FRAC_PI_2) / 2.0;
        let message = PoseInFrame {
            timestamp: Timestamp::of(self.0.pose.t),
            frame_id: LOCAL_FRAME,
            pose: FoxglovePose {
                position: Vector3 {
                    x: local.x,
                    y: local.y,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: half_yaw.sin(),
                    w: half_yaw.cos(),
                },
            },
        };
        serde_json::to_writer(out, &message)
    }
}

#[derive(Serialize)]
struct LocationFix<'a> {
    timestamp: Timestamp,
    frame_id: &'a str,
    latitude: f64,
    longitude: f64,
    altitude: f64,
    position_covariance: [f64; 9],
    position_covariance_type: u8,
}

/// `foxglove.LocationFix`'s "approximated" covariance: the up variance is not estimated.
const COVARIANCE_APPROXIMATED: u8 = 1;

/// The global pose as `foxglove.LocationFix`, its horizontal covariance turned from the datum's frame (+y at the
/// datum's bearing) to east-north.
pub struct GlobalFixMessage {
    snapshot: Arc<PoseSnapshot>,
}

impl GlobalFixMessage {
    /// `None` while the pose has no global part.
    pub fn new(snapshot: Arc<PoseSnapshot>) -> Option<GlobalFixMessage> {
        snapshot.pose.global.is_some().then_some(GlobalFixMessage { snapshot })
    }
}

impl JsonMessage for GlobalFixMessage {
    fn channel(&self) -> &'static JsonChannel {
        &GLOBAL_FIX
    }

    fn t(&self) -> Seconds {
        self.snapshot.pose.t
    }

    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        let global = self.snapshot.pose.global.as_ref().expect("checked in new");
        let bearing = self.snapshot.datum.map_or(0.0, |d| d.y_axis_bearing_deg);
        let message = LocationFix {
            timestamp: Timestamp::of(self.snapshot.pose.t),
            frame_id: GLOBAL_FRAME,
            latitude: global.lat,
            longitude: global.lon,
            altitude: global.height.unwrap_or(0.0),
            position_covariance: crate::geodesy::east_north_covariance(&global.pose.cov, bearing),
            position_covariance_type: COVARIANCE_APPROXIMATED,
        };
        serde_json::to_writer(out, &message)
    }
}

/// A JSON value for a channel at a time: device status, navigation state, marks.
pub struct StateMessage<T> {
    channel: &'static JsonChannel,
    t: Seconds,
    value: T,
}

impl<T: Serialize + Send + 'static> JsonMessage for StateMessage<T> {
    fn channel(&self) -> &'static JsonChannel {
        self.channel
    }

    fn t(&self) -> Seconds {
        self.t
    }

    fn write_json(&self, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        serde_json::to_writer(out, &self.value)
    }
}

/// Queues a published pose for the pose channel and the Foxglove channels.
pub fn record_pose(recorder: &Recorder, snapshot: &Arc<PoseSnapshot>) {
    recorder.record_json(PoseMessage(snapshot.clone()));
    recorder.record_json(LocalPoseMessage(snapshot.clone()));
    if let Some(fix) = GlobalFixMessage::new(snapshot.clone()) {
        recorder.record_json(fix);
    }
}

/// Queues a stored mark (`t`: daemon time it was stored).
pub fn record_mark(recorder: &Recorder, t: Seconds, mark: MarkReport) {
    recorder.record_json(StateMessage {
        channel: &MARKS,
        t,
        value: mark,
    });
}

/// How often device status is looked at; a change of state is recorded at the next look.
const STATUS_LOOK: Duration = Duration::from_millis(100);
/// Device status whose state has not changed is recorded at most this often.
const STATUS_EVERY: Duration = Duration::from_secs(1);

/// Records each device's status (at once when its state changes, otherwise at most every [`STATUS_EVERY`] when
/// anything in it changed) and every change of the navigation state, until `cancel`.
pub fn spawn_state_recorder(
    recorder: Recorder,
    devices: Vec<watch::Receiver<DeviceStatus>>,
    navigation: Option<watch::Receiver<NavStatus>>,
    clock: Clock,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) {
    tracker.spawn(async move {
        let mut last: Vec<Option<(DeviceReport, tokio::time::Instant)>> = vec![None; devices.len()];
        let mut look = tokio::time::interval(STATUS_LOOK);
        let mut navigation = navigation;
        if let Some(nav) = &mut navigation {
            nav.mark_changed();
        }
        loop {
            tokio::select! {
                _ = cancel.cancelled() => break,
                _ = look.tick() => {
                    for (device, last) in devices.iter().zip(&mut last) {
                        let report = DeviceReport::from(&*device.borrow());
                        let due = match last {
                            None => true,
                            Some((was, at)) => {
                                was.state != report.state || (*was != report && at.elapsed() >= STATUS_EVERY)
                            }
                        };
                        if due {
                            recorder.record_json(StateMessage {
                                channel: device_channel(report.device),
                                t: clock.now(),
                                value: report.clone(),
                            });
                            *last = Some((report, tokio::time::Instant::now()));
                        }
                    }
                }
                changed = changed(&mut navigation) => {
                    if changed.is_err() {
                        navigation = None;
                        continue;
                    }
                    let status = navigation.as_mut().expect("changed only with a receiver").borrow_and_update().clone();
                    recorder.record_json(StateMessage {
                        channel: &NAVIGATION,
                        t: clock.now(),
                        value: status,
                    });
                }
            }
        }
    });
}

async fn changed<T>(rx: &mut Option<watch::Receiver<T>>) -> Result<(), watch::error::RecvError> {
    match rx {
        Some(rx) => rx.changed().await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_local_pose_faces_forward_along_x_for_foxglove() {
        let snapshot = Arc::new(PoseSnapshot::initial(Default::default()));
        let mut out = Vec::new();
        LocalPoseMessage(snapshot).write_json(&mut out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        // theta 0 faces +y: a quarter turn from +x.
        let q = &v["pose"]["orientation"];
        let half = std::f64::consts::FRAC_PI_4;
        assert!((q["z"].as_f64().unwrap() - half.sin()).abs() < 1e-12, "{v}");
        assert!((q["w"].as_f64().unwrap() - half.cos()).abs() < 1e-12, "{v}");
        assert_eq!(v["frame_id"], LOCAL_FRAME);
    }

    #[test]
    fn schemas_are_json_with_the_channels_names() {
        for channel in [&POSE, &LOCAL_POSE, &GLOBAL_FIX, &ROBOT_STATUS, &NAVIGATION, &MARKS] {
            let schema: serde_json::Value = serde_json::from_str(channel.schema).unwrap();
            assert_eq!(schema["title"], channel.schema_name, "{}", channel.topic);
        }
    }
}
