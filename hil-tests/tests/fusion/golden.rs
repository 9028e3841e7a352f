//! A recording made by the daemon replays to the very poses it gave when it was made (hil-tests/data/golden).

use std::path::PathBuf;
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
    let out = Command::new(env!("CARGO_BIN_EXE_locd"))
        .args(["replay", "--states", "--config"])
        .arg(golden("config.toml"))
        .arg(golden("outdoor-seed3.rec"))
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
