//! The daemon's configuration file (TOML): loading, and errors that name the file, line and key.
//!
//! Two kinds of mistakes stop start-up, both reported as `FILE:LINE:COLUMN: KEY: what is wrong`:
//! - what serde finds while deserializing: syntax errors, unknown keys (every section denies them), wrong types;
//! - what [`Validate`] finds afterwards: values of the right type but out of range or inconsistent.
//!
//! Each section is its owner's config struct (`[server]` is [`ServerConfig`], and so on); a section only has to
//! implement [`Validate`] to take part.

use crate::devices::gps::GpsConfig;
use crate::devices::gyro::GyroConfig;
use crate::devices::robot::RobotConfig;
use crate::fusion::EstimatorConfig;
use crate::server::ServerConfig;
use serde::Deserialize;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// The whole file. A device section that is absent leaves that device out of the run (state `disabled`).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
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
}

/// `[state]`
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateConfig {
    /// Directory for landmarks and other state that survives restarts (systemd's StateDirectory).
    pub dir: PathBuf,
}

impl Default for StateConfig {
    fn default() -> Self {
        StateConfig {
            dir: PathBuf::from("/var/lib/locd"),
        }
    }
}

/// A configuration problem, located in its file.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based; absent when the problem is not in the text (the file could not be read).
    pub line: Option<usize>,
    /// 1-based, in characters.
    pub column: Option<usize>,
    /// Dotted key path, for example `server.mode`.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        if let Some(key) = &self.key {
            write!(f, ": {key}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

/// Range and consistency checks a config section runs after deserializing.
pub trait Validate {
    /// Reports every problem through `check` (keys relative to this section).
    fn validate(&self, check: &mut Checker);
}

/// Collects validation problems with their dotted key paths.
#[derive(Debug, Default)]
pub struct Checker {
    prefix: Vec<String>,
    problems: Vec<(String, String)>,
}

impl Checker {
    /// Runs `f` with keys prefixed by `name` (a section or sub-table).
    pub fn section(&mut self, name: &str, f: impl FnOnce(&mut Checker)) {
        self.prefix.push(name.to_string());
        f(self);
        self.prefix.pop();
    }

    /// Validates a nested section.
    pub fn nested(&mut self, name: &str, section: &dyn Validate) {
        self.section(name, |c| section.validate(c));
    }

    /// Reports `message` against `key` unless `ok`.
    pub fn require(&mut self, key: &str, ok: bool, message: impl FnOnce() -> String) {
        if !ok {
            let path = self
                .prefix
                .iter()
                .map(String::as_str)
                .chain([key])
                .collect::<Vec<_>>()
                .join(".");
            self.problems.push((path, message()));
        }
    }

    /// `value` must lie in `range` (inclusive); `unit` is shown in the message.
    pub fn range<T: PartialOrd + fmt::Display + Copy>(&mut self, key: &str, value: T, min: T, max: T, unit: &str) {
        // Written so that NaN fails too.
        let inside = value >= min && value <= max;
        self.require(key, inside, || {
            format!("{value} is out of range: must be {min} to {max} {unit}")
        });
    }

    /// `value` must be finite and strictly positive.
    pub fn positive(&mut self, key: &str, value: f64, unit: &str) {
        self.require(key, value.is_finite() && value > 0.0, || {
            format!("{value} is out of range: must be a positive number of {unit}")
        });
    }

    pub fn problems(&self) -> &[(String, String)] {
        &self.problems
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
        check.range("max_clients", self.max_clients, 1, 10_000, "clients");
        check.range("write_timeout_ms", self.write_timeout_ms, 10, 60_000, "ms");
        check.range(
            "max_requests_per_second",
            self.max_requests_per_second,
            1,
            10_000,
            "requests/s",
        );
    }
}

impl Validate for StateConfig {
    fn validate(&self, check: &mut Checker) {
        check.require("dir", !self.dir.as_os_str().is_empty(), || "must not be empty".into());
    }
}

impl Config {
    /// Reads, deserializes and validates `path`.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            line: None,
            column: None,
            key: None,
            message: format!("cannot read: {e}"),
        })?;
        Config::parse(&text, path)
    }

    /// Deserializes and validates `text`, reporting problems against `file`.
    pub fn parse(text: &str, file: &Path) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| serde_error(text, file, &e))?;
        let mut check = Checker::default();
        config.validate(&mut check);
        if let Some((key, message)) = check.problems().first() {
            let span = locate_key(text, key);
            let (line, column) = span.map(|s| line_column(text, s.start)).unzip();
            return Err(ConfigError {
                file: file.to_path_buf(),
                line,
                column,
                key: Some(key.clone()),
                message: message.clone(),
            });
        }
        Ok(config)
    }
}

fn serde_error(text: &str, file: &Path, e: &toml::de::Error) -> ConfigError {
    let span = e.span();
    let (line, column) = span.clone().map(|s| line_column(text, s.start)).unzip();
    // The key path toml knows is only printed when the error has no source text attached.
    let mut bare = e.clone();
    bare.set_input(None);
    let rendered = bare.to_string();
    let mut key = rendered
        .lines()
        .find_map(|l| l.strip_prefix("in `").and_then(|k| k.strip_suffix('`')))
        .map(str::to_string);
    let message = e.message().trim().to_string();
    // For an unknown key the path is its table; name the key itself.
    if let Some(unknown) = message
        .strip_prefix("unknown field `")
        .and_then(|m| m.split('`').next())
    {
        key = Some(match key {
            Some(table) if !table.is_empty() => format!("{table}.{unknown}"),
            _ => unknown.to_string(),
        });
    }
    if key.is_none() {
        key = span.and_then(|s| key_at(text, s));
    }
    ConfigError {
        file: file.to_path_buf(),
        line,
        column,
        key,
        message,
    }
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

/// The dotted key whose entry covers `span`, from the parsed document.
fn key_at(text: &str, span: Range<usize>) -> Option<String> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut path = vec![];
    let mut table = root.get_ref();
    'descend: loop {
        for (k, v) in table.iter() {
            let covers = |r: Range<usize>| r.start <= span.start && span.end <= r.end;
            if covers(k.span()) || covers(v.span()) {
                path.push(k.get_ref().to_string());
                if let toml::de::DeValue::Table(t) = v.get_ref() {
                    if !covers(k.span()) {
                        table = t;
                        continue 'descend;
                    }
                }
                break 'descend;
            }
        }
        break;
    }
    (!path.is_empty()).then(|| path.join("."))
}

/// Where the dotted `key` is written in `text` (its last segment, or the nearest table that exists).
fn locate_key(text: &str, key: &str) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut found = None;
    for segment in key.split('.') {
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == segment)?;
        found = Some(k.span());
        match v.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    found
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
    fn unreadable_file() {
        let e = Config::load(Path::new("/nonexistent/locd.toml")).unwrap_err();
        assert_eq!(e.line, None);
        assert!(e.to_string().starts_with("/nonexistent/locd.toml: cannot read"), "{e}");
    }
}
