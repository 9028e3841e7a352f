//! The daemon's configuration file (TOML): its sections, loading, and writing one back.
//!
//! Each section is its owner's config struct (`[server]` is [`ServerConfig`], and so on) and implements
//! [`Validate`]; errors name the file, line and key ([`crate::validation`]). A config serializes to a file that
//! loads back as the same config, so tests and the demo build theirs as values ([`emulated::EmulatedConfig`]).

pub mod emulated;

use crate::devices::gps::GpsConfig;
use crate::devices::gyro::GyroConfig;
use crate::devices::robot::RobotConfig;
use crate::fusion::EstimatorConfig;
use crate::live_view::FoxgloveConfig;
use crate::navigation::NavigationConfig;
use crate::recorder::config::RecordingConfig;
use crate::server::control::ControlConfig;
use crate::server::listener::resolve_group;
use crate::server::ServerConfig;
use crate::validation::{load_toml, load_toml_text, parse_toml, Checker, ConfigError, Validate};
use crate::zenoh_publisher::ZenohConfig;
use serde::{Deserialize, Serialize};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// The whole file. A device section that is absent leaves that device out of the run (state `disabled`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[robot]`: the Pioneer over P2OS.
    #[serde(default)]
    pub robot: Option<RobotConfig>,
    /// `[gyro]`: the rate gyro's serial ADC board.
    #[serde(default)]
    pub gyro: Option<GyroConfig>,
    /// `[gps]`: the NovAtel (OEM3 to OEM7) or NMEA receiver.
    #[serde(default)]
    pub gps: Option<GpsConfig>,
    /// `[estimator]`: calibration, the Kalman filter, GPS switching, the datum.
    #[serde(default)]
    pub estimator: EstimatorConfig,
    /// `[server]`: the pose socket.
    #[serde(default)]
    pub server: ServerConfig,
    /// `[state]`: where persistent state (landmarks) lives.
    #[serde(default)]
    pub state: StateConfig,
    /// `[navigation]`: limits, gains, obstacle avoidance and safety of driving routes. Absent: locd never drives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub navigation: Option<NavigationConfig>,
    /// `[control]`: who may send motion requests on the Unix socket. Absent: nobody.
    #[serde(default)]
    pub control: ControlConfig,
    /// `[recording]`: where `locd run` records and when it starts a new file. Absent: no recording unless
    /// `--record` asks.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// `[foxglove]`: the live view, a Foxglove WebSocket server. Absent: off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foxglove: Option<FoxgloveConfig>,
    /// `[zenoh]`: the pose over Zenoh as ROS 2 topics and JSON (docs/fleet.md). Absent: off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zenoh: Option<ZenohConfig>,
}

/// `[state]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateConfig {
    /// Directory for landmarks and other state that survives restarts (systemd's StateDirectory).
    pub dir: PathBuf,
    /// Landmarks kept at most; a `?MARK` of a new label beyond this gets an ERROR (marking a stored label again
    /// replaces it and is always taken).
    pub max_marks: usize,
}

impl Default for StateConfig {
    fn default() -> Self {
        StateConfig {
            dir: PathBuf::from("/var/lib/locd"),
            max_marks: 1000,
        }
    }
}

impl Validate for Config {
    fn validate(&self, check: &mut Checker) {
        if let Some(robot) = &self.robot {
            check.nested("robot", robot);
        }
        if let Some(gyro) = &self.gyro {
            check.nested("gyro", gyro);
        }
        if let Some(gps) = &self.gps {
            check.nested("gps", gps);
        }
        check.nested("estimator", &self.estimator);
        check.nested("server", &self.server);
        check.nested("state", &self.state);
        check.nested("control", &self.control);
        check.nested("recording", &self.recording);
        let paths = self.device_paths();
        for (i, (key, path)) in paths.iter().enumerate() {
            if let Some((first, _)) = paths[..i].iter().find(|(_, p)| p == path) {
                // Two tasks on one port would each take the other's bytes (or fail on the port's lock).
                check.require(key, false, || {
                    format!("{} is also {first}: each device needs its own port", path.display())
                });
            }
        }
        if let Some(navigation) = &self.navigation {
            check.nested("navigation", navigation);
        }
        if let Some(foxglove) = &self.foxglove {
            check.nested("foxglove", foxglove);
        }
        if let Some(zenoh) = &self.zenoh {
            check.nested("zenoh", zenoh);
        }
    }
}

impl Validate for ServerConfig {
    fn validate(&self, check: &mut Checker) {
        check.require("socket", !self.socket.as_os_str().is_empty(), || {
            "must not be empty".into()
        });
        // sun_path holds 108 bytes including the terminating NUL.
        check.require("socket", self.socket.as_os_str().len() < 108, || {
            format!(
                "path is {} bytes long; Unix socket paths must be under 108",
                self.socket.as_os_str().len()
            )
        });
        check.require("mode", self.mode <= 0o777, || {
            format!(
                "0o{:o} is out of range: must be permission bits 0o000 to 0o777",
                self.mode
            )
        });
        if let Some(group) = &self.group {
            check.require("group", !group.trim().is_empty(), || "must not be empty".into());
        }
        if let Some(tcp) = &self.tcp {
            check.require("tcp", tcp.ip().is_loopback(), || {
                format!("{tcp} is not a loopback address: the protocol has no authentication, so TCP is loopback only")
            });
        }
        // gpsd's clients hold the release in 64 bytes with its NUL.
        let release_ok =
            (1..64).contains(&self.gpsd_release.len()) && self.gpsd_release.bytes().all(|b| b.is_ascii_graphic());
        check.require("gpsd_release", release_ok, || {
            format!(
                "{:?} is not a release: 1 to 63 printable ASCII characters without spaces, such as \"3.22\"",
                self.gpsd_release
            )
        });
        check.range("max_clients", self.max_clients, 1, 10_000, "clients");
        check.range("max_tcp_clients", self.max_tcp_clients, 1, 10_000, "clients");
        check.range("idle_timeout_s", self.idle_timeout_s, 1, 86_400, "s");
        check.range("write_timeout_ms", self.write_timeout_ms, 10, 60_000, "ms");
        check.range(
            "max_requests_per_second",
            self.max_requests_per_second,
            1,
            10_000,
            "requests/s",
        );
        check.range("max_marks_per_second", self.max_marks_per_second, 1, 1000, "marks/s");
    }
}

impl Validate for StateConfig {
    fn validate(&self, check: &mut Checker) {
        check.require("dir", !self.dir.as_os_str().is_empty(), || "must not be empty".into());
        check.range("max_marks", self.max_marks, 1, 100_000, "marks");
    }
}

impl Config {
    /// The estimator's settings from `path`, for the offline tools: the daemon's own config (its `[estimator]`,
    /// the defaults without one; the whole file is validated as `locd run` would) or a file holding only the
    /// estimator's tables. `[gps]` and `[gyro]` are both a device section of the daemon and a table of the
    /// estimator's: a file that reads as one and not the other is that one, and one that reads as both (only keys
    /// the two share) is taken as the estimator's, whose settings it then sets.
    pub fn load_estimator(path: &Path) -> Result<EstimatorConfig, ConfigError> {
        let text = load_toml_text(path)?;
        let daemon = Config::parse(&text, path);
        let has_estimator_table = toml::from_str::<toml::Table>(&text).is_ok_and(|t| t.contains_key("estimator"));
        if has_estimator_table {
            return daemon.map(|c| c.estimator);
        }
        match (EstimatorConfig::parse(&text, path), daemon) {
            (Ok(estimator), _) => Ok(estimator),
            (Err(_), Ok(daemon)) => Ok(daemon.estimator),
            (Err(estimator_error), Err(daemon_error)) => {
                // Report against the shape the file has: any daemon-only section makes it the daemon's config.
                let daemon_only = ["robot", "server", "state", "navigation", "control", "recording"];
                let looks_like_daemon = toml::from_str::<toml::Table>(&text)
                    .is_ok_and(|t| t.keys().any(|k| daemon_only.contains(&k.as_str())));
                Err(if looks_like_daemon {
                    daemon_error
                } else {
                    estimator_error
                })
            }
        }
    }

    /// Reads, deserializes and validates `path`.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        load_toml(path)
    }

    /// [`Config::load`], then the checks that depend on this machine: the group exists, no device path is a
    /// directory, no two device paths lead to the same file. `run` and `check-config` load this way, so a config that
    /// passes `check-config` starts, and one that cannot start exits with the configuration status.
    pub fn load_for_this_host(path: &Path) -> Result<Config, ConfigError> {
        let text = load_toml_text(path)?;
        let config = Config::parse(&text, path)?;
        let mut check = Checker::default();
        config.check_host(&mut check);
        check.first_problem(&text, path)?;
        Ok(config)
    }

    fn check_host(&self, check: &mut Checker) {
        if let Some(group) = &self.server.group {
            check.section("server", |check| {
                if let Err(e) = resolve_group(group) {
                    check.require("group", false, || e.to_string());
                }
            });
        }
        let paths = self.device_paths();
        for (i, (key, path)) in paths.iter().enumerate() {
            // Absent is fine: the supervisor waits for a device that is not plugged in yet.
            let Ok(metadata) = std::fs::metadata(path) else {
                continue;
            };
            check.require(key, !metadata.is_dir(), || {
                format!("{} is a directory, not a serial device", path.display())
            });
            // Links such as /dev/serial/by-id/... name the same port as /dev/ttyUSB0.
            let same_file = |other: &Path| {
                std::fs::metadata(other).is_ok_and(|m| (m.dev(), m.ino()) == (metadata.dev(), metadata.ino()))
            };
            if let Some((first, other)) = paths[..i].iter().find(|(_, other)| same_file(other)) {
                check.require(key, false, || {
                    format!(
                        "{} is the same port as {first} ({}): each device needs its own port",
                        path.display(),
                        other.display()
                    )
                });
            }
        }
    }

    /// The configured devices' ports, with their dotted keys; empty when no device is configured.
    pub fn device_paths(&self) -> Vec<(&'static str, &Path)> {
        [
            self.robot.as_ref().map(|r| ("robot.path", r.path.as_path())),
            self.gyro.as_ref().map(|g| ("gyro.path", g.path.as_path())),
            self.gps.as_ref().map(|g| ("gps.path", g.path.as_path())),
        ]
        .into_iter()
        .flatten()
        .collect()
    }

    /// Deserializes and validates `text`, reporting problems against `file`.
    pub fn parse(text: &str, file: &Path) -> Result<Config, ConfigError> {
        parse_toml(text, file)
    }

    /// The file [`Config::load`] reads back as this config.
    pub fn to_toml(&self) -> String {
        // Every section is plain tables, numbers, strings and arrays, which TOML holds.
        toml::to_string(self).expect("a config serializes to TOML")
    }

    /// Writes [`Config::to_toml`] to `path`.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, self.to_toml())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ConfigError {
        Config::parse(text, Path::new("test.toml")).unwrap_err()
    }

    #[test]
    fn defaults_and_a_full_server_section() {
        assert_eq!(Config::parse("", Path::new("x")).unwrap(), Config::default());
        let c = Config::parse(
            "[server]\nsocket = \"/tmp/x.sock\"\nmode = 0o600\ngroup = \"locd-clients\"\ntcp = \"127.0.0.1:2947\"\n",
            Path::new("x"),
        )
        .unwrap();
        assert_eq!(c.server.mode, 0o600);
        assert_eq!(c.server.tcp.unwrap().port(), 2947);
        assert_eq!(c.server.group.as_deref(), Some("locd-clients"));
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let e = err("[server]\nsocket = \"/tmp/x.sock\"\n\n  sokcet_mode = 1\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(4), Some("server.sokcet_mode")), "{e}");
        assert_eq!(e.column, Some(3));
        assert!(
            e.to_string()
                .starts_with("test.toml:4:3: server.sokcet_mode: unknown field"),
            "{e}"
        );
        let e = err("[sever]\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(1), Some("sever")), "{e}");
    }

    #[test]
    fn wrong_type_names_line_and_key() {
        let e = err("[state]\ndir = \"/var/lib/locd\"\n[server]\nmax_clients = \"lots\"\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(4), Some("server.max_clients")), "{e}");
        assert!(e.message.contains("invalid type"), "{e}");
    }

    #[test]
    fn syntax_error_has_a_line() {
        let e = err("[server]\nmode = = 3\n");
        assert_eq!(e.line, Some(2), "{e}");
    }

    #[test]
    fn out_of_range_names_line_and_key() {
        let e = err("[server]\nsocket = \"/tmp/s\"\nmode = 0o1777\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("server.mode")), "{e}");
        assert!(e.message.contains("out of range"), "{e}");
        let e = err("[server]\n\ntcp = \"192.168.1.2:2947\"\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("server.tcp")), "{e}");
        let e = err("[server]\nmax_clients = 0\n");
        assert_eq!(e.key.as_deref(), Some("server.max_clients"));
        let e = err("[server]\ngpsd_release = \"3 22\"\n");
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("server.gpsd_release")),
            "{e}"
        );
        assert!(e.message.contains("is not a release"), "{e}");
        let ok = Config::parse("[server]\ngpsd_release = \"3.25\"\n", Path::new("x")).unwrap();
        assert_eq!(ok.server.gpsd_release, "3.25");
        let e = err("[server]\nmax_marks_per_second = 0\n");
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("server.max_marks_per_second")),
            "{e}"
        );
        assert_eq!(e.message, "0 is out of range: must be 1 to 1000 marks/s");
        let e = err("[state]\ndir = \"/var/lib/locd\"\nmax_marks = 100001\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("state.max_marks")), "{e}");
        assert_eq!(e.message, "100001 is out of range: must be 1 to 100000 marks");
        let c = Config::parse(
            "[state]\nmax_marks = 5\n[server]\nmax_marks_per_second = 2\n",
            Path::new("x"),
        )
        .unwrap();
        assert_eq!((c.state.max_marks, c.server.max_marks_per_second), (5, 2));
    }

    #[test]
    fn device_and_estimator_sections_are_validated_with_their_keys() {
        let e = err("[robot]\npath = \"/dev/ttyUSB0\"\nbaud = 12\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("robot.baud")), "{e}");
        let e = err("[gyro]\n\nrate_hz = 5\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("gyro.rate_hz")), "{e}");
        assert!(e.message.contains("out of range"), "{e}");
        let e = err("[estimator.odometry]\nbeta = -1.0\n");
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("estimator.odometry.beta")),
            "{e}"
        );
        let e = err("[estimator]\nodometry = { alpha_left = 1.0, alpah_right = 1.0 }\n");
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("estimator.odometry.alpah_right")),
            "{e}"
        );
        let e = err("[navigation.avoidance]\nstop_distance_m = 0.0\n");
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("navigation.avoidance.stop_distance_m")),
            "{e}"
        );
        let e = err("[gps]\nrate_hz = 50.0\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("gps.rate_hz")), "{e}");
        let e = err("[gps]\ncommands = [\"LOG COM1 BESTPOSB ONTIME 0.1\", \"\"]\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("gps.commands")), "{e}");
        let ok = Config::parse("[robot]\n[gyro]\n[gps]\n[estimator]\n", Path::new("x")).unwrap();
        assert!(ok.robot.is_some() && ok.gyro.is_some() && ok.gps.is_some());
        assert!(Config::parse("", Path::new("x")).unwrap().robot.is_none());
    }

    #[test]
    fn the_shipped_configs_are_valid() {
        for file in ["config/locd.toml", "config/sim.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
            let config = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(
                config.robot.is_some() && config.gyro.is_some() && config.gps.is_some(),
                "{file} configures the devices"
            );
        }
    }

    #[test]
    fn a_duplicate_key_is_named() {
        let e = err("[server]\nmode = 0o600\nmode = 0o660\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("server.mode")), "{e}");
        assert_eq!(e.to_string(), "test.toml:3:1: server.mode: duplicate key");
        let e = err("[gps]\nbaud = 9600\n[estimator]\n[gps]\n");
        assert_eq!(e.key.as_deref(), Some("gps"), "{e}");
    }

    #[test]
    fn the_offline_tools_take_the_estimator_from_the_daemons_config_or_their_own_file() {
        let daemon = config_file("daemon", "[gps]\nbaud = 9600\n[robot]\n");
        assert_eq!(Config::load_estimator(&daemon).unwrap(), EstimatorConfig::default());
        let with_table = config_file("table", "[gps]\nbaud = 9600\n[estimator.gps]\nmin_satellites = 6\n");
        assert_eq!(Config::load_estimator(&with_table).unwrap().gps.min_satellites, 6);
        let own = config_file("own", "[gps]\nmin_satellites = 7\n");
        assert_eq!(Config::load_estimator(&own).unwrap().gps.min_satellites, 7);
        let bad_daemon = config_file("bad", "[robot]\nbaud = 12\n[server]\nmode = 0o7777\n");
        let e = Config::load_estimator(&bad_daemon).unwrap_err();
        assert!(
            e.key
                .as_deref()
                .is_some_and(|k| k.starts_with("robot") || k.starts_with("server")),
            "{e}"
        );
    }

    #[test]
    fn the_recording_section_sets_where_and_when_to_rotate() {
        let c = Config::parse(
            "[recording]\ndir = \"/var/lib/locd/rec\"\nmax_file_bytes = 1000000\nmax_file_seconds = 600.0\n",
            Path::new("x"),
        )
        .unwrap();
        assert_eq!(c.recording.dir.as_deref(), Some(Path::new("/var/lib/locd/rec")));
        assert_eq!(c.recording.rotation().max_bytes, Some(1_000_000));
        assert_eq!(
            c.recording.rotation().max_age,
            Some(std::time::Duration::from_secs(600))
        );
        let e = err("[recording]\nmax_file_seconds = 0.1\n");
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("recording.max_file_seconds")),
            "{e}"
        );
        assert!(Config::parse("", Path::new("x")).unwrap().recording.dir.is_none());
    }

    #[test]
    fn two_devices_on_one_path_are_refused_with_both_keys() {
        let e = err("[robot]\npath = \"/dev/ttyS0\"\n[gps]\npath = \"/dev/ttyS0\"\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(4), Some("gps.path")), "{e}");
        assert!(e.message.contains("/dev/ttyS0 is also robot.path"), "{e}");
    }

    /// `locd.toml` holding `text` (`$DIR` standing for its directory) in a fresh directory.
    fn config_file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("locd-config-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("locd.toml");
        std::fs::write(&path, text.replace("$DIR", &dir.display().to_string())).unwrap();
        path
    }

    #[test]
    fn a_group_that_does_not_exist_is_a_config_error_on_this_host() {
        let path = config_file(
            "group",
            "[server]\nsocket = \"/tmp/x.sock\"\ngroup = \"nosuchgroup-locd\"\n",
        );
        assert!(Config::load(&path).is_ok(), "the file alone is valid");
        let e = Config::load_for_this_host(&path).unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("server.group")), "{e}");
        assert!(e.message.contains("\"nosuchgroup-locd\" does not exist"), "{e}");
        let path = config_file("gid", "[server]\ngroup = \"0\"\n");
        assert_eq!(
            Config::load_for_this_host(&path).unwrap().server.group.as_deref(),
            Some("0")
        );
    }

    #[test]
    fn a_directory_or_a_second_name_for_a_port_is_refused_on_this_host() {
        let path = config_file("dir", "[robot]\npath = \"$DIR\"\n");
        let e = Config::load_for_this_host(&path).unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("robot.path")), "{e}");
        assert!(e.message.ends_with("is a directory, not a serial device"), "{e}");

        let path = config_file(
            "link",
            "[gyro]\npath = \"$DIR/ttyUSB1\"\n[gps]\npath = \"$DIR/by-id\"\n[robot]\npath = \"$DIR/absent\"\n",
        );
        let dir = path.parent().unwrap();
        std::fs::write(dir.join("ttyUSB1"), "").unwrap();
        std::os::unix::fs::symlink(dir.join("ttyUSB1"), dir.join("by-id")).unwrap();
        let e = Config::load_for_this_host(&path).unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(4), Some("gps.path")), "{e}");
        assert!(e.message.contains("is the same port as gyro.path"), "{e}");
        std::fs::remove_file(dir.join("by-id")).unwrap();
        let config = Config::load_for_this_host(&path).unwrap();
        assert_eq!(
            config.device_paths().len(),
            3,
            "an absent device is waited for, not refused"
        );
    }

    #[test]
    fn unreadable_file() {
        let e = Config::load(Path::new("/nonexistent/locd.toml")).unwrap_err();
        assert_eq!(e.line, None);
        assert!(e.to_string().starts_with("/nonexistent/locd.toml: cannot read"), "{e}");
    }
}
