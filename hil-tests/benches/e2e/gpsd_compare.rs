//! locd next to gpsd on the same NMEA stream: one emulated receiver's sentences written, sentence by sentence and at
//! the same instants, to two ptys, one read by gpsd (`gpsd -N -n -b -S PORT /dev/pts/N`) and one by `locd run`, one
//! watching client each. Both daemons run at the same time, so a noisy machine weighs on both alike.
//!
//! Latency of an epoch: from the write of its last sentence to the client's receipt of the report for it (gpsd: the
//! first TPV whose `time` is the epoch's UTC time; locd: the first POSE whose `t` has reached the epoch, as in the
//! main benchmark). CPU per 1000 sentences from each daemon's /proc counters over the same window.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use hil_tests::emu::gps_receiver::{GpsReceiver, ReceiverSettings};
use hil_tests::pty::{PtyDevice, WriteLog};
use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use locd_types::Datum;
use locd_types::Truth;
use tokio_util::sync::CancellationToken;

use crate::case::TempDir;
use crate::clients;
use crate::daemon::Daemon;
use crate::frames;
use crate::proc_stats;
use crate::stats::Summary;

/// Epoch rate of the comparison: the nominal GPS rate.
const EPOCH_HZ: f64 = 10.0;

/// The figures of one daemon.
#[derive(Debug, Default)]
pub struct Side {
    pub epochs: usize,
    pub reported: usize,
    pub latency: Summary,
    pub cpu_stat_s: f64,
    pub cpu_sched_s: Option<f64>,
}

#[derive(Debug)]
pub struct Comparison {
    /// Why locd could not read the GPS, if it could not.
    pub locd_unavailable: Option<String>,
    pub seconds: f64,
    pub sentences: usize,
    pub gpsd: Side,
    pub locd: Side,
}

/// The counters at the start of the measured window.
struct WindowStart {
    at: Instant,
    gpsd_cpu: f64,
    gpsd_sched: Option<f64>,
    locd_cpu: f64,
    locd_sched: Option<f64>,
}

struct Gpsd(Child);

impl Drop for Gpsd {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// UTC milliseconds of the day of a TPV `time` (`2026-12-12T10:05:46.100Z`).
fn tpv_ms_of_day(line: &str) -> Option<u64> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    let time = v["time"].as_str()?;
    let clock = time.split('T').nth(1)?.trim_end_matches('Z');
    let mut parts = clock.split(':');
    let h: f64 = parts.next()?.parse().ok()?;
    let m: f64 = parts.next()?.parse().ok()?;
    let s: f64 = parts.next()?.parse().ok()?;
    Some(((h * 3600.0 + m * 60.0 + s) * 1000.0).round() as u64)
}

/// The NMEA UTC time of day of a sentence, in milliseconds, if it carries one.
fn sentence_ms_of_day(sentence: &str) -> Option<u64> {
    let fields: Vec<&str> = sentence.split(',').collect();
    let kind = fields.first()?.get(3..6)?;
    let hhmmss = match kind {
        "GGA" | "RMC" | "GST" | "ZDA" | "GLL" => *fields.get(if kind == "GLL" { 5 } else { 1 })?,
        _ => return None,
    };
    let h: f64 = hhmmss.get(0..2)?.parse().ok()?;
    let m: f64 = hhmmss.get(2..4)?.parse().ok()?;
    let s: f64 = hhmmss.get(4..)?.parse().ok()?;
    Some(((h * 3600.0 + m * 60.0 + s) * 1000.0).round() as u64)
}

fn free_tcp_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// locd's configuration: the receiver on its own pty, or no device when this locd takes no `[gps]` section.
fn locd_config(dir: &Path, gps: bool) -> EmulatedConfig {
    let config = EmulatedConfig::new(Config::default(), dir);
    if !gps {
        return config;
    }
    // NMEA as it comes: the stream is the same for both daemons, so locd must not reconfigure the receiver.
    config
        .gps(dir.join("gps-locd"))
        .with(|c| c.gps.as_mut().expect("the GPS is configured").setup = false)
}

pub fn run(locd: &Path, measure: Duration) -> anyhow::Result<Comparison> {
    println!("\n== locd vs gpsd: one NMEA stream (GGA, RMC, GST, VTG at {EPOCH_HZ} Hz) to both");
    let gpsd_bin = Path::new("/usr/sbin/gpsd");
    if !gpsd_bin.exists() {
        bail!("gpsd is not installed (hil-tests/benches/e2e.sh installs it: apt-get install -y gpsd gpsd-clients)");
    }
    let dir = TempDir::new("gpsd")?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let (gpsd_log, locd_log) = (Arc::new(WriteLog::default()), Arc::new(WriteLog::default()));
    let (gpsd_pty, locd_pty) = runtime.block_on(async {
        let mut a = PtyDevice::create(&dir.0, "gps-gpsd")?;
        a.log_writes(gpsd_log.clone());
        let mut b = PtyDevice::create(&dir.0, "gps-locd")?;
        b.log_writes(locd_log.clone());
        anyhow::Ok((a, b))
    })?;
    // gpsd drops root for its own user, which may not open a root-owned 0620 pty slave.
    let gpsd_pts = gpsd_pty.pts_path().context("gpsd pty")?.to_path_buf();
    std::fs::set_permissions(&gpsd_pts, std::fs::Permissions::from_mode(0o666))?;

    let port = free_tcp_port()?;
    let gpsd = Gpsd(
        Command::new(gpsd_bin)
            .args(["-N", "-n", "-b", "-S", &port.to_string()])
            .arg(&gpsd_pts)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .context("starting gpsd")?,
    );
    locd_config(&dir.0, true).write(&dir.0.join("locd.toml"))?;
    std::fs::create_dir_all(dir.0.join("state"))?;
    let locd_gps = crate::daemon::check_config(locd, &dir.0.join("locd.toml"));
    let locd_feeds = locd_gps.clone();
    if locd_gps.is_err() {
        // gpsd is still measured; locd runs without a device so the feed and window are the same.
        locd_config(&dir.0, false).write(&dir.0.join("locd.toml"))?;
    }
    let socket = dir.0.join("locd.sock");
    let mut daemon = Daemon::start(locd, &dir.0.join("locd.toml"), &socket, &dir.0.join("locd.log"))?;

    // gpsd's client, on a thread of its own: TPV lines with their receipt instants.
    let deadline = Instant::now() + Duration::from_secs(10);
    let gpsd_conn = loop {
        match TcpStream::connect(("127.0.0.1", port)) {
            Ok(s) => break s,
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => bail!("gpsd does not listen on {port}: {e}"),
        }
    };
    let mut w = gpsd_conn.try_clone()?;
    w.write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")?;
    let gpsd_reader = std::thread::spawn(move || {
        let mut tpv = Vec::new();
        let mut r = BufReader::new(gpsd_conn);
        let mut line = String::new();
        while r.read_line(&mut line).map(|n| n > 0).unwrap_or(false) {
            let at = Instant::now();
            if line.starts_with(r#"{"class":"TPV""#) {
                if let Some(ms) = tpv_ms_of_day(&line) {
                    tpv.push((at, ms));
                }
            }
            line.clear();
        }
        tpv
    });

    let (origin, sync_error) = runtime.block_on(clients::daemon_origin(&socket))?;
    let stop = CancellationToken::new();
    let locd_client = runtime.spawn(clients::watch(socket.clone(), stop.clone()));

    // The feed: the receiver's epochs, each sentence written to both ptys (in alternating order) by separate writes.
    let mut receiver = GpsReceiver::new(
        ReceiverSettings {
            startup_commands: ["GPGGA", "GPRMC", "GPGST", "GPVTG"]
                .iter()
                .map(|m| format!("LOG COM1 {m} ONTIME {}", 1.0 / EPOCH_HZ))
                .collect(),
            ..ReceiverSettings::default()
        },
        Datum::default(),
        Vec::new(),
        11,
    );
    let warmup = Duration::from_secs(3);
    let start = Instant::now();
    let mut window: Option<WindowStart> = None;
    let mut sentences_in_window = 0usize;
    let mut epoch = 0u64;
    let result = runtime.block_on(async {
        loop {
            let due = start + Duration::from_secs_f64(epoch as f64 / EPOCH_HZ);
            tokio::time::sleep_until(due.into()).await;
            if window.is_none() && start.elapsed() >= warmup {
                window = Some(WindowStart {
                    at: Instant::now(),
                    gpsd_cpu: proc_stats::cpu_seconds(gpsd.0.id()).unwrap_or(0.0),
                    gpsd_sched: proc_stats::schedstat_seconds(gpsd.0.id()),
                    locd_cpu: proc_stats::cpu_seconds(daemon.pid()).unwrap_or(0.0),
                    locd_sched: proc_stats::schedstat_seconds(daemon.pid()),
                });
            }
            if let Some(w) = &window {
                if w.at.elapsed() >= measure {
                    break anyhow::Ok(());
                }
            }
            let t = epoch as f64 / EPOCH_HZ;
            let bytes = receiver.poll(t, &Truth { t, ..Truth::default() });
            let text = String::from_utf8_lossy(&bytes).into_owned();
            for (k, sentence) in text.split_inclusive('\n').enumerate() {
                // A pty nobody reads fills up and blocks the writer: without a GPS in locd, only gpsd is fed.
                let order: &[&PtyDevice] = if locd_feeds.is_err() {
                    &[&gpsd_pty]
                } else if (epoch + k as u64).is_multiple_of(2) {
                    &[&gpsd_pty, &locd_pty]
                } else {
                    &[&locd_pty, &gpsd_pty]
                };
                for pty in order {
                    pty.write_all(sentence.as_bytes()).await?;
                }
                if window.is_some() {
                    sentences_in_window += 1;
                }
            }
            epoch += 1;
        }
    });
    result?;
    let WindowStart {
        at: w0,
        gpsd_cpu: g_cpu0,
        gpsd_sched: g_sched0,
        locd_cpu: l_cpu0,
        locd_sched: l_sched0,
    } = window.context("no measurement window")?;
    let w1 = Instant::now();
    let g_cpu1 = proc_stats::cpu_seconds(gpsd.0.id()).unwrap_or(0.0);
    let g_sched1 = proc_stats::schedstat_seconds(gpsd.0.id());
    let l_cpu1 = proc_stats::cpu_seconds(daemon.pid()).unwrap_or(0.0);
    let l_sched1 = proc_stats::schedstat_seconds(daemon.pid());
    std::thread::sleep(Duration::from_millis(500));
    stop.cancel();
    let locd_poses = runtime.block_on(locd_client)??;
    let _ = daemon.stop();
    drop(gpsd);
    let _ = gpsd_pty;
    let gpsd_tpv = gpsd_reader.join().unwrap_or_default();

    // gpsd: the epoch's last sentence write on its pty, matched to the first TPV of that epoch's time.
    let mut gpsd_side = Side::default();
    let mut samples = Vec::new();
    for (written, ms) in last_sentence_writes(&gpsd_log.take()) {
        if written < w0 || written > w1 {
            continue;
        }
        gpsd_side.epochs += 1;
        if let Some((at, _)) = gpsd_tpv.iter().find(|(at, t)| *t == ms && *at >= written) {
            gpsd_side.reported += 1;
            samples.push(at.duration_since(written).as_secs_f64());
        }
    }
    gpsd_side.latency = Summary::of(&mut samples);
    gpsd_side.cpu_stat_s = g_cpu1 - g_cpu0;
    gpsd_side.cpu_sched_s = g_sched0.zip(g_sched1).map(|(a, b)| b - a);

    // locd: the same epochs on its pty, matched to the first POSE that includes them.
    let mut locd_side = Side::default();
    let epochs = frames::gps_epochs(&locd_log.take());
    let tolerance = sync_error + Duration::from_micros(100);
    let mut samples = Vec::new();
    let matcher = locd_poses.matcher(origin, tolerance);
    for e in epochs.iter().filter(|e| e.written >= w0 && e.written <= w1) {
        locd_side.epochs += 1;
        if let Some(received) = matcher.receipt(e.written, e.included_at) {
            locd_side.reported += 1;
            samples.push(received.duration_since(e.written).as_secs_f64());
        }
    }
    locd_side.latency = Summary::of(&mut samples);
    locd_side.cpu_stat_s = l_cpu1 - l_cpu0;
    locd_side.cpu_sched_s = l_sched0.zip(l_sched1).map(|(a, b)| b - a);
    runtime.shutdown_timeout(Duration::from_secs(1));
    Ok(Comparison {
        locd_unavailable: locd_gps.err(),
        seconds: w1.duration_since(w0).as_secs_f64(),
        sentences: sentences_in_window,
        gpsd: gpsd_side,
        locd: locd_side,
    })
}

/// For each epoch in a write log (one sentence per write): the instant its last sentence was written, and its UTC
/// time of day in milliseconds.
fn last_sentence_writes(log: &[(Instant, Vec<u8>)]) -> Vec<(Instant, u64)> {
    let mut out: Vec<(Instant, u64)> = Vec::new();
    let mut current: Option<u64> = None;
    for (at, bytes) in log {
        let sentence = String::from_utf8_lossy(bytes);
        if let Some(ms) = sentence_ms_of_day(&sentence) {
            current = Some(ms);
        }
        if let Some(ms) = current {
            match out.last_mut() {
                Some((last, m)) if *m == ms => *last = *at,
                _ => out.push((*at, ms)),
            }
        }
    }
    out.pop(); // the last epoch may be incomplete
    out
}

impl Comparison {
    /// `ratio locd/gpsd cpu_per_sentence=X latency_p50=Y latency_p99=Z`, the CPU from schedstat where the kernel
    /// has it (exact), else from stat (10 ms ticks); `None` when locd could not read the GPS.
    pub fn figures_line(&self) -> Option<String> {
        if self.locd_unavailable.is_some() {
            return None;
        }
        let ratio = |a: f64, b: f64| if b > 0.0 { format!("{:.3}", a / b) } else { "nan".into() };
        let cpu = match (self.locd.cpu_sched_s, self.gpsd.cpu_sched_s) {
            (Some(l), Some(g)) => ratio(l, g),
            _ => ratio(self.locd.cpu_stat_s, self.gpsd.cpu_stat_s),
        };
        Some(format!(
            "ratio locd/gpsd cpu_per_sentence={cpu} latency_p50={} latency_p99={}",
            ratio(self.locd.latency.p50, self.gpsd.latency.p50),
            ratio(self.locd.latency.p99, self.gpsd.latency.p99),
        ))
    }

    pub fn print(&self) {
        let per_1000 = |s: f64| 1000.0 * s / self.sentences.max(1) as f64 * 1e3;
        println!(
            "  {:.1} s, {} sentences to each daemon ({:.0} per second)",
            self.seconds,
            self.sentences,
            self.sentences as f64 / self.seconds
        );
        if let Some(why) = &self.locd_unavailable {
            println!("  locd: NOT MEASURED, this build cannot read the GPS: {why}");
        }
        for (name, s) in [("gpsd", &self.gpsd), ("locd", &self.locd)] {
            if name == "locd" && self.locd_unavailable.is_some() {
                continue;
            }
            println!(
                "  {name}: {}/{} epochs reported; latency p50/p99/max {}; CPU per 1000 sentences {:.1} ms (stat), {}",
                s.reported,
                s.epochs,
                s.latency.ms(),
                per_1000(s.cpu_stat_s),
                s.cpu_sched_s
                    .map(|c| format!("{:.2} ms (schedstat)", per_1000(c)))
                    .unwrap_or("schedstat unknown".into())
            );
        }
        if self.locd_unavailable.is_some() {
            return;
        }
        let ratio = |a: f64, b: f64| if b > 0.0 { format!("{:.2}", a / b) } else { "n/a".into() };
        println!(
            "  locd/gpsd: latency p50 {}, p99 {}; CPU per sentence {} (stat), {} (schedstat)",
            ratio(self.locd.latency.p50, self.gpsd.latency.p50),
            ratio(self.locd.latency.p99, self.gpsd.latency.p99),
            ratio(self.locd.cpu_stat_s, self.gpsd.cpu_stat_s),
            match (self.locd.cpu_sched_s, self.gpsd.cpu_sched_s) {
                (Some(l), Some(g)) => ratio(l, g),
                _ => "n/a".into(),
            }
        );
    }
}
