//! The fusion task: the only owner of the estimator. It feeds every measurement to it (handing the chunk each batch
//! was decoded from to the recorder first, so a recording replays in the estimator's order), publishes the pose (serialized
//! once) on the watch channel, makes the marks landmark requests ask for and hands them to the
//! [`LandmarkWriter`] without waiting for the disk, and beats a heartbeat the systemd watchdog checks.

use super::landmark_writer::LandmarkWriter;
use crate::clock::Clock;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::{DeviceBatch, DeviceKind};
use crate::landmarks::Landmark;
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::protocol::reply::EstimatorReport;
use crate::protocol::snapshot::PoseSnapshot;
use crate::protocol::tpv::TrackOverGround;
use crate::recorder::Recorder;
use crate::server::MarkQuery;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

/// What the fusion task drives: the estimator. Plain synchronous calls, no I/O.
pub trait Fusion: Send + 'static {
    fn handle(&mut self, measurement: &Measurement);
    fn pose(&self) -> Pose;
    /// The estimator's own state for `?STATUS;` (`measurements` is filled in by the task).
    fn report(&self) -> EstimatorReport;
    /// The current pose as a landmark under `label` (its wall-clock `time` is filled in by the task).
    fn mark(&self, label: &str) -> Landmark;
}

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

pub struct FusionTask<F> {
    pub fusion: F,
    pub measurements: mpsc::Receiver<DeviceBatch>,
    pub queries: mpsc::Receiver<MarkQuery>,
    pub devices: Vec<watch::Receiver<DeviceStatus>>,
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
        let mut health = self.device_states();
        // With no device configured (or all device tasks gone) there is no sender; keep serving the last pose.
        let mut measurements_open = true;
        // The estimator's report only changes when it handles measurements; `None` until the first report.
        let mut reported: Option<u64> = None;
        // A device changing state re-publishes the pose at once, so its health flags never lag `?STATUS;`.
        let device_changed = Arc::new(tokio::sync::Notify::new());
        let watchers: Vec<_> = self
            .devices
            .iter()
            .map(|d| {
                let (mut d, notify) = (d.clone(), device_changed.clone());
                tokio::spawn(async move {
                    let mut state = d.borrow_and_update().state;
                    while d.changed().await.is_ok() {
                        let now = d.borrow_and_update().state;
                        if now != state {
                            state = now;
                            notify.notify_one();
                        }
                    }
                })
            })
            .collect();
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
                    handled += self.handle(m);
                    for _ in 1..BATCH {
                        let Ok(m) = self.measurements.try_recv() else { break };
                        handled += self.handle(m);
                    }
                    health = self.device_states();
                    seq += 1;
                    self.publish(seq, &health, &mut track);
                    if last_report.elapsed() >= TICK {
                        last_report = tokio::time::Instant::now();
                        self.refresh_report(handled, &mut reported);
                    }
                }
                _ = device_changed.notified() => {
                    let now = self.device_states();
                    if now != health {
                        health = now;
                        seq += 1;
                        self.publish(seq, &health, &mut track);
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
                        self.publish(seq, &health, &mut track);
                    }
                    last_report = tokio::time::Instant::now();
                    self.refresh_report(handled, &mut reported);
                }
            }
        }
        for w in watchers {
            w.abort();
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
    fn handle(&mut self, batch: DeviceBatch) -> u64 {
        if let (Some(recorder), Some(chunk)) = (&self.recorder, batch.chunk) {
            recorder.record(chunk);
        }
        let n = batch.measurements.len() as u64;
        for m in batch.measurements {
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

    fn publish(&self, seq: u64, health: &BTreeMap<DeviceKind, DeviceState>, track: &mut TrackOverGround) {
        let pose = self.fusion.pose();
        let course = match &pose.global {
            Some(g) => track.update(g.lat, g.lon),
            None => {
                track.reset();
                None
            }
        };
        let wall = self.wall_time_of(pose.t);
        self.pose.send_replace(Arc::new(PoseSnapshot::new(
            seq,
            pose,
            health.clone(),
            Some(wall),
            course,
        )));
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
                mark.time = crate::protocol::wall_time::iso8601_utc(SystemTime::now());
                self.landmarks.add(mark, reply);
            }
            MarkQuery::List { reply } => self.landmarks.list(reply),
        }
    }
}

#[cfg(test)]
mod tests {
    //! The fusion task with a stand-in estimator and a landmark store whose writes block until the test releases
    //! them, on a one-thread runtime like the daemon's.

    use super::*;
    use crate::landmarks::{LandmarkError, MarkStore};
    use crate::measurement::GyroRate;
    use crate::protocol::reply::MarkReport;
    use crate::server::MarkError;
    use std::sync::Mutex;
    use tokio::sync::oneshot;
    use tokio_util::task::TaskTracker;

    const DEADLINE: Duration = Duration::from_secs(5);

    /// An estimator whose pose is at the newest measurement's time.
    struct LatestTime(f64);

    impl Fusion for LatestTime {
        fn handle(&mut self, measurement: &Measurement) {
            self.0 = measurement.t();
        }

        fn pose(&self) -> Pose {
            Pose {
                t: self.0,
                ..Pose::default()
            }
        }

        fn report(&self) -> EstimatorReport {
            EstimatorReport::default()
        }

        fn mark(&self, label: &str) -> Landmark {
            let pose = self.pose();
            Landmark {
                label: label.into(),
                t: pose.t,
                time: None,
                local: pose.local,
                global: None,
                source: pose.source,
            }
        }
    }

    /// A store whose every write waits for one release from the test; `durable` lists the labels written so far.
    struct GatedStore {
        release: std::sync::mpsc::Receiver<()>,
        writing: std::sync::mpsc::Sender<String>,
        durable: Arc<Mutex<Vec<String>>>,
        marks: Vec<Landmark>,
    }

    impl MarkStore for GatedStore {
        fn add(&mut self, mark: Landmark) -> Result<(), LandmarkError> {
            let _ = self.writing.send(mark.label.clone());
            // A dropped sender (the test ended) releases every write; a write that blocks the runtime thread (and so
            // the test) gives up after the deadline, and the test then fails on the early answer.
            let _ = self.release.recv_timeout(DEADLINE);
            crate::landmarks::validate_label(&mark.label)?;
            self.durable.lock().unwrap().push(mark.label.clone());
            self.marks.push(mark);
            Ok(())
        }

        fn marks(&self) -> &[Landmark] {
            &self.marks
        }
    }

    struct Running {
        measurements: mpsc::Sender<DeviceBatch>,
        queries: mpsc::Sender<MarkQuery>,
        pose: watch::Receiver<Arc<PoseSnapshot>>,
        release: std::sync::mpsc::Sender<()>,
        writing: std::sync::mpsc::Receiver<String>,
        durable: Arc<Mutex<Vec<String>>>,
        cancel: CancellationToken,
        tracker: TaskTracker,
    }

    fn start() -> Running {
        let (measurements_tx, measurements) = mpsc::channel(8);
        let (queries_tx, queries) = mpsc::channel(8);
        let (pose_tx, pose) = watch::channel(Arc::new(PoseSnapshot::initial(BTreeMap::new())));
        let (estimator, _) = watch::channel(EstimatorReport::default());
        let (release, release_rx) = std::sync::mpsc::channel();
        let (writing_tx, writing) = std::sync::mpsc::channel();
        let durable = Arc::new(Mutex::new(Vec::new()));
        let tracker = TaskTracker::new();
        let store = GatedStore {
            release: release_rx,
            writing: writing_tx,
            durable: durable.clone(),
            marks: Vec::new(),
        };
        let task = FusionTask {
            fusion: LatestTime(0.0),
            measurements,
            queries,
            devices: Vec::new(),
            pose: pose_tx,
            estimator,
            heartbeat: Heartbeat::default(),
            clock: Clock::new(),
            log: None,
            recorder: None,
            landmarks: LandmarkWriter::spawn(store, &tracker),
        };
        let cancel = CancellationToken::new();
        tracker.spawn(task.run(cancel.clone()));
        Running {
            measurements: measurements_tx,
            queries: queries_tx,
            pose,
            release,
            writing,
            durable,
            cancel,
            tracker,
        }
    }

    impl Running {
        async fn mark(&self, label: &str) -> oneshot::Receiver<Result<MarkReport, MarkError>> {
            let (reply, answer) = oneshot::channel();
            let label = label.to_string();
            self.queries.send(MarkQuery::Mark { label, reply }).await.unwrap();
            answer
        }

        async fn list(&self) -> Vec<String> {
            let (reply, answer) = oneshot::channel();
            self.queries.send(MarkQuery::List { reply }).await.unwrap();
            let marks = tokio::time::timeout(DEADLINE, answer).await.unwrap().unwrap();
            marks.into_iter().map(|m| m.label).collect()
        }

        /// Waits, without blocking the runtime, until the store has started writing `label`.
        async fn writing(&self, label: &str) {
            let until = tokio::time::Instant::now() + DEADLINE;
            loop {
                match self.writing.try_recv() {
                    Ok(l) => {
                        assert_eq!(l, label);
                        return;
                    }
                    Err(std::sync::mpsc::TryRecvError::Empty) if tokio::time::Instant::now() < until => {
                        tokio::time::sleep(Duration::from_millis(5)).await
                    }
                    Err(e) => panic!("the store never started writing {label}: {e}"),
                }
            }
        }

        /// Sends a gyro sample at `t` and waits for the pose that includes it.
        async fn pose_at(&mut self, t: f64) {
            let gyro = Measurement::Gyro(GyroRate {
                t,
                rate: 0.0,
                saturated: false,
                source: Default::default(),
            });
            let batch = DeviceBatch {
                chunk: None,
                measurements: vec![gyro],
            };
            self.measurements.send(batch).await.unwrap();
            let published = tokio::time::timeout(DEADLINE, self.pose.wait_for(|p| p.pose.t == t)).await;
            assert!(published.is_ok(), "no pose at t = {t} within {DEADLINE:?}");
        }

        async fn stop(self) {
            drop(self.release);
            self.cancel.cancel();
            self.tracker.close();
            tokio::time::timeout(DEADLINE, self.tracker.wait()).await.unwrap();
        }
    }

    /// The answer to a mark, which must come within the deadline.
    async fn answered(answer: oneshot::Receiver<Result<MarkReport, MarkError>>) -> Result<MarkReport, MarkError> {
        tokio::time::timeout(DEADLINE, answer).await.unwrap().unwrap()
    }

    #[tokio::test]
    async fn poses_keep_streaming_while_a_mark_is_written_and_the_mark_is_answered_once_durable() {
        let mut f = start();
        f.pose_at(1.0).await;
        let mut answer = f.mark("door").await;
        f.writing("door").await;
        for t in [2.0, 3.0, 4.0, 5.0] {
            f.pose_at(t).await;
        }
        assert!(matches!(answer.try_recv(), Err(oneshot::error::TryRecvError::Empty)));
        assert!(f.durable.lock().unwrap().is_empty());

        f.release.send(()).unwrap();
        let stored = answered(answer).await.unwrap();
        assert_eq!(stored.label, "door");
        assert_eq!(stored.t, Some(1.0), "the mark is the pose at the request");
        assert!(stored.time.is_some(), "the task stamps the wall-clock time");
        assert_eq!(*f.durable.lock().unwrap(), ["door"]);
        f.stop().await;
    }

    #[tokio::test]
    async fn marks_are_stored_and_listed_in_the_order_they_were_made() {
        let mut f = start();
        f.pose_at(1.0).await;
        let first = f.mark("first").await;
        f.writing("first").await;
        f.pose_at(2.0).await;
        let second = f.mark("second").await;
        let third = f.mark("third").await;
        for _ in 0..3 {
            f.release.send(()).unwrap();
        }
        assert_eq!(answered(first).await.unwrap().t, Some(1.0));
        assert_eq!(answered(second).await.unwrap().t, Some(2.0));
        assert_eq!(answered(third).await.unwrap().t, Some(2.0));
        assert_eq!(*f.durable.lock().unwrap(), ["first", "second", "third"]);
        assert_eq!(f.list().await, ["first", "second", "third"]);
        f.stop().await;
    }

    #[tokio::test]
    async fn a_mark_the_store_refuses_is_answered_with_why() {
        let mut f = start();
        f.pose_at(1.0).await;
        let answer = f.mark("bad\nlabel").await;
        f.release.send(()).unwrap();
        let refused = answered(answer).await;
        assert!(
            matches!(refused, Err(MarkError::Store(LandmarkError::BadLabel))),
            "{refused:?}"
        );
        assert!(f.list().await.is_empty());
        f.stop().await;
    }
}
