//! Navigation commands: `locd goto`, `locd route FILE`, `locd stop`, `locd nav`. `goto` and `route` hold their
//! connection while the route runs (the daemon aborts a route whose client goes), printing the navigator's status,
//! and exit when it arrives or aborts; `--detached` hands the route over and exits at once.

use super::client::{one_shot, ClientArgs, Session};
use super::output;
use crate::navigation::{load_route_entries, RouteEntry, Waypoint};
use anyhow::bail;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::Duration;

/// How often a running route's status is printed.
const POLL: Duration = Duration::from_millis(500);

#[derive(Clone, Debug, clap::Args)]
pub struct GotoArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// WGS-84 latitude, degrees (with --lon).
    #[arg(long, requires = "lon", allow_hyphen_values = true)]
    pub lat: Option<f64>,
    #[arg(long, requires = "lat", allow_hyphen_values = true)]
    pub lon: Option<f64>,
    /// Metres east in the datum's local frame (with --y).
    #[arg(long, requires = "y", allow_hyphen_values = true)]
    pub x: Option<f64>,
    #[arg(long, requires = "x", allow_hyphen_values = true)]
    pub y: Option<f64>,
    /// A landmark's label (`locd marks`): drive to where it was marked.
    #[arg(long, conflicts_with_all = ["lat", "lon", "x", "y"])]
    pub mark: Option<String>,
    /// Arrival tolerance, metres (default: the daemon's).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Keep driving after this command exits.
    #[arg(long)]
    pub detached: bool,
}

#[derive(Clone, Debug, clap::Args)]
pub struct RouteArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// A route file of `[[waypoint]]` tables (docs/navigation.md).
    pub file: PathBuf,
    /// Keep driving after this command exits.
    #[arg(long)]
    pub detached: bool,
}

pub(super) fn entry_json(entry: &RouteEntry) -> Value {
    match entry {
        RouteEntry::Waypoint(w) => waypoint_json(w),
        RouteEntry::Mark {
            label,
            mark,
            tolerance_m,
        } => {
            let mut v = json!({"mark": mark, "tolerance_m": tolerance_m});
            if let Some(label) = label {
                v["label"] = label.as_str().into();
            }
            v
        }
    }
}

fn waypoint_json(w: &Waypoint) -> Value {
    let mut v = json!({"label": w.label, "tolerance_m": w.tolerance_m});
    if let Some(g) = w.geodetic {
        v["lat"] = g.lat.into();
        v["lon"] = g.lon.into();
    }
    if let Some(l) = w.local {
        v["x"] = l.x.into();
        v["y"] = l.y.into();
    }
    v
}

pub fn goto(args: GotoArgs) -> anyhow::Result<()> {
    let mut request = json!({"detached": args.detached});
    match (args.lat.zip(args.lon), args.x.zip(args.y)) {
        (None, None) => match &args.mark {
            Some(mark) => request["mark"] = mark.as_str().into(),
            None => bail!("give --lat and --lon, --x and --y, or --mark"),
        },
        (geodetic, local) => {
            if let Some((lat, lon)) = geodetic {
                request["lat"] = lat.into();
                request["lon"] = lon.into();
            }
            if let Some((x, y)) = local {
                request["x"] = x.into();
                request["y"] = y.into();
            }
        }
    }
    if let Some(t) = args.tolerance {
        request["tolerance_m"] = t.into();
    }
    drive(&args.client, &format!("?GOTO={request}"), args.detached)
}

pub fn route(args: RouteArgs) -> anyhow::Result<()> {
    // Marks are the daemon's to look up, in its landmark store.
    let route = load_route_entries(&args.file)?;
    let request = json!({
        "waypoints": route.iter().map(entry_json).collect::<Vec<_>>(),
        "detached": args.detached,
    });
    drive(&args.client, &format!("?ROUTE={request}"), args.detached)
}

/// Starts the route with `request` and, unless detached, follows it to its end.
fn drive(args: &ClientArgs, request: &str, detached: bool) -> anyhow::Result<()> {
    let mut session = Session::connect(args)?;
    let (mut status, mut line) = session.request(request)?;
    loop {
        let shown = if args.json { line.clone() } else { format_nav(&status) };
        output::print(&format!("{shown}\n"))?;
        if detached || status["state"] != "driving" {
            break;
        }
        std::thread::sleep(POLL);
        (status, line) = session.request("?NAV;")?;
    }
    if status["state"] == "aborted" {
        bail!("route aborted: {}", status["message"].as_str().unwrap_or("?"));
    }
    Ok(())
}

pub fn stop(args: ClientArgs) -> anyhow::Result<()> {
    one_shot(&args, "?STOP;", format_nav)
}

pub fn nav(args: ClientArgs) -> anyhow::Result<()> {
    one_shot(&args, "?NAV;", format_nav)
}

fn num(v: &Value, decimals: usize) -> String {
    v.as_f64().map_or_else(|| "?".into(), |x| format!("{x:.decimals$}"))
}

/// `driving to door (0): 9.60 m bearing 0.0, gps, avoidance clear, 0.40 m/s 0.00 rad/s`
pub fn format_nav(v: &Value) -> String {
    let state = v["state"].as_str().unwrap_or("?");
    let mut out = match v.get("waypoint") {
        Some(w) => format!(
            "{state} to {} ({}): {} m bearing {}",
            w["label"].as_str().unwrap_or("?"),
            w["index"],
            num(&w["distance_m"], 2),
            num(&w["bearing_deg"], 1)
        ),
        None => state.to_string(),
    };
    if let Some(left) = v["waypoint"]["settling_s"].as_f64() {
        out.push_str(&format!(", on it, waiting {left:.0} s for GPS to settle"));
    }
    if let Some(message) = v["message"].as_str() {
        out.push_str(&format!(" ({message})"));
    }
    if let Some(c) = v["controller"].as_str() {
        out.push_str(&format!(", {c}"));
    }
    out.push_str(&format!(
        ", avoidance {}, {} m/s {} rad/s",
        v["avoidance"]["state"].as_str().unwrap_or("?"),
        num(&v["command"]["speed_mps"], 2),
        num(&v["command"]["turn_rate_rad_s"], 2)
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nav_status_reads_as_one_line() {
        let v: Value = serde_json::from_str(
            r#"{"class":"NAV","state":"driving","waypoint":{"index":0,"label":"door","distance_m":9.6,"bearing_deg":0.0},"controller":"gps","avoidance":{"state":"clear"},"command":{"speed_mps":0.4,"turn_rate_rad_s":0.0}}"#,
        )
        .unwrap();
        assert_eq!(
            format_nav(&v),
            "driving to door (0): 9.60 m bearing 0.0, gps, avoidance clear, 0.40 m/s 0.00 rad/s"
        );
        let v: Value = serde_json::from_str(
            r#"{"class":"NAV","state":"driving","waypoint":{"index":1,"label":"a2","distance_m":0.4,"bearing_deg":12.0,"settling_s":41.6},"controller":"gps","avoidance":{"state":"clear"},"command":{"speed_mps":0.0,"turn_rate_rad_s":0.0}}"#,
        )
        .unwrap();
        assert_eq!(
            format_nav(&v),
            "driving to a2 (1): 0.40 m bearing 12.0, on it, waiting 42 s for GPS to settle, gps, avoidance clear, \
             0.00 m/s 0.00 rad/s"
        );
        let v: Value = serde_json::from_str(
            r#"{"state":"aborted","message":"stopped by request","avoidance":{"state":"clear"},"command":{"speed_mps":0.0,"turn_rate_rad_s":0.0}}"#,
        )
        .unwrap();
        assert_eq!(
            format_nav(&v),
            "aborted (stopped by request), avoidance clear, 0.00 m/s 0.00 rad/s"
        );
    }

    #[test]
    fn a_route_file_becomes_the_route_request() {
        let w = Waypoint {
            label: "B".into(),
            geodetic: Some(crate::navigation::LatLon { lat: 34.0, lon: -118.0 }),
            local: None,
            tolerance_m: 1.5,
        };
        assert_eq!(
            entry_json(&RouteEntry::Waypoint(w)),
            json!({"label":"B","tolerance_m":1.5,"lat":34.0,"lon":-118.0})
        );
        let mark = RouteEntry::Mark {
            label: None,
            mark: "door".into(),
            tolerance_m: 0.5,
        };
        assert_eq!(entry_json(&mark), json!({"mark":"door","tolerance_m":0.5}));
    }
}
