//! The server against a fake pose source: a test publishes poses into the watch channel the fusion task would own.

use super::*;
use crate::devices::status::DeviceState;
use crate::devices::DeviceKind;
use crate::pose::{Pose, PoseSource};
use crate::protocol::reply::MarkReport;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicUsize;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio::time::{timeout, Instant};

const DEADLINE: Duration = Duration::from_secs(10);

struct Fixture {
    dir: PathBuf,
    socket: PathBuf,
    pose: watch::Sender<Arc<PoseSnapshot>>,
    seq: u64,
    cancel: CancellationToken,
    tracker: TaskTracker,
    handle: ServerHandle,
    tcp: Option<std::net::SocketAddr>,
    /// What the navigation task sends the robot, when the fixture has one.
    robot: Option<mpsc::Receiver<crate::devices::robot::MotionCommand>>,
}

static NEXT: AtomicUsize = AtomicUsize::new(0);

impl Fixture {
    async fn start(tweak: impl FnOnce(&mut ServerConfig)) -> Fixture {
        Fixture::start_with(tweak, None).await
    }

    /// With a navigation task (on the fixture's poses, with a datum) and `control` as `[control]`.
    async fn with_navigation(control: crate::server::control::ControlConfig) -> Fixture {
        Fixture::start_with(|_| {}, Some(control)).await
    }

    /// Navigation configured, and motion allowed to this test's own uid only.
    async fn with_navigation_for(uid: u32) -> Fixture {
        Fixture::with_navigation(crate::server::control::ControlConfig {
            allowed_uids: vec![uid],
            allowed_groups: Vec::new(),
        })
        .await
    }

    async fn start_with(
        tweak: impl FnOnce(&mut ServerConfig),
        navigation: Option<crate::server::control::ControlConfig>,
    ) -> Fixture {
        let dir = std::env::temp_dir().join(format!(
            "locd-server-test-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let mut config = ServerConfig {
            socket: dir.join("locd.sock"),
            ..ServerConfig::default()
        };
        tweak(&mut config);
        let devices = BTreeMap::from([(DeviceKind::Robot, DeviceState::Connected)]);
        let (pose, pose_rx) = watch::channel(Arc::new(PoseSnapshot::initial(devices)));
        let (_, estimator) = watch::channel(EstimatorReport::default());
        let (robot_tx, robot) = watch::channel(DeviceStatus::new(DeviceKind::Robot, "/dev/robot"));
        std::mem::forget(robot_tx);
        let (marks_tx, mut marks_rx) = mpsc::channel(8);
        let cancel = CancellationToken::new();
        let tracker = TaskTracker::new();
        // A fake landmark store answering like the fusion task does.
        {
            let pose_rx = pose_rx.clone();
            let cancel = cancel.clone();
            tracker.spawn(async move {
                let mut stored: Vec<MarkReport> = vec![];
                while let Some(q) = tokio::select! { q = marks_rx.recv() => q, _ = cancel.cancelled() => None } {
                    match q {
                        MarkQuery::Mark { label, reply } => {
                            let p = pose_rx.borrow().pose.clone();
                            let mark = MarkReport {
                                label,
                                t: Some(p.t),
                                time: None,
                                local: (&p.local).into(),
                                global: None,
                                source: p.source,
                            };
                            stored.push(mark.clone());
                            let _ = reply.send(Ok(mark));
                        }
                        MarkQuery::List { reply } => {
                            let _ = reply.send(stored.clone());
                        }
                    }
                }
            });
        }
        let clock = Clock::new();
        let (nav, robot_commands, control) = match navigation {
            None => (None, None, control::Authoriser::default()),
            Some(control) => {
                let (commands, robot_commands) = mpsc::channel(64);
                let (_, sonar) = watch::channel(crate::devices::robot::SonarRing::default());
                let (task, nav) = crate::daemon::navigation_task::NavigationTask::new(
                    crate::navigation::Navigator::new(crate::navigation::NavigationConfig::default()),
                    pose_rx.clone(),
                    sonar,
                    commands,
                    clock,
                );
                tracker.spawn(task.run(cancel.clone()));
                let control = control::Authoriser::new(&control).unwrap();
                (Some(nav), Some(robot_commands), control)
            }
        };
        let sources = ServerSources {
            pose: pose_rx,
            devices: vec![robot],
            estimator,
            marks: marks_tx,
            clock,
            nav,
            control,
            recording: watch::channel(Default::default()).1,
        };
        let listeners = Listeners::acquire(&config).await.unwrap();
        let tcp = listeners.tcp.as_ref().map(|l| l.local_addr().unwrap());
        let handle = super::spawn(listeners, sources, &config, cancel.clone(), &tracker);
        Fixture {
            socket: config.socket.clone(),
            dir,
            pose,
            seq: 0,
            cancel,
            tracker,
            handle,
            tcp,
            robot: robot_commands,
        }
    }

    /// Publishes a pose whose `t` and `local.x` are `x`, bearing a TPV (as the pose after a receiver epoch does).
    fn publish(&mut self, x: f64) {
        self.publish_bearing(x, self.seq + 1);
    }

    /// Publishes a pose between receiver epochs: it bears no TPV of its own.
    fn publish_between_epochs(&mut self, x: f64) {
        let due = self.pose.borrow().tpv_due;
        self.publish_bearing(x, due);
    }

    fn publish_bearing(&mut self, x: f64, tpv_due: u64) {
        self.seq += 1;
        let pose = Pose {
            t: x,
            local: crate::pose::PlanarPose {
                x,
                ..Default::default()
            },
            source: PoseSource::DeadReckoning,
            ..Pose::default()
        };
        let devices = BTreeMap::from([(DeviceKind::Robot, DeviceState::Connected)]);
        let mut snapshot = PoseSnapshot::new(self.seq, pose, devices, None, None);
        snapshot.tpv_due = tpv_due;
        self.pose.send_replace(Arc::new(snapshot));
    }

    async fn stop(self) {
        self.cancel.cancel();
        self.tracker.close();
        timeout(DEADLINE, self.tracker.wait())
            .await
            .expect("server tasks end on cancel");
        assert!(!self.socket.exists(), "socket removed at shutdown");
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

struct Client {
    lines: tokio::io::Lines<BufReader<tokio::net::unix::OwnedReadHalf>>,
    write: tokio::net::unix::OwnedWriteHalf,
}

impl Client {
    async fn connect(path: &Path) -> Client {
        let (r, w) = UnixStream::connect(path).await.unwrap().into_split();
        let mut c = Client {
            lines: BufReader::new(r).lines(),
            write: w,
        };
        let version = c.next().await.expect("VERSION on connect");
        assert_eq!(version["class"], "VERSION");
        c
    }

    async fn send(&mut self, bytes: &[u8]) {
        self.write.write_all(bytes).await.unwrap();
    }

    /// The next object, or None at EOF.
    async fn next(&mut self) -> Option<Value> {
        let line = timeout(DEADLINE, self.lines.next_line())
            .await
            .expect("a line before the deadline");
        let line = line.ok()??;
        assert!(!line.contains("null"), "{line}");
        Some(serde_json::from_str(&line).unwrap())
    }

    async fn request(&mut self, req: &str) -> Value {
        self.send(format!("{req}\n").as_bytes()).await;
        self.next().await.expect("a reply")
    }
}

#[tokio::test]
async fn pose_status_devices_and_marks() {
    let mut f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    let initial = c.request("?POSE;").await;
    assert_eq!(initial["class"], "POSE");
    assert_eq!(initial["local"]["x"], 0.0);
    f.publish(1.5);
    let pose = c.request("?POSE;").await;
    assert_eq!(pose["local"]["x"], 1.5);
    assert_eq!(pose["devices"]["robot"], "connected");
    let status = c.request("?STATUS;").await;
    assert_eq!(status["class"], "STATUS");
    assert_eq!(status["devices"][0]["device"], "robot");
    assert_eq!(status["devices"][0]["path"], "/dev/robot");
    assert_eq!(status["clients"], 1);
    let devices = c.request("?DEVICES;").await;
    assert_eq!(devices["devices"][0]["class"], "DEVICE");
    assert_eq!(devices["devices"][0]["activated"], false);
    let mark = c.request(r#"?MARK={"label":"door 3"}"#).await;
    assert_eq!(mark["class"], "MARK");
    assert_eq!(mark["mark"]["label"], "door 3");
    assert_eq!(mark["mark"]["local"]["x"], 1.5);
    let marks = c.request("?MARKS;").await;
    assert_eq!(marks["marks"].as_array().unwrap().len(), 1);
    f.stop().await;
}

#[tokio::test]
async fn bad_requests_get_errors_and_the_connection_stays() {
    let f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    let mut oversized = b"?MARK={\"label\":\"".to_vec();
    oversized.extend(std::iter::repeat_n(b'a', 5000));
    oversized.extend(b"\"}\n");
    let cases: Vec<(&[u8], &str)> = vec![
        (b"?NOPE;\n", "unknown request"),
        (b"?WATCH={\"enable\":\n", "malformed"),
        (b"POSE\n", "start with '?'"),
        (&oversized, "longer than"),
        (b"\x00\x01\xff\xfe binary\n", "binary"),
        (b"?MARK={\"label\":\"\"}\n", "label"),
    ];
    for (bytes, expected) in cases {
        c.send(bytes).await;
        let reply = c.next().await.expect("an ERROR, not a hang-up");
        assert_eq!(reply["class"], "ERROR", "{reply}");
        assert!(
            reply["message"].as_str().unwrap().contains(expected),
            "{reply} for {expected}"
        );
    }
    // Still served.
    assert_eq!(c.request("?POSE;").await["class"], "POSE");
    f.stop().await;
}

#[tokio::test]
async fn half_line_waits_without_blocking_others() {
    let mut f = Fixture::start(|_| {}).await;
    let mut half = Client::connect(&f.socket).await;
    half.send(b"?PO").await;
    let mut other = Client::connect(&f.socket).await;
    assert_eq!(other.request("?WATCH={\"enable\":true}").await["class"], "WATCH");
    f.publish(2.0);
    assert_eq!(other.next().await.unwrap()["local"]["x"], 2.0);
    half.send(b"SE;\r\n").await;
    assert_eq!(half.next().await.unwrap()["local"]["x"], 2.0);
    f.stop().await;
}

#[tokio::test]
async fn watch_streams_every_update_and_stops() {
    let mut f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    let w = c.request(r#"?WATCH={"enable":true,"pose":true}"#).await;
    assert_eq!(
        (w["class"].as_str(), w["pose"].as_bool(), w["json"].as_bool()),
        (Some("WATCH"), Some(true), Some(false))
    );
    let mut seen = vec![];
    for i in 1..=20 {
        f.publish(i as f64);
        let p = c.next().await.unwrap();
        assert_eq!(p["class"], "POSE");
        seen.push(p["t"].as_f64().unwrap());
    }
    assert_eq!(seen, (1..=20).map(|i| i as f64).collect::<Vec<_>>());
    let off = c.request(r#"?WATCH={"enable":false}"#).await;
    assert_eq!(off["enable"], false);
    f.publish(99.0);
    // The next line is the answer to this request, not a pose.
    assert_eq!(c.request("?VERSION;").await["class"], "VERSION");
    f.stop().await;
}

#[tokio::test]
async fn watch_rate_limits_the_stream() {
    let mut f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    assert_eq!(c.request(r#"?WATCH={"enable":true,"rate":10}"#).await["rate"], 10.0);
    let start = Instant::now();
    let mut x = 0.0;
    while start.elapsed() < Duration::from_secs(1) {
        x += 1.0;
        f.publish(x);
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    f.publish(-1.0);
    let mut count = 0;
    loop {
        let p = c.next().await.unwrap();
        count += 1;
        if p["t"] == -1.0 {
            break;
        }
    }
    // About ten per second (plus the first, sent at once); never one per update (hundreds were published).
    assert!(
        (5..=14).contains(&count),
        "{count} poses in about a second at rate 10 ({x} published)"
    );
    f.stop().await;
}

#[tokio::test]
async fn gpsd_clients_get_tpv() {
    let mut f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    let w = c.request(r#"?WATCH={"enable":true,"json":true}"#).await;
    assert_eq!(w["json"], true);
    assert_eq!(w["pose"], false);
    f.publish(3.0);
    let tpv = c.next().await.unwrap();
    assert_eq!(tpv["class"], "TPV");
    assert_eq!(tpv["mode"], 1, "no global pose yet: no fix");
    f.stop().await;
}

#[tokio::test]
async fn tpv_follows_the_receiver_epochs_unless_every_pose_is_asked_for() {
    let mut f = Fixture::start(|_| {}).await;
    let mut epochs = Client::connect(&f.socket).await;
    let w = epochs.request(r#"?WATCH={"enable":true,"json":true}"#).await;
    assert_eq!(w["tpv"], "epoch");
    let mut every = Client::connect(&f.socket).await;
    let w = every
        .request(r#"?WATCH={"enable":true,"json":true,"tpv":"pose"}"#)
        .await;
    assert_eq!(w["tpv"], "pose");
    for epoch in 0..3 {
        f.publish(f64::from(epoch));
        assert_eq!(every.next().await.unwrap()["class"], "TPV");
        for i in 1..=4 {
            f.publish_between_epochs(f64::from(epoch) + 0.1 * f64::from(i));
            assert_eq!(every.next().await.unwrap()["class"], "TPV");
        }
    }
    // The last pose has a global position: its TPV (mode 2) ends what the epoch watcher reads.
    let pose = Pose {
        t: 5.0,
        global: Some(crate::pose::GlobalPose {
            pose: crate::pose::PlanarPose::default(),
            lat: 34.0,
            lon: -118.0,
            height: None,
        }),
        ..Pose::default()
    };
    let mut last = PoseSnapshot::new(f.seq + 1, pose, BTreeMap::new(), None, None);
    last.tpv_due = f.pose.borrow().tpv_due + 1;
    f.pose.send_replace(Arc::new(last));
    assert_eq!(every.next().await.unwrap()["mode"], 2);
    let mut modes = Vec::new();
    while modes.last() != Some(&2) {
        let tpv = epochs.next().await.unwrap();
        assert_eq!(tpv["class"], "TPV");
        modes.push(tpv["mode"].as_u64().unwrap());
    }
    assert_eq!(modes, [1, 1, 1, 2], "one TPV per receiver epoch");
    f.stop().await;
}

#[tokio::test]
async fn flooding_client_is_cut_off() {
    let f = Fixture::start(|c| c.max_requests_per_second = 20).await;
    let mut flood = Client::connect(&f.socket).await;
    flood.send("?VERSION;\n".repeat(500).as_bytes()).await;
    let mut versions = 0;
    let last = loop {
        match flood.next().await {
            Some(v) if v["class"] == "VERSION" => versions += 1,
            Some(v) => break v,
            None => panic!("closed without telling the client"),
        }
    };
    assert_eq!(last["class"], "ERROR");
    assert!(last["message"].as_str().unwrap().contains("too many requests"));
    assert!(
        (39..=41).contains(&versions),
        "burst of twice the rate served, then cut: {versions}"
    );
    assert!(flood.next().await.is_none(), "connection closed");
    // Others are still served.
    let mut ok = Client::connect(&f.socket).await;
    assert_eq!(ok.request("?POSE;").await["class"], "POSE");
    f.stop().await;
}

#[tokio::test]
async fn marks_are_limited_across_clients_and_refusals_counted() {
    let f = Fixture::start(|c| {
        c.max_marks_per_second = 5;
        c.max_requests_per_second = 1000;
    })
    .await;
    // Four clients, each far under its own request limit, send 10 marks each at once: together over the limit.
    let mut clients = Vec::new();
    for _ in 0..4 {
        clients.push(Client::connect(&f.socket).await);
    }
    let started = Instant::now();
    for (i, c) in clients.iter_mut().enumerate() {
        let marks: String = (0..10)
            .map(|j| format!("?MARK={{\"label\":\"c{i} m{j}\"}}\n"))
            .collect();
        c.send(marks.as_bytes()).await;
    }
    let (mut stored, mut refused) = (0, 0);
    for c in &mut clients {
        for _ in 0..10 {
            let reply = c.next().await.expect("a reply to every mark");
            match reply["class"].as_str() {
                Some("MARK") => stored += 1,
                Some("ERROR") => {
                    assert_eq!(
                        reply["message"],
                        "too many marks: at most 5 per second across all clients; try again"
                    );
                    refused += 1;
                }
                other => panic!("{other:?}: {reply}"),
            }
        }
    }
    // The burst of twice the rate, plus what the rate adds while the 40 are answered.
    let most = 10 + (5.0 * started.elapsed().as_secs_f64()).ceil() as u64;
    assert!((10..=most).contains(&stored), "{stored} stored (at most {most})");
    assert_eq!(stored + refused, 40);
    assert_eq!(f.handle.marks_refused(), refused);
    // Every client stays connected and is served.
    for c in &mut clients {
        assert_eq!(c.request("?POSE;").await["class"], "POSE");
    }
    assert_eq!(clients[0].request("?STATUS;").await["marks_refused"], refused);
    f.stop().await;
}

#[tokio::test]
async fn client_cap() {
    let f = Fixture::start(|c| c.max_clients = 2).await;
    let _a = Client::connect(&f.socket).await;
    let _b = Client::connect(&f.socket).await;
    let (r, _w) = UnixStream::connect(&f.socket).await.unwrap().into_split();
    let mut lines = BufReader::new(r).lines();
    let refused: Value = serde_json::from_str(&lines.next_line().await.unwrap().unwrap()).unwrap();
    assert_eq!(refused["class"], "ERROR");
    assert!(refused["message"].as_str().unwrap().contains("too many clients"));
    assert!(lines.next_line().await.unwrap().is_none());
    f.stop().await;
}

/// 200 watchers, one client that never reads, one that floods with junk: every watcher gets every published pose's
/// successor promptly, and the stuck client is dropped instead of delaying anyone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_watchers_and_a_stuck_client() {
    // A generous write timeout: the stuck client is caught by it once its socket buffer is full, and a watcher on a
    // loaded CI machine must not be mistaken for a stuck one.
    let mut f = Fixture::start(|c| c.write_timeout_ms = 3000).await;
    const WATCHERS: usize = 200;
    const POSES: usize = 300;
    let published: Arc<Vec<std::sync::Mutex<Option<Instant>>>> =
        Arc::new((0..=POSES).map(|_| std::sync::Mutex::new(None)).collect());
    // The stuck client: asks for the stream, never reads a byte.
    let stuck = UnixStream::connect(&f.socket).await.unwrap();
    stuck.writable().await.unwrap();
    let (_stuck_r, mut stuck_w) = stuck.into_split();
    stuck_w.write_all(b"?WATCH={\"enable\":true}\n").await.unwrap();
    let mut watchers = vec![];
    for _ in 0..WATCHERS {
        let mut c = Client::connect(&f.socket).await;
        assert_eq!(c.request("?WATCH={\"enable\":true}").await["class"], "WATCH");
        let published = published.clone();
        watchers.push(tokio::spawn(async move {
            let mut worst = Duration::ZERO;
            let mut received = 0usize;
            loop {
                let p = c.next().await.expect("stream stays up");
                let seq = p["t"].as_f64().unwrap() as usize;
                let sent = published[seq].lock().unwrap().expect("published before received");
                worst = worst.max(sent.elapsed());
                received += 1;
                if seq == POSES {
                    return (worst, received);
                }
            }
        }));
    }
    // A junk sender alongside.
    let mut junk = Client::connect(&f.socket).await;
    junk.send(&[0xAA; 2000]).await;
    for i in 1..=POSES {
        *published[i].lock().unwrap() = Some(Instant::now());
        f.publish(i as f64);
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    let mut worst = Duration::ZERO;
    let mut fewest = usize::MAX;
    for w in watchers {
        let (lat, received) = timeout(DEADLINE, w)
            .await
            .expect("every watcher sees the last pose")
            .unwrap();
        worst = worst.max(lat);
        fewest = fewest.min(received);
    }
    // The stuck client is cut off once its socket buffer is full and a write has waited out the timeout (on a loaded
    // machine its writer may have coalesced many poses, so keep the stream going until it is).
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut extra = POSES;
    while f.handle.dropped() < 1 {
        assert!(Instant::now() < deadline, "the never-reading client was not dropped");
        extra += 1;
        f.publish(extra as f64);
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    eprintln!("{WATCHERS} watchers: worst pose latency {worst:?}, fewest poses received {fewest} of {POSES}");
    assert!(worst < Duration::from_millis(1000), "worst latency {worst:?}");
    assert!(fewest > POSES / 10, "watchers mostly keep up: {fewest}");
    assert_eq!(f.handle.dropped(), 1, "only the stuck client was dropped");
    assert_eq!(junk.next().await.unwrap()["class"], "ERROR");
    drop(stuck_w);
    f.stop().await;
}

#[tokio::test]
async fn shutdown_ends_clients_and_removes_the_socket() {
    let f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    c.request("?WATCH={\"enable\":true}").await;
    f.cancel.cancel();
    assert!(c.next().await.is_none(), "client sees EOF at shutdown");
    f.stop().await;
}

#[tokio::test]
async fn loopback_tcp_speaks_the_same_protocol() {
    let mut f = Fixture::start(|c| c.tcp = Some("127.0.0.1:0".parse().unwrap())).await;
    let stream = tokio::net::TcpStream::connect(f.tcp.unwrap()).await.unwrap();
    let (r, mut w) = stream.into_split();
    let mut lines = BufReader::new(r).lines();
    async fn next(lines: &mut tokio::io::Lines<BufReader<tokio::net::tcp::OwnedReadHalf>>) -> Value {
        let line = timeout(DEADLINE, lines.next_line()).await.unwrap().unwrap().unwrap();
        serde_json::from_str::<Value>(&line).unwrap()
    }
    // gpsd's VERSION, as its clients expect it: a gpsd release, protocol 3, locd named in `rev`.
    let version = next(&mut lines).await;
    assert_eq!(version["class"], "VERSION");
    assert_eq!(version["release"], crate::protocol::GPSD_RELEASE);
    assert_eq!(
        (version["proto_major"].as_u64(), version["proto_minor"].as_u64()),
        (Some(3), Some(14))
    );
    assert_eq!(version["rev"], concat!("locd ", env!("CARGO_PKG_VERSION")));
    w.write_all(b"?VERSION;\r\n").await.unwrap();
    assert_eq!(next(&mut lines).await, version);
    w.write_all(b"?WATCH={\"enable\":true,\"json\":true};\r\n")
        .await
        .unwrap();
    assert_eq!(next(&mut lines).await["class"], "WATCH");
    f.publish(4.0);
    assert_eq!(next(&mut lines).await["class"], "TPV");
    f.stop().await;
}

/// A line client of the TCP listener.
struct TcpClient {
    lines: tokio::io::Lines<BufReader<tokio::net::tcp::OwnedReadHalf>>,
    write: tokio::net::tcp::OwnedWriteHalf,
}

impl TcpClient {
    async fn connect(f: &Fixture) -> TcpClient {
        let (r, write) = tokio::net::TcpStream::connect(f.tcp.unwrap())
            .await
            .unwrap()
            .into_split();
        TcpClient {
            lines: BufReader::new(r).lines(),
            write,
        }
    }

    /// The next object, or None at EOF.
    async fn next(&mut self) -> Option<Value> {
        let line = timeout(DEADLINE, self.lines.next_line()).await.unwrap().ok()??;
        Some(serde_json::from_str(&line).unwrap())
    }

    async fn request(&mut self, req: &str) -> Value {
        self.write.write_all(format!("{req}\n").as_bytes()).await.unwrap();
        self.next().await.expect("a reply")
    }
}

#[tokio::test]
async fn tcp_is_read_only_and_closes_on_http() {
    let f = Fixture::start(|c| c.tcp = Some("127.0.0.1:0".parse().unwrap())).await;
    let mut tcp = TcpClient::connect(&f).await;
    assert_eq!(tcp.next().await.unwrap()["class"], "VERSION");
    for (request, class) in [
        ("?POSE;", "POSE"),
        ("?STATUS;", "STATUS"),
        ("?DEVICES;", "DEVICES"),
        ("?MARKS;", "MARKS"),
        ("?VERSION;", "VERSION"),
        ("?WATCH;", "WATCH"),
    ] {
        assert_eq!(tcp.request(request).await["class"], class, "{request}");
    }
    let refused = tcp.request(r#"?MARK={"label":"x"}"#).await;
    assert_eq!(refused["class"], "ERROR", "{refused}");
    assert!(
        refused["message"].as_str().unwrap().contains("Unix socket"),
        "{refused}"
    );
    assert_eq!(tcp.request("?POSE;").await["class"], "POSE", "the connection stays");

    // What `curl -X POST --data-binary '?MARK=...' http://127.0.0.1:2947/` sends.
    let mut http = TcpClient::connect(&f).await;
    assert_eq!(http.next().await.unwrap()["class"], "VERSION");
    http.write
        .write_all(b"POST / HTTP/1.1\r\nHost: 127.0.0.1:2947\r\nContent-Length: 20\r\n\r\n?MARK={\"label\":\"x\"}\n")
        .await
        .unwrap();
    assert_eq!(http.next().await, None, "closed without a reply");
    // A header line first (a request split oddly) is HTTP too.
    let mut header = TcpClient::connect(&f).await;
    header.next().await.unwrap();
    header.write.write_all(b"Host: localhost\r\n?POSE;\n").await.unwrap();
    assert_eq!(header.next().await, None);

    // Over the Unix socket a mark is stored, and it is the only one.
    let mut unix = Client::connect(&f.socket).await;
    assert_eq!(unix.request(r#"?MARK={"label":"dock"}"#).await["class"], "MARK");
    let marks = unix.request("?MARKS;").await;
    assert_eq!(marks["marks"].as_array().map(Vec::len), Some(1), "{marks}");
    assert_eq!(marks["marks"][0]["label"], "dock");
    f.stop().await;
}

#[tokio::test]
async fn tcp_clients_cannot_take_the_sockets_slots_and_idle_ones_are_dropped() {
    let f = Fixture::start(|c| {
        c.tcp = Some("127.0.0.1:0".parse().unwrap());
        c.max_clients = 2;
        c.max_tcp_clients = 2;
        c.idle_timeout_s = 1;
    })
    .await;
    let mut held = vec![];
    for _ in 0..2 {
        let mut c = TcpClient::connect(&f).await;
        assert_eq!(c.next().await.unwrap()["class"], "VERSION");
        held.push(c);
    }
    let mut third = TcpClient::connect(&f).await;
    let refused = third.next().await.unwrap();
    assert_eq!(refused["class"], "ERROR", "{refused}");
    // The TCP clients hold none of the socket's slots.
    let mut unix = Client::connect(&f.socket).await;
    assert_eq!(unix.request("?POSE;").await["class"], "POSE");
    let mut watcher = held.pop().unwrap();
    assert_eq!(watcher.request(r#"?WATCH={"enable":true}"#).await["class"], "WATCH");
    // Past the idle timeout: the client that sent nothing more is gone, the watcher stays, and so does the socket
    // client that keeps asking.
    let started = Instant::now();
    let mut idle = held.pop().unwrap();
    for _ in 0..3 {
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert_eq!(unix.request("?POSE;").await["class"], "POSE");
    }
    assert_eq!(idle.next().await, None, "idle client disconnected");
    assert!(started.elapsed() < Duration::from_secs(3));
    assert_eq!(
        watcher.request("?POSE;").await["class"],
        "POSE",
        "a watcher is never idle"
    );
    // Its slot is free again.
    let mut next = TcpClient::connect(&f).await;
    assert_eq!(next.next().await.unwrap()["class"], "VERSION");
    f.stop().await;
}

#[tokio::test]
async fn clients_that_vanish_are_cleaned_up() {
    let mut f = Fixture::start(|_| {}).await;
    for i in 0..50 {
        let mut c = Client::connect(&f.socket).await;
        match i % 3 {
            0 => c.send(b"?WATCH={\"enable\":true}\n").await,
            1 => c.send(b"?STAT").await,
            _ => c.send(&"?POSE;\n".repeat(30).into_bytes()).await,
        }
        drop(c);
        f.publish(i as f64);
    }
    let deadline = Instant::now() + DEADLINE;
    while f.handle.clients() != 0 {
        assert!(
            Instant::now() < deadline,
            "{} clients still counted",
            f.handle.clients()
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let mut c = Client::connect(&f.socket).await;
    assert_eq!(c.request("?STATUS;").await["clients"], 1);
    f.stop().await;
}

use crate::daemon::navigation_task::tests::keep_pose_fresh;

async fn robot_commands(f: &mut Fixture, over: Duration) -> Vec<crate::devices::robot::MotionCommand> {
    let rx = f.robot.as_mut().unwrap();
    let mut got = Vec::new();
    let _ = timeout(over, async {
        while let Some(c) = rx.recv().await {
            got.push(c);
        }
    })
    .await;
    got
}

#[tokio::test]
async fn motion_requests_need_an_allowed_uid_or_group_and_never_move_the_robot_otherwise() {
    let me = rustix::process::getuid().as_raw();
    // Allowed: someone else only. This client is refused.
    let mut f = Fixture::with_navigation_for(me.wrapping_add(1)).await;
    keep_pose_fresh(f.pose.clone(), f.cancel.clone(), Clock::new());
    let mut c = Client::connect(&f.socket).await;
    for req in [
        r#"?GOTO={"x":0,"y":10}"#,
        r#"?ROUTE={"waypoints":[{"x":0,"y":10}]}"#,
        "?STOP;",
    ] {
        let refused = c.request(req).await;
        assert_eq!(refused["class"], "ERROR", "{req}: {refused}");
        assert!(
            refused["message"].as_str().unwrap().starts_with("not authorised"),
            "{refused}"
        );
    }
    assert!(
        robot_commands(&mut f, Duration::from_millis(400)).await.is_empty(),
        "the robot is not commanded"
    );
    let nav = c.request("?NAV;").await;
    assert_eq!(
        (nav["class"].as_str(), nav["state"].as_str()),
        (Some("NAV"), Some("idle")),
        "{nav}"
    );
    f.stop().await;

    // Allowed by uid: the GOTO drives, NAV reports it, and closing the connection stops the robot.
    let mut f = Fixture::with_navigation_for(me).await;
    keep_pose_fresh(f.pose.clone(), f.cancel.clone(), Clock::new());
    let mut c = Client::connect(&f.socket).await;
    let accepted = c.request(r#"?GOTO={"x":0,"y":10,"label":"ahead"}"#).await;
    assert_eq!(
        (accepted["class"].as_str(), accepted["state"].as_str()),
        (Some("NAV"), Some("driving")),
        "{accepted}"
    );
    let driving = robot_commands(&mut f, Duration::from_millis(600)).await;
    let top = driving
        .iter()
        .map(|c| match *c {
            crate::devices::robot::MotionCommand::Velocity { mm_s, .. } => mm_s,
            _ => 0.0,
        })
        .fold(0.0, f64::max);
    assert!(top > 50.0, "the robot is driven: {driving:?}");
    let nav = c.request("?NAV;").await;
    assert_eq!(nav["waypoint"]["label"], "ahead", "{nav}");
    assert_eq!(nav["controller"], "dead_reckoning", "{nav}");
    assert!(
        (nav["waypoint"]["distance_m"].as_f64().unwrap() - 10.0).abs() < 0.01,
        "{nav}"
    );
    drop(c);
    let after = robot_commands(&mut f, Duration::from_millis(1000)).await;
    assert_eq!(
        after.last(),
        Some(&crate::devices::robot::MotionCommand::Stop),
        "{after:?}"
    );
    f.stop().await;

    // Allowed by group (this process's primary gid) on the Unix socket; on TCP the same process is refused.
    let control = control::ControlConfig {
        allowed_uids: Vec::new(),
        allowed_groups: vec![rustix::process::getgid().as_raw().to_string()],
    };
    let mut f = Fixture::start_with(|c| c.tcp = Some("127.0.0.1:0".parse().unwrap()), Some(control)).await;
    keep_pose_fresh(f.pose.clone(), f.cancel.clone(), Clock::new());
    let (r, mut w) = tokio::net::TcpStream::connect(f.tcp.unwrap())
        .await
        .unwrap()
        .into_split();
    let mut tcp = BufReader::new(r).lines();
    let _version = timeout(DEADLINE, tcp.next_line()).await.unwrap().unwrap();
    w.write_all(b"?GOTO={\"x\":0,\"y\":10}\r\n").await.unwrap();
    let line = timeout(DEADLINE, tcp.next_line()).await.unwrap().unwrap().unwrap();
    let refused: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(refused["class"], "ERROR", "{refused}");
    assert!(
        refused["message"].as_str().unwrap().contains("only on the Unix socket"),
        "{refused}"
    );
    assert!(
        robot_commands(&mut f, Duration::from_millis(300)).await.is_empty(),
        "TCP never moves the robot"
    );
    keep_pose_fresh(f.pose.clone(), f.cancel.clone(), Clock::new());
    let mut c = Client::connect(&f.socket).await;
    let accepted = c
        .request(r#"?ROUTE={"waypoints":[{"x":0,"y":10}],"detached":true}"#)
        .await;
    assert_eq!(accepted["state"], "driving", "{accepted}");
    let stopped = c.request("?STOP;").await;
    assert_eq!(stopped["state"], "aborted", "{stopped}");
    assert_eq!(stopped["reason"]["kind"], "stopped", "{stopped}");
    f.stop().await;
}

/// The next object of `class` with `key` equal to `value` on a watching client, skipping others; panics on a POSE.
async fn next_nav(c: &mut Client, key: &str, value: &str) -> Value {
    loop {
        let line = c.next().await.expect("the watch goes on");
        assert_ne!(line["class"], "POSE", "a NAV watch does not stream poses: {line}");
        if line["class"] == "NAV" && line[key] == value {
            return line;
        }
    }
}

#[tokio::test]
async fn a_nav_watch_streams_the_status_and_every_event() {
    let me = rustix::process::getuid().as_raw();
    let f = Fixture::with_navigation_for(me).await;
    keep_pose_fresh(f.pose.clone(), f.cancel.clone(), Clock::new());
    let mut watcher = Client::connect(&f.socket).await;
    let reply = watcher.request(r#"?WATCH={"nav":true}"#).await;
    assert_eq!(
        (reply["class"].as_str(), reply["nav"].as_bool(), reply["pose"].as_bool()),
        (Some("WATCH"), Some(true), Some(false)),
        "{reply}"
    );
    // The watch starts with the current status.
    let first = watcher.next().await.unwrap();
    assert_eq!(
        (first["class"].as_str(), first["state"].as_str()),
        (Some("NAV"), Some("idle")),
        "{first}"
    );

    let mut driver = Client::connect(&f.socket).await;
    assert_eq!(
        driver.request(r#"?GOTO={"x":0,"y":10,"label":"far"}"#).await["state"],
        "driving"
    );
    let driving = next_nav(&mut watcher, "state", "driving").await;
    assert_eq!(driving["waypoint"]["label"], "far", "{driving}");
    assert_eq!(driver.request("?STOP;").await["state"], "aborted");
    let aborted = next_nav(&mut watcher, "event", "aborted").await;
    assert_eq!(aborted["reason"]["kind"], "stopped", "{aborted}");
    assert!(aborted["t"].as_f64().unwrap() > 0.0, "{aborted}");

    // The pose stands within the tolerance of this one: it arrives at once and the route completes.
    let accepted = driver
        .request(r#"?GOTO={"x":0,"y":0.2,"label":"here","tolerance_m":0.5}"#)
        .await;
    assert_eq!(accepted["state"], "driving", "{accepted}");
    let arrived = next_nav(&mut watcher, "event", "arrived").await;
    assert_eq!(
        (
            arrived["label"].as_str(),
            arrived["index"].as_u64(),
            arrived["controller"].as_str()
        ),
        (Some("here"), Some(0), Some("dead_reckoning")),
        "{arrived}"
    );
    assert!(
        (arrived["distance_m"].as_f64().unwrap() - 0.2).abs() < 1e-6,
        "{arrived}"
    );
    next_nav(&mut watcher, "event", "route_complete").await;
    let done = next_nav(&mut watcher, "state", "arrived").await;
    assert!(done.get("event").is_none(), "{done}");

    // NAV off: the watch ends and the connection stays.
    let off = watcher.request(r#"?WATCH={"nav":false}"#).await;
    let off = if off["class"] == "WATCH" {
        off
    } else {
        next_nav_or_watch(&mut watcher).await
    };
    assert_eq!(
        (off["enable"].as_bool(), off["nav"].as_bool()),
        (Some(false), Some(false)),
        "{off}"
    );
    assert_eq!(watcher.request("?NAV;").await["state"], "arrived");
    f.stop().await;

    // Without navigation there is nothing to watch.
    let f = Fixture::start(|_| {}).await;
    let mut c = Client::connect(&f.socket).await;
    let refused = c.request(r#"?WATCH={"nav":true}"#).await;
    assert_eq!(refused["class"], "ERROR", "{refused}");
    assert!(
        refused["message"]
            .as_str()
            .unwrap()
            .contains("navigation is not configured"),
        "{refused}"
    );
    let watch = c.request("?WATCH;").await;
    assert_eq!(
        (watch["enable"].as_bool(), watch["nav"].as_bool()),
        (Some(false), Some(false)),
        "{watch}"
    );
    f.stop().await;
}

/// Skips the NAV objects still in flight after a watch was turned off, up to the WATCH reply.
async fn next_nav_or_watch(c: &mut Client) -> Value {
    loop {
        let line = c.next().await.expect("the WATCH reply");
        if line["class"] == "WATCH" {
            return line;
        }
        assert_eq!(line["class"], "NAV", "{line}");
    }
}

#[tokio::test]
async fn a_goto_or_route_to_a_mark_resolves_it_through_the_landmark_store() {
    let me = rustix::process::getuid().as_raw();
    let f = Fixture::with_navigation_for(me).await;
    keep_pose_fresh(f.pose.clone(), f.cancel.clone(), Clock::new());
    let mut c = Client::connect(&f.socket).await;
    let missing = c.request(r#"?GOTO={"mark":"door"}"#).await;
    assert_eq!(missing["class"], "ERROR", "{missing}");
    assert_eq!(
        missing["message"], "waypoint 0: there is no mark \"door\" (?MARKS; lists the stored ones)",
        "{missing}"
    );
    assert_eq!(c.request("?NAV;").await["state"], "idle");
    assert_eq!(c.request(r#"?MARK={"label":"door"}"#).await["class"], "MARK");
    let accepted = c.request(r#"?GOTO={"mark":"door","tolerance_m":0.5}"#).await;
    assert_eq!(
        (accepted["state"].as_str(), accepted["waypoint"]["label"].as_str()),
        (Some("driving"), Some("door")),
        "{accepted}"
    );
    // The mark is where the pose stands: the route arrives at once.
    let (done, _) = {
        let start = Instant::now();
        loop {
            let nav = c.request("?NAV;").await;
            if nav["state"] != "driving" || start.elapsed() > DEADLINE {
                break (nav, start.elapsed());
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    assert_eq!(done["state"], "arrived", "{done}");
    let route = c
        .request(r#"?ROUTE={"waypoints":[{"x":0,"y":5},{"mark":"window","label":"w"}]}"#)
        .await;
    assert_eq!(route["class"], "ERROR", "{route}");
    assert!(
        route["message"]
            .as_str()
            .unwrap()
            .starts_with("waypoint 1: there is no mark \"window\""),
        "{route}"
    );
    let both = c.request(r#"?GOTO={"mark":"door","x":1,"y":2}"#).await;
    assert!(
        both["message"]
            .as_str()
            .unwrap()
            .contains("give mark or coordinates, not both"),
        "{both}"
    );
    f.stop().await;
}
