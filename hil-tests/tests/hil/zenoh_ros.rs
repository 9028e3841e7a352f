//! The Zenoh publisher (feature `zenoh`) read by an independent client: `zenoh_client.py`, Eclipse Zenoh's Python
//! API with the `rosbags` package's ROS 2 Jazzy type store, in a virtual environment this test makes under the target
//! directory. The router is that script too (Zenoh in router mode serves as `zenohd`). The ROS 2 messages it
//! decodes, the JSON pose and the marks must be what the Unix socket says.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use locd::zenoh_publisher::rmw_keys;
use locd::zenoh_publisher::{ZenohConfig, ZenohMode};
use serde_json::Value;

use crate::free_port;
use crate::support::{Client, Daemon, EmulatedRobot, Scratch, SocketPoses};

pub const CLIENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/hil-tests/tests/hil/zenoh_client.py");

/// The client's interpreter, in a virtual environment of its own under the target directory.
pub fn client_python() -> PathBuf {
    crate::support::python_venv("zenoh-client", &["eclipse-zenoh==1.10.2", "rosbags==0.11.9"])
}

/// A Zenoh router (the client script in router mode) on a loopback port, logging every `locd/*/pose` sample it
/// routes; killed when dropped.
pub struct Router {
    child: Child,
    pub endpoint: String,
}

impl Router {
    pub fn start(python: &Path, port: u16, log: &Path) -> Router {
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut child = Command::new(python)
            .args([CLIENT, "router", &endpoint])
            .arg(log)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the router starts");
        let mut ready = String::new();
        std::io::BufRead::read_line(&mut std::io::BufReader::new(child.stdout.take().unwrap()), &mut ready).unwrap();
        assert_eq!(ready.trim(), "ready", "the router did not start");
        Router { child, endpoint }
    }

    /// Kills the router at once (no goodbye to its sessions), as a crash or a pulled cable would.
    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Every sample logged so far: (robot, sequence number, receive time in Unix seconds).
    pub fn samples(log: &Path) -> Vec<(String, i64, f64)> {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        text.lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .map(|v| {
                (
                    v["robot"].as_str().unwrap().to_string(),
                    v["seq"].as_i64().unwrap_or(-1),
                    v["t"].as_f64().unwrap(),
                )
            })
            .collect()
    }
}

impl Drop for Router {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A `[zenoh]` section for robot `namespace` through `router`.
pub fn zenoh_config(router: &str, namespace: &str, domain_id: u32, rate_hz: f64) -> ZenohConfig {
    ZenohConfig {
        mode: ZenohMode::Peer,
        connect: vec![router.to_string()],
        namespace: namespace.into(),
        domain_id,
        rate_hz,
        ..ZenohConfig::default()
    }
}

/// The names of a process's threads.
fn thread_names(pid: u32) -> Vec<String> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).expect("the daemon's threads");
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
        .map(|name| name.trim_end().to_string())
        .collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(f).collect()
}

/// The UTC time of a decoded header's stamp, as the POSE writes it (milliseconds).
fn stamp_time(header: &Value) -> String {
    let stamp = UNIX_EPOCH + Duration::new(f(&header["stamp"]["sec"]) as u64, f(&header["stamp"]["nanosec"]) as u32);
    let age = SystemTime::now().duration_since(stamp).unwrap();
    assert!(age < Duration::from_secs(120), "stamp {header} is not UTC now");
    locd::wall_time::iso8601_utc(stamp).unwrap()
}

/// The POSEs of a message's `header` stamp whose `part` (`local` or `global`) is at (x, y), to 1e-9 m. By time as
/// well as position: between two SIPs several POSEs (each gyro sample's) share a position. Even so there can be
/// two: a fix and a gyro sample handled within one millisecond give two POSEs with one stamp and one local
/// position, and different global ones.
fn poses_at<'a>(poses: &'a [Value], part: &str, x: f64, y: f64, header: &Value) -> Vec<&'a Value> {
    let time = stamp_time(header);
    let found: Vec<&Value> = poses
        .iter()
        .filter(|p| {
            p["time"].as_str() == Some(time.as_str())
                && p[part]["x"].as_f64().is_some_and(|px| (px - x).abs() < 1e-9)
                && p[part]["y"].as_f64().is_some_and(|py| (py - y).abs() < 1e-9)
        })
        .collect();
    assert!(!found.is_empty(), "({x}, {y}) at {time} is no POSE's {part} position");
    found
}

fn pose_at<'a>(poses: &'a [Value], part: &str, x: f64, y: f64, header: &Value) -> &'a Value {
    poses_at(poses, part, x, y, header)[0]
}

/// The ROS yaw of a quaternion about +z, against the POSE's theta (0 facing +y).
fn check_yaw(q: &Value, theta: f64) {
    let yaw = 2.0 * f(&q["z"]).atan2(f(&q["w"]));
    let turn = (yaw - theta - std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::TAU);
    assert!(
        turn < 1e-9 || std::f64::consts::TAU - turn < 1e-9,
        "yaw {yaw} for theta {theta}"
    );
    assert_eq!((f(&q["x"]), f(&q["y"])), (0.0, 0.0));
}

/// A 6x6 ROS covariance against a POSE's 3x3 one over (x, y, theta): x, y and yaw rows and columns, zeros elsewhere.
fn check_covariance(ros: &[f64], planar: &Value) {
    let planar = floats(planar);
    let axis = [0, 1, 5];
    for row in 0..6 {
        for column in 0..6 {
            let want = match (
                axis.iter().position(|&a| a == row),
                axis.iter().position(|&a| a == column),
            ) {
                (Some(i), Some(j)) => planar[i * 3 + j],
                _ => 0.0,
            };
            assert!(
                (ros[row * 6 + column] - want).abs() < 1e-12,
                "covariance {ros:?} for {planar:?}"
            );
        }
    }
}

#[test]
fn an_independent_ros2_client_sees_the_sockets_poses_over_zenoh() {
    let python = client_python();
    let scratch = Scratch::new("zenoh-ros");
    let router = Router::start(&python, free_port(), &scratch.path("router.log"));
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let zenoh = zenoh_config(&router.endpoint, "rover1", 7, 10.0);
    let config = scratch.write_config(
        scratch
            .emulated_config()
            .links(emu.links())
            .with(|c| c.zenoh = Some(zenoh)),
    );
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next();
    c.ask_until("?POSE;", "POSE", Duration::from_secs(20), |p| p["source"] == "gps");
    // Zenoh's runtimes are all handed over to `app` (locd::zenoh_publisher::runtimes), the session being open by
    // now: its worker `app-0` (and any blocking threads, `app-N`), none of the other runtimes' threads.
    let threads = thread_names(daemon.child.as_ref().unwrap().id());
    assert!(threads.iter().any(|name| name == "app-0"), "{threads:?}");
    assert!(
        !threads
            .iter()
            .any(|name| ["acc-", "tx-", "rx-", "net-"].iter().any(|r| name.starts_with(r))),
        "{threads:?}"
    );
    emu.drive(300.0);
    assert_eq!(c.request(r#"?MARK={"label":"dock"}"#)["class"], "MARK");
    let marks = c.ask("?MARKS;", "MARKS");

    let poses = SocketPoses::start(&scratch.socket());
    let out = Command::new("timeout")
        .arg("90")
        .arg(&python)
        .args([CLIENT, "ros", &router.endpoint, "rover1", "7", "5"])
        .output()
        .expect("the client runs");
    std::thread::sleep(Duration::from_millis(300));
    let poses = poses.finish();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: Value = serde_json::from_slice(&out.stdout).expect("the client's JSON");

    // The type hashes rosbags computes from its own Jazzy type descriptions (REP-2016) are the ones locd keys by;
    // the client subscribed on keys built with rosbags' hashes, so samples arriving at all says the same.
    for ty in [
        rmw_keys::ODOMETRY,
        rmw_keys::NAV_SAT_FIX,
        rmw_keys::POSE_WITH_COVARIANCE_STAMPED,
        rmw_keys::TF_MESSAGE,
        rmw_keys::DIAGNOSTIC_ARRAY,
    ] {
        assert_eq!(got["hashes"][ty.name], ty.hash, "{}", ty.name);
    }

    // The ROS graph: the node and one publisher per topic, as rmw_zenoh's liveliness tokens.
    let tokens: Vec<&str> = got["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    let node: Vec<&str> = tokens.iter().filter(|t| t.contains("/NN/")).copied().collect();
    assert_eq!(node.len(), 1, "{tokens:?}");
    let parts: Vec<&str> = node[0].split('/').collect();
    assert_eq!(
        (parts[0], parts[1], parts[5], parts[7], parts[8]),
        ("@ros2_lv", "7", "NN", "%rover1", "locd")
    );
    for (topic, ty) in [
        ("odom", "nav_msgs::msg::dds_::Odometry_"),
        ("pose", "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"),
        ("fix", "sensor_msgs::msg::dds_::NavSatFix_"),
        ("tf", "tf2_msgs::msg::dds_::TFMessage_"),
        ("diagnostics", "diagnostic_msgs::msg::dds_::DiagnosticArray_"),
    ] {
        let token = tokens
            .iter()
            .find(|t| t.contains(&format!("/%rover1%{topic}/")))
            .unwrap_or_else(|| panic!("no token for {topic}: {tokens:?}"));
        let p: Vec<&str> = token.split('/').collect();
        assert_eq!(p.len(), 13, "{token}");
        assert_eq!(
            (p[2], p[5], p[10], p[12]),
            (parts[2], "MP", ty, "::,10:,:,:,,"),
            "{token}"
        );
        assert!(p[11].starts_with("RIHS01_"), "{token}");
    }

    let topics = &got["topics"];
    let mut sequences = Vec::new();
    for m in topics["odom"].as_array().unwrap() {
        assert_eq!(m["encoding"], "application/cdr", "{m}");
        let a = &m["attachment"];
        assert_eq!(
            (a["bytes"].as_u64(), a["gid"].as_str().unwrap().len()),
            (Some(33), 32),
            "{m}"
        );
        sequences.push(a["seq"].as_i64().unwrap());
        let msg = &m["msg"];
        assert_eq!(
            (msg["header"]["frame_id"].as_str(), msg["child_frame_id"].as_str()),
            (Some("odom"), Some("base_link"))
        );
        let position = &msg["pose"]["pose"]["position"];
        let pose = pose_at(&poses, "local", f(&position["x"]), f(&position["y"]), &msg["header"]);
        assert_eq!(f(&position["z"]), 0.0);
        check_yaw(&msg["pose"]["pose"]["orientation"], f(&pose["local"]["theta"]));
        check_covariance(&floats(&msg["pose"]["covariance"]), &pose["local"]["cov"]);
        let twist = &msg["twist"]["twist"];
        assert_eq!(f(&twist["linear"]["x"]), f(&pose["speed"]), "{msg}");
        assert_eq!(f(&twist["angular"]["z"]), f(&pose["yaw_rate"]), "{msg}");
    }
    assert!(sequences.windows(2).all(|w| w[1] > w[0]), "{sequences:?}");

    for m in topics["pose"].as_array().unwrap() {
        let msg = &m["msg"];
        assert_eq!(msg["header"]["frame_id"], "map");
        let position = &msg["pose"]["pose"]["position"];
        let pose = pose_at(&poses, "global", f(&position["x"]), f(&position["y"]), &msg["header"]);
        check_yaw(&msg["pose"]["pose"]["orientation"], f(&pose["global"]["theta"]));
        check_covariance(&floats(&msg["pose"]["covariance"]), &pose["global"]["cov"]);
    }

    for m in topics["fix"].as_array().unwrap() {
        let msg = &m["msg"];
        assert_eq!(msg["header"]["frame_id"], "map");
        let (lat, lon) = (f(&msg["latitude"]), f(&msg["longitude"]));
        let time = stamp_time(&msg["header"]);
        let pose = poses
            .iter()
            .find(|p| {
                p["time"].as_str() == Some(time.as_str())
                    && p["global"]["lat"].as_f64() == Some(lat)
                    && p["global"]["lon"].as_f64() == Some(lon)
            })
            .unwrap_or_else(|| panic!("{msg} is no POSE's WGS-84 position at its stamp"));
        match pose["global"]["height"].as_f64() {
            Some(height) => assert_eq!(f(&msg["altitude"]), height),
            None => assert!(msg["altitude"].is_null(), "{msg}: NaN without a height"),
        }
        assert_eq!(
            (msg["status"]["status"].as_i64(), msg["status"]["service"].as_u64()),
            (Some(0), Some(1))
        );
        assert_eq!(msg["position_covariance_type"], 1);
        // East-north-up from the datum's frame: a rotation keeps the trace and the determinant.
        let (e, g) = (floats(&msg["position_covariance"]), floats(&pose["global"]["cov"]));
        assert!((e[0] + e[4] - g[0] - g[4]).abs() < 1e-12, "{e:?} {g:?}");
        assert!(
            (e[0] * e[4] - e[1] * e[3] - (g[0] * g[4] - g[1] * g[3])).abs() < 1e-12,
            "{e:?} {g:?}"
        );
        assert_eq!((e[1], e[8]), (e[3], e[0].max(e[4])));
    }

    for m in topics["tf"].as_array().unwrap() {
        let transforms = m["msg"]["transforms"].as_array().unwrap();
        assert_eq!(transforms.len(), 2, "{m}");
        let (map_odom, odom_base) = (&transforms[0], &transforms[1]);
        assert_eq!(
            (
                map_odom["header"]["frame_id"].as_str(),
                map_odom["child_frame_id"].as_str()
            ),
            (Some("map"), Some("odom"))
        );
        assert_eq!(
            (
                odom_base["header"]["frame_id"].as_str(),
                odom_base["child_frame_id"].as_str()
            ),
            (Some("odom"), Some("base_link"))
        );
        let t = &odom_base["transform"]["translation"];
        let candidates = poses_at(&poses, "local", f(&t["x"]), f(&t["y"]), &odom_base["header"]);
        // map -> odom -> base_link is the global pose of one of them.
        let mo = &map_odom["transform"];
        let yaw = 2.0 * f(&mo["rotation"]["z"]).atan2(f(&mo["rotation"]["w"]));
        let (s, co) = yaw.sin_cos();
        let x = f(&mo["translation"]["x"]) + co * f(&t["x"]) - s * f(&t["y"]);
        let y = f(&mo["translation"]["y"]) + s * f(&t["x"]) + co * f(&t["y"]);
        assert!(
            candidates.iter().any(|pose| {
                (x - f(&pose["global"]["x"])).abs() < 1e-9 && (y - f(&pose["global"]["y"])).abs() < 1e-9
            }),
            "{m} for {candidates:?}"
        );
    }

    let diagnostics = &topics["diagnostics"][1]["msg"]["status"];
    for device in ["robot", "gyro", "gps"] {
        let status = diagnostics
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == format!("locd: {device}"))
            .unwrap_or_else(|| panic!("no {device} in {diagnostics}"));
        assert_eq!(
            (status["level"].as_u64(), status["message"].as_str()),
            (Some(0), Some("connected")),
            "{status}"
        );
        let value = |key: &str| {
            status["values"]
                .as_array()
                .unwrap()
                .iter()
                .find(|v| v["key"] == key)
                .map(|v| v["value"].clone())
        };
        assert!(
            value("frames").unwrap().as_str().unwrap().parse::<u64>().unwrap() > 0,
            "{status}"
        );
        assert!(value("rate_hz").is_some() && value("rejects").is_some(), "{status}");
    }

    for m in topics["json_pose"].as_array().unwrap() {
        assert_eq!(m["key"], "locd/rover1/pose");
        let payload = m["payload"].as_str().unwrap();
        assert!(payload.ends_with("\r\n"), "{payload:?}");
        let pose: Value = serde_json::from_str(payload).unwrap();
        assert!(poses.contains(&pose), "{pose} is no POSE of the socket");
    }

    let answers = got["marks"].as_array().unwrap();
    assert_eq!(answers.len(), 1, "{answers:?}");
    assert_eq!(answers[0]["key"], "locd/rover1/marks");
    let answer: Value = serde_json::from_str(answers[0]["payload"].as_str().unwrap()).unwrap();
    assert_eq!(answer, marks);
    eprintln!(
        "zenoh client: {} odom, {} pose, {} fix, {} tf, {} JSON poses equal to the socket's; {} tokens; first odom {}",
        topics["odom"].as_array().unwrap().len(),
        topics["pose"].as_array().unwrap().len(),
        topics["fix"].as_array().unwrap().len(),
        topics["tf"].as_array().unwrap().len(),
        topics["json_pose"].as_array().unwrap().len(),
        tokens.len(),
        topics["odom"][0]["msg"]
    );
}
