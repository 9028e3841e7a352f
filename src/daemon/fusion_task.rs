//! The fusion task: the only owner of the estimator. It feeds every measurement to it (handing the chunk each batch
//! was decoded from to the recorder first, so a recording replays in the estimator's order), publishes the pose (serialized
//! once) on the watch channel, makes the marks landmark requests ask for and hands them to the
//! [`LandmarkWriter`] without waiting for the disk, and beats a heartbeat the systemd watchdog checks.

use super::landmark_writer::LandmarkWriter;
use super::recording_channels;
use crate::clock::Clock;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::{DeviceBatch, DeviceKind};
use crate::geodesy::Datum;
use crate::landmarks::Landmark;
use crate::measurement::{GpsFix, Measurement};
use crate::pose::Pose;
use crate::protocol::reply::EstimatorReport;
use crate::protocol::reply::MarkReport;
use crate::protocol::snapshot::PoseSnapshot;
use crate::protocol::tpv::TrackOverGround;
use crate::protocol::tpv_cadence::TpvCadence;
use crate::recorder::Recorder;
use crate::server::{MarkError, MarkQuery};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::sync::{mpsc, oneshot, watch, Notify};
use tokio_util::sync::CancellationToken;

/// What the fusion task drives: the estimator. Plain synchronous calls, no I/O.
pub trait Fusion: Send + 'static {
    fn handle(&mut self, measurement: &Measurement);
    fn pose(&self) -> Pose;
    /// The estimator's own state for `?STATUS;` (`measurements` is filled in by the task).
    fn report(&self) -> EstimatorReport;
    /// The current pose as a landmark under `label` (its wall-clock `time` is filled in by the task).
    fn mark(&self, label: &str) -> Landmark;
    /// The datum of the global frame, once there is one (navigation converts waypoints through it).
    fn datum(&self) -> Option<Datum> {
        None
    }
}

/// Where a mark request's answer goes.
type MarkReplySender = oneshot::Sender<Result<MarkReport, MarkError>>;

/// Milliseconds on the daemon clock of the fusion loop's latest turn.
#[derive(Clone, Default)]
pub struct Heartbeat(Arc<AtomicU64>);

impl Heartbeat {
    fn beat(&self, clock: &Clock) {
        self.0.store((clock.now() * 1000.0) as u64, Ordering::Relaxed);
    }

    /// How long ago the fusion loop last turned.
    pub fn age(&self, clock: &Clock) -> Duration {
        let last = self.0.load(Ordering::Relaxed);
        let now = (clock.now() * 1000.0) as u64;
        Duration::from_millis(now.saturating_sub(last))
    }
}

/// How long the task waits for work before it turns anyway (heartbeat, device-health changes), and how often the
/// estimator's report is refreshed. The wait starts afresh at every turn, so a streaming daemon wakes only for its
/// devices: a fixed 200 ms interval cost two wake-ups (the timer wheel's cascade, then the tick) per tick, a fifth
/// of the wake-ups of a 10 Hz NMEA receiver.
const TICK: Duration = Duration::from_millis(200);
/// Device batches handled in one turn before publishing, when they queue up.
const BATCH: usize = 64;

/// What the published poses carry of the receiver's epochs: the gpsd TPV cadence, and the newest fix and the count
/// of fixes so far (for the live view).
#[derive(Default)]
struct ReceiverEpochs {
    tpv: TpvCadence,
    fixes: u64,
    last: Option<Arc<GpsFix>>,
}

pub struct FusionTask<F> {
    pub fusion: F,
    pub measurements: mpsc::Receiver<DeviceBatch>,
    pub queries: mpsc::Receiver<MarkQuery>,
    pub devices: Vec<watch::Receiver<DeviceStatus>>,
    /// Woken by the device tasks when a device's state changes (`DeviceContext::state_changed`); a state change
    /// re-publishes the pose at once, so its health flags never lag `?STATUS;`. Counter updates, several per
    /// frame, do not wake it.
    pub device_state_changed: Arc<Notify>,
    pub pose: watch::Sender<Arc<PoseSnapshot>>,
    pub estimator: watch::Sender<EstimatorReport>,
    pub heartbeat: Heartbeat,
    pub clock: Clock,
    /// Gets a copy of every measurement handled, when set.
    pub log: Option<mpsc::UnboundedSender<Measurement>>,
    /// `--record`: gets every batch's chunk just before its measurements are handled.
    pub recorder: Option<Recorder>,
    /// Stores the marks; dropped with the task, which lets it finish the marks queued.
    pub landmarks: LandmarkWriter,
}

impl<F: Fusion> FusionTask<F> {
    pub async fn run(mut self, cancel: CancellationToken) {
        let mut seq = 0u64;
        let mut handled = 0u64;
        let mut track = TrackOverGround::default();
        let mut epochs = ReceiverEpochs::default();
        let mut health = self.device_states();
        // With no device configured (or all device tasks gone) there is no sender; keep serving the last pose.
        let mut measurements_open = true;
        // The estimator's report only changes when it handles measurements; `None` until the first report.
        let mut reported: Option<u64> = None;
        let mut last_report = tokio::time::Instant::now();
        loop {
            self.heartbeat.beat(&self.clock);
            tokio::select! {
                biased;
                _ = cancel.cancelled() => break,
                m = self.measurements.recv(), if measurements_open => {
                    let Some(m) = m else {
                        measurements_open = false;
                        continue;
                    };
                    handled += self.handle(m, &mut epochs);
                    for _ in 1..BATCH {
                        let Ok(m) = self.measurements.try_recv() else { break };
                        handled += self.handle(m, &mut epochs);
                    }
                    health = self.device_states();
                    seq += 1;
                    self.publish(seq, &health, &mut track, &mut epochs);
                    if last_report.elapsed() >= TICK {
                        last_report = tokio::time::Instant::now();
                        self.refresh_report(handled, &mut reported);
                    }
                }
                _ = self.device_state_changed.notified() => {
                    let now = self.device_states();
                    if now != health {
                        health = now;
                        seq += 1;
                        self.publish(seq, &health, &mut track, &mut epochs);
                    }
                }
                q = self.queries.recv() => {
                    if let Some(q) = q {
                        self.answer(q);
                    }
                }
                // A fresh timer each turn, dropped (and so never woken) when work comes first.
                _ = tokio::time::sleep(TICK) => {
                    let now = self.device_states();
                    if now != health {
                        health = now;
                        seq += 1;
                        self.publish(seq, &health, &mut track, &mut epochs);
                    }
                    last_report = tokio::time::Instant::now();
                    self.refresh_report(handled, &mut reported);
                }
            }
        }
    }

    /// Rebuilds the estimator's report if measurements were handled since the last one (`reported` is the count
    /// at that report).
    fn refresh_report(&self, handled: u64, reported: &mut Option<u64>) {
        if *reported == Some(handled) {
            return;
        }
        *reported = Some(handled);
        let mut report = self.fusion.report();
        report.measurements = handled;
        self.estimator.send_if_modified(|old| {
            let changed = *old != report;
            *old = report;
            changed
        });
    }

    /// Records the batch's chunk, then handles its measurements; returns how many.
    fn handle(&mut self, batch: DeviceBatch, epochs: &mut ReceiverEpochs) -> u64 {
        if let (Some(recorder), Some(chunk)) = (&self.recorder, batch.chunk) {
            recorder.record(chunk);
        }
        let n = batch.measurements.len() as u64;
        for m in batch.measurements {
            if let Measurement::Gps(fix) = &m {
                epochs.tpv.epoch();
                epochs.fixes += 1;
                epochs.last = Some(Arc::new(fix.clone()));
            }
            self.fusion.handle(&m);
            if let Some(log) = &self.log {
                let _ = log.send(m);
            }
        }
        n
    }

    fn device_states(&self) -> BTreeMap<DeviceKind, DeviceState> {
        self.devices
            .iter()
            .map(|d| {
                let d = d.borrow();
                (d.device, d.state)
            })
            .collect()
    }

    fn publish(
        &self,
        seq: u64,
        health: &BTreeMap<DeviceKind, DeviceState>,
        track: &mut TrackOverGround,
        epochs: &mut ReceiverEpochs,
    ) {
        let pose = self.fusion.pose();
        let course = match &pose.global {
            Some(g) => track.update(g.lat, g.lon),
            None => {
                track.reset();
                None
            }
        };
        let wall = self.wall_time_of(pose.t);
        let mut snapshot = PoseSnapshot::new(seq, pose, health.clone(), Some(wall), course);
        snapshot.datum = self.fusion.datum();
        snapshot.tpv_due = epochs.tpv.pose(snapshot.pose.t);
        snapshot.gps_fixes = epochs.fixes;
        snapshot.gps_fix = epochs.last.clone();
        let snapshot = Arc::new(snapshot);
        if let Some(recorder) = &self.recorder {
            recording_channels::record_pose(recorder, &snapshot);
        }
        self.pose.send_replace(snapshot);
    }

    /// The wall-clock instant of daemon time `t` (now, for a pose with no measurement yet).
    fn wall_time_of(&self, t: f64) -> SystemTime {
        let now = SystemTime::now();
        let ago = self.clock.now() - t;
        if t > 0.0 && ago.is_finite() && ago >= 0.0 {
            now.checked_sub(Duration::from_secs_f64(ago)).unwrap_or(now)
        } else {
            now
        }
    }

    fn answer(&self, query: MarkQuery) {
        match query {
            MarkQuery::Mark { label, reply } => {
                let mut mark = self.fusion.mark(&label);
                // Kept with the mark, so ?MARKS shows it after a restart too.
                mark.time = crate::wall_time::iso8601_utc(SystemTime::now());
                match &self.recorder {
                    Some(recorder) => self.landmarks.add(mark, self.record_when_stored(recorder, reply)),
                    None => self.landmarks.add(mark, reply),
                }
            }
            MarkQuery::List { reply } => self.landmarks.list(reply),
        }
    }
}

impl<F> FusionTask<F> {
    /// A reply channel for the landmark writer that records the mark once it is stored, then answers `reply`.
    fn record_when_stored(&self, recorder: &Recorder, reply: MarkReplySender) -> MarkReplySender {
        let (tx, rx) = oneshot::channel::<Result<MarkReport, MarkError>>();
        let (recorder, clock) = (recorder.clone(), self.clock);
        tokio::spawn(async move {
            let Ok(result) = rx.await else { return };
            if let Ok(mark) = &result {
                recording_channels::record_mark(&recorder, clock.now(), mark.clone());
            }
            let _ = reply.send(result);
        });
        tx
    }
}

#[cfg(test)]
mod tests;
