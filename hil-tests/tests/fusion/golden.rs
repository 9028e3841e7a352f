//! A recording made by the daemon replays to the very poses it gave when it was made (hil-tests/data/golden), and
//! so does its conversion to MCAP.

use std::path::{Path, PathBuf};
use std::process::Command;

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("hil-tests/data/golden")
        .join(name)
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[test]
fn recording_replays_bit_for_bit_to_its_poses() {
    replays_to_the_golden_poses(&golden("outdoor-seed3.rec"));
}

#[test]
fn the_recording_converted_to_mcap_replays_to_the_same_poses() {
    let dir = std::env::temp_dir().join(format!("locd-golden-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let converted = dir.join("outdoor-seed3.mcap");
    let convert = || {
        Command::new(env!("CARGO_BIN_EXE_locd"))
            .arg("convert-recording")
            .arg(golden("outdoor-seed3.rec"))
            .arg(&converted)
            .output()
            .unwrap()
    };
    let out = convert();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::read(&converted).unwrap().starts_with(b"\x89MCAP0\r\n"));
    // The output is never overwritten.
    assert!(!convert().status.success());
    replays_to_the_golden_poses(&converted);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn replays_to_the_golden_poses(recording: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_locd"))
        .args(["replay", "--states", "--config"])
        .arg(golden("config.toml"))
        .arg(recording)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<&[u8]> = out.stdout.split(|&c| c == b'\n').filter(|l| !l.is_empty()).collect();

    // The sample first: a difference is reported at the first sampled pose that differs.
    let sample = std::fs::read(golden("poses-sample.jsonl")).unwrap();
    for entry in sample.split(|&c| c == b'\n').filter(|l| !l.is_empty()) {
        let space = entry.iter().position(|&c| c == b' ').unwrap();
        let index: usize = std::str::from_utf8(&entry[..space]).unwrap().parse().unwrap();
        let expected = &entry[space + 1..];
        let got = lines.get(index).copied().unwrap_or_default();
        assert!(
            got == expected,
            "pose {index} differs\n expected {}\n      got {}",
            String::from_utf8_lossy(expected),
            String::from_utf8_lossy(got)
        );
    }

    let digest = std::fs::read_to_string(golden("poses.digest")).unwrap();
    let field = |name: &str| {
        digest
            .lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
            .unwrap_or_else(|| panic!("poses.digest has no {name}"))
            .to_owned()
    };
    assert_eq!(lines.len(), field("lines").parse::<usize>().unwrap(), "number of poses");
    assert_eq!(
        format!("{:016x}", fnv1a64(&out.stdout)),
        field("fnv1a64"),
        "hash of the whole output"
    );
}
