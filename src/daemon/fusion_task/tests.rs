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

/// A store whose every write (of one batch of marks) waits for one release from the test; `durable` lists the labels written so far.
struct GatedStore {
    release: std::sync::mpsc::Receiver<()>,
    writing: std::sync::mpsc::Sender<String>,
    durable: Arc<Mutex<Vec<String>>>,
    marks: Vec<Landmark>,
}

impl MarkStore for GatedStore {
    fn add(&mut self, marks: Vec<Landmark>) -> Vec<Result<(), LandmarkError>> {
        for mark in &marks {
            let _ = self.writing.send(mark.label.clone());
        }
        // A dropped sender (the test ended) releases every write; a write that blocks the runtime thread (and so
        // the test) gives up after the deadline, and the test then fails on the early answer.
        let _ = self.release.recv_timeout(DEADLINE);
        marks
            .into_iter()
            .map(|mark| {
                crate::landmarks::validate_label(&mark.label)?;
                self.durable.lock().unwrap().push(mark.label.clone());
                self.marks.push(mark);
                Ok(())
            })
            .collect()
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
        device_state_changed: Default::default(),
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
        matches!(refused, Err(MarkError::Store(LandmarkError::BadLabel(_)))),
        "{refused:?}"
    );
    assert!(f.list().await.is_empty());
    f.stop().await;
}
