//! The navigation task: drives [`Navigator`] at 10 Hz with the fusion task's pose, the robot's sonar and the
//! daemon clock, sends its velocity commands through the robot task's command queue, and publishes the navigator's
//! status (a watch channel) and events (a broadcast channel) for `?NAV;` and `?WATCH={"nav":true}`.
//!
//! The robot gets commands only while a route runs or the robot is still decelerating from one; then one
//! [`MotionCommand::Stop`], and nothing more until the next route, so the task never fights another command source
//! while idle. A route started by a client holds that client's lease: when the client's connection ends the lease
//! closes and the route aborts (`client_gone`), unless the route was started detached.

use crate::clock::Clock;
use crate::devices::robot::{MotionCommand, SonarRing};
use crate::navigation::{AbortReason, NavEvent, NavInput, NavState, NavStatus, Navigator, VelocityCommand};
use crate::protocol::snapshot::PoseSnapshot;
use crate::server::nav_requests::{NavHandle, NavRequest};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;

/// The navigator's update period (the paper's 0.1 s control step).
pub const PERIOD: Duration = Duration::from_millis(100);
/// Events kept for a slow watcher before it misses some.
const EVENT_BUFFER: usize = 64;

pub struct NavigationTask {
    pub navigator: Navigator,
    pub pose: watch::Receiver<Arc<PoseSnapshot>>,
    pub sonar: watch::Receiver<SonarRing>,
    pub commands: mpsc::Sender<MotionCommand>,
    pub requests: mpsc::Receiver<NavRequest>,
    pub status: watch::Sender<NavStatus>,
    pub events: broadcast::Sender<NavEvent>,
    pub clock: Clock,
}

/// The command as the robot task takes it: mm/s and deg/s.
fn motion(command: VelocityCommand) -> MotionCommand {
    MotionCommand::Velocity {
        mm_s: command.speed_mps * 1000.0,
        deg_s: command.turn_rate_rad_s.to_degrees(),
    }
}

impl NavigationTask {
    /// A task for `navigator` and the handle that reaches it.
    pub fn new(
        navigator: Navigator,
        pose: watch::Receiver<Arc<PoseSnapshot>>,
        sonar: watch::Receiver<SonarRing>,
        commands: mpsc::Sender<MotionCommand>,
        clock: Clock,
    ) -> (Self, NavHandle) {
        let (requests_tx, requests) = mpsc::channel(16);
        let (status, status_rx) = watch::channel(navigator.status());
        let (events, _) = broadcast::channel(EVENT_BUFFER);
        let handle = NavHandle {
            requests: requests_tx,
            status: status_rx,
            events: events.clone(),
            default_tolerance_m: navigator.config().default_tolerance_m,
        };
        let task = NavigationTask {
            navigator,
            pose,
            sonar,
            commands,
            requests,
            status,
            events,
            clock,
        };
        (task, handle)
    }

    pub async fn run(mut self, cancel: CancellationToken) {
        let mut tick = tokio::time::interval(PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut lease: Option<oneshot::Receiver<()>> = None;
        let mut sonar_seen = self.sonar.borrow().sip;
        // Whether the robot may be moving on our commands and has not been sent a Stop since.
        let mut commanding = false;
        let mut requests_open = true;
        loop {
            tokio::select! {
                biased;
                _ = cancel.cancelled() => break,
                request = self.requests.recv(), if requests_open => match request {
                    Some(request) => self.handle(request, &mut lease),
                    None => requests_open = false,
                },
                _ = tick.tick() => {
                    let t = self.clock.now();
                    if lease.as_mut().is_some_and(|l| matches!(l.try_recv(), Err(oneshot::error::TryRecvError::Closed))) {
                        tracing::info!("navigation: the client that started the route disconnected; stopping");
                        self.navigator.cancel(t, AbortReason::ClientGone);
                        lease = None;
                    }
                    let (command, status) = self.step(t, &mut sonar_seen);
                    let driving = matches!(status.state, NavState::Driving);
                    if driving || command != VelocityCommand::STOP {
                        commanding = true;
                        self.send(motion(command)).await;
                    } else if commanding {
                        commanding = false;
                        lease = None;
                        self.send(MotionCommand::Stop).await;
                    }
                    self.publish(status);
                }
            }
        }
    }

    /// One navigator update on the newest pose and the sonar readings after SIP `sonar_seen`; publishes its
    /// events and returns the command and the status after it.
    fn step(&mut self, t: f64, sonar_seen: &mut u64) -> (VelocityCommand, NavStatus) {
        let snapshot = self.pose.borrow().clone();
        let sonar: Vec<_> = {
            let ring = self.sonar.borrow();
            let new = ring.since(*sonar_seen).collect();
            *sonar_seen = ring.sip;
            new
        };
        let output = self.navigator.update(&NavInput {
            t,
            pose: &snapshot.pose,
            datum: snapshot.datum,
            sonar: &sonar,
        });
        for event in output.events {
            tracing::info!(event = %serde_json::to_string(&event).unwrap_or_default(), "navigation");
            // No watcher is not an error.
            let _ = self.events.send(event);
        }
        (output.command, self.navigator.status())
    }

    fn handle(&mut self, request: NavRequest, lease: &mut Option<oneshot::Receiver<()>>) {
        match request {
            NavRequest::Start {
                route,
                lease: new_lease,
                reply,
            } => {
                let result = self.navigator.start(route);
                if result.is_ok() {
                    *lease = new_lease;
                    self.publish(self.navigator.status());
                }
                let _ = reply.send(result);
            }
            NavRequest::Stop { reply } => {
                self.navigator.stop(self.clock.now());
                self.publish(self.navigator.status());
                *lease = None;
                let _ = reply.send(());
            }
        }
    }

    /// Publishes `status` if it differs from the last one, so NAV watchers hear of changes only.
    fn publish(&self, status: NavStatus) {
        self.status.send_if_modified(|current| {
            let changed = *current != status;
            if changed {
                *current = status;
            }
            changed
        });
    }

    async fn send(&self, command: MotionCommand) {
        // The robot task only goes away at shutdown, which stops the robot itself.
        let _ = self.commands.send(command).await;
    }
}

#[cfg(test)]
pub(crate) mod tests;
