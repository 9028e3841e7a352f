//! `locd replay --capture`: the real receiver captures of drivers/novatel/tests/data (copies of the shared
//! captures) through the daemon's own GPS ingest give the fixes the driver's capture tests find.

use novatel::framer::Framer;
use novatel::message::{decode_frame, Message};
use novatel::FixAssembler;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("drivers/novatel/tests/data")
        .join(name)
}

/// The GPS measurements `locd replay --capture gps=FILE --measurements` decodes from `capture`.
fn captured_fixes(capture: &Path) -> Vec<Value> {
    let dir = std::env::temp_dir().join(format!("locd-capture-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("locd.toml");
    std::fs::write(&config, "[gps]\nbaud = 115200\nsetup = false\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_locd"))
        .args(["replay", "--measurements", "--config"])
        .arg(&config)
        .arg("--capture")
        .arg(format!("gps={}", capture.display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .inspect(|m| assert_eq!(m["kind"], "gps", "{m}"))
        .collect()
}

/// The fixes the driver alone makes of `capture`, as its capture tests do (framer, decoder, one fix per epoch),
/// with the last epoch, which the daemon hands out only when its successor begins: (latitude, longitude) of each
/// valid one.
fn driver_fixes(capture: &Path) -> Vec<(f64, f64)> {
    let mut framer = Framer::new();
    let mut frames = framer.feed(&std::fs::read(capture).unwrap());
    frames.extend(framer.finish());
    let mut assembler = FixAssembler::new();
    let mut fixes: Vec<_> = frames
        .iter()
        .filter_map(|f| decode_frame(f).ok())
        .flat_map(|m| assembler.push(&m, 0.0))
        .collect();
    fixes.extend(assembler.finish());
    fixes
        .iter()
        .filter(|f| f.valid)
        .map(|f| (f.lat.unwrap(), f.lon.unwrap()))
        .collect()
}

/// Every BESTPOS in `capture`.
fn bestpos_count(capture: &Path) -> usize {
    let mut framer = Framer::new();
    let mut frames = framer.feed(&std::fs::read(capture).unwrap());
    frames.extend(framer.finish());
    frames
        .iter()
        .filter(|f| matches!(decode_frame(f), Ok(Message::BestPos(..))))
        .count()
}

fn lat_lon(m: &Value) -> (f64, f64) {
    (m["lat"].as_f64().unwrap(), m["lon"].as_f64().unwrap())
}

#[test]
fn novatel_binary_and_ascii_captures_give_the_drivers_fixes_and_are_twins() {
    let binary = captured_fixes(&data("gavlab/ParsingData.GPS"));
    let ascii = captured_fixes(&data("gavlab/ParsingData.ASC"));
    let logs = driver_fixes(&data("gavlab/ParsingData.GPS"));
    assert_eq!(bestpos_count(&data("gavlab/ParsingData.GPS")), 84);
    // The last epoch is handed out only when its successor begins, which it never does in a capture.
    assert!(logs.len() >= 83, "{}", logs.len());
    assert!(
        binary.len() + 1 >= logs.len() && binary.len() >= 82,
        "{} of {}",
        binary.len(),
        logs.len()
    );
    for (i, m) in binary.iter().enumerate() {
        assert_eq!(lat_lon(m), logs[i], "fix {i}: {m}");
        assert_eq!(m["quality"], "good", "{m}");
        assert!((m["lat"].as_f64().unwrap() - 32.5953).abs() < 1e-3);
    }
    assert_eq!(ascii.len(), binary.len());
    for (a, b) in ascii.iter().zip(&binary) {
        // The ASCII logs print the binary ones' values to the receiver's precision.
        let ((alat, alon), (blat, blon)) = (lat_lon(a), lat_lon(b));
        assert!((alat - blat).abs() < 1e-11 && (alon - blon).abs() < 1e-11, "{a} {b}");
        // Sigmas are printed to 4 decimals in ASCII.
        assert!(
            (a["sigma"].as_f64().unwrap() - b["sigma"].as_f64().unwrap()).abs() < 1e-4,
            "{a} {b}"
        );
        assert_eq!((&a["satellites"], &a["quality"]), (&b["satellites"], &b["quality"]));
    }
    eprintln!(
        "ParsingData: {} fixes through --capture from binary and from ASCII, the driver's {}",
        binary.len(),
        logs.len()
    );
}

/// gpsd's expected positions in a `.chk` file, to nine decimals.
fn gpsd_positions(chk: &str) -> BTreeSet<(String, String)> {
    std::fs::read_to_string(data(&format!("gpsd/{chk}")))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("{\"class\":\"TPV\""))
        .filter_map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            Some((
                format!("{:.9}", v["lat"].as_f64()?),
                format!("{:.9}", v["lon"].as_f64()?),
            ))
        })
        .collect()
}

#[test]
fn nmea_logs_give_gpsds_positions() {
    for (log, chk) in [
        ("telit-he910.log", "telit-he910.log.chk"),
        ("isync.log", "isync.log.chk"),
    ] {
        let fixes = captured_fixes(&data(&format!("gpsd/{log}")));
        let ours: BTreeSet<_> = fixes
            .iter()
            .filter(|m| m["quality"] != "none")
            .map(|m| {
                (
                    format!("{:.9}", m["lat"].as_f64().unwrap()),
                    format!("{:.9}", m["lon"].as_f64().unwrap()),
                )
            })
            .collect();
        let driver: BTreeSet<_> = driver_fixes(&data(&format!("gpsd/{log}")))
            .iter()
            .map(|(lat, lon)| (format!("{lat:.9}"), format!("{lon:.9}")))
            .collect();
        let theirs = gpsd_positions(chk);
        eprintln!(
            "{log}: {} positions, the driver's {}, gpsd's {}",
            ours.len(),
            driver.len(),
            theirs.len()
        );
        assert!(ours.len() >= 10, "{log}: {}", ours.len());
        assert_eq!(ours, theirs, "{log}: gpsd's positions");
        assert!(
            ours.is_subset(&driver) && driver.len() <= ours.len() + 1,
            "{log}: the driver's positions"
        );
    }
}
