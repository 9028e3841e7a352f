//! The paper's navigation (section 4.2, Figure 5): driving between waypoints given in two representations, with a
//! GPS controller while GPS is good, a dead-reckoning controller while it is not, and obstacle avoidance from the
//! sonar ring under both. Pure state machines: pose, datum and sonar in, a velocity command out, time passed in.
//! docs/navigation.md describes the design and the `[navigation]` keys.

pub mod avoidance;
pub mod config;
pub mod dead_reckoning_controller;
pub mod goal;
pub mod gps_controller;
pub mod limiter;
pub mod navigator;
pub mod route;
pub mod safety;
pub mod steering;
pub mod waypoint;

#[cfg(test)]
mod closed_loop_tests;
#[cfg(all(test, feature = "emulator"))]
mod figure5_offline_tests;

pub use avoidance::{AvoidanceState, DiscPose, SonarReading};
pub use config::NavigationConfig;
pub use navigator::{ControllerKind, NavEvent, NavInput, NavOutput, NavState, NavStatus, Navigator, RouteError};
pub use route::{load_route, load_route_entries, parse_route, parse_route_entries, RouteEntry};
pub use safety::AbortReason;
pub use steering::VelocityCommand;
pub use waypoint::{LatLon, LocalPoint, MarkLookup, Target, Waypoint};
