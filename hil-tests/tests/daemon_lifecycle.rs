//! The real `locd` binary, with no devices present, spoken to only through its socket, its output and its exit codes:
//! VERSION on connect, ERROR on bad requests with the connection kept, clean SIGTERM exit, config errors with file,
//! line and key, and a second daemon on the same socket refused.

mod support;

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;
use support::{Client, Daemon, Scratch, LOCD};

#[test]
fn version_on_connect_errors_keep_the_connection_and_sigterm_exits_cleanly() {
    let scratch = Scratch::new("lifecycle");
    let config = scratch.config_with_absent_devices();
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    let version = c.next().unwrap();
    assert_eq!(version["class"], "VERSION");
    assert_eq!(version["proto_major"], 1);
    assert_eq!(version["release"], env!("CARGO_PKG_VERSION"));

    let mut oversized = b"?WATCH={\"x\":\"".to_vec();
    oversized.extend(std::iter::repeat_n(b'z', 3000));
    oversized.extend(b"\"}\n");
    let bad: Vec<Vec<u8>> = vec![
        b"?NOSUCH;\n".to_vec(),
        b"?WATCH={\"enable\":\n".to_vec(),
        oversized,
        b"\xff\xfe\x00\x01\n".to_vec(),
        b"hello\n".to_vec(),
    ];
    for request in bad {
        c.send(&request);
        let reply = c.next().expect("an ERROR, not a hang-up");
        assert_eq!(reply["class"], "ERROR", "{reply}");
        assert!(!reply["message"].as_str().unwrap().is_empty());
    }
    let pose = c.request("?POSE;");
    assert_eq!(pose["class"], "POSE");
    assert_eq!(pose["source"], "dead_reckoning");
    assert_eq!(pose["devices"]["robot"], "absent", "{pose}");
    assert_eq!(pose["devices"]["gps"], "absent");
    assert_eq!(pose["degraded"], true);
    let status = c.request("?STATUS;");
    assert_eq!(status["class"], "STATUS");
    assert_eq!(status["clients"], 1);
    let states: Vec<(&str, &str)> = status["devices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| (d["device"].as_str().unwrap(), d["state"].as_str().unwrap()))
        .collect();
    assert_eq!(states, vec![("robot", "absent"), ("gyro", "absent"), ("gps", "absent")]);
    let devices = c.request("?DEVICES;");
    assert_eq!(
        devices["devices"][0]["path"],
        scratch.dir.join("no-robot").display().to_string()
    );
    let watch = c.request(r#"?WATCH={"enable":true,"json":true}"#);
    assert_eq!(
        (watch["class"].as_str(), watch["json"].as_bool()),
        (Some("WATCH"), Some(true))
    );

    // Socket mode from the config.
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(scratch.socket()).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);

    let (status, took) = daemon.stop(rustix::process::Signal::TERM);
    assert_eq!(status.code(), Some(0), "{}", daemon.stderr());
    assert!(took < Duration::from_secs(2), "SIGTERM took {took:?}");
    assert!(c.next().is_none(), "client sees EOF");
    assert!(!scratch.socket().exists(), "socket removed on exit");
    eprintln!("SIGTERM to exit: {took:?}");
}

#[test]
fn sigint_exits_cleanly_too() {
    let scratch = Scratch::new("sigint");
    let mut daemon = Daemon::start(&scratch.config_with_absent_devices(), &scratch.socket());
    let (status, took) = daemon.stop(rustix::process::Signal::INT);
    assert_eq!(status.code(), Some(0));
    assert!(took < Duration::from_secs(2), "{took:?}");
    assert!(!scratch.socket().exists());
}

#[test]
fn a_second_daemon_on_the_same_socket_fails_clearly() {
    let scratch = Scratch::new("second");
    let config = scratch.config_with_absent_devices();
    let mut first = Daemon::start(&config, &scratch.socket());
    let second = Command::new(LOCD)
        .args(["run", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(second.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(stderr.contains("another locd is already running on"), "{stderr}");
    assert!(stderr.contains(&scratch.socket().display().to_string()), "{stderr}");
    // The first is untouched and still serving.
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    let (status, _) = first.stop(rustix::process::Signal::TERM);
    assert_eq!(status.code(), Some(0));
}

#[test]
fn a_stale_socket_from_a_crash_is_replaced() {
    let scratch = Scratch::new("stale");
    let config = scratch.config_with_absent_devices();
    let mut crashed = Daemon::start(&config, &scratch.socket());
    crashed.stop(rustix::process::Signal::KILL);
    assert!(scratch.socket().exists(), "SIGKILL leaves the socket behind");
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    assert_eq!(daemon.stop(rustix::process::Signal::TERM).0.code(), Some(0));
}

/// `locd run --config F` or `locd check-config F` on a file holding `text` (`$DIR` standing for its directory).
fn run_with_config(command: &str, text: &str) -> (Option<i32>, String, PathBuf, Scratch) {
    let scratch = Scratch::new("badconfig");
    let path = scratch.dir.join("bad.toml");
    std::fs::write(&path, text.replace("$DIR", &scratch.dir.display().to_string())).unwrap();
    let mut locd = Command::new(LOCD);
    match command {
        "run" => locd.args(["run", "--config"]),
        _ => locd.arg(command),
    };
    let out = locd.arg(&path).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        path,
        scratch,
    )
}

#[test]
fn config_errors_name_file_line_and_key() {
    let cases = [
        (
            "[server]\nsocket = \"/tmp/x.sock\"\nsokcet = 1\n",
            3,
            "server.sokcet",
            "unknown field",
        ),
        (
            "[server]\n\nmax_clients = \"many\"\n",
            3,
            "server.max_clients",
            "invalid type",
        ),
        ("[server]\nmode = 0o7777\n", 2, "server.mode", "out of range"),
        ("[server]\ntcp = \"10.0.0.1:2947\"\n", 2, "server.tcp", "loopback"),
        ("[nonsense]\n", 1, "nonsense", "unknown field"),
        (
            "[server]\nmode = 0o600\nmode = 0o660\n",
            3,
            "server.mode",
            "duplicate key",
        ),
        (
            "[server]\nsocket = \"$DIR/s\"\ngroup = \"nosuchgroup\"\n",
            3,
            "server.group",
            "\"nosuchgroup\" does not exist",
        ),
        (
            "[robot]\npath = \"$DIR/tty\"\n[gps]\npath = \"$DIR/tty\"\n",
            4,
            "gps.path",
            "is also robot.path",
        ),
        ("[gyro]\npath = \"$DIR\"\n", 2, "gyro.path", "is a directory"),
    ];
    // `check-config` passes exactly what `run` can start with.
    for command in ["run", "check-config"] {
        for (text, line, key, what) in cases {
            let (code, stderr, path, _scratch) = run_with_config(command, text);
            assert_eq!(code, Some(78), "{command}: config errors exit with EX_CONFIG: {stderr}");
            let location = format!("{}:{line}:", path.display());
            assert!(stderr.contains(&location), "{command}: {location} in {stderr}");
            assert!(stderr.contains(&format!(": {key}: ")), "{command}: {key} in {stderr}");
            assert!(stderr.contains(what), "{command}: {what} in {stderr}");
        }
    }
    let (code, stderr, _, _s) = run_with_config("run", "[server\n");
    assert_eq!(code, Some(78));
    assert!(stderr.contains(":1:"), "{stderr}");
}

#[test]
fn check_config_validates_without_starting() {
    let scratch = Scratch::new("check");
    let good = scratch.config_with_absent_devices();
    let out = Command::new(LOCD).arg("check-config").arg(&good).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(": ok"), "{stdout}");
    assert!(!stdout.contains("no device configured"), "{stdout}");
    assert!(
        stdout.contains(&format!("\n  gps {}\n", scratch.dir.join("no-gps").display())),
        "{stdout}"
    );
    assert!(!scratch.socket().exists(), "check-config binds nothing");
    let empty = scratch.dir.join("empty.toml");
    std::fs::write(&empty, "").unwrap();
    let out = Command::new(LOCD).arg("check-config").arg(&empty).output().unwrap();
    assert!(out.status.success(), "an empty file is valid");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("\n  no device configured"), "{stdout}");
    let bad = scratch.dir.join("bad.toml");
    std::fs::write(&bad, "[state]\ndirectory = \"/x\"\n").unwrap();
    let out = Command::new(LOCD).arg("check-config").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(78));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("{}:2:1: state.directory: unknown field", bad.display())),
        "{stderr}"
    );
}

#[test]
fn client_commands_talk_to_the_daemon() {
    let scratch = Scratch::new("clients");
    let mut daemon = Daemon::start(&scratch.config_with_absent_devices(), &scratch.socket());
    let run = |args: &[&str]| {
        let out = Command::new(LOCD)
            .args(args)
            .arg("--socket")
            .arg(scratch.socket())
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, stdout, _) = run(&["pose", "--json"]);
    assert_eq!(code, Some(0));
    let pose: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(pose["class"], "POSE");
    let (code, stdout, _) = run(&["pose"]);
    assert_eq!(code, Some(0));
    assert!(stdout.contains("local    x 0.000 m"), "{stdout}");
    let (code, stdout, _) = run(&["status"]);
    assert_eq!(code, Some(0));
    assert!(stdout.contains("estimator"), "{stdout}");
    let (code, stdout, _) = run(&["marks"]);
    assert_eq!(code, Some(0), "{stdout}");
    // No daemon at that path: a clear error, exit 1.
    let out = Command::new(LOCD)
        .args(["pose", "--socket", "/nonexistent/locd.sock"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is locd running?"));
    assert_eq!(daemon.stop(rustix::process::Signal::TERM).0.code(), Some(0));
}

#[test]
fn marks_survive_a_restart() {
    marks_survive_a_stop_by(rustix::process::Signal::TERM);
}

#[test]
fn acknowledged_marks_survive_kill_9() {
    marks_survive_a_stop_by(rustix::process::Signal::KILL);
}

/// Two marks, answered, then the daemon stopped by `signal` and started again: both are there, in order.
fn marks_survive_a_stop_by(signal: rustix::process::Signal) {
    let scratch = Scratch::new("marks");
    let config = scratch.config_with_absent_devices();
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next().unwrap();
    let mark = c.request(r#"?MARK={"label":"door 3"}"#);
    assert_eq!(mark["class"], "MARK", "{mark}");
    assert_eq!(mark["mark"]["label"], "door 3");
    assert_eq!(mark["mark"]["local"]["x"], 0.0);
    assert!(mark["mark"]["time"].is_string());
    assert_eq!(c.request(r#"?MARK={"label":"dock"}"#)["class"], "MARK");
    let stopped = daemon.stop(signal).0;
    if signal == rustix::process::Signal::TERM {
        assert_eq!(stopped.code(), Some(0));
    }

    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next().unwrap();
    assert_eq!(labels(&c.request("?MARKS;")), ["door 3", "dock"]);
    assert_eq!(daemon.stop(rustix::process::Signal::TERM).0.code(), Some(0));
}

/// A store of 300 marks filled by three clients at once (past the journal's compaction), a new label refused as
/// full, a stored one taken again, then kill -9: every acknowledged mark is there after the restart, in order.
#[test]
fn a_full_store_refuses_new_labels_and_keeps_every_acknowledged_mark_through_kill_9() {
    const MAX: usize = 300;
    let scratch = Scratch::new("marks-full");
    let config = scratch.emulated_config().with(|c| {
        c.state.max_marks = MAX;
        c.server.max_marks_per_second = 1000;
        c.server.max_requests_per_second = 1000;
    });
    let config = scratch.write_config(config);
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let writers: Vec<_> = (0..3)
        .map(|i| {
            let socket = scratch.socket();
            std::thread::spawn(move || {
                let mut c = Client::connect(&socket);
                c.next().unwrap();
                let marks: String = (0..MAX / 3)
                    .map(|j| format!("?MARK={{\"label\":\"m{:03}\"}}\n", 3 * j + i))
                    .collect();
                c.send(marks.as_bytes());
                (0..MAX / 3)
                    .map(|_| c.next().expect("a reply to every mark"))
                    .filter(|reply| reply["class"] == "MARK")
                    .count()
            })
        })
        .collect();
    let stored: usize = writers.into_iter().map(|w| w.join().unwrap()).sum();
    assert_eq!(stored, MAX);
    let mut c = Client::connect(&scratch.socket());
    c.next().unwrap();
    let full = c.request(r#"?MARK={"label":"one more"}"#);
    assert_eq!(full["class"], "ERROR", "{full}");
    assert_eq!(
        full["message"],
        format!("mark not stored: landmark store full ({MAX} marks)")
    );
    assert_eq!(c.request(r#"?MARK={"label":"m000"}"#)["class"], "MARK");
    let before: Vec<String> = labels(&c.request("?MARKS;"));
    assert_eq!(before.len(), MAX);
    assert_eq!(before.last().map(String::as_str), Some("m000"));
    let state = scratch.path("state");
    assert!(
        state.join("marks.json").exists(),
        "the journal was compacted into the snapshot"
    );
    let journal = std::fs::read_to_string(state.join("marks.journal")).unwrap();
    assert!(
        journal.lines().count() < MAX,
        "{} journal lines",
        journal.lines().count()
    );
    daemon.stop(rustix::process::Signal::KILL);

    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next().unwrap();
    assert_eq!(labels(&c.request("?MARKS;")), before);
    assert_eq!(daemon.stop(rustix::process::Signal::TERM).0.code(), Some(0));
}

fn labels(marks: &serde_json::Value) -> Vec<String> {
    marks["marks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["label"].as_str().unwrap().to_string())
        .collect()
}
