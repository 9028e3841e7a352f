//! Replay: bit-for-bit determinism, in the library and through the binary.

use super::support::{generate, indoor, indoor_runs};
use locd::fusion::EstimatorConfig;
use locd::offline::replay::replay;
use locd_types::json_lines::read_measurements;
use std::io::Write;

fn measurement_file() -> String {
    let (ms, _) = generate(&indoor(indoor_runs()[0].1.clone(), 11));
    let mut s = String::new();
    for m in &ms {
        s += &serde_json::to_string(m).unwrap();
        s.push('\n');
    }
    s
}

#[test]
fn replay_is_deterministic_bit_for_bit_and_the_binary_agrees() {
    let text = measurement_file();
    let cfg_text = "[odometry]\nalpha_left = 1.12\nalpha_right = 1.12\nbeta = 1.1111\n";
    let cfg = EstimatorConfig::parse(cfg_text, std::path::Path::new("est.toml")).unwrap();
    let run = |states: bool| {
        let mut out = Vec::new();
        replay(cfg.clone(), read_measurements(text.as_bytes()), states, &mut out).unwrap();
        out
    };
    let a = run(true);
    let b = run(true);
    assert_eq!(a, b);
    let lines = a.split(|&c| c == b'\n').filter(|l| !l.is_empty()).count();
    assert_eq!(lines, text.lines().count());
    // The lines are poses with the filter's state once the gyro is trusted.
    let last: serde_json::Value = serde_json::from_slice(a.split(|&c| c == b'\n').nth(lines - 1).unwrap()).unwrap();
    assert_eq!(last["heading_source"], "gyro");
    assert_eq!(last["filter"]["x"].as_array().unwrap().len(), 3);
    assert!(last["local"]["cov"].as_array().unwrap().len() == 9);

    let dir = std::env::temp_dir().join(format!("locd-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cfg_path, input) = (dir.join("est.toml"), dir.join("in.jsonl"));
    std::fs::write(
        &cfg_path,
        format!(
            "[estimator]\n{}",
            cfg_text.replace("[odometry]", "[estimator.odometry]")
        ),
    )
    .unwrap();
    std::fs::File::create(&input)
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_locd"))
        .args(["replay", "--states", "--config"])
        .arg(&cfg_path)
        .arg(&input)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stdout == a, "the binary's poses differ from the library's");

    // A bad line is an error naming it.
    std::fs::write(
        &input,
        format!(
            "{}{{\"t\":1,\"kind\":\"wheels\"}}\n",
            text.lines().next().unwrap().to_owned() + "\n"
        ),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_locd"))
        .args(["replay", "--config"])
        .arg(&cfg_path)
        .arg(&input)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("line 2"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
