//! Client commands: `locd pose`, `watch`, `status`, `mark LABEL`, `marks`. They speak the socket protocol like any
//! other client; human-readable output by default, `--json` for the raw lines.

use super::output;
use anyhow::{bail, Context};
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::Duration;

/// The socket of a daemon started with the packaged config.
pub const DEFAULT_SOCKET: &str = "/run/locd/locd.sock";

#[derive(Clone, Debug, clap::Args)]
pub struct ClientArgs {
    /// The daemon's socket.
    #[arg(long, default_value = DEFAULT_SOCKET)]
    pub socket: PathBuf,
    /// Print the daemon's JSON lines as they are.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Debug, clap::Args)]
pub struct WatchArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// At most this many poses per second.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Stream gpsd TPV reports instead of POSE objects.
    #[arg(long)]
    pub tpv: bool,
}

#[derive(Clone, Debug, clap::Args)]
pub struct MarkArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// The landmark's name.
    pub label: String,
}

pub(super) struct Session {
    lines: BufReader<UnixStream>,
    out: UnixStream,
}

impl Session {
    pub(super) fn connect(args: &ClientArgs) -> anyhow::Result<Session> {
        let stream = UnixStream::connect(&args.socket).with_context(|| {
            format!(
                "connecting to {} (is locd running? --socket PATH)",
                args.socket.display()
            )
        })?;
        stream.set_read_timeout(Some(Duration::from_secs(5)))?;
        let out = stream.try_clone()?;
        let mut session = Session {
            lines: BufReader::new(stream),
            out,
        };
        let version = session.next()?;
        if version["class"] != "VERSION" {
            bail!("{} did not greet like locd: {version}", args.socket.display());
        }
        Ok(session)
    }

    fn next_line(&mut self) -> anyhow::Result<String> {
        let mut line = String::new();
        if self.lines.read_line(&mut line).context("reading from the daemon")? == 0 {
            bail!("the daemon closed the connection");
        }
        Ok(line.trim_end().to_string())
    }

    fn next(&mut self) -> anyhow::Result<Value> {
        let line = self.next_line()?;
        serde_json::from_str(&line).with_context(|| format!("the daemon sent something that is not JSON: {line}"))
    }

    /// Sends `request` and returns the reply, or the daemon's ERROR as an error.
    pub(super) fn request(&mut self, request: &str) -> anyhow::Result<(Value, String)> {
        writeln!(self.out, "{request}").context("writing to the daemon")?;
        let line = self.next_line()?;
        let value: Value = serde_json::from_str(&line)?;
        if value["class"] == "ERROR" {
            bail!(
                "the daemon refused {request}: {}",
                value["message"].as_str().unwrap_or("?")
            );
        }
        Ok((value, line))
    }
}

pub(super) fn one_shot(args: &ClientArgs, request: &str, show: fn(&Value) -> String) -> anyhow::Result<()> {
    let mut session = Session::connect(args)?;
    let (reply, line) = session.request(request)?;
    let mut out = output::stdout();
    if args.json {
        writeln!(out, "{line}")?;
    } else {
        writeln!(out, "{}", show(&reply))?;
    }
    Ok(())
}

pub fn pose(args: ClientArgs) -> anyhow::Result<()> {
    one_shot(&args, "?POSE;", format_pose)
}

pub fn status(args: ClientArgs) -> anyhow::Result<()> {
    one_shot(&args, "?STATUS;", format_status)
}

pub fn marks(args: ClientArgs) -> anyhow::Result<()> {
    one_shot(&args, "?MARKS;", |v| {
        let marks = v["marks"].as_array().cloned().unwrap_or_default();
        if marks.is_empty() {
            return "no landmarks".into();
        }
        marks.iter().map(format_mark).collect::<Vec<_>>().join("\n")
    })
}

pub fn mark(args: MarkArgs) -> anyhow::Result<()> {
    let request = format!("?MARK={}", serde_json::json!({ "label": args.label }));
    one_shot(&args.client, &request, |v| {
        format!("marked {}", format_mark(&v["mark"]))
    })
}

pub fn watch(args: WatchArgs) -> anyhow::Result<()> {
    let mut session = Session::connect(&args.client)?;
    let mut request = serde_json::json!({"enable": true, "pose": !args.tpv, "json": args.tpv});
    if let Some(rate) = args.rate {
        request["rate"] = rate.into();
    }
    session.request(&format!("?WATCH={request}"))?;
    // Poses may be seconds apart when nothing moves: no read timeout while streaming.
    session.lines.get_ref().set_read_timeout(None)?;
    let mut out = output::stdout();
    loop {
        let line = session.next_line()?;
        if args.client.json {
            writeln!(out, "{line}")?;
            continue;
        }
        let v: Value = serde_json::from_str(&line)?;
        match v["class"].as_str() {
            Some("POSE") => writeln!(out, "{}", format_pose_line(&v))?,
            Some("TPV") => writeln!(
                out,
                "mode {} lat {} lon {} track {} speed {}",
                v["mode"],
                num(&v["lat"], 7),
                num(&v["lon"], 7),
                num(&v["track"], 1),
                num(&v["speed"], 2)
            )?,
            _ => writeln!(out, "{line}")?,
        }
    }
}

fn num(v: &Value, decimals: usize) -> String {
    v.as_f64().map_or_else(|| "?".into(), |x| format!("{x:.decimals$}"))
}

fn degrees(v: &Value) -> String {
    v.as_f64()
        .map_or_else(|| "?".into(), |x| format!("{:.1}°", x.to_degrees()))
}

fn devices_line(v: &Value) -> String {
    v.as_object()
        .map(|m| {
            m.iter()
                .map(|(k, s)| format!("{k} {}", s.as_str().unwrap_or("?")))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}

fn format_pose(v: &Value) -> String {
    let mut out = vec![];
    let l = &v["local"];
    out.push(format!(
        "local    x {} m  y {} m  heading {}",
        num(&l["x"], 3),
        num(&l["y"], 3),
        degrees(&l["theta"])
    ));
    match v.get("global") {
        Some(g) => out.push(format!(
            "global   lat {}  lon {}  height {} m  (x {} m  y {} m  heading {})",
            num(&g["lat"], 7),
            num(&g["lon"], 7),
            num(&g["height"], 2),
            num(&g["x"], 3),
            num(&g["y"], 3),
            degrees(&g["theta"])
        )),
        None => out.push("global   unknown (no datum yet)".into()),
    }
    let fix = match v.get("since_good_fix") {
        Some(f) => format!(
            "last good fix {} s / {} m ago",
            num(&f["seconds"], 1),
            num(&f["metres"], 1)
        ),
        None => "never had a good fix".into(),
    };
    out.push(format!(
        "source   {} (heading from {}); {fix}",
        v["source"].as_str().unwrap_or("?"),
        v["heading_source"].as_str().unwrap_or("?")
    ));
    out.push(format!(
        "motion   speed {} m/s  yaw rate {}/s  distance {} m",
        num(&v["speed"], 2),
        degrees(&v["yaw_rate"]),
        num(&v["distance"], 2)
    ));
    let degraded = if v["degraded"] == true { "  [degraded]" } else { "" };
    out.push(format!("devices  {}{degraded}", devices_line(&v["devices"])));
    out.join("\n")
}

fn format_pose_line(v: &Value) -> String {
    let l = &v["local"];
    let global = v
        .get("global")
        .map(|g| format!("  lat {} lon {}", num(&g["lat"], 7), num(&g["lon"], 7)))
        .unwrap_or_default();
    format!(
        "t {}  x {} y {} heading {}{global}  {}{}",
        num(&v["t"], 2),
        num(&l["x"], 3),
        num(&l["y"], 3),
        degrees(&l["theta"]),
        v["source"].as_str().unwrap_or("?"),
        if v["degraded"] == true { " [degraded]" } else { "" }
    )
}

fn format_status(v: &Value) -> String {
    let mut out = vec![];
    for d in v["devices"].as_array().into_iter().flatten() {
        let identity = d
            .get("identity")
            .and_then(Value::as_object)
            .map(|m| {
                m.iter()
                    .map(|(k, x)| format!("{k}={}", x.as_str().unwrap_or("?")))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .unwrap_or_default();
        out.push(format!(
            "{:<6} {:<10} {}  {} Hz  frames {} rejects {} lost {} reconnects {}  {identity}{}",
            d["device"].as_str().unwrap_or("?"),
            d["state"].as_str().unwrap_or("?"),
            d["path"].as_str().unwrap_or("-"),
            num(&d["rate_hz"], 1),
            d["frames"],
            d["rejects"],
            d["lost"],
            d["reconnects"],
            d.get("message")
                .and_then(Value::as_str)
                .map(|m| format!("  ({m})"))
                .unwrap_or_default()
        ));
    }
    if out.is_empty() {
        out.push("no devices configured".into());
    }
    let e = &v["estimator"];
    out.push(format!(
        "estimator  source {}  heading {}  gyro bias {} deg/s  gps {}  distance {} m  measurements {}",
        e["source"].as_str().unwrap_or("?"),
        e["heading_source"].as_str().unwrap_or("?"),
        num(&e["gyro_bias"], 3),
        e["gps"].as_str().unwrap_or("?"),
        num(&e["distance"], 1),
        e["measurements"]
    ));
    out.push(format!("clients {}  uptime {} s", v["clients"], num(&v["uptime"], 0)));
    out.push(format_recording(&v["recording"]));
    out.join("\n")
}

/// `recording off`, `recording to FILE  123456 B`, `recording failed (REASON)  FILE  123456 B  dropped 12`.
fn format_recording(r: &Value) -> String {
    let state = r["state"].as_str().unwrap_or("off");
    if state == "off" {
        return "recording off".into();
    }
    let file = r["file"].as_str().unwrap_or("?");
    let dropped = match r["dropped"].as_u64() {
        Some(0) | None => String::new(),
        Some(n) => format!("  dropped {n}"),
    };
    match state {
        "failed" => format!(
            "recording failed ({})  {file}  {} B{dropped}",
            r["reason"].as_str().unwrap_or("?"),
            r["bytes"]
        ),
        _ => format!("recording to {file}  {} B  files {}{dropped}", r["bytes"], r["files"]),
    }
}

fn format_mark(m: &Value) -> String {
    let l = &m["local"];
    let global = match m.get("global") {
        Some(g) => format!("  lat {} lon {}", num(&g["lat"], 7), num(&g["lon"], 7)),
        None => String::new(),
    };
    format!(
        "{:<20} x {} m  y {} m  heading {}{global}  {}",
        m["label"].as_str().unwrap_or("?"),
        num(&l["x"], 3),
        num(&l["y"], 3),
        degrees(&l["theta"]),
        m["time"].as_str().unwrap_or("")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn human_pose_shows_unknowns_as_question_marks() {
        let v = serde_json::json!({"class":"POSE","local":{"x":1.0,"y":2.5,"theta":0.0},"source":"dead_reckoning",
            "heading_source":"odometry","devices":{"robot":"connected","gps":"absent"},"degraded":true});
        let text = format_pose(&v);
        assert!(text.contains("x 1.000 m  y 2.500 m"), "{text}");
        assert!(text.contains("global   unknown"), "{text}");
        assert!(text.contains("speed ? m/s"), "{text}");
        assert!(text.contains("gps absent, robot connected  [degraded]"), "{text}");
    }

    #[test]
    fn the_recording_line_says_its_state() {
        assert_eq!(
            format_recording(&serde_json::json!({"state":"off","bytes":0})),
            "recording off"
        );
        let failed = serde_json::json!({"state":"failed","file":"/r/a.mcap","bytes":151552,"dropped":168,
            "reason":"No space left on device (os error 28)"});
        assert_eq!(
            format_recording(&failed),
            "recording failed (No space left on device (os error 28))  /r/a.mcap  151552 B  dropped 168"
        );
        let on = serde_json::json!({"state":"recording","file":"/r/b.mcap","bytes":522,"files":2,"dropped":0});
        assert_eq!(format_recording(&on), "recording to /r/b.mcap  522 B  files 2");
    }
}
