//! The pose socket server: a Unix socket (and optionally a loopback TCP port for gpsd clients), one task per client.
//! The TCP port is read-only (requests that change state get an ERROR; a first line that is HTTP closes it), since
//! anyone on the machine can reach it while the socket's permissions choose who may.
//!
//! Nothing here ever waits for a client. The fusion task publishes each pose on a `watch` channel; its lines are
//! serialized once, by the first client that sends them, and shared. Each client has a reader task, which answers
//! requests and queues the replies, and a writer task, which writes those replies and, while the client watches,
//! picks up the newest snapshot itself whenever it is ready (a slow client skips poses rather than queueing them):
//! a published pose costs one wake-up and one write per watching client. A client is disconnected if its reply queue
//! overflows or a write does not finish within the write timeout, or if it neither watches nor sends anything for the
//! idle timeout; one that sends more requests than the flood limit is cut off. Each listener has its own client
//! limit.

mod client;
mod client_socket;
pub mod control;
pub mod line_reader;
pub mod listener;
mod log_rate;
mod mark_rate;
pub mod nav_requests;
mod token_bucket;

use client::Access;
use log_rate::{with_unlogged, LogRate};

use crate::clock::Clock;
use crate::devices::status::DeviceStatus;
use crate::landmarks::LandmarkError;
use crate::protocol::reply::{EstimatorReport, MarkReport};
use crate::protocol::snapshot::PoseSnapshot;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch, Semaphore};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

pub use listener::{ListenError, Listeners};

/// The `[server]` section of the config file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    /// Path of the Unix socket (used when systemd does not pass one in).
    pub socket: PathBuf,
    /// Permission bits of a socket locd binds itself.
    pub mode: u32,
    /// Group given to a socket locd binds itself (name or number); unchanged if absent.
    pub group: Option<String>,
    /// Optional loopback TCP address (for example 127.0.0.1:2947) speaking the same protocol, for gpsd clients.
    pub tcp: Option<SocketAddr>,
    /// The gpsd release the TCP listener's VERSION names (cgps warns unless it equals its own release).
    pub gpsd_release: String,
    /// Clients served at once on the Unix socket; more are refused with an ERROR.
    pub max_clients: usize,
    /// Clients served at once on the TCP port, apart from the socket's, so that TCP clients (any local user) cannot
    /// take the socket's slots.
    pub max_tcp_clients: usize,
    /// A client that has sent nothing for this long and is not watching is disconnected, seconds.
    pub idle_timeout_s: u64,
    /// A write to a client that takes longer than this disconnects it, milliseconds.
    pub write_timeout_ms: u64,
    /// Sustained requests per second a client may send before it is cut off (bursts of twice this are allowed).
    pub max_requests_per_second: u32,
    /// Sustained `?MARK`s per second taken across all clients (bursts of twice this); more get an ERROR.
    pub max_marks_per_second: u32,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            socket: PathBuf::from("/run/locd/locd.sock"),
            mode: 0o660,
            group: None,
            tcp: None,
            gpsd_release: crate::protocol::GPSD_RELEASE.to_string(),
            max_clients: 256,
            max_tcp_clients: 64,
            idle_timeout_s: 60,
            write_timeout_ms: 500,
            max_requests_per_second: 50,
            max_marks_per_second: 10,
        }
    }
}

/// A landmark request handed to the task that owns the estimator (which hands marks on to the landmark store).
#[derive(Debug)]
pub enum MarkQuery {
    /// Mark the current pose under `label`; the reply, sent once the mark is durable, is the stored mark or why it
    /// could not be stored.
    Mark {
        label: String,
        reply: oneshot::Sender<Result<MarkReport, MarkError>>,
    },
    /// Every stored mark, oldest first.
    List { reply: oneshot::Sender<Vec<MarkReport>> },
}

/// Why a mark was not stored.
#[derive(Debug, thiserror::Error)]
pub enum MarkError {
    #[error(transparent)]
    Store(#[from] LandmarkError),
    /// The store's queue is full: marks are arriving faster than the disk takes them.
    #[error("the landmark store is busy; try again")]
    StoreBusy,
    /// The store's task has ended (shutdown, or it failed).
    #[error("the landmark store has stopped")]
    StoreStopped,
}

/// Where the server reads what it serves. Everything is a channel: the server never locks the estimator.
#[derive(Clone)]
pub struct ServerSources {
    pub pose: watch::Receiver<Arc<PoseSnapshot>>,
    pub devices: Vec<watch::Receiver<DeviceStatus>>,
    pub estimator: watch::Receiver<EstimatorReport>,
    pub marks: mpsc::Sender<MarkQuery>,
    pub clock: Clock,
    /// The navigation task, when navigation is configured.
    pub nav: Option<nav_requests::NavHandle>,
    /// Who may send motion requests (`[control]`).
    pub control: control::Authoriser,
    /// The recording's state for `?STATUS;` (off without `--record`).
    pub recording: watch::Receiver<crate::recorder::RecordingStatus>,
}

/// Per-client limits, from [`ServerConfig`].
#[derive(Clone, Copy, Debug)]
pub struct ClientLimits {
    pub write_timeout: Duration,
    /// Silence after which a client that does not watch is disconnected.
    pub idle_timeout: Duration,
    pub requests_per_second: u32,
    /// Lines queued for a client's writer before the client counts as fallen behind.
    pub queue: usize,
}

impl From<&ServerConfig> for ClientLimits {
    fn from(c: &ServerConfig) -> Self {
        ClientLimits {
            write_timeout: Duration::from_millis(c.write_timeout_ms),
            idle_timeout: Duration::from_secs(c.idle_timeout_s),
            requests_per_second: c.max_requests_per_second,
            queue: 128,
        }
    }
}

/// Shared by every client task.
struct Shared {
    sources: ServerSources,
    limits: ClientLimits,
    clients: AtomicU64,
    /// Clients disconnected for falling behind, flooding or a write timeout (for logs and tests).
    dropped: AtomicU64,
    /// Clients refused at the client limit, between log lines about them.
    refused: std::sync::Mutex<LogRate>,
    /// The gpsd-compatible listener's VERSION line.
    gpsd_version: bytes::Bytes,
    /// The limit on marks across all clients (held only to take a token).
    marks: std::sync::Mutex<mark_rate::MarkRate>,
}

/// Counters the server exposes while it runs.
#[derive(Clone)]
pub struct ServerHandle {
    shared: Arc<Shared>,
}

impl ServerHandle {
    /// Clients connected right now.
    pub fn clients(&self) -> u64 {
        self.shared.clients.load(Ordering::Relaxed)
    }

    /// Clients cut off so far (fell behind, write timeout, flood).
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Marks refused so far for exceeding `max_marks_per_second`.
    pub fn marks_refused(&self) -> u64 {
        self.shared.marks.lock().map_or(0, |m| m.refused())
    }
}

/// Starts accepting on `listeners`; every task is spawned on `tracker` and ends when `cancel` fires.
pub fn spawn(
    listeners: Listeners,
    sources: ServerSources,
    config: &ServerConfig,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) -> ServerHandle {
    let shared = Arc::new(Shared {
        sources,
        limits: ClientLimits::from(config),
        clients: AtomicU64::new(0),
        dropped: AtomicU64::new(0),
        refused: std::sync::Mutex::default(),
        gpsd_version: crate::protocol::reply::Reply::gpsd_version(&config.gpsd_release).to_line(),
        marks: std::sync::Mutex::new(mark_rate::MarkRate::new(config.max_marks_per_second)),
    });
    let Listeners { unix, tcp } = listeners;
    {
        let slots = Arc::new(Semaphore::new(config.max_clients));
        let (shared, cancel, t) = (shared.clone(), cancel.clone(), tracker.clone());
        tracker.spawn(async move {
            let mut failures = LogRate::default();
            loop {
                let accepted = tokio::select! {
                    _ = cancel.cancelled() => break,
                    a = unix.listener.accept() => a,
                };
                match accepted {
                    Ok((stream, _)) => {
                        let peer = control::Peer::of(&stream)
                            .inspect_err(|e| tracing::warn!("client credentials unreadable: {e}"))
                            .ok();
                        match client_socket::ClientSocket::from_tokio(stream) {
                            Ok(stream) => client::admit(stream, Access::Full, peer, &shared, &slots, &cancel, &t),
                            Err(e) => tracing::warn!("client connection unusable: {e}"),
                        }
                    }
                    Err(e) => accept_failed(e, &mut failures).await,
                }
            }
            // Dropping the bound socket here removes its path (unless systemd owns it).
            drop(unix);
        });
    }
    if let Some(tcp) = tcp {
        let slots = Arc::new(Semaphore::new(config.max_tcp_clients));
        let (shared, cancel, t) = (shared.clone(), cancel, tracker.clone());
        tracker.spawn(async move {
            let mut failures = LogRate::default();
            loop {
                let accepted = tokio::select! {
                    _ = cancel.cancelled() => break,
                    a = tcp.accept() => a,
                };
                match accepted {
                    Ok((stream, peer)) if peer.ip().is_loopback() => {
                        let _ = stream.set_nodelay(true);
                        client::admit(stream, Access::ReadOnly, None, &shared, &slots, &cancel, &t)
                    }
                    Ok((_, peer)) => tracing::warn!(%peer, "refused a TCP client that is not on loopback"),
                    Err(e) => accept_failed(e, &mut failures).await,
                }
            }
        });
    }
    ServerHandle { shared }
}

/// accept() fails for resource exhaustion (EMFILE and friends): say so (once per [`log_rate::LOG_INTERVAL`], with
/// the count of the others) and give the system a moment.
async fn accept_failed(e: std::io::Error, failures: &mut LogRate) {
    if let Some(unlogged) = failures.event(tokio::time::Instant::now()) {
        tracing::warn!("{}", with_unlogged(format_args!("accept failed: {e}"), unlogged));
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
}

#[cfg(test)]
mod tests;
