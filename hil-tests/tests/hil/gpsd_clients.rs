//! gpsd's own clients against locd's gpsd-compatible TCP listener: `gpspipe -w`, `cgps` on a terminal (a pty) and
//! Python's `gps` module, each checked against the poses the Unix socket streams meanwhile. They need Debian's
//! gpsd-clients and python3-gps, installed on first use when missing (`hil_tests::debian_packages`).

use std::collections::HashSet;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::free_port;
use crate::support::{Client, Daemon, EmulatedRobot, Scratch, SocketPoses};

/// The interpreter Debian's python3-gps installs into (a `python3` earlier on PATH may be another one).
const DEBIAN_PYTHON: &str = "/usr/bin/python3";

fn require(program: &str, package: &str) {
    let found = Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(found, "{program} is not installed although its package {package} is");
}

/// The global positions (lat, lon bits) of the poses the Unix socket streamed.
fn global_positions(poses: SocketPoses) -> HashSet<(u64, u64)> {
    poses
        .finish()
        .iter()
        .filter_map(|pose| {
            let global = &pose["global"];
            Some((global["lat"].as_f64()?.to_bits(), global["lon"].as_f64()?.to_bits()))
        })
        .collect()
}

/// Whether `x` is a 32-bit float widened to 64 bits and printed with the noise that adds (1.600000023841858).
fn widened_f32(x: f64) -> bool {
    let narrow = x as f32;
    f64::from(narrow) == x && format!("{x}").len() > format!("{narrow}").len() + 2
}

/// Seconds of the day of an ISO 8601 UTC time (`2026-12-16T21:17:57.490Z`).
fn seconds_of_day(time: &str) -> f64 {
    let clock = time.split_once('T').unwrap().1.trim_end_matches('Z');
    let parts: Vec<f64> = clock.split(':').map(|p| p.parse().unwrap()).collect();
    parts[0] * 3600.0 + parts[1] * 60.0 + parts[2]
}

/// Every number in a JSON value.
fn numbers(v: &Value, out: &mut Vec<f64>) {
    match v {
        Value::Number(n) => out.extend(n.as_f64()),
        Value::Array(a) => a.iter().for_each(|v| numbers(v, out)),
        Value::Object(o) => o.values().for_each(|v| numbers(v, out)),
        _ => {}
    }
}

#[test]
fn gpspipe_cgps_and_python_gps_read_locd_as_they_read_gpsd() {
    hil_tests::debian_packages::ensure(&["gpsd", "gpsd-clients", "python3-gps"]);
    require("gpspipe", "gpsd-clients");
    require("cgps", "gpsd-clients");
    let python_gps = Command::new(DEBIAN_PYTHON).args(["-c", "import gps"]).status();
    assert!(
        python_gps.is_ok_and(|s| s.success()),
        "{DEBIAN_PYTHON} has no gps module although python3-gps is installed"
    );

    let scratch = Scratch::new("gpsd-clients");
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let port = free_port();
    let addr: std::net::SocketAddr = ([127, 0, 0, 1], port).into();
    let config = scratch.write_config(
        scratch
            .emulated_config()
            .links(emu.links())
            .with(|c| c.server.tcp = Some(addr)),
    );
    let _daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next();
    c.ask_until("?POSE;", "POSE", Duration::from_secs(20), |p| p["source"] == "gps");
    let epoch_rate = locd::devices::gps::GpsConfig::default().rate_hz;

    // gpspipe -w for three seconds, beside a POSE watcher on the Unix socket.
    let poses = SocketPoses::start(&scratch.socket());
    let window = 3.0;
    let out = Command::new("timeout")
        .args([
            "15",
            "gpspipe",
            "-w",
            "-x",
            &format!("{window}"),
            &format!("127.0.0.1:{port}"),
        ])
        .output()
        .expect("gpspipe runs");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let lines: Vec<Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let version = lines.iter().find(|v| v["class"] == "VERSION").expect("a VERSION");
    assert_eq!(
        (version["proto_major"].as_u64(), version["release"].as_str()),
        (Some(3), Some("3.22")),
        "{version}"
    );
    assert!(version["rev"].as_str().unwrap().starts_with("locd "), "{version}");
    let tpvs: Vec<&Value> = lines.iter().filter(|v| v["class"] == "TPV").collect();
    let times: Vec<f64> = tpvs
        .iter()
        .map(|t| seconds_of_day(t["time"].as_str().unwrap()))
        .collect();
    let span = times.last().unwrap() - times[0];
    let per_second = (times.len() - 1) as f64 / span;
    eprintln!(
        "gpspipe -w: {} TPV over {span:.2} s of their times: {per_second:.1}/s (the receiver's epochs: {epoch_rate}/s)",
        tpvs.len()
    );
    assert!(
        (per_second - epoch_rate).abs() <= 0.15 * epoch_rate,
        "{per_second:.1} TPV/s, receiver {epoch_rate} epochs/s:\n{text}"
    );
    for tpv in &tpvs {
        assert_eq!(tpv["mode"], 3, "{tpv}");
        assert_eq!(tpv["status"], 1, "anchored to GPS: {tpv}");
        let mut values = Vec::new();
        numbers(tpv, &mut values);
        assert!(!values.iter().any(|&x| widened_f32(x)), "widened float in {tpv}");
    }
    let seen = global_positions(poses);
    let matched = tpvs
        .iter()
        .filter(|t| {
            seen.contains(&(
                t["lat"].as_f64().unwrap().to_bits(),
                t["lon"].as_f64().unwrap().to_bits(),
            ))
        })
        .count();
    // The last TPV may come after the POSE watcher stopped.
    assert!(
        matched + 1 >= tpvs.len(),
        "{matched} of {} TPV positions are POSE positions",
        tpvs.len()
    );

    // Python's gps module: VERSION and five fixes, each a position the POSE stream carried.
    let poses = SocketPoses::start(&scratch.socket());
    let script = r#"
import gps, json, sys
session = gps.gps(host="127.0.0.1", port=int(sys.argv[1]), mode=gps.WATCH_ENABLE | gps.WATCH_JSON)
fixes = []
for report in session:
    if report["class"] == "TPV" and report.get("mode", 0) >= 2:
        fixes.append({"lat": report.lat, "lon": report.lon, "mode": report.mode, "epx": report.epx,
                      "fix_lat": session.fix.latitude, "fix_lon": session.fix.longitude})
        if len(fixes) == 5:
            break
print(json.dumps({"version": dict(session.version), "fixes": fixes}))
"#;
    let out = Command::new("timeout")
        .args(["15", DEBIAN_PYTHON, "-c", script, &port.to_string()])
        .output()
        .expect("python runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let seen = global_positions(poses);
    let report: Value = serde_json::from_slice(&out.stdout).expect("the script's JSON");
    assert_eq!(report["version"]["proto_major"], 3, "{report}");
    let fixes = report["fixes"].as_array().unwrap();
    assert_eq!(fixes.len(), 5);
    for fix in fixes {
        let (lat, lon) = (fix["lat"].as_f64().unwrap(), fix["lon"].as_f64().unwrap());
        assert_eq!(
            (fix["fix_lat"].as_f64(), fix["fix_lon"].as_f64()),
            (Some(lat), Some(lon))
        );
        assert!(
            seen.contains(&(lat.to_bits(), lon.to_bits())),
            "{fix} is no POSE position"
        );
        assert!(!widened_f32(fix["epx"].as_f64().unwrap()), "{fix}");
    }
    eprintln!("python gps: {}", fixes[0]);

    // cgps on a terminal: no version warning, and the position it shows is one the daemon sent.
    let poses = SocketPoses::start(&scratch.socket());
    let mut cgps = Command::new("cgps");
    cgps.arg(format!("127.0.0.1:{port}"));
    let screen = run_on_terminal(cgps, Duration::from_secs(4));
    let seen = global_positions(poses);
    let text = strip_terminal_controls(&screen);
    assert!(!text.contains("WARNING"), "cgps warned:\n{text}");
    let lat = shown_number_before(&text, " N").unwrap_or_else(|| panic!("no latitude on cgps's screen:\n{text}"));
    let lon = shown_number_before(&text, " W")
        .or_else(|| shown_number_before(&text, " E"))
        .unwrap_or_else(|| panic!("no longitude on cgps's screen:\n{text}"));
    let shown = |(value, decimals): (f64, i32), x: f64| (value - x.abs()).abs() <= 0.51 * 10f64.powi(-decimals);
    assert!(
        seen.iter()
            .any(|&(a, b)| shown(lat, f64::from_bits(a)) && shown(lon, f64::from_bits(b))),
        "cgps shows {lat:?} {lon:?}, which no POSE carried"
    );
    // "NO FIX" turns into "3D FIX" by rewriting its first two characters only.
    let three_d = text.lines().any(|l| l.trim() == "3D" || l.contains("3D FIX"));
    assert!(three_d, "cgps shows no 3D fix:\n{text}");
    eprintln!("cgps shows {lat:?}, {lon:?} and no warning");
}

/// Runs `command` with a pseudo-terminal of 80x24 as its stdin, stdout and stderr for `period`, kills it, and
/// returns everything it wrote.
fn run_on_terminal(mut command: Command, period: Duration) -> Vec<u8> {
    use rustix::pty::OpenptFlags;
    let master = rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC).unwrap();
    rustix::pty::grantpt(&master).unwrap();
    rustix::pty::unlockpt(&master).unwrap();
    let name = rustix::pty::ptsname(&master, Vec::new()).unwrap();
    let slave: OwnedFd = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(name.to_string_lossy().as_ref())
        .unwrap()
        .into();
    let size = rustix::termios::Winsize {
        ws_row: 24,
        ws_col: 80,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    rustix::termios::tcsetwinsize(&slave, size).unwrap();
    let mut child = command
        .env("TERM", "vt100")
        .stdin(Stdio::from(slave.try_clone().unwrap()))
        .stdout(Stdio::from(slave.try_clone().unwrap()))
        .stderr(Stdio::from(slave))
        .spawn()
        .expect("the program starts");
    // The command holds the terminal's ends it handed the program: closed, the program's exit closes the terminal.
    drop(command);
    let mut master = std::fs::File::from(master);
    let reader = std::thread::spawn({
        let mut master = master.try_clone().unwrap();
        move || {
            let mut screen = Vec::new();
            // Ends with EIO once the program's end of the terminal is closed.
            let _ = master.read_to_end(&mut screen);
            screen
        }
    });
    let start = Instant::now();
    while start.elapsed() < period {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = master.write_all(b"q");
    std::thread::sleep(Duration::from_millis(300));
    let _ = child.kill();
    let _ = child.wait();
    reader.join().unwrap()
}

/// The text a terminal program wrote, without its control sequences (cursor moves, character sets, attributes).
fn strip_terminal_controls(bytes: &[u8]) -> String {
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            0x1b => {
                i += 1;
                match bytes.get(i) {
                    // CSI: parameters then one final byte from @ to ~.
                    Some(b'[') => {
                        i += 1;
                        while i < bytes.len() && !(0x40..=0x7e).contains(&bytes[i]) {
                            i += 1;
                        }
                        out.push(b'\n');
                    }
                    // Character set selection: one more byte.
                    Some(b'(' | b')') => i += 1,
                    _ => {}
                }
                i += 1;
            }
            b'\r' | b'\n' => {
                out.push(b'\n');
                i += 1;
            }
            b => {
                if b >= 0x20 {
                    out.push(b);
                }
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The first number written whole right before `suffix` (as cgps writes "34.018623100 N"), with its decimals.
fn shown_number_before(text: &str, suffix: &str) -> Option<(f64, i32)> {
    text.match_indices(suffix).find_map(|(at, _)| {
        let before = &text[..at];
        let start = before
            .rfind(|c: char| !(c.is_ascii_digit() || c == '.'))
            .map_or(0, |i| i + 1);
        let number = &before[start..];
        let decimals = number.split_once('.')?.1.len();
        (decimals >= 6).then(|| number.parse().ok().map(|v| (v, decimals as i32)))?
    })
}
