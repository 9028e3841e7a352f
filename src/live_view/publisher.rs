//! The live view's task: the Foxglove WebSocket server and what it publishes.
//!
//! It only reads: the pose `watch` channel (each snapshot it takes is published; a snapshot published while it is
//! busy is skipped, never queued), the devices' and the navigator's status channels, and once a second the marks
//! (a `?MARKS`-style query that is dropped, not waited for, when the fusion task's queue is full). Logging to a
//! channel without subscribers costs nothing; with subscribers the SDK queues per client and drops for a client that
//! falls behind. Nothing here can hold up the fusion task.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/pose/local` | `foxglove.PoseInFrame` | the dead-reckoned pose, frame `local`, every update |
//! | `/pose/global` | `foxglove.PoseInFrame` | the GPS-anchored pose, frame `global`, every update |
//! | `/pose/global/location` | `foxglove.LocationFix` | the same on the map, with its covariance |
//! | `/gps/fix` | `foxglove.LocationFix` | each receiver fix the estimator took in, with the receiver's sigma |
//! | `/track/local`, `/track/global` | `foxglove.PosesInFrame` | the path so far, a point per `track_spacing_m`, 1 Hz |
//! | `/marks` | `foxglove.SceneUpdate` | the landmarks, labelled, frame `local`, on change |
//! | `/navigation` | JSON (`locd.Navigation`) | the navigator's state, on change |
//! | `/devices` | JSON (`locd.Devices`) | each device's status (as `?STATUS;`), 1 Hz |

use super::messages::{self, GLOBAL_FRAME, LOCAL_FRAME};
use super::FoxgloveConfig;
use crate::devices::status::DeviceStatus;
use crate::navigation::NavStatus;
use crate::pose::PlanarPose;
use crate::protocol::reply::{DeviceReport, MarkReport};
use crate::protocol::snapshot::PoseSnapshot;
use crate::server::MarkQuery;
use foxglove::messages::{LocationFix, PoseInFrame, PosesInFrame, SceneUpdate};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::sync::{mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;

/// Why the live view did not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveViewError {
    #[error("foxglove live view on {addr}: {message}")]
    Start {
        addr: std::net::SocketAddr,
        message: String,
    },
    #[error("foxglove live view channel {topic}: {message}")]
    Channel { topic: &'static str, message: String },
}

/// What the live view reads.
pub struct LiveViewSources {
    pub pose: watch::Receiver<Arc<PoseSnapshot>>,
    pub devices: Vec<watch::Receiver<DeviceStatus>>,
    pub marks: mpsc::Sender<MarkQuery>,
    pub navigation: Option<watch::Receiver<NavStatus>>,
}

/// The running server and its channels.
pub struct LiveView {
    /// Binds the channels to the server: a channel whose context is gone is closed.
    _context: Arc<Context>,
    server: WebSocketServerHandle,
    config: FoxgloveConfig,
    local: Channel<PoseInFrame>,
    global: Channel<PoseInFrame>,
    location: Channel<LocationFix>,
    gps: Channel<LocationFix>,
    track_local: Channel<PosesInFrame>,
    track_global: Channel<PosesInFrame>,
    marks: Channel<SceneUpdate>,
    navigation: Arc<RawChannel>,
    devices: Arc<RawChannel>,
}

const NAVIGATION_SCHEMA: &str = r#"{"title":"locd navigation state (as ?NAV;)","type":"object",
"properties":{"state":{"type":"string"},"waypoint":{"type":"object"},"controller":{"type":"string"},
"avoidance":{"type":"string"},"command":{"type":"object","properties":{"v":{"type":"number"},"w":{"type":"number"}}}}}"#;
const DEVICES_SCHEMA: &str = r#"{"title":"locd devices (as ?STATUS;)","type":"object",
"properties":{"devices":{"type":"array","items":{"type":"object","properties":{"device":{"type":"string"},
"path":{"type":"string"},"state":{"type":"string"},"frames":{"type":"integer"},"rejects":{"type":"integer"},
"lost":{"type":"integer"},"reconnects":{"type":"integer"},"rate_hz":{"type":"number"}}}}}}"#;

impl LiveView {
    /// Binds the server (inside the tokio runtime) and advertises the channels.
    pub async fn start(config: &FoxgloveConfig) -> Result<LiveView, LiveViewError> {
        let ctx = Context::new();
        let addr = config.listen;
        let server = WebSocketServer::new()
            .name(concat!("locd ", env!("CARGO_PKG_VERSION")))
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .start()
            .await
            .map_err(|e| LiveViewError::Start {
                addr,
                message: e.to_string(),
            })?;
        let json = |topic: &'static str, name: &str, schema: &'static str| {
            ChannelBuilder::new(topic)
                .context(&ctx)
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema.as_bytes()))
                .build_raw()
                .map_err(|e| LiveViewError::Channel {
                    topic,
                    message: e.to_string(),
                })
        };
        Ok(LiveView {
            config: config.clone(),
            local: ChannelBuilder::new("/pose/local").context(&ctx).build(),
            global: ChannelBuilder::new("/pose/global").context(&ctx).build(),
            location: ChannelBuilder::new("/pose/global/location").context(&ctx).build(),
            gps: ChannelBuilder::new("/gps/fix").context(&ctx).build(),
            track_local: ChannelBuilder::new("/track/local").context(&ctx).build(),
            track_global: ChannelBuilder::new("/track/global").context(&ctx).build(),
            marks: ChannelBuilder::new("/marks").context(&ctx).build(),
            navigation: json("/navigation", "locd.Navigation", NAVIGATION_SCHEMA)?,
            devices: json("/devices", "locd.Devices", DEVICES_SCHEMA)?,
            server,
            _context: ctx,
        })
    }

    /// The port the server listens on (the configured one, or the one the system chose for port 0).
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// Publishes until `cancel`, then stops the server.
    pub async fn run(self, mut sources: LiveViewSources, cancel: CancellationToken) {
        let mut tracks = Tracks::new(self.config.track_points, self.config.track_spacing_m);
        let mut fixes_published = 0u64;
        let mut marks_asked: Option<oneshot::Receiver<Vec<MarkReport>>> = None;
        let mut marks_shown: Option<Vec<MarkReport>> = None;
        let mut second = tokio::time::interval(Duration::from_secs(1));
        second.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut navigation = sources.navigation.take();
        loop {
            tokio::select! {
                biased;
                _ = cancel.cancelled() => break,
                changed = sources.pose.changed() => {
                    if changed.is_err() {
                        break;
                    }
                    let snapshot = sources.pose.borrow_and_update().clone();
                    self.publish_pose(&snapshot, &mut tracks, &mut fixes_published);
                }
                changed = wait_changed(&mut navigation) => match changed {
                    Some(status) => self.publish_json(&self.navigation, &status),
                    None => navigation = None,
                },
                marks = wait_reply(&mut marks_asked) => {
                    marks_asked = None;
                    if let Ok(marks) = marks {
                        if marks_shown.as_ref() != Some(&marks) {
                            self.marks.log(&messages::marks(&marks, Some(SystemTime::now())));
                            marks_shown = Some(marks);
                        }
                    }
                }
                _ = second.tick() => {
                    let wall = Some(SystemTime::now());
                    self.track_local.log(&messages::track(tracks.local.make_contiguous(), LOCAL_FRAME, wall));
                    if !tracks.global.is_empty() {
                        self.track_global.log(&messages::track(tracks.global.make_contiguous(), GLOBAL_FRAME, wall));
                    }
                    let devices: Vec<DeviceReport> =
                        sources.devices.iter().map(|d| DeviceReport::from(&*d.borrow())).collect();
                    self.publish_json(&self.devices, &serde_json::json!({ "devices": devices }));
                    if marks_asked.is_none() {
                        let (reply, answer) = oneshot::channel();
                        if sources.marks.try_send(MarkQuery::List { reply }).is_ok() {
                            marks_asked = Some(answer);
                        }
                    }
                }
            }
        }
        let _ = self.server.stop();
    }

    fn publish_pose(&self, snapshot: &PoseSnapshot, tracks: &mut Tracks, fixes_published: &mut u64) {
        if snapshot.seq == 0 {
            return;
        }
        let wall = snapshot.wall;
        let pose = &snapshot.pose;
        self.local.log(&messages::pose_in_frame(&pose.local, LOCAL_FRAME, wall));
        tracks.add_local(&pose.local);
        if let Some(global) = &pose.global {
            self.global
                .log(&messages::pose_in_frame(&global.pose, GLOBAL_FRAME, wall));
            let bearing = snapshot.datum.map_or(0.0, |d| d.y_axis_bearing_deg);
            self.location.log(&messages::fused_location(global, bearing, wall));
            tracks.add_global(&global.pose);
        }
        if snapshot.gps_fixes != *fixes_published {
            *fixes_published = snapshot.gps_fixes;
            if let Some(fix) = &snapshot.gps_fix {
                self.gps.log(&messages::gps_location(fix, wall));
            }
        }
    }

    fn publish_json(&self, channel: &RawChannel, value: &impl serde::Serialize) {
        match serde_json::to_vec(value) {
            Ok(bytes) => channel.log(&bytes),
            Err(e) => tracing::warn!("live view: {} not published: {e}", channel.topic()),
        }
    }
}

/// The next value of a status channel that is there; `None` once its sender is gone.
async fn wait_changed<T: Clone>(channel: &mut Option<watch::Receiver<T>>) -> Option<T> {
    match channel {
        Some(rx) => match rx.changed().await {
            Ok(()) => Some(rx.borrow_and_update().clone()),
            Err(_) => None,
        },
        None => std::future::pending().await,
    }
}

async fn wait_reply<T>(pending: &mut Option<oneshot::Receiver<T>>) -> Result<T, oneshot::error::RecvError> {
    match pending {
        Some(rx) => rx.await,
        None => std::future::pending().await,
    }
}

/// The two tracks: a point whenever the pose has moved `spacing` metres from the last one, the oldest dropped
/// beyond `capacity`.
struct Tracks {
    local: VecDeque<PlanarPose>,
    global: VecDeque<PlanarPose>,
    capacity: usize,
    spacing: f64,
}

impl Tracks {
    fn new(capacity: usize, spacing: f64) -> Tracks {
        Tracks {
            local: VecDeque::new(),
            global: VecDeque::new(),
            capacity,
            spacing,
        }
    }

    fn add_local(&mut self, p: &PlanarPose) {
        Self::add(&mut self.local, p, self.capacity, self.spacing);
    }

    fn add_global(&mut self, p: &PlanarPose) {
        Self::add(&mut self.global, p, self.capacity, self.spacing);
    }

    fn add(track: &mut VecDeque<PlanarPose>, p: &PlanarPose, capacity: usize, spacing: f64) {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return;
        }
        if track
            .back()
            .is_some_and(|last| (p.x - last.x).hypot(p.y - last.y) < spacing)
        {
            return;
        }
        if track.len() == capacity {
            track.pop_front();
        }
        track.push_back(*p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_track_keeps_a_point_per_spacing_and_its_newest_points() {
        let mut tracks = Tracks::new(3, 0.5);
        for i in 0..20 {
            let p = PlanarPose {
                x: f64::from(i) * 0.2,
                ..PlanarPose::default()
            };
            tracks.add_local(&p);
        }
        let xs: Vec<f64> = tracks.local.iter().map(|p| p.x).collect();
        // A point at 0, 0.6, 1.2, ... 3.6: the newest three.
        assert_eq!(xs.len(), 3);
        assert!((xs[2] - 3.6).abs() < 1e-9 && (xs[0] - 2.4).abs() < 1e-9, "{xs:?}");
        tracks.add_local(&PlanarPose {
            x: f64::NAN,
            ..PlanarPose::default()
        });
        assert_eq!(tracks.local.len(), 3);
    }
}
