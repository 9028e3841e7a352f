//! The Zenoh session and what it publishes, on Zenoh's own runtime.
//!
//! The daemon runs on one current-thread runtime, which Zenoh does not support; the publisher runs on Zenoh's `app`
//! runtime instead, which the daemon hands all of Zenoh's other runtimes over to (`runtimes`): one thread for the
//! publisher and Zenoh's links alike. Nothing crosses back to the daemon but what it already shares with every
//! reader: the pose `watch` channel (the newest snapshot is taken at each tick of
//! `rate_hz`; a snapshot published in between is skipped, never queued), the devices' status channels, and the
//! landmark queue for a marks query (`try_send`: a full queue answers the query with an error instead of waiting).
//! Every put uses congestion control "drop": a sample that finds the link's queue full (a stalled or slow network)
//! is dropped, never waited for. A router that goes away is reconnected by Zenoh's own connector (retried every
//! 200 to 500 ms), and the liveliness tokens and publishers are declared again on the new link. So nothing here can
//! hold up the fusion task or a socket client.

use super::cdr::CdrWriter;
use super::rmw_keys::{self, PublisherQos, RosGraph, RosType};
use super::ros_messages::{self, Stamp};
use super::schedule::{period, Schedule};
use super::wake_timer::WakeTimer;
use super::{ZenohConfig, ZenohMode};
use crate::devices::status::DeviceStatus;
use crate::protocol::reply::{MarksReply, Reply};
use crate::protocol::snapshot::PoseSnapshot;
use crate::server::MarkQuery;
use bytes::{Bytes, BytesMut};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::{mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::sample::Locality;
use zenoh::{Session, Wait};

/// What the publisher reads.
pub struct ZenohSources {
    pub pose: watch::Receiver<Arc<PoseSnapshot>>,
    pub devices: Vec<watch::Receiver<DeviceStatus>>,
    pub marks: mpsc::Sender<MarkQuery>,
}

/// How long a marks query waits for the landmark store's answer.
const MARKS_TIMEOUT: Duration = Duration::from_secs(2);
/// Between two attempts to open the session when opening fails (an endpoint to listen on is taken, ...).
const REOPEN_PERIOD: Duration = Duration::from_secs(2);
/// The history depth the publishers declare (ROS's default profile: reliable, volatile, keep last 10).
const QOS: PublisherQos = PublisherQos { depth: 10 };

/// Starts the publisher on Zenoh's `app` runtime; a task on `tracker` ends when the publisher does, so shutdown
/// waits for it.
///
/// On Zenoh's runtime, not one of its own: with Zenoh's runtimes handed over to `app`'s one thread
/// ([`super::runtimes`]), the publisher's timer, its puts and Zenoh's write of them are one thread's work, one
/// wake-up a tick. A put only queues its sample in the link's batch; the `tx` task that writes the batch runs on the
/// same thread once the tick's puts are done, so it finds them all there and writes them at once. (With a thread of
/// its own, each tick woke both the publisher's thread and Zenoh's `tx` thread.)
pub fn spawn(config: ZenohConfig, sources: ZenohSources, cancel: CancellationToken, tracker: &TaskTracker) {
    let publisher = zenoh_runtime::ZRuntime::Application.spawn(run(config, sources, cancel));
    tracker.spawn(async move {
        if let Err(e) = publisher.await {
            tracing::error!("zenoh: the publisher failed: {e}");
        }
    });
}

/// The Zenoh configuration of `[zenoh]`.
fn session_config(config: &ZenohConfig) -> zenoh::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let list = |endpoints: &[String]| serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".into());
    c.insert_json5("mode", &format!("{:?}", mode_name(config.mode)))?;
    c.insert_json5("connect/endpoints", &list(&config.connect))?;
    c.insert_json5("listen/endpoints", &list(&config.listen))?;
    // Open at once whether a router answers or not, and keep trying it: the robot does not wait for the network.
    c.insert_json5("connect/timeout_ms", "0")?;
    c.insert_json5("connect/exit_on_failure", "false")?;
    c.insert_json5(
        "connect/retry",
        r#"{ period_init_ms: 200, period_max_ms: 500, period_increase_factor: 2 }"#,
    )?;
    // Routers are configured, not looked for on the robot's network; rmw_zenoh's nodes do the same.
    c.insert_json5("scouting/multicast/enabled", "false")?;
    Ok(c)
}

fn mode_name(mode: ZenohMode) -> &'static str {
    match mode {
        ZenohMode::Peer => "peer",
        ZenohMode::Client => "client",
    }
}

async fn open(config: &ZenohConfig, cancel: &CancellationToken) -> Option<Session> {
    loop {
        let attempt = async {
            let c = session_config(config)?;
            zenoh::open(c).await
        };
        match attempt.await {
            Ok(session) => return Some(session),
            Err(e) => tracing::warn!("zenoh: cannot open the session ({e}); trying again in {REOPEN_PERIOD:?}"),
        }
        tokio::select! {
            _ = cancel.cancelled() => return None,
            _ = tokio::time::sleep(REOPEN_PERIOD) => {}
        }
    }
}

/// One topic: its publisher, its GID, how many samples it has put, and the storage its messages are written in.
struct Topic {
    publisher: Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    /// Where the next message is written (the previous message's allocation, once Zenoh has let go of it).
    storage: BytesMut,
    /// The previous message's length: room enough for the next one, as a topic's messages keep their size.
    last_len: usize,
}

impl Topic {
    fn new(publisher: Publisher<'static>, gid: [u8; 16]) -> Topic {
        Topic {
            publisher,
            gid,
            sequence: 0,
            storage: BytesMut::new(),
            last_len: 0,
        }
    }

    /// The message `write` writes (None if it declines), written where the previous one was.
    fn message(&mut self, write: impl FnOnce(&mut CdrWriter) -> bool) -> Option<Bytes> {
        let mut w = CdrWriter::reusing(std::mem::take(&mut self.storage), self.last_len);
        let written = write(&mut w);
        let (message, storage) = w.split();
        self.storage = storage;
        written.then(|| {
            self.last_len = message.len();
            message
        })
    }

    /// Puts one sample with rmw_zenoh's attachment (source time `time_ns`), in the publisher's encoding.
    /// Synchronous: with congestion control "drop", a put that finds no free batch waits at most Zenoh's
    /// `wait_before_drop` (1 ms) and is dropped.
    fn put(&mut self, payload: Bytes, time_ns: i64) {
        self.sequence += 1;
        let attachment = rmw_keys::attachment(self.sequence, time_ns, &self.gid);
        let put = self
            .publisher
            .put(ZBytes::from(payload))
            .attachment(ZBytes::from(attachment));
        if let Err(e) = put.wait() {
            tracing::debug!("zenoh: {} not put: {e}", self.publisher.key_expr());
        }
    }
}

fn now_ns() -> i64 {
    let since = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
    i64::try_from(since.as_nanos()).unwrap_or(i64::MAX)
}

/// Everything declared on the session; dropping it undeclares it all.
struct Declared {
    odom: Topic,
    pose: Topic,
    fix: Topic,
    tf: Topic,
    diagnostics: Topic,
    json_pose: Topic,
    _marks: zenoh::query::Queryable<()>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

/// A publisher on `key` as every topic's is declared: its key expression declared first, so that a put hands the
/// session's routing the key's numeric id, by which it finds the key's cached route, instead of its text (about 100
/// bytes for a ROS topic) to copy and look up chunk by chunk; only to other sessions (locd subscribes to nothing of
/// its own); congestion control "drop"; `encoding` for every sample.
async fn declare_publisher(session: &Session, key: String, encoding: Encoding) -> zenoh::Result<Publisher<'static>> {
    let key = session.declare_keyexpr(key).await?;
    session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Drop)
        .allowed_destination(Locality::Remote)
        .encoding(encoding)
        .await
}

/// Declares the ROS publishers, each with its liveliness token and its entity id.
struct RosDeclarer<'a> {
    session: &'a Session,
    graph: &'a RosGraph,
    zid: [u8; 16],
    tokens: &'a mut Vec<zenoh::liveliness::LivelinessToken>,
    entity: u32,
}

impl RosDeclarer<'_> {
    async fn topic(&mut self, topic: &str, ty: RosType) -> zenoh::Result<Topic> {
        self.entity += 1;
        let token = self.graph.publisher_token(self.entity, topic, &ty, QOS);
        self.tokens.push(self.session.liveliness().declare_token(token).await?);
        let key = self.graph.topic_key(topic, &ty);
        let publisher = declare_publisher(self.session, key, Encoding::APPLICATION_CDR).await?;
        Ok(Topic::new(publisher, rmw_keys::publisher_gid(&self.zid, self.entity)))
    }
}

async fn declare(session: &Session, config: &ZenohConfig, marks: mpsc::Sender<MarkQuery>) -> zenoh::Result<Declared> {
    let zid = session.zid();
    let graph = RosGraph {
        domain_id: config.domain_id,
        session_id: zid.to_string(),
        namespace: config.namespace.clone(),
    };
    let mut tokens = vec![session.liveliness().declare_token(graph.node_token()).await?];
    let mut ros = RosDeclarer {
        session,
        graph: &graph,
        zid: zid.to_le_bytes(),
        tokens: &mut tokens,
        entity: 0,
    };
    let odom = ros.topic("odom", rmw_keys::ODOMETRY).await?;
    let pose = ros.topic("pose", rmw_keys::POSE_WITH_COVARIANCE_STAMPED).await?;
    let fix = ros.topic("fix", rmw_keys::NAV_SAT_FIX).await?;
    let tf = ros.topic("tf", rmw_keys::TF_MESSAGE).await?;
    let diagnostics = ros.topic("diagnostics", rmw_keys::DIAGNOSTIC_ARRAY).await?;
    let zid = ros.zid;
    let ns = &config.namespace;
    let json_pose = Topic::new(
        declare_publisher(session, format!("locd/{ns}/pose"), Encoding::APPLICATION_JSON).await?,
        rmw_keys::publisher_gid(&zid, 0),
    );
    // Answered by a task of their own, started from Zenoh's callback: the publisher's loop waits for its timer
    // alone.
    let marks_key = format!("locd/{ns}/marks");
    let runtime = tokio::runtime::Handle::current();
    let reply_key = marks_key.clone();
    let marks = session
        .declare_queryable(marks_key)
        .callback(move |query| {
            runtime.spawn(answer_marks(query, reply_key.clone(), marks.clone()));
        })
        .await?;
    Ok(Declared {
        odom,
        pose,
        fix,
        tf,
        diagnostics,
        json_pose,
        _marks: marks,
        _tokens: tokens,
    })
}

async fn run(config: ZenohConfig, mut sources: ZenohSources, cancel: CancellationToken) {
    let Some(session) = open(&config, &cancel).await else {
        return;
    };
    let mut declared = match declare(&session, &config, sources.marks.clone()).await {
        Ok(d) => d,
        Err(e) => {
            tracing::error!("zenoh: declaring the topics failed ({e}); nothing is published");
            let _ = session.close().await;
            return;
        }
    };
    tracing::info!(
        "zenoh: publishing /{ns}/odom, /{ns}/pose, /{ns}/fix, /{ns}/tf, /{ns}/diagnostics (ROS domain {}) and \
         locd/{ns}/pose as {} {}",
        config.domain_id,
        session.zid(),
        mode_name(config.mode),
        ns = config.namespace
    );
    let mut schedule = Schedule::new(
        Instant::now(),
        period(config.rate_hz),
        period(config.diagnostics_rate_hz),
    );
    let mut timer = WakeTimer::on_current_runtime();
    let mut published_seq = 0u64;
    // One wait for the whole run, not one a tick (each would register with the token and unregister again); polled
    // after the timer, so that a tick's wake-up does not poll it as well.
    let cancelled = cancel.cancelled();
    tokio::pin!(cancelled);
    loop {
        tokio::select! {
            biased;
            _ = timer.sleep_until(schedule.next_wake()) => {
                let due = schedule.due(Instant::now());
                let snapshot = sources.pose.borrow_and_update().clone();
                let mut tick = Tick::default();
                if due.pose && snapshot.seq != published_seq && snapshot.seq != 0 {
                    published_seq = snapshot.seq;
                    tick.pose(&mut declared, &snapshot);
                }
                if due.diagnostics {
                    let stamp = Stamp::of(snapshot.wall.unwrap_or_else(SystemTime::now));
                    let devices = &sources.devices;
                    tick.diagnostics = declared.diagnostics.message(|w| {
                        ros_messages::diagnostics(w, devices.iter().map(|d| d.borrow()), &snapshot, stamp);
                        true
                    });
                }
                tick.put(&mut declared, now_ns());
            }
            _ = &mut cancelled => break,
        }
    }
    drop(declared);
    let _ = session.close().await;
}

/// A tick's samples, built before any is put so that the puts follow each other without a pause: where Zenoh's
/// `tx` task runs on another thread than the publisher (a `ZENOH_RUNTIME` of the user's), the first put wakes it
/// and it then finds most of the others already queued.
#[derive(Default)]
struct Tick {
    odom: Option<Bytes>,
    tf: Option<Bytes>,
    pose: Option<Bytes>,
    fix: Option<Bytes>,
    json_pose: Option<Bytes>,
    diagnostics: Option<Bytes>,
}

impl Tick {
    /// The pose topics of `snapshot` (none before the first pose with a UTC time).
    fn pose(&mut self, declared: &mut Declared, snapshot: &PoseSnapshot) {
        let Some(wall) = snapshot.wall else {
            return;
        };
        let stamp = Stamp::of(wall);
        self.odom = declared.odom.message(|w| {
            ros_messages::odometry(w, snapshot, stamp);
            true
        });
        self.tf = declared.tf.message(|w| {
            ros_messages::tf(w, snapshot, stamp);
            true
        });
        self.pose = declared.pose.message(|w| ros_messages::global_pose(w, snapshot, stamp));
        self.fix = declared.fix.message(|w| ros_messages::nav_sat_fix(w, snapshot, stamp));
        // The line the socket's clients were sent, shared rather than copied.
        self.json_pose = Some(snapshot.pose_line());
    }

    /// Puts the samples, all with the source time `time_ns` (the tick's).
    fn put(self, declared: &mut Declared, time_ns: i64) {
        let samples = [
            (&mut declared.odom, self.odom),
            (&mut declared.tf, self.tf),
            (&mut declared.pose, self.pose),
            (&mut declared.fix, self.fix),
            (&mut declared.diagnostics, self.diagnostics),
            (&mut declared.json_pose, self.json_pose),
        ];
        for (topic, payload) in samples {
            if let Some(payload) = payload {
                topic.put(payload, time_ns);
            }
        }
    }
}

/// Answers one marks query with the socket's MARKS line, or with why there is none.
/// The reply is keyed `key`, the queryable's own key, whatever wildcard the query used.
async fn answer_marks(query: zenoh::query::Query, key: String, marks: mpsc::Sender<MarkQuery>) {
    let (reply, answer) = oneshot::channel();
    let line = match marks.try_send(MarkQuery::List { reply }) {
        Err(mpsc::error::TrySendError::Full(_)) => Err("the estimator is busy; try again"),
        Err(mpsc::error::TrySendError::Closed(_)) => Err("landmarks are unavailable (the estimator is not running)"),
        Ok(()) => match tokio::time::timeout(MARKS_TIMEOUT, answer).await {
            Ok(Ok(marks)) => Ok(Reply::Marks(MarksReply { marks }).to_line()),
            Ok(Err(_)) => Err("landmarks are unavailable (the estimator is not running)"),
            Err(_) => Err("the estimator did not answer in time"),
        },
    };
    let sent = match line {
        Ok(line) => {
            query
                .reply(key, line.to_vec())
                .encoding(Encoding::APPLICATION_JSON)
                .await
        }
        Err(message) => query.reply_err(message).await,
    };
    if let Err(e) = sent {
        tracing::debug!("zenoh: marks query not answered: {e}");
    }
}
