//! Clients: many watchers at full rate, clients that never read, bad requests, clients that vanish.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use rustix::process::Signal;
use serde_json::Value;

use crate::rig;
use crate::support::Client;

fn watch_poses(socket: &std::path::Path, period: Duration) -> Vec<(Instant, f64)> {
    let s = UnixStream::connect(socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut out = s.try_clone().unwrap();
    out.write_all(b"?WATCH={\"enable\":true,\"pose\":true}\n").unwrap();
    let mut lines = BufReader::new(s);
    let mut poses = Vec::new();
    let end = Instant::now() + period;
    let mut line = String::new();
    while Instant::now() < end {
        line.clear();
        if lines.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["class"] == "POSE" {
            if let Some(t) = v["t"].as_f64() {
                poses.push((Instant::now(), t));
            }
        }
    }
    poses
}

/// How many POSE lines one watcher receives in `period`. The 200 background watchers only count: parsing every line
/// in 200 threads of the test's unoptimised build costs more CPU than the daemon does, and on a 2-core machine beside
/// the accuracy runs it slowed the reference watcher's own reads, which is not what the test measures.
fn count_poses(socket: &std::path::Path, period: Duration) -> usize {
    let s = UnixStream::connect(socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut out = s.try_clone().unwrap();
    out.write_all(b"?WATCH={\"enable\":true,\"pose\":true}\n").unwrap();
    let mut lines = BufReader::new(s);
    let end = Instant::now() + period;
    let mut line = Vec::new();
    let mut poses = 0;
    while Instant::now() < end {
        line.clear();
        if lines.read_until(b'\n', &mut line).unwrap_or(0) == 0 {
            break;
        }
        poses += usize::from(line.starts_with(b"{\"class\":\"POSE\""));
    }
    poses
}

/// Delay of each pose past the earliest (arrival since the first minus daemon time since the first), sorted, ms.
fn delays_ms(poses: &[(Instant, f64)]) -> Vec<f64> {
    let (a0, t0) = poses[0];
    let raw: Vec<f64> = poses
        .iter()
        .map(|(a, t)| (a.duration_since(a0).as_secs_f64() - (t - t0)) * 1e3)
        .collect();
    let min = raw.iter().copied().fold(f64::INFINITY, f64::min);
    let mut d: Vec<f64> = raw.iter().map(|x| x - min).collect();
    d.sort_by(f64::total_cmp);
    d
}

#[test]
fn two_hundred_watchers_and_bad_clients_do_not_delay_anyone() {
    let (scratch, _emu, mut daemon, mut c) = rig("clients");
    let socket = scratch.socket();
    let period = Duration::from_secs(4);

    // Alone first: the reference latency.
    let alone = delays_ms(&watch_poses(&socket, Duration::from_secs(2)));

    // A client that never reads, one that sends half a line and waits, one that vanishes mid-request, and a stream
    // of malformed, oversized and binary requests on another connection.
    let mut never_reads = UnixStream::connect(&socket).unwrap();
    never_reads
        .write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
        .unwrap();
    let mut half_line = UnixStream::connect(&socket).unwrap();
    half_line.write_all(b"?WATCH={\"enable\":tr").unwrap();
    let bad = std::thread::spawn({
        let socket = socket.clone();
        move || {
            let mut c = Client::connect(&socket);
            c.next();
            let mut oversized = b"?WATCH={\"x\":\"".to_vec();
            oversized.extend(std::iter::repeat_n(b'z', 3000));
            oversized.extend(b"\"}\n");
            let mut errors = 0;
            for _ in 0..10 {
                for request in [
                    &b"?NOSUCH;\n"[..],
                    &b"?WATCH={\"enable\":\n"[..],
                    &oversized[..],
                    &b"\xff\xfe\x00\x01\n"[..],
                ] {
                    c.send(request);
                    if c.next().is_some_and(|r| r["class"] == "ERROR") {
                        errors += 1;
                    }
                }
                let mut vanishing = UnixStream::connect(&socket).unwrap();
                let _ = vanishing.write_all(b"?WATCH={\"enable\":true,\"pose\":tr");
                drop(vanishing);
                // Slower than the server's flood limit: these clients are malformed, not flooding.
                std::thread::sleep(Duration::from_millis(150));
            }
            errors
        }
    });

    // 200 watchers at full rate, and the reference among them.
    let watchers: Vec<_> = (0..200)
        .map(|_| {
            let socket = socket.clone();
            std::thread::spawn(move || count_poses(&socket, period))
        })
        .collect();
    let loaded = delays_ms(&watch_poses(&socket, period));
    let counts: Vec<usize> = watchers.into_iter().map(|w| w.join().unwrap()).collect();
    let errors = bad.join().unwrap();
    let pct = |d: &[f64], p: f64| d[((d.len() - 1) as f64 * p) as usize];
    eprintln!(
        "pose delay alone: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} poses",
        pct(&alone, 0.5),
        pct(&alone, 0.99),
        alone.last().unwrap(),
        alone.len()
    );
    eprintln!(
        "pose delay with 200 watchers, a non-reader, half lines, vanishing and bad clients: p50 {:.2} ms, p99 {:.2} ms, \
         max {:.2} ms over {} poses; watchers got {}..{} poses each; {errors} of 40 bad requests answered with ERROR",
        pct(&loaded, 0.5),
        pct(&loaded, 0.99),
        loaded.last().unwrap(),
        loaded.len(),
        counts.iter().min().unwrap(),
        counts.iter().max().unwrap()
    );
    assert_eq!(errors, 40);
    // Poses at the rate the devices make them (100 Hz gyro, 10 Hz SIPs) reach every watcher.
    assert!(
        loaded.len() as f64 > 50.0 * period.as_secs_f64(),
        "{} poses",
        loaded.len()
    );
    assert!(
        *counts.iter().min().unwrap() as f64 > 0.8 * loaded.len() as f64,
        "{counts:?}"
    );
    assert!(pct(&loaded, 0.99) < 100.0, "p99 delay {:.1} ms", pct(&loaded, 0.99));
    // The half-line client is still connected and can finish its request.
    half_line.write_all(b"ue}\n").unwrap();
    // The daemon still answers, and the non-reader did not stop it.
    assert_eq!(c.ask("?STATUS;", "STATUS")["class"], "STATUS");
    drop(never_reads);
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}
