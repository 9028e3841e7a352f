//! The landmark writer: the one task that owns the landmark store, so that writing and syncing a mark never runs on
//! the daemon's runtime thread, where the fusion task streams poses.
//!
//! The fusion task makes the mark (the estimator's pose at the request) and hands it over without waiting. The writer
//! takes the requests queued, in order: the marks queued before a listing (or the end of the queue) go to the store in
//! one write on tokio's blocking pool while the writer waits for it, so marks reach the store in the order they were
//! made, a flood of marks costs one append and one sync per batch, and `?MARKS` lists every mark made before it. A
//! `?MARK` is answered only after its mark is on disk (the store syncs before it returns), so an acknowledged mark
//! survives kill -9. Compaction, when the store says it is due, runs on the blocking pool after the answers went
//! out. At shutdown the writer finishes the requests already queued.

use crate::landmarks::{Landmark, MarkStore};
use crate::protocol::reply::MarkReport;
use crate::server::MarkError;
use tokio::sync::{mpsc, oneshot};
use tokio_util::task::TaskTracker;

/// Requests waiting for the writer; beyond this a mark is refused as busy rather than blocking the fusion task.
const QUEUE: usize = 16;

/// The fusion task's handle on the writer. Dropping it lets the writer finish its queue and end.
#[derive(Debug)]
pub struct LandmarkWriter {
    requests: mpsc::Sender<StoreRequest>,
}

#[derive(Debug)]
enum StoreRequest {
    Add {
        mark: Box<Landmark>,
        reply: oneshot::Sender<Result<MarkReport, MarkError>>,
    },
    List {
        reply: oneshot::Sender<Vec<MarkReport>>,
    },
}

impl LandmarkWriter {
    /// Starts the writer, owning `store`, on `tracker`.
    pub fn spawn<S: MarkStore>(store: S, tracker: &TaskTracker) -> LandmarkWriter {
        let (requests, queue) = mpsc::channel(QUEUE);
        tracker.spawn(run(store, queue));
        LandmarkWriter { requests }
    }

    /// Queues `mark` for the store; `reply` gets the stored mark once it is durable, or why it was not stored.
    pub fn add(&self, mark: Landmark, reply: oneshot::Sender<Result<MarkReport, MarkError>>) {
        if let Err(refused) = self.requests.try_send(StoreRequest::Add {
            mark: Box::new(mark),
            reply,
        }) {
            let (error, request) = match refused {
                mpsc::error::TrySendError::Full(r) => (MarkError::StoreBusy, r),
                mpsc::error::TrySendError::Closed(r) => (MarkError::StoreStopped, r),
            };
            if let StoreRequest::Add { mark, reply } = request {
                tracing::warn!(label = %mark.label, "landmark not stored: {error}");
                let _ = reply.send(Err(error));
            }
        }
    }

    /// Queues a listing; `reply` gets every stored mark, after the marks queued before it. A full or stopped queue
    /// drops `reply`, which its asker sees as the landmarks being unavailable.
    pub fn list(&self, reply: oneshot::Sender<Vec<MarkReport>>) {
        let _ = self.requests.try_send(StoreRequest::List { reply });
    }
}

/// Requests taken from the queue in one turn.
const BATCH: usize = 64;

async fn run<S: MarkStore>(store: S, mut queue: mpsc::Receiver<StoreRequest>) {
    let mut store = Some(store);
    let mut requests = Vec::with_capacity(BATCH);
    while queue.recv_many(&mut requests, BATCH).await > 0 {
        let mut adds = Vec::new();
        for request in requests.drain(..) {
            match request {
                StoreRequest::Add { mark, reply } => adds.push((*mark, reply)),
                StoreRequest::List { reply } => {
                    store = write(store, std::mem::take(&mut adds)).await;
                    let Some(s) = &store else { return };
                    let _ = reply.send(s.marks().iter().map(MarkReport::from).collect());
                }
            }
        }
        store = write(store, adds).await;
        store = match store {
            Some(s) if s.compact_due() => blocking(s, |s| s.compact()).await.map(|(s, compacted)| {
                if let Err(e) = compacted {
                    tracing::warn!("landmark store not compacted (its journal keeps every mark): {e}");
                }
                s
            }),
            other => other,
        };
        if store.is_none() {
            return;
        }
    }
}

/// Runs `f` on the store on the blocking pool; `None` if it panicked (the store went down with it).
async fn blocking<S: MarkStore, T: Send + 'static>(
    mut store: S,
    f: impl FnOnce(&mut S) -> T + Send + 'static,
) -> Option<(S, T)> {
    match tokio::task::spawn_blocking(move || {
        let out = f(&mut store);
        (store, out)
    })
    .await
    {
        Ok(done) => Some(done),
        Err(e) => {
            tracing::error!("the landmark store failed: {e}");
            None
        }
    }
}

/// Stores `adds` in one write and answers each; `None` (the adds answered as stopped) if the store is gone.
async fn write<S: MarkStore>(
    store: Option<S>,
    adds: Vec<(Landmark, oneshot::Sender<Result<MarkReport, MarkError>>)>,
) -> Option<S> {
    let store = store?;
    if adds.is_empty() {
        return Some(store);
    }
    let (marks, replies): (Vec<Landmark>, Vec<_>) = adds
        .into_iter()
        .map(|(mark, reply)| {
            let report = MarkReport::from(&mark);
            (mark, (report, reply))
        })
        .unzip();
    let Some((store, results)) = blocking(store, move |s| s.add(marks)).await else {
        for (_, reply) in replies {
            let _ = reply.send(Err(MarkError::StoreStopped));
        }
        return None;
    };
    for ((report, reply), result) in replies.into_iter().zip(results) {
        match &result {
            Ok(()) => tracing::info!(label = %report.label, "landmark marked"),
            Err(e) => tracing::warn!(label = %report.label, "landmark not stored: {e}"),
        }
        let _ = reply.send(result.map(|()| report).map_err(MarkError::from));
    }
    Some(store)
}
