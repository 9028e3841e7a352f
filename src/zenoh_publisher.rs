//! The Zenoh publisher (cargo feature `zenoh`, `[zenoh]` in the config): the pose as ROS 2 topics, CDR-encoded and
//! keyed as ROS 2's own Zenoh middleware (rmw_zenoh) lays them out, so `ros2 topic echo` and ROS subscribers take
//! them as any ROS node's, and as the socket's POSE object under `locd/<namespace>/pose` for everything else; the
//! marks answer queries on `locd/<namespace>/marks`. Several daemons, each with its own namespace, share one router.
//! docs/fleet.md.
//!
//! The section is parsed by every build, so a config stays valid across builds; a build without the feature refuses
//! it with a clear error rather than ignoring it.
//!
//! | file | what |
//! |---|---|
//! | `cdr` | the CDR (XCDR1, little endian) writer the messages are written with |
//! | `ros_messages` | the five ROS 2 messages built from a pose snapshot and the devices' status (pure) |
//! | `rmw_keys` | rmw_zenoh's key expressions, liveliness tokens, QoS string and attachment (pure) |
//! | `schedule` | when the publisher wakes and which topics are due then (pure) |
//! | `wake_timer` | the timer it wakes by: a timerfd, one wake-up a deadline |
//! | `runtimes` | Zenoh's own runtimes on one thread (`ZENOH_RUNTIME`, set before the session opens) |
//! | `task` | the session on Zenoh's own `app` runtime and what it publishes |

#[cfg(feature = "zenoh")]
pub mod cdr;
#[cfg(feature = "zenoh")]
pub mod rmw_keys;
#[cfg(feature = "zenoh")]
pub mod ros_messages;
#[cfg(feature = "zenoh")]
pub mod runtimes;
#[cfg(feature = "zenoh")]
pub mod schedule;
#[cfg(feature = "zenoh")]
pub mod task;
#[cfg(feature = "zenoh")]
pub mod wake_timer;

use crate::validation::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// How the session joins the Zenoh network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    /// As rmw_zenoh's nodes: connects to the routers and, through their gossip, directly to other peers.
    Peer,
    /// Talks only to the router it is connected to (one link, the router forwards everything).
    Client,
}

/// `[zenoh]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    pub mode: ZenohMode,
    /// Router (or peer) endpoints to connect to, `tcp/HOST:PORT`; tried again until one answers.
    pub connect: Vec<String>,
    /// Endpoints to accept other peers on, `tcp/HOST:PORT` (port 0: any free one); empty: none.
    pub listen: Vec<String>,
    /// This robot's name: its ROS namespace (`/<namespace>/odom`, ...) and its key in `locd/<namespace>/pose`. One
    /// ROS name token, so that `locd/*/pose` matches every robot of a fleet.
    pub namespace: String,
    /// ROS_DOMAIN_ID of the topics (ROS 2 allows 0 to 232).
    pub domain_id: u32,
    /// `odom`, `pose`, `fix`, `tf` and `locd/<namespace>/pose` carry the newest pose at most this often, Hz.
    pub rate_hz: f64,
    /// `diagnostics` carries every device's state this often, Hz.
    pub diagnostics_rate_hz: f64,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        ZenohConfig {
            mode: ZenohMode::Peer,
            // rmw_zenoh's router listens there by default.
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: Vec::new(),
            namespace: "robot".into(),
            domain_id: 0,
            rate_hz: 10.0,
            diagnostics_rate_hz: 1.0,
        }
    }
}

/// Why `endpoint` is not `tcp/HOST:PORT`, if it is not.
fn endpoint_problem(endpoint: &str) -> Option<String> {
    let Some(address) = endpoint.strip_prefix("tcp/") else {
        return Some(format!(
            "{endpoint:?} is not a TCP endpoint: locd's Zenoh speaks TCP only, written tcp/HOST:PORT"
        ));
    };
    let port_ok = address
        .rsplit_once(':')
        .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
    (!port_ok).then(|| format!("{endpoint:?} has no HOST:PORT after tcp/ (for example tcp/127.0.0.1:7447)"))
}

/// A ROS 2 name token: a letter or underscore, then letters, digits and underscores, no double underscore.
fn is_ros_token(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !name.contains("__")
}

impl Validate for ZenohConfig {
    fn validate(&self, check: &mut Checker) {
        check.require_feature("mode", cfg!(feature = "zenoh"), "zenoh", "the Zenoh publisher");
        check.require("connect", !self.connect.is_empty() || !self.listen.is_empty(), || {
            "no endpoint: give a router to connect to (tcp/HOST:PORT), or one to listen on".into()
        });
        for (key, endpoints) in [("connect", &self.connect), ("listen", &self.listen)] {
            for (i, endpoint) in endpoints.iter().enumerate() {
                if let Some(problem) = endpoint_problem(endpoint) {
                    check.require(&format!("{key}[{i}]"), false, || problem);
                }
            }
        }
        check.require("namespace", is_ros_token(&self.namespace), || {
            format!(
                "{:?} is not one ROS name token: a letter or _, then letters, digits and single _ (it is the \
                 robot's ROS namespace and one chunk of locd/<namespace>/pose)",
                self.namespace
            )
        });
        check.range("domain_id", self.domain_id, 0, 232, "(ROS_DOMAIN_ID)");
        check.range("rate_hz", self.rate_hz, 0.1, 200.0, "Hz");
        check.range("diagnostics_rate_hz", self.diagnostics_rate_hz, 0.01, 10.0, "Hz");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use std::path::Path;

    fn err(text: &str) -> crate::validation::ConfigError {
        Config::parse(text, Path::new("locd.toml")).unwrap_err()
    }

    #[test]
    fn off_by_default_and_refused_by_a_build_without_the_feature() {
        assert_eq!(Config::parse("", Path::new("x")).unwrap().zenoh, None);
        if cfg!(feature = "zenoh") {
            let on = Config::parse("[zenoh]\n", Path::new("x")).unwrap();
            assert_eq!(on.zenoh, Some(ZenohConfig::default()));
            let full = "[zenoh]\nmode = \"client\"\nconnect = [\"tcp/10.0.0.1:7447\", \"tcp/[::1]:7447\"]\n\
                        listen = [\"tcp/0.0.0.0:0\"]\nnamespace = \"rover_2\"\ndomain_id = 42\nrate_hz = 20\n\
                        diagnostics_rate_hz = 0.5\n";
            let full = Config::parse(full, Path::new("x")).unwrap().zenoh.unwrap();
            assert_eq!(full.mode, ZenohMode::Client);
            assert_eq!((full.connect.len(), full.domain_id, full.rate_hz), (2, 42, 20.0));
        } else {
            let e = err("[zenoh]\n");
            assert_eq!(e.key.as_deref(), Some("zenoh.mode"), "{e}");
            assert!(e.message.contains("built without the Zenoh publisher"), "{e}");
        }
    }

    #[test]
    fn each_bad_value_names_its_line_and_key() {
        if !cfg!(feature = "zenoh") {
            return;
        }
        let e = err("[zenoh]\nnamespace = \"robot1\"\nconnect = [\"tcp/127.0.0.1:7447\", \"udp/1.2.3.4:7447\"]\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("zenoh.connect[1]")), "{e}");
        assert!(e.message.contains("not a TCP endpoint"), "{e}");
        let e = err("[zenoh]\nlisten = [\"tcp/127.0.0.1\"]\n");
        assert_eq!(e.key.as_deref(), Some("zenoh.listen[0]"), "{e}");
        let e = err("[zenoh]\nconnect = []\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("zenoh.connect")), "{e}");
        let e = err("[zenoh]\n\nnamespace = \"robot/1\"\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("zenoh.namespace")), "{e}");
        assert!(e.to_string().starts_with("locd.toml:3:1: zenoh.namespace: "), "{e}");
        for bad in ["", "1robot", "a__b", "rob*", "rob ot"] {
            let e = err(&format!("[zenoh]\nnamespace = {bad:?}\n"));
            assert_eq!(e.key.as_deref(), Some("zenoh.namespace"), "{bad:?}: {e}");
        }
        let e = err("[zenoh]\ndomain_id = 233\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("zenoh.domain_id")), "{e}");
        let e = err("[zenoh]\nrate_hz = 0\n");
        assert_eq!(e.key.as_deref(), Some("zenoh.rate_hz"), "{e}");
        let e = err("[zenoh]\ndiagnostics_rate_hz = nan\n");
        assert_eq!(e.key.as_deref(), Some("zenoh.diagnostics_rate_hz"), "{e}");
        let e = err("[zenoh]\nmode = \"router\"\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("zenoh.mode")), "{e}");
        let e = err("[zenoh]\nrouter = \"tcp/127.0.0.1:7447\"\n");
        assert_eq!(e.key.as_deref(), Some("zenoh.router"), "{e}");
    }
}
