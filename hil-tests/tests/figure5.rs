//! The figure5 scenario's world and its route file: the route's two representations agree through the scenario's
//! datum, the GPS shadows fall where the route says, the obstacles stand where the navigation tests need them, and
//! the robot moves only when commanded.

use hil_tests::geo_frame::GpsZoneKind;
use hil_tests::geodesy_ref::local_to_geodetic;
use hil_tests::motor_control::DriveCommand;
use hil_tests::obstacles::{distance, polygon_distance, Footprint, Point};
use hil_tests::scenario::Scenario;
use hil_tests::world::{RobotSettings, World};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RouteFile {
    waypoint: Vec<Waypoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Waypoint {
    label: String,
    lat: f64,
    lon: f64,
    x: f64,
    y: f64,
    tolerance_m: f64,
}

fn route() -> Vec<Waypoint> {
    let text = include_str!("../scenarios/figure5-route.toml");
    toml::from_str::<RouteFile>(text).expect("figure5-route.toml").waypoint
}

#[test]
fn the_route_goes_a_to_b_to_a_in_two_representations_that_agree() {
    let scenario = Scenario::load("figure5").unwrap();
    assert!(scenario.trajectory.is_none(), "the robot moves only when commanded");
    let route = route();
    let labels: Vec<&str> = route.iter().map(|w| w.label.as_str()).collect();
    assert_eq!(labels, ["A", "a1", "a2", "B", "b1", "b2", "A"]);
    for w in &route {
        let (lat, lon, _) = local_to_geodetic(&scenario.datum, w.x, w.y, 0.0);
        // 1e-8 degrees is about a millimetre.
        assert!(
            (lat - w.lat).abs() < 1e-8 && (lon - w.lon).abs() < 1e-8,
            "{}: file {} {}, datum gives {lat:.9} {lon:.9}",
            w.label,
            w.lat,
            w.lon
        );
        assert!(w.tolerance_m > 0.0 && w.tolerance_m <= 2.5, "{w:?}");
    }
    let a = [route[0].x, route[0].y];
    let b = [route[3].x, route[3].y];
    assert!(distance(a, b) >= 100.0, "A to B is {} m", distance(a, b));
    let building = |label: &str| {
        scenario
            .obstacles
            .iter()
            .find(|o| o.label == label)
            .unwrap_or_else(|| panic!("{label}"))
            .polygon
            .clone()
    };
    let between = polygon_distance(&building("building A"), &building("building B"));
    assert!(between >= 100.0, "buildings {between} m apart");
}

/// The local points every 10 cm along the legs of the route.
fn along(from: &Waypoint, to: &Waypoint) -> Vec<Point> {
    let n = (distance([from.x, from.y], [to.x, to.y]) / 0.1).ceil() as usize;
    (0..=n)
        .map(|k| {
            let f = k as f64 / n as f64;
            [from.x + f * (to.x - from.x), from.y + f * (to.y - from.y)]
        })
        .collect()
}

#[test]
fn gps_is_lost_from_a_to_b_out_and_c_to_d_back_and_the_car_blocks_the_way_out() {
    let scenario = Scenario::load("figure5").unwrap();
    let route = route();
    for (leg, (from, to)) in route.iter().zip(&route[1..]).enumerate() {
        let points = along(from, to);
        let outage: Vec<&Point> = points
            .iter()
            .filter(|p| scenario.gps_zone_at(p[0], p[1]) == Some(GpsZoneKind::Outage))
            .collect();
        match (from.label.as_str(), to.label.as_str()) {
            // a (3, 46) to b (3, 64) and c (-3, 64) to d (-3, 46): 18 m without a fix, one shadow per way.
            ("a1", "a2") | ("b1", "b2") => {
                let ys: Vec<f64> = outage.iter().map(|p| p[1]).collect();
                let (lo, hi) = (
                    ys.iter().copied().fold(f64::MAX, f64::min),
                    ys.iter().copied().fold(0.0, f64::max),
                );
                assert!(
                    (lo - 46.0).abs() <= 0.15 && (hi - 64.0).abs() <= 0.15,
                    "leg {leg}: {lo}..{hi}"
                );
                // Degraded fixes at both mouths of the corridor.
                for y in [43.0, 67.0] {
                    assert_eq!(scenario.gps_zone_at(from.x, y), Some(GpsZoneKind::Degraded));
                }
            }
            _ => assert!(outage.is_empty(), "leg {leg} has no shadow"),
        }
        // The robot's body along the leg: only the way out's first leg meets an obstacle (the parked car).
        let body = Footprint::default();
        let heading = -(to.x - from.x).atan2(to.y - from.y);
        let field = scenario.obstacle_field();
        let hits: Vec<&str> = (0..field.len())
            .filter(|&i| {
                points
                    .iter()
                    .any(|p| field.clearance(i, &body.corners(p[0], p[1], heading), 0.0) == 0.0)
            })
            .map(|i| field.label(i))
            .collect();
        if leg == 0 {
            assert_eq!(hits, ["parked car"]);
        } else {
            // The crossing pedestrian stands 7 m off the a2 -> B leg before the walk.
            assert!(hits.is_empty(), "leg {leg} runs into {hits:?}");
        }
    }
    // The corridor's walls are 3 m from each lane: within the sonar's 5 m.
    for w in &route[1..3] {
        assert_eq!(w.x, 3.0);
    }
}

#[test]
fn the_robot_stays_put_until_commanded_and_driving_north_hits_only_building_b() {
    let scenario = Scenario::load("figure5").unwrap();
    // An ideal robot, so it keeps to x = 0 exactly.
    let mut world = World::commanded(RobotSettings::default(), scenario.seed);
    world.set_obstacles(scenario.obstacle_field());
    world.advance_to(60.0, 0.001);
    assert_eq!(world.truth().distance, 0.0, "no command, no motion");
    assert_eq!(
        world.obstacles().person_at(0, 60.0).0,
        [-6.0, 100.0],
        "the pedestrian waits"
    );
    assert_eq!(world.stats().collisions, 0);
    assert!(
        (world.stats().min_clearance_m.unwrap() - 1.75).abs() < 1e-9,
        "2 m from building A's wall"
    );

    world.command(DriveCommand::Enable(true));
    world.command(DriveCommand::Vel(500.0));
    let mut started_at = None;
    while world.time() < 320.0 {
        world.advance_to(world.time() + 0.1, 0.001);
        let t = world.time();
        if started_at.is_none() && world.obstacles().person_at(0, t).0 != [-6.0, 100.0] {
            started_at = Some(world.truth().y);
        }
    }
    // The walk starts when the robot is 9 m from the pedestrian: at y = 100 - sqrt(81 - 36).
    let y0 = started_at.expect("the pedestrian walked");
    assert!(
        (y0 - (100.0 - 45f64.sqrt())).abs() < 0.06,
        "walk started with the robot at y = {y0}"
    );
    let stats = world.stats();
    assert_eq!(stats.collisions, 1, "{stats:?}");
    assert_eq!(stats.collision_log[0].obstacle, "building B");
    assert!((stats.collision_log[0].y - 121.75).abs() < 0.01, "{stats:?}");
    // Without avoidance the pedestrian passes 4.4 m ahead of the robot's front edge.
    let person = stats.min_person_clearance_m.unwrap();
    assert!(person > 1.0, "pedestrian clearance {person} m");
}
