//! What the emulated robot can run into and its sonar can see: structures (walls, buildings, parked vehicles) as
//! polygons, and people as discs walking a path. Declared in a scenario (`[[obstacles]]`, `[[people]]`), placed in
//! the local frame in metres.
//!
//! A person stands at the start of their path until their start: a world time (`start_s`), or the robot coming
//! within `start_when_robot_within_m` of them, whichever is first; then walks the path at `speed_m_s`, once, back and
//! forth, or round a loop. The trigger makes "a person steps into the robot's path" happen in front of the robot
//! however long a commanded robot took to get there.

use serde::{Deserialize, Serialize};

/// A point or vector of the local frame, metres.
pub type Point = [f64; 2];

/// What a structure is; the world treats all alike, the kind says what it stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StructureKind {
    #[default]
    Wall,
    Building,
    Vehicle,
}

/// A fixed obstacle: the `[[obstacles]]` tables of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Structure {
    /// Names it in collision reports.
    pub label: String,
    #[serde(default)]
    pub kind: StructureKind,
    /// Vertices (x, y) in metres, in order; the polygon closes itself.
    pub polygon: Vec<Point>,
}

/// How a person walks their path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Walk {
    /// To the end of the path, then stands there.
    #[default]
    Once,
    /// To the end and back, again and again.
    BackAndForth,
    /// Round the path as a closed loop.
    Loop,
}

/// A person: the `[[people]]` tables of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Person {
    pub label: String,
    /// Radius of the disc the person occupies, metres.
    #[serde(default = "default_person_radius")]
    pub radius_m: f64,
    /// Walking speed, m/s.
    #[serde(default = "default_walking_speed")]
    pub speed_m_s: f64,
    /// Waypoints of the walk, metres; the person stands at the first until the start.
    pub path: Vec<Point>,
    /// World time at which the walk starts, seconds (absent: only the trigger starts it, or at once without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_s: Option<f64>,
    /// The walk starts when the robot's centre comes within this distance of the person, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_when_robot_within_m: Option<f64>,
    #[serde(default)]
    pub walk: Walk,
}

fn default_person_radius() -> f64 {
    0.25
}

fn default_walking_speed() -> f64 {
    1.2
}

impl Person {
    /// Where the person is `walked_s` seconds after starting.
    pub fn position_after(&self, walked_s: f64) -> Point {
        let mut points = self.path.clone();
        if self.walk == Walk::Loop {
            points.push(self.path[0]);
        }
        let length: f64 = points.windows(2).map(|w| distance(w[0], w[1])).sum();
        if length <= 0.0 || walked_s <= 0.0 {
            return self.path[0];
        }
        let mut s = self.speed_m_s * walked_s;
        match self.walk {
            Walk::Once => s = s.min(length),
            Walk::Loop => s = s.rem_euclid(length),
            Walk::BackAndForth => {
                s = s.rem_euclid(2.0 * length);
                if s > length {
                    s = 2.0 * length - s;
                }
            }
        }
        for w in points.windows(2) {
            let d = distance(w[0], w[1]);
            if s <= d {
                let f = if d > 0.0 { s / d } else { 0.0 };
                return [w[0][0] + f * (w[1][0] - w[0][0]), w[0][1] + f * (w[1][1] - w[0][1])];
            }
            s -= d;
        }
        *points.last().unwrap_or(&self.path[0])
    }
}

/// The robot's body seen from above: a rectangle centred on the centre of rotation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Footprint {
    /// Along the direction of travel, metres.
    pub length_m: f64,
    /// Across it, metres.
    pub width_m: f64,
}

impl Default for Footprint {
    /// The Pioneer 1 AT's body, 50 cm long and 49 cm wide over the wheels.
    fn default() -> Self {
        Footprint {
            length_m: 0.50,
            width_m: 0.49,
        }
    }
}

impl Footprint {
    /// The four corners in the local frame for the robot at (x, y) with the paper's theta (forward is
    /// (-sin theta, cos theta)), in order round the rectangle.
    pub fn corners(&self, x: f64, y: f64, theta: f64) -> [Point; 4] {
        let (s, c) = theta.sin_cos();
        let forward = [-s * self.length_m / 2.0, c * self.length_m / 2.0];
        let left = [-c * self.width_m / 2.0, -s * self.width_m / 2.0];
        let at = |f: f64, l: f64| [x + f * forward[0] + l * left[0], y + f * forward[1] + l * left[1]];
        [at(1.0, 1.0), at(1.0, -1.0), at(-1.0, -1.0), at(-1.0, 1.0)]
    }
}

/// Something hit by a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Distance from the ray's origin, metres.
    pub range: f64,
    /// Angle between the ray and the surface normal at the hit, radians (0 = head on, pi/2 = grazing).
    pub incidence: f64,
}

/// The obstacles of a world and the state of the people's walks.
#[derive(Clone, Debug, Default)]
pub struct ObstacleField {
    structures: Vec<Structure>,
    people: Vec<Person>,
    /// When each person started walking, world seconds.
    started: Vec<Option<f64>>,
}

impl ObstacleField {
    pub fn new(structures: Vec<Structure>, people: Vec<Person>) -> ObstacleField {
        let started = people
            .iter()
            .map(|p| match (p.start_s, p.start_when_robot_within_m) {
                (None, None) => Some(0.0),
                _ => None,
            })
            .collect();
        ObstacleField {
            structures,
            people,
            started,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.structures.is_empty() && self.people.is_empty()
    }

    pub fn structures(&self) -> &[Structure] {
        &self.structures
    }

    pub fn people(&self) -> &[Person] {
        &self.people
    }

    /// How many obstacles there are: structures first, then people, in [`ObstacleField::label`]'s numbering.
    pub fn len(&self) -> usize {
        self.structures.len() + self.people.len()
    }

    /// The label of obstacle `i` (structures first, then people).
    pub fn label(&self, i: usize) -> &str {
        match self.structures.get(i) {
            Some(s) => &s.label,
            None => &self.people[i - self.structures.len()].label,
        }
    }

    /// Starts the walks that are due at world time `t` with the robot's centre at `robot`.
    pub fn update(&mut self, t: f64, robot: Point) {
        for (i, p) in self.people.iter().enumerate() {
            if self.started[i].is_some() {
                continue;
            }
            let timed = p.start_s.is_some_and(|s| t >= s);
            let triggered = p
                .start_when_robot_within_m
                .is_some_and(|r| distance(robot, p.path[0]) <= r);
            if timed || triggered {
                self.started[i] = Some(t);
                tracing::info!("{} starts walking at t {t:.2} s", p.label);
            }
        }
    }

    /// Where person `i` is at world time `t` (a centre and a radius).
    pub fn person_at(&self, i: usize, t: f64) -> (Point, f64) {
        let p = &self.people[i];
        let walked = self.started[i].map_or(0.0, |s| t - s);
        (p.position_after(walked), p.radius_m)
    }

    /// Distance from the footprint's rectangle (`corners`) to obstacle `i` at time `t`, metres; 0 when they touch or
    /// overlap.
    pub fn clearance(&self, i: usize, corners: &[Point; 4], t: f64) -> f64 {
        match self.structures.get(i) {
            Some(s) => polygon_distance(corners, &s.polygon),
            None => {
                let (centre, radius) = self.person_at(i - self.structures.len(), t);
                (point_polygon_distance(centre, corners) - radius).max(0.0)
            }
        }
    }

    /// The nearest surface a ray from `origin` along the unit vector `dir` meets within `max_range`, at time `t`.
    pub fn cast(&self, origin: Point, dir: Point, max_range: f64, t: f64) -> Option<RayHit> {
        let mut best: Option<RayHit> = None;
        let mut keep = |hit: Option<RayHit>| {
            if let Some(h) = hit {
                if h.range <= max_range && best.is_none_or(|b| h.range < b.range) {
                    best = Some(h);
                }
            }
        };
        for s in &self.structures {
            let n = s.polygon.len();
            for k in 0..n {
                keep(ray_segment(origin, dir, s.polygon[k], s.polygon[(k + 1) % n]));
            }
        }
        for i in 0..self.people.len() {
            let (centre, radius) = self.person_at(i, t);
            keep(ray_disc(origin, dir, centre, radius));
        }
        best
    }
}

pub fn distance(a: Point, b: Point) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross(a: Point, b: Point) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn dot(a: Point, b: Point) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Whether a point lies inside a polygon (even-odd rule).
pub fn contains(polygon: &[Point], p: Point) -> bool {
    let n = polygon.len();
    let mut inside = false;
    for i in 0..n {
        let [xi, yi] = polygon[i];
        let [xj, yj] = polygon[(i + n - 1) % n];
        if (yi > p[1]) != (yj > p[1]) && p[0] < (xj - xi) * (p[1] - yi) / (yj - yi) + xi {
            inside = !inside;
        }
    }
    inside
}

fn point_segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let f = if len2 > 0.0 {
        (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    distance(p, [a[0] + f * ab[0], a[1] + f * ab[1]])
}

/// Distance from a point to a polygon's area, metres (0 inside).
pub fn point_polygon_distance(p: Point, polygon: &[Point]) -> f64 {
    if contains(polygon, p) {
        return 0.0;
    }
    let n = polygon.len();
    (0..n)
        .map(|k| point_segment_distance(p, polygon[k], polygon[(k + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

fn segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool {
    let d1 = cross(sub(b, a), sub(c, a));
    let d2 = cross(sub(b, a), sub(d, a));
    let d3 = cross(sub(d, c), sub(a, c));
    let d4 = cross(sub(d, c), sub(b, c));
    (d1 * d2 <= 0.0) && (d3 * d4 <= 0.0) && !(d1 == 0.0 && d2 == 0.0)
}

/// Distance between two polygons' areas, metres (0 when they overlap or touch).
pub fn polygon_distance(a: &[Point], b: &[Point]) -> f64 {
    let (na, nb) = (a.len(), b.len());
    for i in 0..na {
        for j in 0..nb {
            if segments_cross(a[i], a[(i + 1) % na], b[j], b[(j + 1) % nb]) {
                return 0.0;
            }
        }
    }
    if contains(b, a[0]) || contains(a, b[0]) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for &p in a {
        best = best.min(point_polygon_distance(p, b));
    }
    for &p in b {
        best = best.min(point_polygon_distance(p, a));
    }
    best
}

fn ray_segment(origin: Point, dir: Point, a: Point, b: Point) -> Option<RayHit> {
    let edge = sub(b, a);
    let denom = cross(dir, edge);
    if denom.abs() < 1e-12 {
        return None;
    }
    let to_a = sub(a, origin);
    let t = cross(to_a, edge) / denom;
    let u = cross(to_a, dir) / denom;
    if t < 0.0 || !(0.0..=1.0).contains(&u) {
        return None;
    }
    let len = dot(edge, edge).sqrt();
    // |sin| of the angle between the ray and the edge is the |cos| of the angle to the normal.
    let cos_incidence = (denom / len).abs().min(1.0);
    Some(RayHit {
        range: t,
        incidence: cos_incidence.acos(),
    })
}

fn ray_disc(origin: Point, dir: Point, centre: Point, radius: f64) -> Option<RayHit> {
    let oc = sub(origin, centre);
    let b = dot(oc, dir);
    let c = dot(oc, oc) - radius * radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    if t < 0.0 {
        return None;
    }
    let hit = [origin[0] + t * dir[0], origin[1] + t * dir[1]];
    let normal = sub(hit, centre);
    let cos_incidence = (-dot(normal, dir) / radius.max(1e-12)).clamp(0.0, 1.0);
    Some(RayHit {
        range: t,
        incidence: cos_incidence.acos(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, side: f64) -> Vec<Point> {
        vec![[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]
    }

    #[test]
    fn footprint_corners_follow_the_heading() {
        let f = Footprint::default();
        // Facing +y: the front corners are at y = +0.25, left is -x.
        let c = f.corners(0.0, 0.0, 0.0);
        assert!(
            (c[0][0] + 0.245).abs() < 1e-12 && (c[0][1] - 0.25).abs() < 1e-12,
            "{c:?}"
        );
        // Turned 90 degrees CCW: facing -x.
        let c = f.corners(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        assert!(
            (c[0][0] - 0.75).abs() < 1e-12 && (c[0][1] - 1.755).abs() < 1e-12,
            "{c:?}"
        );
    }

    #[test]
    fn clearances_of_structures_and_people() {
        let wall = Structure {
            label: "wall".into(),
            kind: StructureKind::Wall,
            polygon: vec![[-5.0, 3.0], [5.0, 3.0], [5.0, 3.2], [-5.0, 3.2]],
        };
        let person = Person {
            label: "walker".into(),
            radius_m: 0.25,
            speed_m_s: 1.0,
            path: vec![[-3.0, 1.0], [3.0, 1.0]],
            start_s: Some(10.0),
            start_when_robot_within_m: None,
            walk: Walk::Once,
        };
        let mut field = ObstacleField::new(vec![wall], vec![person]);
        let body = Footprint::default().corners(0.0, 0.0, 0.0);
        assert!((field.clearance(0, &body, 0.0) - 2.75).abs() < 1e-12);
        // The person waits at (-3, 1) until t = 10, then walks +x at 1 m/s: at t = 13 they are at (0, 1), over
        // the robot's front edge (y = 0.25) by 0.25 - (1 - 0.25) < 0: touching.
        field.update(5.0, [0.0, 0.0]);
        let far = field.clearance(1, &body, 5.0);
        assert!((far - ((3.0f64 - 0.245).hypot(0.75) - 0.25)).abs() < 1e-9, "{far}");
        field.update(10.0, [0.0, 0.0]);
        assert_eq!(field.person_at(0, 13.0).0, [0.0, 1.0]);
        assert!((field.clearance(1, &body, 13.0) - 0.5).abs() < 1e-12);
        assert_eq!(
            field.clearance(1, &Footprint::default().corners(0.0, 0.6, 0.0), 13.0),
            0.0
        );
        assert_eq!(field.person_at(0, 100.0).0, [3.0, 1.0], "stands at the end");
        assert_eq!(field.label(1), "walker");
    }

    #[test]
    fn a_triggered_walk_starts_when_the_robot_comes_near() {
        let person = Person {
            label: "p".into(),
            radius_m: 0.3,
            speed_m_s: 0.5,
            path: vec![[2.0, 10.0], [-2.0, 10.0]],
            start_s: None,
            start_when_robot_within_m: Some(5.0),
            walk: Walk::BackAndForth,
        };
        let mut field = ObstacleField::new(vec![], vec![person]);
        field.update(20.0, [0.0, 0.0]);
        assert_eq!(field.person_at(0, 20.0).0, [2.0, 10.0]);
        field.update(30.0, [0.0, 5.8]);
        assert_eq!(field.person_at(0, 34.0).0, [0.0, 10.0]);
        // Back and forth: at the far end after 8 s, back at the middle after 12 s.
        assert_eq!(field.person_at(0, 38.0).0, [-2.0, 10.0]);
        assert_eq!(field.person_at(0, 42.0).0, [0.0, 10.0]);
    }

    #[test]
    fn rays_meet_the_nearest_surface_with_its_incidence() {
        let field = ObstacleField::new(
            vec![Structure {
                label: "box".into(),
                kind: StructureKind::Building,
                polygon: square(-1.0, 4.0, 2.0),
            }],
            vec![Person {
                label: "p".into(),
                radius_m: 0.5,
                speed_m_s: 1.0,
                path: vec![[3.0, 0.0]],
                start_s: None,
                start_when_robot_within_m: None,
                walk: Walk::Once,
            }],
        );
        let head_on = field.cast([0.0, 0.0], [0.0, 1.0], 5.0, 0.0).unwrap();
        assert!((head_on.range - 4.0).abs() < 1e-12 && head_on.incidence.abs() < 1e-9);
        let d = [0.2f64.sin(), 0.2f64.cos()];
        let slanted = field.cast([0.0, 0.0], d, 5.0, 0.0).unwrap();
        assert!((slanted.range - 4.0 / 0.2f64.cos()).abs() < 1e-12);
        assert!((slanted.incidence - 0.2).abs() < 1e-9);
        assert!(
            field.cast([0.0, 0.0], [0.0, 1.0], 3.9, 0.0).is_none(),
            "beyond the range"
        );
        let person = field.cast([0.0, 0.0], [1.0, 0.0], 5.0, 0.0).unwrap();
        assert!((person.range - 2.5).abs() < 1e-12 && person.incidence.abs() < 1e-9);
        assert!(field.cast([0.0, 0.0], [0.0, -1.0], 5.0, 0.0).is_none());
    }

    #[test]
    fn polygons_touch_overlap_or_keep_their_distance() {
        let a = square(0.0, 0.0, 1.0);
        assert_eq!(polygon_distance(&a, &square(0.5, 0.5, 1.0)), 0.0);
        assert_eq!(polygon_distance(&a, &square(0.25, 0.25, 0.5)), 0.0, "inside");
        assert!((polygon_distance(&a, &square(3.0, 0.0, 1.0)) - 2.0).abs() < 1e-12);
    }
}
