//! End-to-end benchmark: the real `locd run` binary against the emulated devices on pseudo-terminals, with 1 and 100
//! clients watching the pose, at nominal and stress rates; at nominal rates with a client polling `?POSE;`, without
//! and with a flood of `?MARK`s from ten other clients; then, in the same invocation, locd next to Debian's gpsd on
//! the same NMEA stream.
//!
//! Run it through `hil-tests/benches/e2e.sh` (which installs gpsd and builds everything in release mode), or directly:
//! `cargo bench --bench e2e -- [--seconds N] [--only NAME[,NAME..]] [--zenoh tcp/HOST:PORT]`. It prints figures and
//! never fails on them. `--zenoh` (with a locd built `--features zenoh`) has the daemon publish over Zenoh through
//! that router as well (docs/fleet.md), to measure what the publisher costs.
//!
//! # How latency is measured
//! Every emulated device writes through a [`PtyDevice`] whose [`WriteLog`] keeps each chunk with the monotonic
//! instant its `write` returned. After a run the chunks are decoded with the device's own protocol crate, so every
//! frame gets the instant its last byte left the emulator. Each client stamps every line it reads with the same
//! clock (this process's `Instant`, CLOCK_MONOTONIC, which the daemon's `Instant` shares). A POSE carries `t`, the
//! daemon-clock time of the newest measurement in it; the daemon's clock origin on ours is found from `?STATUS;`
//! `uptime` (the exchange with the shortest round trip of several, error at most half of it, printed).
//! A frame is in a pose when the pose's `t` has reached the frame's daemon time: for SIPs and GPS that is the read
//! time, never before the write; for the gyro it is the board-clock time the daemon maps each sample to, which this
//! benchmark recomputes from the write log with the gyro crate's own [`BoardClock`]. The latency of a frame is the
//! receipt instant of the first pose (per client) that includes it minus the frame's write instant.
//! - dropped: a frame no pose ever included, at a client that stayed to the end;
//! - late: a frame whose pose arrived after the same device's next frame had been written.

mod case;
mod clients;
mod daemon;
mod frames;
mod gpsd_compare;
mod marks;
mod proc_stats;
mod stats;

use std::time::Duration;

/// What one case runs.
#[derive(Clone, Debug)]
pub struct Case {
    pub name: &'static str,
    pub sip_hz: f64,
    pub gyro_hz: u16,
    pub gps_hz: f64,
    pub clients: usize,
    /// A client polling `?POSE;` and timing each answer.
    pub poller: bool,
    /// [`marks::FLOODERS`] clients each sending [`marks::MARKS_PER_SECOND`] `?MARK`s.
    pub mark_flood: bool,
}

const fn nominal(name: &'static str, clients: usize) -> Case {
    Case {
        name,
        sip_hz: 10.0,
        gyro_hz: 100,
        gps_hz: 10.0,
        clients,
        poller: false,
        mark_flood: false,
    }
}

const fn stress(name: &'static str, clients: usize) -> Case {
    Case {
        name,
        sip_hz: 100.0,
        gyro_hz: 1000,
        gps_hz: 20.0,
        clients,
        poller: false,
        mark_flood: false,
    }
}

const CASES: [Case; 6] = [
    nominal("nominal, 1 client", 1),
    nominal("nominal, 100 clients", 100),
    stress("stress, 1 client", 1),
    stress("stress, 100 clients", 100),
    Case {
        poller: true,
        ..nominal("nominal, 1 client, POSE poll", 1)
    },
    Case {
        poller: true,
        mark_flood: true,
        ..nominal("nominal, 1 client, POSE poll, MARK flood", 1)
    },
];

struct Options {
    seconds: f64,
    only: Option<Vec<String>>,
    zenoh_router: Option<String>,
}

fn options() -> Options {
    let mut o = Options {
        seconds: 20.0,
        only: None,
        zenoh_router: None,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => o.seconds = args.next().and_then(|s| s.parse().ok()).expect("--seconds N"),
            "--only" => o.only = args.next().map(|s| s.split(',').map(str::to_string).collect()),
            "--zenoh" => o.zenoh_router = Some(args.next().expect("--zenoh tcp/HOST:PORT")),
            // cargo bench passes --bench; criterion-style filters are not used here.
            _ => {}
        }
    }
    o
}

fn wanted(o: &Options, name: &str) -> bool {
    o.only
        .as_ref()
        .is_none_or(|only| only.iter().any(|w| name.contains(w.as_str()) || case::slug(name) == *w))
}

fn main() {
    let o = options();
    let locd = std::path::PathBuf::from(env!("CARGO_BIN_EXE_locd"));
    println!(
        "locd e2e benchmark: {} s measured per case, binary {}",
        o.seconds,
        locd.display()
    );
    println!("load before: {}", proc_stats::loadavg());
    let mut reports = Vec::new();
    for case in CASES.iter().filter(|c| wanted(&o, c.name)) {
        match case::run_case(
            &locd,
            case,
            Duration::from_secs_f64(o.seconds),
            o.zenoh_router.as_deref(),
        ) {
            Ok(r) => {
                r.print();
                reports.push(r);
            }
            Err(e) => println!("\n== {}: FAILED to run: {e:#}", case.name),
        }
    }
    if !reports.is_empty() {
        case::print_table(&reports);
    }
    let mut comparison = None;
    if wanted(&o, "gpsd") {
        match gpsd_compare::run(&locd, Duration::from_secs_f64(o.seconds)) {
            Ok(r) => {
                r.print();
                comparison = Some(r);
            }
            Err(e) => println!("\n== locd vs gpsd: FAILED to run: {e:#}"),
        }
    }
    println!("\nload after: {}", proc_stats::loadavg());
    // The figures again, one per line, for scripts: `key=value` fields after the line's kind and name.
    println!();
    if let Some(line) = comparison.as_ref().and_then(gpsd_compare::Comparison::figures_line) {
        println!("{line}");
    }
    for r in &reports {
        println!("{}", r.figures_line());
    }
}
