//! The command line's output: every command ends quietly on a closed pipe (`locd marks | head`), and the demo says
//! when its run had no GPS fix instead of scoring the dead reckoning twice.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::rig;
use crate::support::{wait_blocking, Scratch, LOCD};

/// Runs `locd ARGS` with standard output a pipe whose reader is already gone, as for `locd ARGS | head` once
/// `head` has exited; gives up after `limit`.
fn into_closed_pipe(args: &[&std::ffi::OsStr], limit: Duration) -> Output {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let mut child = Command::new(LOCD)
        .args(args)
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if wait_blocking(limit, || child.try_wait().unwrap().is_some()).is_none() {
        let _ = child.kill();
        panic!("locd {args:?} still running {limit:?} after its output closed");
    }
    child.wait_with_output().unwrap()
}

#[test]
fn every_command_ends_quietly_on_a_closed_pipe() {
    let (scratch, emu, mut daemon, _c) = rig("pipes");
    let socket = scratch.socket();
    let config = scratch.dir.join("locd.toml");
    let s = |text: &'static str| std::ffi::OsStr::new(text);
    let commands: Vec<Vec<&std::ffi::OsStr>> = vec![
        vec![s("check-config"), config.as_os_str()],
        vec![s("pose"), s("--socket"), socket.as_os_str()],
        vec![s("status"), s("--socket"), socket.as_os_str()],
        vec![s("status"), s("--json"), s("--socket"), socket.as_os_str()],
        vec![s("mark"), s("dock"), s("--socket"), socket.as_os_str()],
        vec![s("marks"), s("--socket"), socket.as_os_str()],
        vec![s("watch"), s("--socket"), socket.as_os_str()],
        vec![s("watch"), s("--json"), s("--socket"), socket.as_os_str()],
        vec![s("watch"), s("--tpv"), s("--socket"), socket.as_os_str()],
    ];
    emu.drive(200.0);
    for args in commands {
        let started = Instant::now();
        let out = into_closed_pipe(&args, Duration::from_secs(10));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "locd {args:?}: {stderr}");
        assert_eq!(stderr, "", "locd {args:?} says nothing");
        eprintln!("locd {args:?}: exit 0 after {:?}", started.elapsed());
    }
    // The daemon's own broken pipe stays an error: a client whose daemon went away says so.
    daemon.stop(rustix::process::Signal::TERM);
    let out = into_closed_pipe(&[s("pose"), s("--socket"), socket.as_os_str()], Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is locd running?"));
}

/// A scenario indoors (the receiver has no solution anywhere), short enough for a test.
const INDOOR: &str = r#"
name = "indoor-short"
description = "two metres along a corridor, no GPS solution anywhere"
seed = 3

[[gps_zones]]
kind = "outage"
polygon = [[-1000.0, -1000.0], [1000.0, -1000.0], [1000.0, 1000.0], [-1000.0, 1000.0]]

[trajectory]
limits = { accel = 0.4, rot_accel = 90.0 }

[[trajectory.segments]]
kind = "wait"
seconds = 6.0

[[trajectory.segments]]
kind = "straight"
distance = 2.0
speed = 0.4
"#;

#[test]
fn the_demo_without_a_fix_says_so_instead_of_a_second_table() {
    let scratch = Scratch::new("demo-indoor");
    let scenario = scratch.dir.join("indoor.toml");
    std::fs::write(&scenario, INDOOR).unwrap();
    let plot = scratch.dir.join("plot.svg");
    let out = Command::new(LOCD)
        .args(["demo", "--scenario"])
        .arg(&scenario)
        .arg("--plot")
        .arg(&plot)
        .arg("--dir")
        .arg(scratch.dir.join("run"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("\nno GPS fix in this run\n"), "{stdout}");
    assert!(!stdout.contains("with GPS"), "{stdout}");
    assert_eq!(
        stdout.matches("distance travelled (truth)").count(),
        1,
        "one table: {stdout}"
    );
    assert!(plot.exists());
}
