//! Answering the navigation requests: `?NAV;` for anyone, and the motion requests (`GOTO`, `ROUTE`, `STOP`) for
//! authorised Unix-socket peers only, each accepted or refused one logged with the peer's uid and pid.

use super::control::{Authoriser, Peer};
use crate::navigation::{NavEvent, NavStatus, RouteError, Waypoint};
use crate::protocol::nav::{NavReply, WaypointRequest};
use crate::protocol::reply::{MarkReport, Reply};
use crate::protocol::request::Request;
use bytes::Bytes;
use std::time::Duration;
use tokio::sync::{broadcast, mpsc, oneshot, watch};

/// Held by the client that started a route; dropping it (the connection ends) aborts the route.
pub type RouteLease = oneshot::Sender<()>;

/// What the server asks of the navigation task. Authorisation is the server's: a request here is allowed.
#[derive(Debug)]
pub enum NavRequest {
    /// Drive `route` from its first waypoint, replacing any route in progress. With a `lease` the route runs only
    /// while its sender lives; without one it is detached.
    Start {
        route: Vec<Waypoint>,
        lease: Option<oneshot::Receiver<()>>,
        reply: oneshot::Sender<Result<(), RouteError>>,
    },
    /// Stop the route in progress; the reply comes once the navigator has taken it.
    Stop { reply: oneshot::Sender<()> },
}

/// The channels the rest of the daemon uses to reach the navigation task.
#[derive(Clone, Debug)]
pub struct NavHandle {
    pub requests: mpsc::Sender<NavRequest>,
    pub status: watch::Receiver<NavStatus>,
    pub events: broadcast::Sender<NavEvent>,
    /// The tolerance of a waypoint requested without one.
    pub default_tolerance_m: f64,
}

/// How long a motion request may wait for the navigation task.
const NAV_TIMEOUT: Duration = Duration::from_secs(2);

/// What a connection keeps for its navigation requests.
#[derive(Default)]
pub(super) struct NavSession {
    /// The client's Unix-socket credentials; none on TCP.
    pub peer: Option<Peer>,
    /// Held while a route this client started without `detached` runs; dropped with the connection.
    pub lease: Option<RouteLease>,
}

fn status_line(nav: &NavHandle) -> Bytes {
    Reply::Nav(NavReply {
        status: nav.status.borrow().clone(),
    })
    .to_line()
}

/// The waypoints of a motion request that name a mark, which the caller resolves through the landmark store.
pub(super) fn names_a_mark(request: &Request) -> bool {
    let waypoints = match request {
        Request::Goto(goto) => std::slice::from_ref(&goto.waypoint),
        Request::Route(route) => &route.waypoints[..],
        _ => &[],
    };
    waypoints.iter().any(|w| w.mark.is_some())
}

/// The answer to a navigation request (`Nav`, `Goto`, `Route` or `Stop`), with the stored `marks` when the request
/// [`names_a_mark`].
pub(super) async fn answer(
    request: Request,
    nav: Option<&NavHandle>,
    authoriser: &Authoriser,
    session: &mut NavSession,
    marks: &[MarkReport],
) -> Bytes {
    let Some(nav) = nav else {
        return Reply::error("navigation is not configured ([navigation] and [robot])").to_line();
    };
    if request.is_motion() {
        let (uid, pid) = (
            session.peer.as_ref().map(|p| p.uid),
            session.peer.as_ref().and_then(|p| p.pid),
        );
        let what = match &request {
            Request::Goto(_) => "GOTO",
            Request::Route(_) => "ROUTE",
            _ => "STOP",
        };
        if let Err(refused) = authoriser.check(session.peer.as_ref()) {
            tracing::warn!(request = what, ?uid, ?pid, "motion request refused: {refused}");
            return Reply::error(refused.to_string()).to_line();
        }
        tracing::info!(request = what, ?uid, ?pid, "motion request accepted");
    }
    let (waypoints, detached) = match request {
        Request::Nav => return status_line(nav),
        Request::Stop => {
            let (reply, done) = oneshot::channel();
            if let Err(e) = ask(nav, NavRequest::Stop { reply }, done).await {
                return Reply::error(e).to_line();
            }
            session.lease = None;
            return status_line(nav);
        }
        Request::Goto(goto) => (vec![goto.waypoint], goto.detached),
        Request::Route(route) => (route.waypoints, route.detached),
        _ => return Reply::error("not a navigation request").to_line(),
    };
    let route = match to_waypoints(&waypoints, nav.default_tolerance_m, marks) {
        Ok(route) => route,
        Err(e) => return Reply::error(e).to_line(),
    };
    let (lease, held) = if detached {
        (None, None)
    } else {
        let (lease, held) = oneshot::channel();
        (Some(lease), Some(held))
    };
    let (reply, answer) = oneshot::channel();
    match ask(
        nav,
        NavRequest::Start {
            route,
            lease: held,
            reply,
        },
        answer,
    )
    .await
    {
        Ok(Ok(())) => {
            session.lease = lease;
            status_line(nav)
        }
        Ok(Err(e)) => Reply::error(format!("route refused: {e}")).to_line(),
        Err(e) => Reply::error(e).to_line(),
    }
}

fn to_waypoints(
    requests: &[WaypointRequest],
    default_tolerance_m: f64,
    marks: &[MarkReport],
) -> Result<Vec<crate::navigation::Waypoint>, String> {
    requests
        .iter()
        .enumerate()
        .map(|(i, w)| w.waypoint(i, default_tolerance_m, marks).map_err(|e| e.to_string()))
        .collect()
}

async fn ask<T>(nav: &NavHandle, request: NavRequest, answer: oneshot::Receiver<T>) -> Result<T, &'static str> {
    tokio::time::timeout(NAV_TIMEOUT, nav.requests.send(request))
        .await
        .map_err(|_| "the navigation task is busy; try again")?
        .map_err(|_| "navigation has stopped")?;
    tokio::time::timeout(NAV_TIMEOUT, answer)
        .await
        .map_err(|_| "the navigation task did not answer in time")?
        .map_err(|_| "navigation has stopped")
}
