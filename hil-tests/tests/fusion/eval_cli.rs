//! `locd eval` on the outdoor scenario end to end: it refuses global poses against the truth's local frame without a
//! datum, scores them with the scenario's datum or with `--frame local`, and writes every figure as SVG and PNG.

use hil_tests::offline::generate;
use hil_tests::scenario::Scenario;
use locd_types::json_lines::write_json_lines;
use std::path::Path;
use std::process::{Command, Output};

fn eval(config: &Path, dir: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_locd"))
        .arg("eval")
        .arg("--config")
        .arg(config)
        .arg("--truth")
        .arg(dir.join("truth.jsonl"))
        .args(extra)
        .arg(dir.join("measurements.jsonl"))
        .output()
        .unwrap()
}

/// The final Kalman filter error in % of distance from eval's Table 1.
fn kalman_percent(out: &Output) -> f64 {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.starts_with("Kalman filter")).expect(&text);
    // The first column in % is Table 1's.
    line.split_whitespace()
        .find(|t| t.ends_with('%'))
        .unwrap()
        .trim_end_matches('%')
        .parse()
        .unwrap()
}

#[test]
fn eval_refuses_mixed_frames_and_draws_the_outdoor_run() {
    let s = Scenario::load("outdoor").unwrap();
    let (ms, truth) = generate(&s, s.seed);
    let dir = std::env::temp_dir().join(format!("locd-eval-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    write_json_lines(&dir.join("measurements.jsonl"), &ms).unwrap();
    write_json_lines(&dir.join("truth.jsonl"), &truth).unwrap();
    // The shipped emulator config has no datum: the case that scored the frames' offset.
    let no_datum = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml");
    let sim = std::fs::read_to_string(&no_datum).unwrap();
    let d = s.datum;
    let with_datum = dir.join("datum.toml");
    std::fs::write(
        &with_datum,
        format!(
            "{sim}\n[estimator.datum]\nlat = {}\nlon = {}\nheight = {}\ny_axis_bearing_deg = {}\n",
            d.lat,
            d.lon,
            d.height,
            d.bearing_deg_or_north()
        ),
    )
    .unwrap();

    let refused = eval(&no_datum, &dir, &[]);
    assert!(!refused.status.success());
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(
        message.contains("[estimator.datum]") && message.contains("--frame local"),
        "{message}"
    );
    assert!(
        refused.stdout.is_empty(),
        "nothing scored: {}",
        String::from_utf8_lossy(&refused.stdout)
    );

    let local = eval(&no_datum, &dir, &["--frame", "local"]);
    assert!(local.status.success(), "{}", String::from_utf8_lossy(&local.stderr));

    let prefix = dir.join("outdoor");
    let global = eval(&with_datum, &dir, &["--figures", prefix.to_str().unwrap()]);
    assert!(global.status.success(), "{}", String::from_utf8_lossy(&global.stderr));
    let percent = kalman_percent(&global);
    assert!(percent < 2.0, "Kalman filter {percent} % with GPS and the datum");
    for figure in ["map", "signals", "error"] {
        let svg = std::fs::read_to_string(dir.join(format!("outdoor-{figure}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{figure}");
        let png = std::fs::read(dir.join(format!("outdoor-{figure}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{figure}");
    }
    let map = std::fs::read_to_string(dir.join("outdoor-map.svg")).unwrap();
    assert!(
        map.contains("GPS fix, receiver: good"),
        "GPS was used outdoors, so the key shows it"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
