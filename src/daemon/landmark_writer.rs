//! The landmark writer: the one task that owns the landmark store, so that writing and syncing a mark never runs on
//! the daemon's runtime thread, where the fusion task streams poses.
//!
//! The fusion task makes the mark (the estimator's pose at the request) and hands it over without waiting. The writer
//! takes one request at a time: each write runs on tokio's blocking pool while the writer waits for it, so marks
//! reach the file in the order they were made and `?MARKS` lists every mark made before it. A `?MARK` is answered
//! only after its mark is on disk (the store syncs before it returns), so an acknowledged mark survives kill -9. At
//! shutdown the writer finishes the requests already queued.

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

async fn run<S: MarkStore>(mut store: S, mut queue: mpsc::Receiver<StoreRequest>) {
    while let Some(request) = queue.recv().await {
        match request {
            StoreRequest::Add { mark, reply } => {
                let report = MarkReport::from(&*mark);
                let label = mark.label.clone();
                let written = tokio::task::spawn_blocking(move || {
                    let result = store.add(*mark);
                    (store, result)
                })
                .await;
                let result = match written {
                    Ok((back, result)) => {
                        store = back;
                        result
                    }
                    Err(e) => {
                        // The store went down with the panic; the requests still queued are dropped with the queue.
                        tracing::error!(%label, "the landmark store failed: {e}");
                        let _ = reply.send(Err(MarkError::StoreStopped));
                        return;
                    }
                };
                match &result {
                    Ok(()) => tracing::info!(%label, "landmark marked"),
                    Err(e) => tracing::warn!(%label, "landmark not stored: {e}"),
                }
                let _ = reply.send(result.map(|()| report).map_err(MarkError::from));
            }
            StoreRequest::List { reply } => {
                let _ = reply.send(store.marks().iter().map(MarkReport::from).collect());
            }
        }
    }
}
