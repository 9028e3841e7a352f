//! Helpers shared by the end-to-end tests of the root `locd` package (each test file has `mod support;`): scratch
//! directories, a device task's context with the ends the test watches, and waiting on a device's status.
//!
//! Not every test file uses every helper.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use locd::clock::Clock;
use locd::devices::status::DeviceStatus;
use locd::devices::{DeviceContext, DeviceKind};
use locd::measurement::Measurement;
use locd::recorder::RecordTap;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

static NEXT: AtomicUsize = AtomicUsize::new(0);

/// A scratch directory unique to this process and call, removed when dropped: tests run in parallel, each in its own.
pub struct Scratch {
    pub dir: PathBuf,
}

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!(
            "locd-e2e-{name}-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch { dir }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The test's ends of a device task: what it measures, what it says about itself, and how to stop it.
pub struct TaskEnds {
    pub measurements: mpsc::Receiver<Measurement>,
    pub status: watch::Receiver<DeviceStatus>,
    pub cancel: CancellationToken,
}

/// A [`DeviceContext`] for one device task run in-process, without a recording.
pub fn device_context(kind: DeviceKind, path: &Path) -> (DeviceContext, TaskEnds) {
    let (measurements_tx, measurements) = mpsc::channel(4096);
    let (status_tx, status) = watch::channel(DeviceStatus::new(kind, path.display().to_string()));
    let cancel = CancellationToken::new();
    let ctx = DeviceContext {
        clock: Clock::new(),
        measurements: measurements_tx,
        status: status_tx,
        record: RecordTap::disabled(kind),
        cancel: cancel.clone(),
    };
    (
        ctx,
        TaskEnds {
            measurements,
            status,
            cancel,
        },
    )
}

/// Waits up to `limit` for the device's status to satisfy `pred`; panics naming `what` and the last status.
pub async fn wait_status(
    status: &mut watch::Receiver<DeviceStatus>,
    what: &str,
    limit: Duration,
    pred: impl FnMut(&DeviceStatus) -> bool,
) {
    let reached = matches!(tokio::time::timeout(limit, status.wait_for(pred)).await, Ok(Ok(_)));
    assert!(
        reached,
        "status never became {what} within {limit:?}: {:?}",
        *status.borrow()
    );
}

/// Polls `cond` every 10 ms for up to `limit`; whether it held.
pub async fn wait_until(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = tokio::time::Instant::now() + limit;
    loop {
        if cond() {
            return true;
        }
        if tokio::time::Instant::now() >= end {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}
