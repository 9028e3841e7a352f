//! The live view (feature `foxglove`) read by an independent client: `foxglove_client.py`, written from the
//! Foxglove WebSocket protocol alone, in a virtual environment this test makes under the target directory (websockets and
//! protobuf from PyPI). What it decodes must be what the Unix socket's POSE objects say.

use std::collections::HashSet;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use crate::free_port;
use crate::support::{Client, Daemon, EmulatedRobot, Scratch, SocketPoses};

/// The client's interpreter, in a virtual environment of its own under the target directory.
fn client_python() -> PathBuf {
    crate::support::python_venv("foxglove-client", &["websockets>=13", "protobuf>=5"])
}

fn f(v: &Value) -> f64 {
    // protobuf's JSON form leaves zeros out.
    v.as_f64().unwrap_or(0.0)
}

#[test]
fn an_independent_foxglove_client_sees_the_sockets_poses() {
    let python = client_python();
    let scratch = Scratch::new("foxglove");
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let port = free_port();
    let live = locd::live_view::FoxgloveConfig {
        listen: ([127, 0, 0, 1], port).into(),
        ..Default::default()
    };
    let config = scratch.write_config(
        scratch
            .emulated_config()
            .links(emu.links())
            .with(|c| c.foxglove = Some(live)),
    );
    let _daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next();
    c.ask_until("?POSE;", "POSE", Duration::from_secs(20), |p| p["source"] == "gps");

    let poses = SocketPoses::start(&scratch.socket());
    let topics = "/pose/local,/pose/global/location,/gps/fix,/track/local,/devices";
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/hil-tests/tests/hil/foxglove_client.py");
    let out = Command::new("timeout")
        .arg("60")
        .arg(&python)
        .args([script, &format!("ws://127.0.0.1:{port}"), topics, "5"])
        .output()
        .expect("the client runs");
    let poses = poses.finish();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: Value = serde_json::from_slice(&out.stdout).expect("the client's JSON");

    let local: HashSet<(u64, u64)> = poses
        .iter()
        .map(|p| (f(&p["local"]["x"]).to_bits(), f(&p["local"]["y"]).to_bits()))
        .collect();
    for m in got["/pose/local"].as_array().unwrap() {
        assert_eq!(m["frame_id"], "local");
        let position = &m["pose"]["position"];
        let (x, y) = (f(&position["x"]), f(&position["y"]));
        assert!(
            local.contains(&(x.to_bits(), y.to_bits())),
            "{m} is no POSE's local position"
        );
        let pose = poses
            .iter()
            .find(|p| f(&p["local"]["x"]) == x && f(&p["local"]["y"]) == y)
            .unwrap();
        let q = &m["pose"]["orientation"];
        let yaw = 2.0 * f(&q["z"]).atan2(f(&q["w"]));
        let turn = (yaw - f(&pose["local"]["theta"]) - std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::TAU);
        assert!(
            turn < 1e-9 || std::f64::consts::TAU - turn < 1e-9,
            "yaw {yaw} for {pose}"
        );
    }
    for m in got["/pose/global/location"].as_array().unwrap() {
        let (lat, lon) = (f(&m["latitude"]), f(&m["longitude"]));
        let pose = poses
            .iter()
            .find(|p| f(&p["global"]["lat"]) == lat && f(&p["global"]["lon"]) == lon)
            .unwrap_or_else(|| panic!("{m} is no POSE's global position"));
        let cov = pose["global"]["cov"].as_array().unwrap();
        let shown: Vec<f64> = m["position_covariance"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(
            [shown[0], shown[1], shown[3], shown[4]],
            [f(&cov[0]), f(&cov[1]), f(&cov[3]), f(&cov[4])],
            "{m}"
        );
    }
    let last = poses.last().unwrap();
    for m in got["/gps/fix"].as_array().unwrap() {
        let cov = m["position_covariance"].as_array().unwrap();
        // The emulated receiver reports 0.8 m.
        assert_eq!(f(&cov[0]), 0.8 * 0.8, "{m}");
        let north = (f(&m["latitude"]) - f(&last["global"]["lat"])).to_radians() * 6.371e6;
        assert!(north.abs() < 10.0, "fix {m} is {north:.1} m from the fused position");
    }
    assert!(!got["/track/local"][0]["poses"].as_array().unwrap().is_empty());
    let devices = got["/devices"][4]["devices"].as_array().unwrap();
    assert!(
        devices
            .iter()
            .any(|d| d["device"] == "gps" && d["state"] == "connected"),
        "{devices:?}"
    );
    eprintln!(
        "foxglove client: {} local poses, {} locations, {} GPS fixes, all equal to the socket's; first location {}",
        got["/pose/local"].as_array().unwrap().len(),
        got["/pose/global/location"].as_array().unwrap().len(),
        got["/gps/fix"].as_array().unwrap().len(),
        got["/pose/global/location"][0]
    );
}
