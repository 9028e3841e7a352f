//! The unit the fusion task publishes on the pose `watch` channel: one pose, serialized at most once for every
//! client.

use super::reply::{PoseReply, Reply};
use super::tpv::TpvReply;
use crate::devices::status::DeviceState;
use crate::devices::DeviceKind;
use crate::geodesy::Datum;
use crate::measurement::GpsFix;
use crate::pose::Pose;
use crate::wall_time::iso8601_utc;
use bytes::Bytes;
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};
use std::time::SystemTime;

/// The latest pose and its two wire forms. Shared as `Arc<PoseSnapshot>`. Each line is built by the first client
/// that sends it and then shared (`Bytes`, so handing it to a hundred clients copies no data); a form nobody
/// watches is never built, and a pose superseded before any client wanted it costs no serialization.
#[derive(Clone, Debug)]
pub struct PoseSnapshot {
    pub pose: Pose,
    /// Devices' states when the pose was published (the pose's health flags).
    pub devices: BTreeMap<DeviceKind, DeviceState>,
    /// Increases by one per published pose (0 is the initial, empty pose).
    pub seq: u64,
    /// The datum of the estimator's global frame, once there is one.
    pub datum: Option<Datum>,
    /// Poses so far that bear a gpsd TPV (see [`super::tpv_cadence`]): a gpsd stream sends this pose's TPV when the
    /// count differs from the one it last sent.
    pub tpv_due: u64,
    /// The newest receiver fix the estimator has taken in, and how many it has taken in so far.
    pub gps_fix: Option<Arc<GpsFix>>,
    pub gps_fixes: u64,
    /// The wall-clock instant of the pose, when there is one.
    pub wall: Option<SystemTime>,
    /// ISO 8601 UTC time of the pose, when the wall clock gave one.
    time: Option<String>,
    /// Track over ground for the TPV line, degrees.
    track: Option<f64>,
    pose_line: OnceLock<Bytes>,
    tpv_line: OnceLock<Bytes>,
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
        PoseSnapshot {
            pose,
            devices,
            seq,
            datum: None,
            tpv_due: 0,
            gps_fix: None,
            gps_fixes: 0,
            wall,
            time: wall.and_then(iso8601_utc),
            track,
            pose_line: OnceLock::new(),
            tpv_line: OnceLock::new(),
        }
    }

    /// The pose before any measurement: everything unknown, all devices as given.
    pub fn initial(devices: BTreeMap<DeviceKind, DeviceState>) -> Self {
        PoseSnapshot::new(0, Pose::default(), devices, None, None)
    }

    /// The POSE line.
    pub fn pose_line(&self) -> Bytes {
        self.pose_line
            .get_or_init(|| Reply::Pose(PoseReply::new(&self.pose, self.time.clone(), &self.devices)).to_line())
            .clone()
    }

    /// The gpsd TPV line.
    pub fn tpv_line(&self) -> Bytes {
        self.tpv_line
            .get_or_init(|| Reply::Tpv(TpvReply::new("locd", &self.pose, self.time.clone(), self.track)).to_line())
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_line_is_built_once_and_shared() {
        let pose = Pose {
            t: 12.5,
            ..Pose::default()
        };
        let snapshot = PoseSnapshot::new(3, pose, BTreeMap::new(), Some(SystemTime::UNIX_EPOCH), None);
        let first = snapshot.pose_line();
        let second = snapshot.pose_line();
        // The same allocation: the second client got the first one's bytes, not a new serialization.
        assert_eq!(first.as_ptr(), second.as_ptr());
        let text = std::str::from_utf8(&first).unwrap();
        assert!(
            text.starts_with(r#"{"class":"POSE""#) && text.ends_with("\r\n"),
            "{text}"
        );
        assert!(text.contains(r#""t":12.5"#), "{text}");
        let tpv = snapshot.tpv_line();
        assert_eq!(tpv.as_ptr(), snapshot.tpv_line().as_ptr());
        assert!(std::str::from_utf8(&tpv).unwrap().starts_with(r#"{"class":"TPV""#));
    }
}
