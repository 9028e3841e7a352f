//! The unit the fusion task publishes on the pose `watch` channel: one pose, serialized once for every client.

use super::reply::{PoseReply, Reply};
use super::tpv::TpvReply;
use super::wall_time::iso8601_utc;
use crate::devices::status::DeviceState;
use crate::devices::DeviceKind;
use crate::pose::Pose;
use bytes::Bytes;
use std::collections::BTreeMap;
use std::time::SystemTime;

/// The latest pose and its two wire forms. Shared as `Arc<PoseSnapshot>`; the lines are `Bytes`, so handing one to
/// a hundred clients copies no data.
#[derive(Clone, Debug)]
pub struct PoseSnapshot {
    pub pose: Pose,
    /// Devices' states when the pose was published (the pose's health flags).
    pub devices: BTreeMap<DeviceKind, DeviceState>,
    /// Increases by one per published pose (0 is the initial, empty pose).
    pub seq: u64,
    /// The POSE line.
    pub pose_line: Bytes,
    /// The gpsd TPV line.
    pub tpv_line: Bytes,
}

impl PoseSnapshot {
    /// `wall` is the wall-clock instant of `pose.t`; `track` the track over ground (see [`super::tpv`]).
    pub fn new(
        seq: u64,
        pose: Pose,
        devices: BTreeMap<DeviceKind, DeviceState>,
        wall: Option<SystemTime>,
        track: Option<f64>,
    ) -> Self {
        let time = wall.and_then(iso8601_utc);
        let pose_line = Reply::Pose(PoseReply::new(&pose, time.clone(), &devices)).to_line();
        let tpv_line = Reply::Tpv(TpvReply::new("locd", &pose, time, track)).to_line();
        PoseSnapshot {
            pose,
            devices,
            seq,
            pose_line,
            tpv_line,
        }
    }

    /// The pose before any measurement: everything unknown, all devices as given.
    pub fn initial(devices: BTreeMap<DeviceKind, DeviceState>) -> Self {
        PoseSnapshot::new(0, Pose::default(), devices, None, None)
    }
}
