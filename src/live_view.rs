//! The live view: a Foxglove WebSocket server (the official `foxglove` crate, cargo feature `foxglove`) that
//! publishes the fused poses, the GPS fixes with their covariance, the track, the marks, the navigation state and
//! the devices' status in Foxglove's well-known schemas, so the Foxglove app shows them on its map, 3D, plot and
//! raw-message panels. Off unless the config has a `[foxglove]` section. docs/foxglove.md.
//!
//! The section is parsed by every build, so a config stays valid across builds; a build without the feature refuses
//! it with a clear error rather than ignoring it.

#[cfg(feature = "foxglove")]
pub mod messages;
#[cfg(feature = "foxglove")]
pub mod publisher;

use crate::validation::{Checker, Validate};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;

/// `[foxglove]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FoxgloveConfig {
    /// Where the WebSocket server listens: a loopback address unless `allow_non_loopback`.
    pub listen: SocketAddr,
    /// Serve on an address other machines can reach. The live view has no authentication: anyone who can connect
    /// sees where the robot is.
    pub allow_non_loopback: bool,
    /// Points of the track kept and published, one per `track_spacing_m` travelled.
    pub track_points: usize,
    /// Distance between two points of the track, metres.
    pub track_spacing_m: f64,
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        FoxgloveConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 8765)),
            allow_non_loopback: false,
            track_points: 5000,
            track_spacing_m: 0.1,
        }
    }
}

impl Validate for FoxgloveConfig {
    fn validate(&self, check: &mut Checker) {
        check.require_feature("listen", cfg!(feature = "foxglove"), "foxglove", "the live view");
        check.require(
            "listen",
            self.listen.ip().is_loopback() || self.allow_non_loopback,
            || {
                format!(
                    "{} is not a loopback address: the live view has no authentication, so it listens on loopback \
                     (127.0.0.1) unless allow_non_loopback = true says otherwise",
                    self.listen
                )
            },
        );
        check.range("track_points", self.track_points, 2, 1_000_000, "points");
        check.positive("track_spacing_m", self.track_spacing_m, "metres");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use std::path::Path;

    #[test]
    fn off_by_default_and_loopback_unless_allowed() {
        assert_eq!(Config::parse("", Path::new("x")).unwrap().foxglove, None);
        let remote = Config::parse("[foxglove]\nlisten = \"0.0.0.0:8765\"\n", Path::new("x")).unwrap_err();
        assert_eq!(remote.key.as_deref(), Some("foxglove.listen"), "{remote}");
        if cfg!(feature = "foxglove") {
            assert!(remote.message.contains("is not a loopback address"), "{remote}");
            let on = Config::parse("[foxglove]\n", Path::new("x")).unwrap();
            assert_eq!(on.foxglove, Some(FoxgloveConfig::default()));
            let allowed = "[foxglove]\nlisten = \"0.0.0.0:8765\"\nallow_non_loopback = true\n";
            assert!(Config::parse(allowed, Path::new("x")).is_ok());
            let spacing = Config::parse("[foxglove]\ntrack_spacing_m = 0\n", Path::new("x")).unwrap_err();
            assert_eq!(spacing.key.as_deref(), Some("foxglove.track_spacing_m"));
        } else {
            assert!(remote.message.contains("built without the live view"), "{remote}");
            let on = Config::parse("[foxglove]\n", Path::new("x")).unwrap_err();
            assert!(on.message.contains("built without the live view"), "{on}");
        }
    }
}
