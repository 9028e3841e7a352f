//! The navigation task in real time against a published pose that stands still: what it sends the robot when a
//! route starts, is stopped, and loses its client.

use super::*;
use crate::geodesy::{Datum, Geodetic};
use crate::navigation::{LocalPoint, NavState, NavigationConfig, RouteError, Waypoint};
use crate::pose::Pose;
use std::collections::BTreeMap;

struct Rig {
    handle: NavHandle,
    commands: mpsc::Receiver<MotionCommand>,
    cancel: CancellationToken,
}

/// Re-publishes a certain pose at the origin of a datum, facing +y, fresh every 50 ms until `cancel`.
pub(crate) fn keep_pose_fresh(pose: watch::Sender<Arc<PoseSnapshot>>, cancel: CancellationToken, clock: Clock) {
    tokio::spawn(async move {
        let mut seq = 0;
        while !cancel.is_cancelled() {
            seq += 1;
            let p = Pose {
                t: clock.now(),
                ..Pose::default()
            };
            let mut snapshot = PoseSnapshot::new(seq, p, BTreeMap::new(), None, None);
            snapshot.datum = Some(Datum {
                origin: Geodetic {
                    lat: 34.0,
                    lon: -118.0,
                    height: 60.0,
                },
                y_axis_bearing_deg: 0.0,
            });
            pose.send_replace(Arc::new(snapshot));
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
}

/// A task on a fresh pose ([`keep_pose_fresh`]).
fn start() -> Rig {
    let clock = Clock::new();
    let (pose_tx, pose) = watch::channel(Arc::new(PoseSnapshot::initial(BTreeMap::new())));
    let (_, sonar) = watch::channel(SonarRing::default());
    let (commands_tx, commands) = mpsc::channel(64);
    let (task, handle) = NavigationTask::new(
        Navigator::new(NavigationConfig::default()),
        pose,
        sonar,
        commands_tx,
        clock,
    );
    let cancel = CancellationToken::new();
    tokio::spawn(task.run(cancel.clone()));
    keep_pose_fresh(pose_tx, cancel.clone(), clock);
    Rig {
        handle,
        commands,
        cancel,
    }
}

fn ahead(y: f64) -> Vec<Waypoint> {
    vec![Waypoint {
        label: "ahead".into(),
        geodetic: None,
        local: Some(LocalPoint { x: 0.0, y }),
        tolerance_m: 0.5,
    }]
}

async fn start_route(rig: &Rig, route: Vec<Waypoint>, lease: Option<oneshot::Receiver<()>>) -> Result<(), RouteError> {
    let (reply, answer) = oneshot::channel();
    rig.handle
        .requests
        .send(NavRequest::Start { route, lease, reply })
        .await
        .unwrap();
    answer.await.unwrap()
}

/// Commands received over `d`.
async fn collect(rig: &mut Rig, d: Duration) -> Vec<MotionCommand> {
    let mut got = Vec::new();
    let _ = tokio::time::timeout(d, async {
        while let Some(c) = rig.commands.recv().await {
            got.push(c);
        }
    })
    .await;
    got
}

fn speed(c: &MotionCommand) -> f64 {
    match *c {
        MotionCommand::Velocity { mm_s, .. } => mm_s,
        _ => 0.0,
    }
}

#[tokio::test]
async fn idle_sends_nothing_a_route_drives_and_stop_ends_in_one_stop() {
    let mut rig = start();
    assert!(
        collect(&mut rig, Duration::from_millis(350)).await.is_empty(),
        "idle: no commands"
    );
    let started = tokio::time::Instant::now();
    start_route(&rig, ahead(10.0), None).await.unwrap();
    let driving = collect(&mut rig, Duration::from_millis(1050)).await;
    let elapsed = started.elapsed().as_secs_f64();
    assert!(
        (9..=12).contains(&driving.len()),
        "10 Hz: {} commands in 1 s",
        driving.len()
    );
    // Accelerating at 0.3 m/s^2 from rest, straight ahead.
    let speeds: Vec<f64> = driving.iter().map(speed).collect();
    assert!(speeds.windows(2).all(|w| w[1] >= w[0]), "{speeds:?}");
    let last = speeds.last().copied().unwrap();
    assert!(
        // The first update's step covers the period since the idle update before the start.
        last > 200.0 && last <= 300.0 * (elapsed + PERIOD.as_secs_f64()) + 1e-6,
        "after {elapsed:.3} s: {last} mm/s"
    );
    assert_eq!(rig.handle.status.borrow().state, NavState::Driving);

    let (reply, done) = oneshot::channel();
    rig.handle.requests.send(NavRequest::Stop { reply }).await.unwrap();
    done.await.unwrap();
    let stopping = collect(&mut rig, Duration::from_millis(800)).await;
    assert_eq!(stopping.last(), Some(&MotionCommand::Stop), "{stopping:?}");
    assert_eq!(stopping.iter().filter(|c| **c == MotionCommand::Stop).count(), 1);
    // Decelerating at 0.8 m/s^2 takes under 0.5 s from 0.3 m/s.
    assert!(stopping.len() <= 6, "{stopping:?}");
    assert!(matches!(
        rig.handle.status.borrow().state,
        NavState::Aborted {
            reason: AbortReason::Stopped,
            ..
        }
    ));
    assert!(
        collect(&mut rig, Duration::from_millis(300)).await.is_empty(),
        "nothing after the stop"
    );
    rig.cancel.cancel();
}

#[tokio::test]
async fn a_route_aborts_when_its_client_goes_and_a_detached_one_does_not() {
    let mut rig = start();
    let mut events = rig.handle.events.subscribe();
    let (lease, held) = oneshot::channel::<()>();
    start_route(&rig, ahead(10.0), Some(held)).await.unwrap();
    assert!(collect(&mut rig, Duration::from_millis(300))
        .await
        .iter()
        .any(|c| speed(c) > 0.0));
    drop(lease);
    let after = collect(&mut rig, Duration::from_millis(800)).await;
    assert_eq!(after.last(), Some(&MotionCommand::Stop), "{after:?}");
    let event = events.recv().await.unwrap();
    assert!(
        matches!(
            event,
            NavEvent::Aborted {
                reason: AbortReason::ClientGone,
                ..
            }
        ),
        "{event:?}"
    );

    start_route(&rig, ahead(10.0), None).await.unwrap();
    let detached = collect(&mut rig, Duration::from_millis(600)).await;
    assert!(detached.iter().all(|c| *c != MotionCommand::Stop) && detached.len() >= 5);
    assert_eq!(rig.handle.status.borrow().state, NavState::Driving);
    rig.cancel.cancel();
}

#[tokio::test]
async fn a_bad_route_is_refused_and_the_robot_not_commanded() {
    let mut rig = start();
    assert_eq!(start_route(&rig, Vec::new(), None).await, Err(RouteError::Empty));
    assert!(collect(&mut rig, Duration::from_millis(300)).await.is_empty());
    rig.cancel.cancel();
}
