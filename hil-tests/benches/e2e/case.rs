//! One case: the emulated devices on ptys, the daemon on them, the watching clients, and the figures.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use hil_tests::rig::{Rig, RigOptions};
use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use tokio::io::AsyncWriteExt;
use tokio_util::sync::CancellationToken;

use crate::clients::{self, ClientLog};
use crate::daemon::Daemon;
use crate::frames::{self, SentFrame};
use crate::marks::{self, FloodLog};
use crate::proc_stats;
use crate::stats::Summary;
use crate::Case;

/// A temporary directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> anyhow::Result<TempDir> {
        let dir = std::env::temp_dir().join(format!("locd-bench-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        Ok(TempDir(dir))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The emulated robot of `locd-emu` ([`Rig`]: world, Pioneer AT, gyro board and NovAtel receiver, no scenario, so
/// the robot stands until commanded) with the SIP cycle of the case and every device's writes logged, on a runtime
/// of its own so that the clients' work cannot delay a device's writes. The gyro rate and GPS logs are whatever the
/// daemon commands.
pub struct Emulators {
    runtime: tokio::runtime::Runtime,
    rig: Rig,
    /// An instant before any device wrote: the origin for the gyro board-clock mapping of [`frames::gyro_frames`].
    pub epoch: Instant,
}

impl Emulators {
    pub fn start(dir: &Path, sip_hz: f64) -> anyhow::Result<Emulators> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("emulators")
            .enable_all()
            .build()?;
        let epoch = Instant::now();
        let options = RigOptions {
            sip_cycle: Some(Duration::from_secs_f64(1.0 / sip_hz)),
            log_writes: true,
            ..RigOptions::default()
        };
        let rig = {
            let _entered = runtime.enter();
            Rig::start(dir, None, options)?
        };
        Ok(Emulators { runtime, rig, epoch })
    }

    /// Everything device `name` wrote so far, with the instants its writes returned.
    pub fn take_writes(&self, name: &str) -> Vec<(Instant, Vec<u8>)> {
        self.rig
            .devices
            .iter()
            .find(|d| d.name == name)
            .and_then(|d| d.writes.as_ref())
            .map(|w| w.take())
            .unwrap_or_default()
    }

    pub fn shutdown(self) {
        let Emulators { runtime, rig, .. } = self;
        if let Err(e) = runtime.block_on(rig.stop()) {
            println!("  stopping the emulators: {e:#}");
        }
        runtime.shutdown_timeout(Duration::from_secs(1));
    }
}

/// The daemon's configuration for the rig, with or without the GPS, publishing over Zenoh through `zenoh_router`
/// when given.
fn config(dir: &Path, case: &Case, gps: bool, zenoh_router: Option<&str>) -> EmulatedConfig {
    let config = EmulatedConfig::new(Config::default(), dir)
        .robot(dir.join("robot"))
        .gyro(dir.join("gyro"))
        .with(|c| c.gyro.as_mut().expect("the gyro is configured").rate_hz = case.gyro_hz)
        .with(|c| {
            c.zenoh = zenoh_router.map(|router| locd::zenoh_publisher::ZenohConfig {
                connect: vec![router.to_string()],
                namespace: "bench".into(),
                ..Default::default()
            })
        });
    if !gps {
        return config;
    }
    config
        .gps(dir.join("gps"))
        .with(|c| c.gps.as_mut().expect("the GPS is configured").rate_hz = case.gps_hz)
}

/// Latency and delivery of one device's frames, over every client.
#[derive(Debug, Default)]
pub struct DeviceFigures {
    pub frames: usize,
    pub latency: Summary,
    pub dropped: usize,
    pub late: usize,
}

/// Everything one case measured.
#[derive(Debug)]
pub struct CaseReport {
    pub case: Case,
    pub seconds: f64,
    pub sync_error: Duration,
    pub clients_connected: usize,
    pub clients_cut: usize,
    pub poses_received: usize,
    pub cpu_s: f64,
    pub sched_cpu_s: Option<f64>,
    /// On-CPU seconds of the daemon's threads over the window, by thread name, most first (schedstat).
    pub threads: Vec<(String, f64)>,
    /// Of those, the Zenoh publisher's threads' ([`is_zenoh_thread`]), when the daemon publishes.
    pub zenoh_cpu_s: Option<f64>,
    pub frames_in: usize,
    pub vm_hwm_kb: Option<u64>,
    pub devices: Vec<(&'static str, DeviceFigures)>,
    pub all: Summary,
    pub clean_exit: bool,
    /// Round trips of the poller's `?POSE;`, when the case has one.
    pub pose_rtt: Option<Summary>,
    /// The flooders' answers, summed, when the case floods.
    pub flood: Option<FloodLog>,
}

/// For every frame written in `window`, the first pose each client received that includes it.
fn figures(
    frames: &[SentFrame],
    window: (Instant, Instant),
    logs: &[ClientLog],
    origin: Instant,
    tolerance: Duration,
    all: &mut Vec<f64>,
) -> DeviceFigures {
    let mut out = DeviceFigures::default();
    let mut samples = Vec::new();
    let chosen: Vec<usize> = (0..frames.len())
        .filter(|&i| frames[i].written >= window.0 && frames[i].written <= window.1)
        .collect();
    out.frames = chosen.len();
    for log in logs {
        let matcher = log.matcher(origin, tolerance);
        for &i in &chosen {
            let f = frames[i];
            let Some(received) = matcher.receipt(f.written, f.included_at) else {
                out.dropped += 1;
                continue;
            };
            let latency = received.duration_since(f.written).as_secs_f64();
            samples.push(latency);
            if frames.get(i + 1).is_some_and(|next| received > next.written) {
                out.late += 1;
            }
        }
    }
    all.extend_from_slice(&samples);
    out.latency = Summary::of(&mut samples);
    out
}

/// Runs one case for `measure` and returns its figures; with `zenoh_router`, the daemon also publishes through it.
pub fn run_case(locd: &Path, case: &Case, measure: Duration, zenoh_router: Option<&str>) -> anyhow::Result<CaseReport> {
    println!(
        "\n== {} (SIPs {} Hz, gyro {} Hz, GPS {} Hz){}",
        case.name,
        case.sip_hz,
        case.gyro_hz,
        case.gps_hz,
        zenoh_router
            .map(|r| format!(", publishing over Zenoh through {r}"))
            .unwrap_or_default()
    );
    let dir = TempDir::new("e2e")?;
    let emulators = Emulators::start(&dir.0, case.sip_hz)?;
    let config_path = dir.0.join("locd.toml");
    config(&dir.0, case, true, zenoh_router).write(&config_path)?;
    let mut with_gps = true;
    if let Err(e) = crate::daemon::check_config(locd, &config_path) {
        println!("  this locd does not take a [gps] section ({e}); running robot and gyro only");
        config(&dir.0, case, false, zenoh_router).write(&config_path)?;
        with_gps = false;
    }
    std::fs::create_dir_all(dir.0.join("state"))?;
    let socket = dir.0.join("locd.sock");
    let mut daemon = Daemon::start(locd, &config_path, &socket, &dir.0.join("locd.log"))?;
    let pid = daemon.pid();

    let clients_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("clients")
        .enable_all()
        .build()?;
    // The gyro bias is estimated over the first 5 s at rest; the filter runs after that.
    clients_rt.block_on(wait_for_gyro_filter(&socket, Duration::from_secs(30)))?;
    let (origin, sync_error) = clients_rt.block_on(clients::daemon_origin(&socket))?;

    let stop = CancellationToken::new();
    let handles: Vec<_> = (0..case.clients)
        .map(|_| clients_rt.spawn(clients::watch(socket.clone(), stop.clone())))
        .collect();
    let poller = case
        .poller
        .then(|| clients_rt.spawn(marks::poll_pose(socket.clone(), stop.clone())));
    let flooders: Vec<_> = (0..if case.mark_flood { marks::FLOODERS } else { 0 })
        .map(|id| clients_rt.spawn(marks::flood(socket.clone(), id, stop.clone())))
        .collect();
    std::thread::sleep(Duration::from_secs(1));

    let w0 = Instant::now();
    let cpu0 = proc_stats::cpu_seconds(pid).context("reading the daemon's /proc stat")?;
    let sched0 = proc_stats::schedstat_seconds(pid);
    let threads0 = proc_stats::thread_seconds(pid);
    std::thread::sleep(measure);
    let w1 = Instant::now();
    let cpu1 = proc_stats::cpu_seconds(pid).context("reading the daemon's /proc stat")?;
    let sched1 = proc_stats::schedstat_seconds(pid);
    let mut threads: Vec<(String, f64)> = proc_stats::thread_seconds(pid)
        .into_iter()
        .map(|(name, s)| {
            let before = threads0.get(&name).copied().unwrap_or(0.0);
            (name, s - before)
        })
        .collect();
    threads.sort_by(|a, b| b.1.total_cmp(&a.1));
    let zenoh_cpu_s = zenoh_router.map(|_| {
        threads
            .iter()
            .filter(|(name, _)| is_zenoh_thread(name))
            .map(|(_, s)| s)
            .sum()
    });
    // Poses for the window's last frames may still be on their way.
    std::thread::sleep(Duration::from_millis(500));
    stop.cancel();
    let mut logs = Vec::new();
    let mut cut = 0;
    for h in handles {
        match clients_rt.block_on(h) {
            Ok(Ok(log)) => {
                cut += usize::from(log.disconnected);
                logs.push(log);
            }
            Ok(Err(e)) => println!("  client failed: {e:#}"),
            Err(e) => println!("  client task failed: {e}"),
        }
    }
    let pose_rtt = match poller.map(|p| clients_rt.block_on(p)) {
        Some(Ok(Ok(mut rtts))) => Some(Summary::of(&mut rtts)),
        Some(Ok(Err(e))) => {
            println!("  poller failed: {e:#}");
            None
        }
        Some(Err(e)) => {
            println!("  poller task failed: {e}");
            None
        }
        None => None,
    };
    let mut flood = case.mark_flood.then(FloodLog::default);
    for h in flooders {
        match clients_rt.block_on(h) {
            Ok(Ok(log)) => flood.get_or_insert_default().add(&log),
            Ok(Err(e)) => println!("  flooder failed: {e:#}"),
            Err(e) => println!("  flooder task failed: {e}"),
        }
    }
    let vm_hwm_kb = proc_stats::status_kb(pid, "VmHWM:");
    let clean_exit = daemon.stop()?;

    let robot_log = emulators.take_writes("robot");
    let gyro_log = emulators.take_writes("gyro");
    let gps_log = emulators.take_writes("gps");
    let epoch = emulators.epoch;
    emulators.shutdown();

    let tolerance = sync_error + Duration::from_micros(100);
    let mut all = Vec::new();
    let window = (w0, w1);
    let device_frames = [
        ("robot (SIP)", frames::sips(&robot_log)),
        ("gyro", frames::gyro_frames(&gyro_log, epoch)),
        ("gps (epoch)", frames::gps_epochs(&gps_log)),
    ];
    let mut devices = Vec::new();
    let mut frames_in = 0;
    for (name, frames) in device_frames
        .iter()
        .filter(|(name, _)| with_gps || !name.starts_with("gps"))
    {
        let f = figures(frames, window, &logs, origin, tolerance, &mut all);
        frames_in += f.frames;
        devices.push((*name, f));
    }
    Ok(CaseReport {
        case: case.clone(),
        seconds: w1.duration_since(w0).as_secs_f64(),
        sync_error,
        clients_connected: logs.len(),
        clients_cut: cut,
        poses_received: logs.iter().map(|l| l.poses.len()).sum(),
        cpu_s: cpu1 - cpu0,
        sched_cpu_s: sched0.zip(sched1).map(|(a, b)| b - a),
        threads,
        zenoh_cpu_s,
        frames_in,
        vm_hwm_kb,
        devices,
        all: Summary::of(&mut all),
        clean_exit,
        pose_rtt,
        flood,
    })
}

/// The threads the Zenoh publisher adds to the daemon: Zenoh's runtimes' `app-N`, `acc-N`, `tx-N`, `rx-N` and
/// `net-N` (src/zenoh_publisher/runtimes.rs hands them all over to `app`, and the publisher runs there), and
/// `locd-zenoh`, `locd-zenoh-rt`: the publisher's own thread and runtime in earlier builds, which the benchmark
/// still measures when comparing with them.
pub fn is_zenoh_thread(name: &str) -> bool {
    name.starts_with("locd-zenoh")
        || name.rsplit_once('-').is_some_and(|(runtime, n)| {
            ["app", "acc", "tx", "rx", "net"].contains(&runtime) && n.parse::<u32>().is_ok()
        })
}

/// Waits until `?STATUS;` says the robot and gyro are connected and the heading comes from the gyro filter.
async fn wait_for_gyro_filter(socket: &Path, limit: Duration) -> anyhow::Result<()> {
    use tokio::io::AsyncBufReadExt;
    let deadline = Instant::now() + limit;
    let stream = tokio::net::UnixStream::connect(socket).await?;
    let (rx, mut tx) = stream.into_split();
    let mut lines = tokio::io::BufReader::new(rx).lines();
    let mut last = String::new();
    while Instant::now() < deadline {
        tx.write_all(b"?STATUS;\n").await?;
        while let Some(line) = lines.next_line().await? {
            if line.starts_with(r#"{"class":"STATUS""#) {
                last = line;
                break;
            }
        }
        let v: serde_json::Value = serde_json::from_str(&last).unwrap_or_default();
        if v["estimator"]["heading_source"] == "gyro" {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    anyhow::bail!("the daemon did not reach gyro heading within {limit:?}; last STATUS: {last}")
}

impl CaseReport {
    pub fn print(&self) {
        let c = &self.case;
        println!(
            "  {:.1} s measured; {} of {} clients to the end ({} cut off); {} poses received; clock sync +-{:.0} us",
            self.seconds,
            self.clients_connected - self.clients_cut,
            c.clients,
            self.clients_cut,
            self.poses_received,
            self.sync_error.as_secs_f64() * 1e6
        );
        for (name, f) in &self.devices {
            println!(
                "  {name:12} {:6} frames  latency p50/p99/max {}  dropped {}  late {}",
                f.frames,
                f.latency.ms(),
                f.dropped,
                f.late
            );
        }
        println!("  all frames   latency p50/p99/max {}", self.all.ms());
        if let Some(rtt) = &self.pose_rtt {
            println!("  ?POSE; round trip p50/p99/max {} ({} polls)", rtt.ms(), rtt.count);
        }
        if let Some(f) = &self.flood {
            println!(
                "  MARK flood: {} sent by {} clients ({:.0}/s each); {} stored, {} refused by the rate limit, {} as full, \
                 {} other answers{}",
                f.sent,
                marks::FLOODERS,
                marks::MARKS_PER_SECOND,
                f.stored,
                f.rate_limited,
                f.full,
                f.other,
                if f.disconnected { "; a flooder was disconnected" } else { "" }
            );
        }
        println!(
            "  daemon CPU {:.3} s = {:.2} % of one core; {:.1} us per input frame{}",
            self.cpu_s,
            100.0 * self.cpu_s / self.seconds,
            1e6 * self.cpu_s / self.frames_in.max(1) as f64,
            self.sched_cpu_s
                .map(|s| format!(
                    " (schedstat: {:.2} %, {:.1} us/frame)",
                    100.0 * s / self.seconds,
                    1e6 * s / self.frames_in.max(1) as f64
                ))
                .unwrap_or_default()
        );
        let busiest: Vec<String> = self
            .threads
            .iter()
            .take(8)
            .map(|(name, s)| format!("{name} {:.3}", s))
            .collect();
        println!("  CPU by thread, s: {}", busiest.join(", "));
        if let Some(z) = self.zenoh_cpu_s {
            println!(
                "  the Zenoh publisher's threads: {z:.3} s = {:.3} % of one core",
                100.0 * z / self.seconds
            );
        }
        println!(
            "  peak RSS (VmHWM) {}; exit on SIGTERM {}",
            self.vm_hwm_kb
                .map(|k| format!("{:.1} MB", k as f64 / 1024.0))
                .unwrap_or("unknown".into()),
            if self.clean_exit { "clean" } else { "NOT clean" }
        );
    }
}

impl CaseReport {
    /// `case NAME p99_ms=X cpu_pct=Y rss_mb=Z dropped=N [zenoh_cpu_pct=W]`: NAME is the case's name in lower case with `_` for every
    /// run of other characters; the CPU is schedstat's where the kernel has it (exact), else stat's (10 ms ticks);
    /// dropped counts frames no pose included, at every client that stayed to the end; zenoh_cpu_pct is the Zenoh
    /// publisher's threads' share, when it publishes.
    pub fn figures_line(&self) -> String {
        let dropped: usize = self.devices.iter().map(|(_, f)| f.dropped).sum();
        let cpu_s = self.sched_cpu_s.unwrap_or(self.cpu_s);
        let rss_mb = self
            .vm_hwm_kb
            .map_or("unknown".to_string(), |k| format!("{:.1}", k as f64 / 1024.0));
        let zenoh = self
            .zenoh_cpu_s
            .map(|z| format!(" zenoh_cpu_pct={:.3}", 100.0 * z / self.seconds))
            .unwrap_or_default();
        format!(
            "case {} p99_ms={:.3} cpu_pct={:.2} rss_mb={rss_mb} dropped={dropped}{zenoh}",
            slug(self.case.name),
            self.all.p99 * 1e3,
            100.0 * cpu_s / self.seconds,
        )
    }
}

/// `nominal, 1 client` as `nominal_1_client`.
pub fn slug(name: &str) -> String {
    let mut out = String::new();
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.is_empty() && !out.ends_with('_') {
            out.push('_');
        }
    }
    out.trim_end_matches('_').to_string()
}

/// The summary table of every case.
pub fn print_table(reports: &[CaseReport]) {
    println!("\n| case | latency p50 / p99 / max | CPU % of a core | CPU per frame | peak RSS | dropped | late |");
    println!("|---|---|---|---|---|---|---|");
    for r in reports {
        let dropped: usize = r.devices.iter().map(|(_, f)| f.dropped).sum();
        let late: usize = r.devices.iter().map(|(_, f)| f.late).sum();
        println!(
            "| {} | {} | {:.2} % | {:.1} us | {} | {} | {} |",
            r.case.name,
            r.all.ms(),
            100.0 * r.cpu_s / r.seconds,
            1e6 * r.cpu_s / r.frames_in.max(1) as f64,
            r.vm_hwm_kb
                .map(|k| format!("{:.1} MB", k as f64 / 1024.0))
                .unwrap_or("?".into()),
            dropped,
            late
        );
    }
}
