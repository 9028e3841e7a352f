//! The navigator: the pure state machine that drives a route. Each update takes the time, the estimator's pose and
//! datum and the newest sonar readings, and returns the velocity command and what happened (controller switches,
//! arrivals, aborts). No clock and no I/O: the daemon and a replay drive the same struct.
//!
//! Layers, top to bottom: safety (a stale or uncertain pose aborts), the controller the estimator's GPS state picks
//! (the GPS controller while the global pose comes from GPS, the dead-reckoning controller otherwise), obstacle
//! avoidance overriding it, and the rate limiter, which keeps every change of the command, a controller switch
//! included, within the configured accelerations.

use super::avoidance::{Avoidance, AvoidanceState, SonarReading};
use super::config::NavigationConfig;
use super::dead_reckoning_controller::local_offset;
use super::goal::{robot_bearing_rad, GoalOffset};
use super::gps_controller::gps_offset;
use super::limiter::VelocityLimiter;
use super::safety::{check_pose, AbortReason};
use super::steering::{steer, VelocityCommand};
use super::waypoint::{LatLon, Waypoint};
use crate::geodesy::{Datum, LocalFrame};
use crate::landmarks::validate_label;
use crate::pose::{PlanarPose, Pose, PoseSource};
use serde::Serialize;

/// Which controller steers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// On the geodetic difference between the global position and the waypoint's latitude and longitude.
    Gps,
    /// On the dead-reckoned pose in the local frame and the waypoint's metric coordinates.
    DeadReckoning,
}

/// What the navigator is doing.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum NavState {
    Idle,
    Driving,
    /// The last waypoint of the route was reached.
    Arrived,
    Aborted {
        reason: AbortReason,
        message: String,
    },
}

/// Something that happened during an update.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum NavEvent {
    /// The controller changed, at this position (local frame metres; WGS-84 where known).
    ControllerSwitch {
        t: f64,
        from: ControllerKind,
        to: ControllerKind,
        x: f64,
        y: f64,
        #[serde(skip_serializing_if = "Option::is_none")]
        lat: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        lon: Option<f64>,
    },
    /// Waypoint `index` was reached, `distance_m` from it by the pose steered on.
    Arrived {
        t: f64,
        index: usize,
        label: String,
        distance_m: f64,
        controller: ControllerKind,
    },
    /// The last waypoint was reached and the robot has stopped.
    RouteComplete { t: f64 },
    Aborted {
        t: f64,
        reason: AbortReason,
        message: String,
    },
}

/// The active waypoint as the navigator sees it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActiveWaypoint {
    pub index: usize,
    pub label: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// degrees clockwise from north
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bearing_deg: Option<f64>,
    /// While the robot stands on the waypoint waiting for GPS to settle after an outage (`gps_settle_s`): the
    /// seconds left before it counts as reached. Without it a client would see `driving` and a robot that stands.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub settling_s: Option<f64>,
}

/// The navigator's state for NAV.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NavStatus {
    #[serde(flatten)]
    pub state: NavState,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub waypoint: Option<ActiveWaypoint>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerKind>,
    pub avoidance: AvoidanceState,
    pub command: VelocityCommand,
}

/// One update's inputs.
#[derive(Clone, Copy, Debug)]
pub struct NavInput<'a> {
    /// daemon time now
    pub t: f64,
    /// the estimator's newest pose
    pub pose: &'a Pose,
    /// the datum of the estimator's global frame, once there is one
    pub datum: Option<Datum>,
    /// sonar readings since the last update
    pub sonar: &'a [SonarReading],
}

/// One update's outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct NavOutput {
    pub command: VelocityCommand,
    pub events: Vec<NavEvent>,
}

/// Why a route is refused before it starts.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RouteError {
    #[error("a route needs at least one waypoint")]
    Empty,
    #[error("waypoint {index}: {message}")]
    BadWaypoint { index: usize, message: String },
}

#[derive(Clone, Debug, PartialEq)]
enum Phase {
    Idle,
    Driving(usize),
    /// Waypoint reached: stopping before the next one starts.
    Stopping(usize),
    Finished,
    Aborted(AbortReason),
}

/// The route-driving state machine.
#[derive(Clone, Debug)]
pub struct Navigator {
    cfg: NavigationConfig,
    route: Vec<Waypoint>,
    phase: Phase,
    frame: Option<LocalFrame>,
    controller: Option<ControllerKind>,
    goal: Option<GoalOffset>,
    limiter: VelocityLimiter,
    avoidance: Avoidance,
    pending: Vec<NavEvent>,
    /// When the pose last came back to GPS from dead reckoning during the route.
    gps_back_at: Option<f64>,
    /// The waypoint the robot has stood on waiting for GPS to settle: from then until it is reached, NAV shows the
    /// hold even while the fixes' wander carries the pose a little off it and the robot steers back.
    held_waypoint: Option<usize>,
    /// The seconds left of that hold, as of the last update.
    settling_left_s: Option<f64>,
}

impl Navigator {
    pub fn new(cfg: NavigationConfig) -> Self {
        Navigator {
            cfg,
            route: Vec::new(),
            phase: Phase::Idle,
            frame: None,
            controller: None,
            goal: None,
            limiter: VelocityLimiter::default(),
            avoidance: Avoidance::default(),
            pending: Vec::new(),
            gps_back_at: None,
            held_waypoint: None,
            settling_left_s: None,
        }
    }

    pub fn config(&self) -> &NavigationConfig {
        &self.cfg
    }

    /// Starts driving `route` from its first waypoint, replacing any route in progress.
    pub fn start(&mut self, route: Vec<Waypoint>) -> Result<(), RouteError> {
        if route.is_empty() {
            return Err(RouteError::Empty);
        }
        for (index, w) in route.iter().enumerate() {
            check_waypoint(w).map_err(|message| RouteError::BadWaypoint { index, message })?;
        }
        self.route = route;
        self.phase = Phase::Driving(0);
        self.controller = None;
        self.goal = None;
        self.gps_back_at = None;
        self.held_waypoint = None;
        self.avoidance.reset();
        Ok(())
    }

    /// Stops the route in progress (it aborts with reason `stopped`); the robot decelerates to a stop.
    pub fn stop(&mut self, t: f64) {
        self.cancel(t, AbortReason::Stopped);
    }

    /// Aborts the route in progress for a reason from outside the navigator (a request, the route's client gone).
    pub fn cancel(&mut self, t: f64, reason: AbortReason) {
        if matches!(self.phase, Phase::Driving(_) | Phase::Stopping(_)) {
            self.abort(t, reason);
        }
    }

    fn abort(&mut self, t: f64, reason: AbortReason) {
        self.pending.push(NavEvent::Aborted {
            t,
            message: reason.to_string(),
            reason: reason.clone(),
        });
        self.phase = Phase::Aborted(reason);
        self.avoidance.reset();
    }

    pub fn status(&self) -> NavStatus {
        let state = match &self.phase {
            Phase::Idle => NavState::Idle,
            Phase::Driving(_) | Phase::Stopping(_) => NavState::Driving,
            Phase::Finished => NavState::Arrived,
            Phase::Aborted(reason) => NavState::Aborted {
                message: reason.to_string(),
                reason: reason.clone(),
            },
        };
        let waypoint = match self.phase {
            Phase::Driving(index) | Phase::Stopping(index) => Some(ActiveWaypoint {
                index,
                label: self.route[index].label.clone(),
                distance_m: self.goal.map(|g| g.distance_m),
                bearing_deg: self.goal.map(|g| g.bearing_deg),
                settling_s: self.settling_left_s,
            }),
            _ => None,
        };
        NavStatus {
            state,
            waypoint,
            controller: self.controller.filter(|_| waypoint_active(&self.phase)),
            avoidance: self.avoidance.state(),
            command: self.limiter.last(),
        }
    }

    /// One step: the command to send now and the events since the last update.
    pub fn update(&mut self, input: &NavInput) -> NavOutput {
        let t = input.t;
        self.settling_left_s = None;
        if let Some(datum) = input.datum {
            if self.frame.as_ref().map(|f| *f.datum()) != Some(datum) {
                self.frame = Some(LocalFrame::new(datum));
            }
        }
        self.avoidance
            .observe(t, &input.pose.local, input.sonar, &self.cfg.avoidance);
        let wanted = match self.phase.clone() {
            Phase::Driving(index) => self.drive(t, index, input.pose),
            Phase::Stopping(index) => {
                if self.limiter.last() == VelocityCommand::STOP {
                    if index + 1 < self.route.len() {
                        self.phase = Phase::Driving(index + 1);
                        self.goal = None;
                    } else {
                        self.phase = Phase::Finished;
                        self.pending.push(NavEvent::RouteComplete { t });
                    }
                }
                VelocityCommand::STOP
            }
            Phase::Idle | Phase::Finished | Phase::Aborted(_) => VelocityCommand::STOP,
        };
        let command = self.limiter.apply(t, wanted, &self.cfg);
        NavOutput {
            command,
            events: std::mem::take(&mut self.pending),
        }
    }

    /// The wanted command while driving to waypoint `index`.
    fn drive(&mut self, t: f64, index: usize, pose: &Pose) -> VelocityCommand {
        let global = pose.global.as_ref();
        let kind = match (pose.source, global) {
            (PoseSource::Gps, Some(_)) => ControllerKind::Gps,
            _ => ControllerKind::DeadReckoning,
        };
        let steered: PlanarPose = global.map_or(pose.local, |g| g.pose);
        if let Some(reason) = check_pose(t, pose.t, &steered, &self.cfg.safety) {
            self.abort(t, reason);
            return VelocityCommand::STOP;
        }
        let target = match self.route[index].target(self.frame.as_ref()) {
            Ok(target) => target,
            Err(e) => {
                self.abort(t, AbortReason::NoTarget { message: e.to_string() });
                return VelocityCommand::STOP;
            }
        };
        if let Some(from) = self.controller.filter(|&from| from != kind) {
            self.pending.push(NavEvent::ControllerSwitch {
                t,
                from,
                to: kind,
                x: steered.x,
                y: steered.y,
                lat: global.map(|g| g.lat),
                lon: global.map(|g| g.lon),
            });
            if kind == ControllerKind::Gps {
                self.gps_back_at = Some(t);
            }
        }
        self.controller = Some(kind);
        let frame_bearing = self.frame.map_or(0.0, |f| f.datum().y_axis_bearing_deg);
        let goal = match (kind, global) {
            (ControllerKind::Gps, Some(g)) => gps_offset(
                LatLon { lat: g.lat, lon: g.lon },
                robot_bearing_rad(frame_bearing, g.pose.theta),
                target.geodetic,
            ),
            _ => local_offset(steered.x, steered.y, steered.theta, frame_bearing, target.local),
        };
        self.goal = Some(goal);
        let settle_left_s = self
            .gps_back_at
            .map(|back| self.cfg.gps_settle_s - (t - back))
            .filter(|&left| kind == ControllerKind::Gps && left > 0.0);
        let on_waypoint = goal.distance_m <= target.tolerance_m;
        match settle_left_s {
            Some(left) if on_waypoint || self.held_waypoint == Some(index) => {
                self.held_waypoint = Some(index);
                self.settling_left_s = Some(left);
            }
            _ => self.held_waypoint = None,
        }
        if on_waypoint && settle_left_s.is_some() {
            // On the waypoint by fixes that may still carry the outage's error: stand and let them settle.
            return VelocityCommand::STOP;
        }
        if on_waypoint {
            self.pending.push(NavEvent::Arrived {
                t,
                index,
                label: target.label,
                distance_m: goal.distance_m,
                controller: kind,
            });
            self.phase = Phase::Stopping(index);
            self.avoidance.reset();
            return VelocityCommand::STOP;
        }
        let wanted = steer(&goal, &self.cfg);
        self.avoidance
            .command(&pose.local, &goal, wanted, self.limiter.last().speed_mps, &self.cfg)
    }
}

fn waypoint_active(phase: &Phase) -> bool {
    matches!(phase, Phase::Driving(_) | Phase::Stopping(_))
}

/// What is wrong with a waypoint handed in from outside a route file (a GOTO), if anything.
fn check_waypoint(w: &Waypoint) -> Result<(), String> {
    validate_label(&w.label).map_err(|e| format!("label {:?}: {e}", w.label))?;
    if !(w.tolerance_m.is_finite() && w.tolerance_m > 0.0) {
        return Err(format!(
            "tolerance_m {} must be a positive number of metres",
            w.tolerance_m
        ));
    }
    if w.geodetic.is_none() && w.local.is_none() {
        return Err("no position: give lat/lon, x/y or a mark".into());
    }
    if let Some(g) = w.geodetic {
        if !(g.lat.abs() <= 90.0 && g.lon.abs() <= 180.0) {
            return Err(format!("lat {} lon {} is not a WGS-84 position", g.lat, g.lon));
        }
    }
    if let Some(l) = w.local {
        if !(l.x.is_finite() && l.y.is_finite()) {
            return Err(format!("x {} y {} is not a position", l.x, l.y));
        }
    }
    Ok(())
}
