//! A daemon config for a run on emulated devices (`locd demo`, the end-to-end tests and benchmarks): everything the
//! run writes inside one scratch directory, the devices on the emulator's links, built as a value and written to the
//! file the daemon reads.

use super::Config;
use crate::devices::gps::GpsConfig;
use crate::devices::gyro::GyroConfig;
use crate::devices::robot::RobotConfig;
use crate::devices::DeviceKind;
use locd_types::Datum;
use std::path::{Path, PathBuf};

/// Builds a [`Config`] for a run in one directory.
#[derive(Clone, Debug)]
pub struct EmulatedConfig {
    /// Where each device section comes from when a device is added.
    base: Config,
    config: Config,
}

impl EmulatedConfig {
    /// A run in `dir`: the socket `dir/locd.sock` (mode 0o600, no TCP listener), the state in `dir/state`, the
    /// estimator as `base` has it, and no device until one is added.
    pub fn new(base: Config, dir: &Path) -> EmulatedConfig {
        let mut config = Config {
            robot: None,
            gyro: None,
            gps: None,
            ..base.clone()
        };
        config.server.socket = dir.join("locd.sock");
        config.server.mode = 0o600;
        config.server.tcp = None;
        config.state.dir = dir.join("state");
        EmulatedConfig { base, config }
    }

    /// The robot on `path`, with the base's other `[robot]` settings (the defaults where it has none).
    pub fn robot(mut self, path: impl Into<PathBuf>) -> EmulatedConfig {
        let section = self.base.robot.clone().unwrap_or_default();
        self.config.robot = Some(RobotConfig {
            path: path.into(),
            ..section
        });
        self
    }

    /// The gyro board on `path`, with the base's other `[gyro]` settings.
    pub fn gyro(mut self, path: impl Into<PathBuf>) -> EmulatedConfig {
        let section = self.base.gyro.clone().unwrap_or_default();
        self.config.gyro = Some(GyroConfig {
            path: path.into(),
            ..section
        });
        self
    }

    /// The GPS receiver on `path`, with the base's other `[gps]` settings.
    pub fn gps(mut self, path: impl Into<PathBuf>) -> EmulatedConfig {
        let section = self.base.gps.clone().unwrap_or_default();
        self.config.gps = Some(GpsConfig {
            path: path.into(),
            ..section
        });
        self
    }

    /// Device `kind` on `path`.
    pub fn device(self, kind: DeviceKind, path: impl Into<PathBuf>) -> EmulatedConfig {
        match kind {
            DeviceKind::Robot => self.robot(path),
            DeviceKind::Gyro => self.gyro(path),
            DeviceKind::Gps => self.gps(path),
        }
    }

    /// Each device on the link the emulator gives it, by the device's name (`robot`, `gyro`, `gps`); links of
    /// other names are no device of the daemon's and left out.
    pub fn links<'a>(self, links: impl IntoIterator<Item = (&'a str, &'a Path)>) -> EmulatedConfig {
        links.into_iter().fold(self, |built, (name, path)| {
            match DeviceKind::ALL.into_iter().find(|k| k.name() == name) {
                Some(kind) => built.device(kind, path),
                None => built,
            }
        })
    }

    /// The estimator anchored at the emulated world's datum, its bearing stated as the world has it, so the global
    /// pose is in the truth's frame.
    pub fn world_datum(mut self, datum: Datum) -> EmulatedConfig {
        self.config.estimator.datum = Some(datum.with_known_bearing());
        self
    }

    /// Odometry calibrated as `locd calibrate` would find the emulated robot: its wheel factors, effective-axle
    /// factor and axle length.
    pub fn calibrated(mut self, alpha_left: f64, alpha_right: f64, beta: f64, axle_length_m: f64) -> EmulatedConfig {
        let odometry = &mut self.config.estimator.odometry;
        odometry.alpha_left = alpha_left;
        odometry.alpha_right = alpha_right;
        odometry.beta = beta;
        odometry.axle_length_m = axle_length_m;
        self
    }

    /// Changes anything else of the config (a device's rate, its set-up).
    pub fn with(mut self, change: impl FnOnce(&mut Config)) -> EmulatedConfig {
        change(&mut self.config);
        self
    }

    pub fn build(self) -> Config {
        self.config
    }

    /// Writes the config to `path` and returns it.
    pub fn write(self, path: &Path) -> std::io::Result<Config> {
        self.config.write(path)?;
        Ok(self.config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validation::{Checker, Validate};

    #[test]
    fn a_run_in_one_directory_round_trips_through_its_file() {
        let dir = Path::new("/tmp/locd-emulated-config");
        let config = EmulatedConfig::new(Config::default(), dir)
            .links([
                ("robot", dir.join("robot").as_path()),
                ("gps", dir.join("gps").as_path()),
            ])
            .links([("truth", dir.join("truth").as_path())])
            .world_datum(Datum::default())
            .calibrated(1.06, 1.07, 1.12, 0.6)
            .with(|c| c.gps.as_mut().unwrap().setup = false)
            .build();
        assert_eq!(config.server.socket, dir.join("locd.sock"));
        assert_eq!((config.server.mode, config.server.tcp), (0o600, None));
        assert_eq!(config.state.dir, dir.join("state"));
        assert_eq!(config.robot.as_ref().unwrap().path, dir.join("robot"));
        assert!(config.gyro.is_none());
        assert!(!config.gps.as_ref().unwrap().setup);
        assert_eq!(config.estimator.datum.unwrap().y_axis_bearing_deg, Some(0.0));
        assert_eq!(config.estimator.odometry.beta, 1.12);
        let mut check = Checker::default();
        config.validate(&mut check);
        assert!(check.problems().is_empty(), "{:?}", check.problems());
        assert_eq!(Config::parse(&config.to_toml(), Path::new("x")).unwrap(), config);
    }

    #[test]
    fn device_sections_start_from_the_base() {
        let base = Config::parse(
            "[gyro]\nrate_hz = 200\n[server]\ntcp = \"127.0.0.1:2947\"\n[estimator.odometry]\nbeta = 1.5\n",
            Path::new("x"),
        )
        .unwrap();
        let config = EmulatedConfig::new(base, Path::new("/tmp/r"))
            .gyro("/tmp/r/gyro")
            .build();
        let gyro = config.gyro.as_ref().unwrap();
        assert_eq!((gyro.rate_hz, gyro.path.as_path()), (200, Path::new("/tmp/r/gyro")));
        assert_eq!(config.server.tcp, None);
        assert_eq!(config.estimator.odometry.beta, 1.5);
    }

    #[test]
    fn the_shipped_configs_round_trip_through_toml() {
        for file in ["config/locd.toml", "config/sim.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
            let config = Config::load(&path).unwrap();
            assert_eq!(Config::parse(&config.to_toml(), &path).unwrap(), config, "{file}");
        }
    }
}
