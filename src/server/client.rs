//! One client connection: a reader/dispatcher task and its own writer task, which also streams the pose.

use super::control::Peer;
use super::line_reader::{Incoming, LineReader};
use super::log_rate::with_unlogged;
use super::nav_requests::{self, NavHandle, NavSession};
use super::token_bucket::TokenBucket;
use super::{MarkQuery, Shared};
use crate::navigation::{NavEvent, NavStatus};
use crate::protocol::nav::{NavEventReply, NavReply};
use crate::protocol::reply::{DeviceReport, DeviceSummary, DevicesReply, MarksReply, Reply, StatusReply, WatchReply};
use crate::protocol::request::{looks_like_http, parse_request, Request, RequestError, TpvEvery, WatchState};
use crate::protocol::snapshot::PoseSnapshot;
use crate::protocol::MAX_REQUEST_LEN;
use bytes::{Buf, Bytes};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};
use tokio::sync::{broadcast, mpsc, oneshot, watch, OwnedSemaphorePermit, Semaphore};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// How long a landmark request may wait for the estimator's task.
const MARK_TIMEOUT: Duration = Duration::from_secs(2);

/// What a listener's clients may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Access {
    /// The Unix socket, whose permissions say who may connect: every request.
    Full,
    /// The loopback TCP port, open to every local user and to any web page a local browser shows: only requests
    /// that change nothing, and a first line that looks like HTTP closes the connection.
    ReadOnly,
}

pub(super) fn admit<S>(
    stream: S,
    access: Access,
    peer: Option<Peer>,
    shared: &Arc<Shared>,
    slots: &Arc<Semaphore>,
    cancel: &CancellationToken,
    tracker: &TaskTracker,
) where
    S: AsyncRead + AsyncWrite + Send + Unpin + 'static,
{
    let shared = shared.clone();
    match slots.clone().try_acquire_owned() {
        Ok(permit) => {
            let cancel = cancel.child_token();
            tracker.spawn(serve(stream, access, peer, shared, permit, cancel));
        }
        Err(_) => {
            let refused = shared.refused.lock().map(|mut r| r.event(Instant::now()));
            if let Ok(Some(unlogged)) = refused {
                let message = "client refused: the maximum number of clients is connected";
                tracing::warn!("{}", with_unlogged(message, unlogged));
            }
            let timeout = shared.limits.write_timeout;
            tracker.spawn(async move {
                let mut stream = stream;
                let line = Reply::error("too many clients; try again later").to_line();
                let _ = tokio::time::timeout(timeout, stream.write_all(&line)).await;
            });
        }
    }
}

/// Why a connection ended, for the log.
#[derive(Debug)]
enum End {
    ClientClosed,
    Shutdown,
    FellBehind,
    Writer(WriteEnd),
    Flood,
    /// Neither watching nor sending anything for the idle timeout.
    Idle,
    /// A read-only client's first line was HTTP.
    Http,
    ReadError(std::io::Error),
}

/// Why the writer stopped.
#[derive(Debug)]
enum WriteEnd {
    /// Its queue closed: the connection is over.
    Done,
    /// Told to stop (shutdown, or the reader gave up on the client).
    Stopped,
    Failed(std::io::Error),
    TimedOut,
}

async fn serve<S>(
    stream: S,
    access: Access,
    peer: Option<Peer>,
    shared: Arc<Shared>,
    permit: OwnedSemaphorePermit,
    cancel: CancellationToken,
) where
    S: AsyncRead + AsyncWrite + Send + Unpin + 'static,
{
    let _permit = permit;
    shared.clients.fetch_add(1, Ordering::Relaxed);
    let (read_half, write_half) = tokio::io::split(stream);
    let (out, queue) = mpsc::channel::<Outgoing>(shared.limits.queue);
    let writer = Writer {
        w: write_half,
        queue,
        pose: shared.sources.pose.clone(),
        nav: shared.sources.nav.clone(),
        nav_stream: None,
        watch: WatchState::default(),
        last_sent: None,
        tpv_sent: None,
        timeout: shared.limits.write_timeout,
    };
    let mut writer = tokio::spawn(writer.run(cancel.clone()));
    let mut conn = Connection {
        shared: &shared,
        out,
        watch: WatchState::default(),
        flood: TokenBucket::new(shared.limits.requests_per_second),
        nav: NavSession { peer, lease: None },
        access,
        requests: 0,
    };
    let end = tokio::select! {
        end = conn.run(read_half, &cancel) => end,
        written = &mut writer => End::Writer(written.unwrap_or(WriteEnd::Done)),
    };
    match &end {
        End::ClientClosed | End::Shutdown | End::Writer(WriteEnd::Done | WriteEnd::Stopped) => {
            tracing::debug!(?end, "client disconnected")
        }
        End::ReadError(e) | End::Writer(WriteEnd::Failed(e)) => tracing::debug!("client connection failed: {e}"),
        End::Http => tracing::info!("closed a TCP connection that spoke HTTP (nothing in it was acted on)"),
        End::Idle => tracing::debug!("idle client disconnected"),
        End::FellBehind | End::Flood | End::Writer(WriteEnd::TimedOut) => {
            shared.dropped.fetch_add(1, Ordering::Relaxed);
            tracing::info!(?end, "client cut off");
        }
    }
    let Connection { out, .. } = conn;
    drop(out);
    if !matches!(end, End::Writer(_)) {
        if matches!(end, End::FellBehind | End::Shutdown) {
            // Do not wait for a client that is not reading.
            cancel.cancel();
        }
        let _ = writer.await;
    }
    shared.clients.fetch_sub(1, Ordering::Relaxed);
}

/// What the reader hands its writer, in order.
#[derive(Debug)]
enum Outgoing {
    /// A reply line.
    Line(Bytes),
    /// The client's streaming options changed (queued after the WATCH reply, so the reply goes out first).
    Watch(WatchState),
}

/// The client's writer: reply lines from the reader's queue, and the pose stream, which it takes from the watch
/// channel itself so that a published pose costs one task wake-up and one write per watching client. Every write
/// must finish within `timeout`; the first failure or timeout ends the connection.
struct Writer<W> {
    w: W,
    queue: mpsc::Receiver<Outgoing>,
    pose: watch::Receiver<Arc<PoseSnapshot>>,
    /// The navigation task, when navigation is configured.
    nav: Option<NavHandle>,
    /// While the client watches NAV: the navigator's status and its events.
    nav_stream: Option<NavStream>,
    watch: WatchState,
    last_sent: Option<Instant>,
    /// The snapshot's `tpv_due` when this client's last TPV went out.
    tpv_sent: Option<u64>,
    timeout: Duration,
}

impl<W: AsyncWrite + Unpin> Writer<W> {
    async fn run(mut self, stop: CancellationToken) -> WriteEnd {
        // A rate-limited watcher with a pose waiting for its slot.
        let mut due: Option<Instant> = None;
        // Made once: a fresh `cancelled()` per turn locks the token's tree for every pose written.
        let stopped = stop.cancelled();
        tokio::pin!(stopped);
        let end = loop {
            let watching = self.watch.streams_pose();
            let step = tokio::select! {
                biased;
                _ = &mut stopped => break WriteEnd::Stopped,
                out = self.queue.recv() => match out {
                    None => break WriteEnd::Done,
                    Some(Outgoing::Line(line)) => self.write(&line).await,
                    Some(Outgoing::Watch(state)) => self.rewatch(state).await,
                },
                item = next_nav(&mut self.nav_stream), if self.nav_stream.is_some() => match item {
                    NavItem::Event(event) => self.write(&Reply::NavEvent(NavEventReply { event }).to_line()).await,
                    NavItem::Missed(missed) => {
                        tracing::info!(missed, "a NAV watcher fell behind the navigation events");
                        let message = format!("{missed} navigation events were missed: the client reads too slowly");
                        self.write(&Reply::error(message).to_line()).await
                    }
                    NavItem::Status => self.write_nav_status().await,
                    // The navigation task is gone: the daemon is shutting down.
                    NavItem::Ended => {
                        self.nav_stream = None;
                        Ok(())
                    }
                },
                changed = self.pose.changed(), if watching && due.is_none() => match changed {
                    Ok(()) => match self.rate_slot() {
                        Some(at) => {
                            due = Some(at);
                            Ok(())
                        }
                        None => self.stream_latest().await,
                    },
                    // The fusion task is gone: the daemon is shutting down.
                    Err(_) => break WriteEnd::Stopped,
                },
                _ = sleep_until_some(due), if due.is_some() => {
                    due = None;
                    self.stream_latest().await
                },
            };
            if let Err(end) = step {
                break end;
            }
            if !self.watch.streams_pose() {
                due = None;
            }
        };
        if matches!(end, WriteEnd::Done) {
            let _ = tokio::time::timeout(self.timeout, self.w.shutdown()).await;
        }
        end
    }

    async fn write(&mut self, line: &[u8]) -> Result<(), WriteEnd> {
        match tokio::time::timeout(self.timeout, self.w.write_all(line)).await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(WriteEnd::Failed(e)),
            Err(_) => {
                tracing::info!("client write timed out after {:?}: disconnecting it", self.timeout);
                Err(WriteEnd::TimedOut)
            }
        }
    }

    /// Writes all of `buf` (several lines, in one system call where the stream takes vectored writes) within the
    /// write timeout.
    async fn write_buf(&mut self, mut buf: impl bytes::Buf) -> Result<(), WriteEnd> {
        match tokio::time::timeout(self.timeout, self.w.write_all_buf(&mut buf)).await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(WriteEnd::Failed(e)),
            Err(_) => {
                tracing::info!("client write timed out after {:?}: disconnecting it", self.timeout);
                Err(WriteEnd::TimedOut)
            }
        }
    }

    /// New streaming options; a stream that starts begins with the current pose, like gpsd, rather than waiting
    /// for the next update.
    async fn rewatch(&mut self, state: WatchState) -> Result<(), WriteEnd> {
        let was = std::mem::replace(&mut self.watch, state);
        if state.tpv && !was.tpv {
            self.tpv_sent = None;
        }
        if !state.nav {
            self.nav_stream = None;
        } else if self.nav_stream.is_none() {
            // The reader only lets `nav` through when navigation is configured.
            if let Some(nav) = &self.nav {
                let mut stream = NavStream {
                    status: nav.status.clone(),
                    events: nav.events.subscribe(),
                };
                stream.status.borrow_and_update();
                self.nav_stream = Some(stream);
                self.write_nav_status().await?;
            }
        }
        if state.streams_pose() && !was.streams_pose() {
            if self.pose.borrow().seq > 0 {
                return self.stream_latest().await;
            }
            self.pose.borrow_and_update();
        }
        Ok(())
    }

    /// When the next streamed object may go out, if not now.
    fn rate_slot(&self) -> Option<Instant> {
        let rate = self.watch.rate?;
        let next = self.last_sent? + Duration::from_secs_f64(1.0 / rate);
        (next > Instant::now()).then_some(next)
    }

    async fn write_nav_status(&mut self) -> Result<(), WriteEnd> {
        let Some(stream) = self.nav_stream.as_mut() else {
            return Ok(());
        };
        let status = stream.status.borrow_and_update().clone();
        self.write(&Reply::Nav(NavReply { status }).to_line()).await
    }

    /// Writes the newest snapshot's lines this client streams: its POSE, and its TPV if the snapshot bears one
    /// (every pose, or one per receiver epoch as gpsd sends; a stream that starts begins with one).
    async fn stream_latest(&mut self) -> Result<(), WriteEnd> {
        let snapshot = self.pose.borrow_and_update().clone();
        let tpv = self.watch.tpv && (self.watch.tpv_every == TpvEvery::Pose || self.tpv_sent != Some(snapshot.tpv_due));
        if !(self.watch.pose || tpv) {
            return Ok(());
        }
        self.last_sent = Some(Instant::now());
        if tpv {
            self.tpv_sent = Some(snapshot.tpv_due);
        }
        match (self.watch.pose, tpv) {
            (true, true) => self.write_buf(snapshot.pose_line().chain(snapshot.tpv_line())).await,
            (true, false) => self.write(&snapshot.pose_line()).await,
            (false, true) => self.write(&snapshot.tpv_line()).await,
            (false, false) => Ok(()),
        }
    }
}

struct Connection<'a> {
    shared: &'a Shared,
    out: mpsc::Sender<Outgoing>,
    watch: WatchState,
    flood: TokenBucket,
    nav: NavSession,
    access: Access,
    /// Lines other than blank ones read so far.
    requests: u64,
}

impl Connection<'_> {
    async fn run<R: AsyncRead + Unpin>(&mut self, read_half: R, cancel: &CancellationToken) -> End {
        let mut reader = LineReader::new(read_half, MAX_REQUEST_LEN + 2);
        if let Err(end) = self.send(self.version_line()) {
            return end;
        }
        let idle = self.shared.limits.idle_timeout;
        let mut idle_at = Instant::now() + idle;
        loop {
            let step = tokio::select! {
                biased;
                _ = cancel.cancelled() => return End::Shutdown,
                incoming = reader.next() => {
                    idle_at = Instant::now() + idle;
                    match incoming {
                        Ok(incoming) => self.incoming(incoming).await,
                        Err(e) => Err(End::ReadError(e)),
                    }
                },
                // A client that holds a slot without using it (a watcher uses it all the time).
                _ = tokio::time::sleep_until(idle_at), if !self.watch.enabled() => Err(End::Idle),
            };
            if let Err(end) = step {
                return end;
            }
        }
    }

    /// The VERSION line: locd's on the Unix socket, gpsd's on the gpsd-compatible TCP listener.
    fn version_line(&self) -> Bytes {
        match self.access {
            Access::Full => Reply::version().to_line(),
            Access::ReadOnly => self.shared.gpsd_version.clone(),
        }
    }

    /// Queues a line for the writer; a full queue means the client is not keeping up.
    fn send(&self, line: Bytes) -> Result<(), End> {
        self.queue(Outgoing::Line(line))
    }

    fn queue(&self, out: Outgoing) -> Result<(), End> {
        self.out.try_send(out).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => End::FellBehind,
            mpsc::error::TrySendError::Closed(_) => End::Writer(WriteEnd::Done),
        })
    }

    async fn incoming(&mut self, incoming: Incoming) -> Result<(), End> {
        match incoming {
            Incoming::Closed => Err(End::ClientClosed),
            Incoming::Skipped => self.charge(),
            Incoming::TooLong => {
                self.charge()?;
                self.send(Reply::error(RequestError::TooLong.to_string()).to_line())
            }
            Incoming::Line(line) => {
                if line.iter().all(|b| b.is_ascii_whitespace()) {
                    return Ok(());
                }
                self.requests += 1;
                if self.access == Access::ReadOnly && self.requests == 1 && looks_like_http(&line) {
                    return Err(End::Http);
                }
                self.charge()?;
                let reply = match parse_request(&line) {
                    // Motion requests go on to the authoriser, whose refusal says "not authorised".
                    Ok(request)
                        if self.access == Access::ReadOnly && request.changes_state() && !request.is_motion() =>
                    {
                        Reply::error(
                            "this request changes the daemon's state: send it on the Unix socket, not over TCP",
                        )
                        .to_line()
                    }
                    Ok(request) => self.answer(request).await?,
                    Err(e) => Reply::error(e.to_string()).to_line(),
                };
                if reply.is_empty() {
                    return Ok(());
                }
                self.send(reply)
            }
        }
    }

    /// Counts one request against the flood limit; over it, the client is told and cut off.
    fn charge(&mut self) -> Result<(), End> {
        if self.flood.take(Instant::now()) {
            return Ok(());
        }
        let _ = self.send(Reply::error("too many requests; disconnecting").to_line());
        Err(End::Flood)
    }

    async fn answer(&mut self, request: Request) -> Result<Bytes, End> {
        let sources = &self.shared.sources;
        Ok(match request {
            Request::Version => self.version_line(),
            Request::Pose => sources.pose.borrow().pose_line(),
            Request::Watch(change) => {
                let was = self.watch;
                if let Some(change) = change {
                    if change.nav == Some(true) && sources.nav.is_none() {
                        return Ok(Reply::error(
                            "no NAV to watch: navigation is not configured ([navigation] and [robot])",
                        )
                        .to_line());
                    }
                    self.watch = self.watch.apply(&change);
                }
                let reply = Reply::Watch(WatchReply {
                    enable: self.watch.enabled(),
                    pose: self.watch.pose,
                    json: self.watch.tpv,
                    nav: self.watch.nav,
                    rate: self.watch.rate,
                    tpv: self.watch.tpv.then_some(self.watch.tpv_every),
                })
                .to_line();
                if self.watch != was {
                    self.send(reply)?;
                    self.queue(Outgoing::Watch(self.watch))?;
                    return Ok(Bytes::new());
                }
                reply
            }
            Request::Status => Reply::Status(StatusReply {
                devices: sources
                    .devices
                    .iter()
                    .map(|d| DeviceReport::from(&*d.borrow()))
                    .collect(),
                estimator: sources.estimator.borrow().clone(),
                clients: self.shared.clients.load(Ordering::Relaxed),
                clients_dropped: self.shared.dropped.load(Ordering::Relaxed),
                marks_refused: self.shared.marks.lock().map_or(0, |m| m.refused()),
                uptime: Some(sources.clock.now()),
                recording: sources.recording.borrow().clone(),
            })
            .to_line(),
            Request::Devices => Reply::Devices(DevicesReply {
                devices: sources
                    .devices
                    .iter()
                    .map(|d| DeviceSummary::from(&*d.borrow()))
                    .collect(),
            })
            .to_line(),
            Request::Mark(mark) => {
                let admitted = match self.shared.marks.lock() {
                    Ok(mut rate) => rate.admit(Instant::now()),
                    Err(_) => Err("the mark limit is unavailable".to_string()),
                };
                if let Err(refusal) = admitted {
                    return Ok(Reply::error(refusal).to_line());
                }
                let (tx, rx) = oneshot::channel();
                let query = MarkQuery::Mark {
                    label: mark.label,
                    reply: tx,
                };
                match ask(&sources.marks, query, rx).await {
                    Ok(Ok(mark)) => Reply::Mark(crate::protocol::reply::MarkReply { mark }).to_line(),
                    Ok(Err(e)) => Reply::error(format!("mark not stored: {e}")).to_line(),
                    Err(e) => Reply::error(e.to_string()).to_line(),
                }
            }
            request @ (Request::Nav | Request::Goto(_) | Request::Route(_) | Request::Stop) => {
                let marks = if nav_requests::names_a_mark(&request) {
                    let (tx, rx) = oneshot::channel();
                    match ask(&sources.marks, MarkQuery::List { reply: tx }, rx).await {
                        Ok(marks) => marks,
                        Err(e) => return Ok(Reply::error(format!("cannot look the mark up: {e}")).to_line()),
                    }
                } else {
                    Vec::new()
                };
                let (nav, control) = (sources.nav.as_ref(), &sources.control);
                nav_requests::answer(request, nav, control, &mut self.nav, &marks).await
            }
            Request::Marks => {
                let (tx, rx) = oneshot::channel();
                match ask(&sources.marks, MarkQuery::List { reply: tx }, rx).await {
                    Ok(marks) => Reply::Marks(MarksReply { marks }).to_line(),
                    Err(e) => Reply::error(e.to_string()).to_line(),
                }
            }
        })
    }
}

/// Why a landmark request got no answer from the estimator's task.
#[derive(Debug, thiserror::Error)]
enum AskError {
    #[error("the estimator is busy; try again")]
    Busy,
    #[error("landmarks are unavailable (the estimator is not running)")]
    Unavailable,
    #[error("the estimator did not answer in time")]
    NoAnswer,
}

async fn ask<T>(to: &mpsc::Sender<MarkQuery>, query: MarkQuery, reply: oneshot::Receiver<T>) -> Result<T, AskError> {
    tokio::time::timeout(MARK_TIMEOUT, to.send(query))
        .await
        .map_err(|_| AskError::Busy)?
        .map_err(|_| AskError::Unavailable)?;
    tokio::time::timeout(MARK_TIMEOUT, reply)
        .await
        .map_err(|_| AskError::NoAnswer)?
        .map_err(|_| AskError::Unavailable)
}

/// The navigator's channels a NAV watcher reads.
struct NavStream {
    status: watch::Receiver<NavStatus>,
    events: broadcast::Receiver<NavEvent>,
}

/// What a NAV watcher is woken for.
enum NavItem {
    Event(NavEvent),
    /// This many events were lost to a slow reader.
    Missed(u64),
    /// The status changed.
    Status,
    Ended,
}

/// The next event, before a status change that happened with it.
async fn next_nav(stream: &mut Option<NavStream>) -> NavItem {
    let Some(stream) = stream else {
        return std::future::pending().await;
    };
    tokio::select! {
        biased;
        event = stream.events.recv() => match event {
            Ok(event) => NavItem::Event(event),
            Err(broadcast::error::RecvError::Lagged(missed)) => NavItem::Missed(missed),
            Err(broadcast::error::RecvError::Closed) => NavItem::Ended,
        },
        changed = stream.status.changed() => match changed {
            Ok(()) => NavItem::Status,
            Err(_) => NavItem::Ended,
        },
    }
}

async fn sleep_until_some(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
