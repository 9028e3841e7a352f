//! Raw device captures (`locd replay --capture gps=FILE`): the bytes a device sent, as a logger or `cat` of the port
//! saved them (NovAtel binary or ASCII logs, NMEA, a P2OS byte stream, the gyro board's frames), without the times a
//! recording has. They are cut into reads and handed to [`super::replay::recorded_measurements`], so they go through
//! the daemon's own ingest, set up from the config's device sections.
//!
//! A capture holds no times: each read of [`CAPTURE_READ`] bytes is stamped with the time its last byte would have
//! arrived at the section's baud rate (10 bits a byte, the line busy throughout). Fix positions, qualities and
//! sigmas do not depend on it; the spacing of measurements does, so a robot or gyro capture replays with the line's
//! timing, not the device's cycle.

use crate::config::Config;
use crate::devices::DeviceKind;
use crate::recorder::RecordedChunk;
use std::path::PathBuf;
use std::str::FromStr;

pub use locd_types::serial_line::READ_BYTES as CAPTURE_READ;

/// `DEVICE=FILE` on the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct CaptureSpec {
    pub device: DeviceKind,
    pub path: PathBuf,
}

impl FromStr for CaptureSpec {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let (device, path) = text
            .split_once('=')
            .ok_or_else(|| format!("{text:?}: expected DEVICE=FILE, for example gps=capture.gps"))?;
        let device = DeviceKind::ALL
            .into_iter()
            .find(|d| d.name() == device)
            .ok_or_else(|| format!("{device:?} is not a device: robot, gyro or gps"))?;
        if path.is_empty() {
            return Err(format!("{text:?}: no file after {device}="));
        }
        Ok(CaptureSpec {
            device,
            path: PathBuf::from(path),
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("a {device} capture needs a [{device}] section in the config (its decoder and baud rate)")]
    NotConfigured { device: DeviceKind },
    #[error("two captures for the {0}")]
    Twice(DeviceKind),
}

/// The baud rate of `device`'s section in `config`.
fn baud(config: &Config, device: DeviceKind) -> Option<u32> {
    match device {
        DeviceKind::Robot => config.robot.as_ref().map(|r| r.baud),
        DeviceKind::Gyro => config.gyro.as_ref().map(|g| g.baud),
        DeviceKind::Gps => config.gps.as_ref().map(|g| g.baud),
    }
}

/// `bytes` cut into reads of [`CAPTURE_READ`], each stamped with the arrival of its last byte at `baud`.
pub fn paced_reads(device: DeviceKind, bytes: &[u8], baud: u32) -> Vec<RecordedChunk> {
    locd_types::serial_line::paced_reads(bytes, baud, CAPTURE_READ)
        .map(|(t, read)| RecordedChunk {
            device,
            t,
            bytes: read.to_vec(),
        })
        .collect()
}

/// The reads of every capture, merged in time order, for [`super::replay::recorded_measurements`].
pub fn capture_chunks(config: &Config, captures: &[CaptureSpec]) -> Result<Vec<RecordedChunk>, CaptureError> {
    let mut all = Vec::new();
    for (i, capture) in captures.iter().enumerate() {
        if captures[..i].iter().any(|c| c.device == capture.device) {
            return Err(CaptureError::Twice(capture.device));
        }
        let baud = baud(config, capture.device).ok_or(CaptureError::NotConfigured { device: capture.device })?;
        let bytes = std::fs::read(&capture.path).map_err(|source| CaptureError::Io {
            path: capture.path.clone(),
            source,
        })?;
        all.extend(paced_reads(capture.device, &bytes, baud));
    }
    // Stable: reads of one device keep their order, and equal times keep the devices' order on the command line.
    all.sort_by(|a, b| a.t.total_cmp(&b.t));
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_name_a_device_and_a_file() {
        assert_eq!(
            "gps=a=b.log".parse::<CaptureSpec>().unwrap(),
            CaptureSpec {
                device: DeviceKind::Gps,
                path: PathBuf::from("a=b.log")
            }
        );
        assert!("lidar=x".parse::<CaptureSpec>().unwrap_err().contains("not a device"));
        assert!("gps".parse::<CaptureSpec>().unwrap_err().contains("DEVICE=FILE"));
        assert!("gps=".parse::<CaptureSpec>().unwrap_err().contains("no file"));
    }

    #[test]
    fn reads_are_timed_by_the_line_rate_and_merged() {
        let config = Config::parse("[gps]\nbaud = 9600\n[robot]\nbaud = 38400\n", std::path::Path::new("x")).unwrap();
        let dir = std::env::temp_dir().join(format!("locd-capture-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("gps"), [1u8; 128]).unwrap();
        std::fs::write(dir.join("robot"), [2u8; 448]).unwrap();
        let specs = [
            format!("gps={}", dir.join("gps").display()).parse().unwrap(),
            format!("robot={}", dir.join("robot").display()).parse().unwrap(),
        ];
        let merged = capture_chunks(&config, &specs).unwrap();
        assert_eq!(merged.len(), 2 + 7);
        assert!(merged.windows(2).all(|w| w[0].t <= w[1].t));
        // The GPS's 128 bytes at 9600 baud end at 133 ms, after the robot's 448 at 38400 (117 ms).
        let devices: Vec<_> = merged.iter().map(|c| c.device).collect();
        assert_eq!(devices.last(), Some(&DeviceKind::Gps));
        assert_eq!(devices.iter().filter(|d| **d == DeviceKind::Gps).count(), 2);
        assert_eq!(devices[0], DeviceKind::Robot);
        let no_gyro: CaptureSpec = "gyro=/dev/null".parse().unwrap();
        assert!(matches!(
            capture_chunks(&config, &[no_gyro]),
            Err(CaptureError::NotConfigured {
                device: DeviceKind::Gyro
            })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
