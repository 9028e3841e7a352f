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

/// `locd replay` and `locd eval` report a bad config as `run` and `check-config` do: file, line and key, and exit
/// status 78 (EX_CONFIG); a bad input file is another failure (status 1).
#[test]
fn the_offline_tools_name_a_config_errors_file_line_and_key_and_exit_78() {
    let dir = std::env::temp_dir().join(format!("locd-offline-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (input, truth) = (dir.join("in.jsonl"), dir.join("truth.jsonl"));
    std::fs::write(&input, measurement_file()).unwrap();
    std::fs::write(&truth, "").unwrap();
    let locd = |args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_locd"))
            .args(args)
            .output()
            .unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    for (name, text, expected) in [
        (
            "estimator.toml",
            "[odometry]\n\nbeta = -1.0\n",
            "estimator.toml:3:1: odometry.beta: must be",
        ),
        (
            "locd.toml",
            "[server]\n[estimator.gps]\nlost_sigma_m = 0.5\n",
            "locd.toml:3:1: estimator.gps.lost_sigma_m: must be",
        ),
        (
            "typo.toml",
            "[odometry]\nbetta = 1.0\n",
            "typo.toml:2:1: odometry.betta: unknown field",
        ),
    ] {
        let config = dir.join(name);
        std::fs::write(&config, text).unwrap();
        let replay = [
            "replay".as_ref(),
            "--config".as_ref(),
            config.as_os_str(),
            input.as_os_str(),
        ];
        let eval = [
            "eval".as_ref(),
            "--config".as_ref(),
            config.as_os_str(),
            "--truth".as_ref(),
            truth.as_os_str(),
            input.as_os_str(),
        ];
        for args in [&replay[..], &eval[..]] {
            let (status, stderr) = locd(args);
            assert_eq!(status, Some(78), "{args:?}: {stderr}");
            let located = format!("{}", dir.join(expected).display());
            assert!(stderr.contains(&located), "{args:?}: {stderr}");
        }
    }
    // A good config with an input that is not a measurement file: not a config error.
    let config = dir.join("good.toml");
    std::fs::write(&config, "[odometry]\nbeta = 1.1\n").unwrap();
    std::fs::write(&input, "{\"kind\":\"wheels\"}\n").unwrap();
    let (status, stderr) = locd(&[
        "replay".as_ref(),
        "--config".as_ref(),
        config.as_os_str(),
        input.as_os_str(),
    ]);
    assert_eq!(status, Some(1), "{stderr}");
    assert!(stderr.contains("line 1: not a measurement"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}
