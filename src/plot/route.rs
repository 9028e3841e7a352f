//! The map of a driven route (the paper's Figure 5): the world's truth and the estimate the navigator steered on,
//! the waypoints, the points where the controller switched, the structures and the people's paths, and the zones
//! where GPS is poor. Two panels on equal axes: the whole route, and the stretch around the switches enlarged, where
//! the tracks part; the key sits in a column to the right of both.

use super::legend::{self, Entry, Sample};
use super::style::{self, draw_marker, Axis, LineLook, MarkerKind, LOST, MARGIN, REGAINED, TEXT, TRUTH, WAYPOINT};
use super::style::{X_LABEL_AREA, Y_LABEL_AREA};
use super::{Figure, FONT};
use plotters::coord::Shift;
use plotters::prelude::*;

/// What a polygon of the world is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AreaKind {
    /// A building or a wall.
    Structure,
    /// A parked vehicle.
    Vehicle,
    /// No GPS solution.
    GpsOutage,
    /// A poor solution: few satellites, wandering errors.
    GpsDegraded,
    /// The receiver locks onto reflections and reports them as good.
    GpsMultipath,
}

/// A polygon of the world, metres in the truth's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Area {
    pub kind: AreaKind,
    pub label: Option<String>,
    pub polygon: Vec<(f64, f64)>,
}

/// A controller switch where the navigator reported it (its pose's position).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwitchPoint {
    pub x: f64,
    pub y: f64,
    /// To the dead-reckoning controller (else back to the GPS one).
    pub to_dead_reckoning: bool,
}

/// The route figure.
#[derive(Clone, Debug, Default)]
pub struct RouteFigure {
    pub title: String,
    /// (x, y) metres
    pub truth: Vec<(f64, f64)>,
    /// The global pose the navigator steered on, (x, y) metres.
    pub estimate: Vec<(f64, f64)>,
    /// (label, x, y)
    pub waypoints: Vec<(String, f64, f64)>,
    pub switches: Vec<SwitchPoint>,
    pub areas: Vec<Area>,
    /// Each person's path.
    pub walks: Vec<Vec<(f64, f64)>>,
    /// Where the robot touched something (truth).
    pub collisions: Vec<(f64, f64)>,
    /// Lines of figures for the key (arrivals, switch times).
    pub notes: Vec<String>,
}

const WIDTH: u32 = 1300;
const HEIGHT: u32 = 1000;
const LEGEND: u32 = 360;

const ESTIMATE: LineLook = LineLook {
    colour: BLACK,
    width: 2,
    dash: None,
};
const WALK: LineLook = LineLook {
    colour: RGBColor(200, 0, 160),
    width: 2,
    dash: Some((8, 5)),
};
const STRUCTURE: RGBColor = RGBColor(150, 150, 150);
const VEHICLE: RGBColor = RGBColor(90, 110, 150);
const OUTAGE_ZONE: RGBAColor = RGBAColor(220, 40, 40, 0.22);
const DEGRADED_ZONE: RGBAColor = RGBAColor(240, 160, 0, 0.25);
const MULTIPATH_ZONE: RGBAColor = RGBAColor(120, 60, 200, 0.22);
const COLLISION: RGBColor = RGBColor(230, 0, 0);

/// A view of the world in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Bounds {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Bounds {
    fn of(points: impl IntoIterator<Item = (f64, f64)>) -> Option<Bounds> {
        let mut b: Option<Bounds> = None;
        for (x, y) in points.into_iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
            b = Some(match b {
                None => Bounds {
                    x0: x,
                    x1: x,
                    y0: y,
                    y1: y,
                },
                Some(b) => Bounds {
                    x0: b.x0.min(x),
                    x1: b.x1.max(x),
                    y0: b.y0.min(y),
                    y1: b.y1.max(y),
                },
            });
        }
        b
    }

    fn padded(self, pad: f64) -> Bounds {
        Bounds {
            x0: self.x0 - pad,
            x1: self.x1 + pad,
            y0: self.y0 - pad,
            y1: self.y1 + pad,
        }
    }

    fn contains(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }

    /// The axes showing at least this box in a plot of `w` by `h` pixels, with equal metres per pixel.
    fn axes(&self, w: f64, h: f64) -> (Axis, Axis) {
        let (bw, bh) = ((self.x1 - self.x0).max(1.0), (self.y1 - self.y0).max(1.0));
        let per_px = (bw / w).max(bh / h);
        let (cx, cy) = (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1));
        let (hw, hh) = (0.5 * per_px * w, 0.5 * per_px * h);
        (
            Axis::new(cx - hw, cx + hw, ((w / 80.0) as usize).max(2), "x (m), east"),
            Axis::new(cy - hh, cy + hh, ((h / 80.0) as usize).max(2), "y (m), north"),
        )
    }
}

/// Where the segment from `p` to `q` crosses the vertical line at `x`.
fn lerp_x(x: f64, p: (f64, f64), q: (f64, f64)) -> (f64, f64) {
    (x, p.1 + (q.1 - p.1) * (x - p.0) / (q.0 - p.0))
}

/// Where the segment from `p` to `q` crosses the horizontal line at `y`.
fn lerp_y(y: f64, p: (f64, f64), q: (f64, f64)) -> (f64, f64) {
    (p.0 + (q.0 - p.0) * (y - p.1) / (q.1 - p.1), y)
}

/// `polygon` clipped to `b` (Sutherland-Hodgman against each side in turn): plotters draws a polygon wherever its
/// vertices are, over the tick labels too.
fn clip_polygon(polygon: &[(f64, f64)], b: &Bounds) -> Vec<(f64, f64)> {
    type Inside = fn(&Bounds, (f64, f64)) -> bool;
    type Cut = fn(&Bounds, (f64, f64), (f64, f64)) -> (f64, f64);
    let sides: [(Inside, Cut); 4] = [
        (|b, p| p.0 >= b.x0, |b, p, q| lerp_x(b.x0, p, q)),
        (|b, p| p.0 <= b.x1, |b, p, q| lerp_x(b.x1, p, q)),
        (|b, p| p.1 >= b.y0, |b, p, q| lerp_y(b.y0, p, q)),
        (|b, p| p.1 <= b.y1, |b, p, q| lerp_y(b.y1, p, q)),
    ];
    let mut out: Vec<(f64, f64)> = polygon.to_vec();
    for (inside, cut) in sides {
        let input = std::mem::take(&mut out);
        for (i, &q) in input.iter().enumerate() {
            let p = input[(i + input.len() - 1) % input.len()];
            match (inside(b, p), inside(b, q)) {
                (true, true) => out.push(q),
                (true, false) => out.push(cut(b, p, q)),
                (false, true) => {
                    out.push(cut(b, p, q));
                    out.push(q);
                }
                (false, false) => {}
            }
        }
    }
    out
}

/// The runs of `points` inside `b`, each a polyline: a track leaving the view is cut, not drawn across the labels.
fn runs_inside(points: &[(f64, f64)], b: &Bounds) -> Vec<Vec<(f64, f64)>> {
    let mut runs = vec![Vec::new()];
    for &p in points {
        if b.contains(p) {
            runs.last_mut().expect("one run at least").push(p);
        } else if !runs.last().expect("one run at least").is_empty() {
            runs.push(Vec::new());
        }
    }
    runs.retain(|r| r.len() > 1);
    runs
}

fn area_fill(kind: AreaKind) -> RGBAColor {
    match kind {
        AreaKind::Structure => STRUCTURE.to_rgba(),
        AreaKind::Vehicle => VEHICLE.to_rgba(),
        AreaKind::GpsOutage => OUTAGE_ZONE,
        AreaKind::GpsDegraded => DEGRADED_ZONE,
        AreaKind::GpsMultipath => MULTIPATH_ZONE,
    }
}

impl RouteFigure {
    /// The letters of the switch points in their order: a, b, c, ... as the paper names them.
    fn switch_letter(i: usize) -> String {
        let letter = (b'a' + (i % 26) as u8) as char;
        if i < 26 {
            letter.to_string()
        } else {
            format!("{letter}{}", i / 26)
        }
    }

    /// The whole route: the tracks, the waypoints and the structures near them.
    fn overview(&self) -> Bounds {
        let moving = self.truth.iter().chain(&self.estimate).copied();
        let marks = self.waypoints.iter().map(|w| (w.1, w.2));
        Bounds::of(moving.chain(marks))
            .unwrap_or(Bounds {
                x0: -1.0,
                x1: 1.0,
                y0: -1.0,
                y1: 1.0,
            })
            .padded(6.0)
    }

    /// Around the switch points, where dead reckoning takes over: the tracks' lateral differences are a few metres.
    fn enlarged(&self) -> Option<Bounds> {
        let b = Bounds::of(self.switches.iter().map(|s| (s.x, s.y)))?;
        Some(b.padded(6.0))
    }

    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        view: Bounds,
        heading: &str,
        labels: bool,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (w, h) = area.dim_in_pixel();
        let plot_w = w.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(10) as f64;
        let plot_h = h.saturating_sub(2 * MARGIN + X_LABEL_AREA + 24).max(10) as f64;
        let (head, body) = area.split_vertically(24);
        head.draw(&Text::new(
            heading.to_string(),
            ((MARGIN + Y_LABEL_AREA) as i32, 4),
            (FONT, 15).into_font().color(&TEXT),
        ))?;
        let (x, y) = view.axes(plot_w, plot_h);
        let shown = Bounds {
            x0: x.lo,
            x1: x.hi,
            y0: y.lo,
            y1: y.hi,
        };
        let mut chart = style::chart(&body, &x, &y)?;
        for a in &self.areas {
            let clipped = clip_polygon(&a.polygon, &shown);
            if clipped.len() >= 3 {
                chart.draw_series(std::iter::once(Polygon::new(clipped, area_fill(a.kind).filled())))?;
            }
        }
        if labels {
            for a in &self.areas {
                let Some(label) = &a.label else { continue };
                let clipped = clip_polygon(&a.polygon, &shown);
                if let Some(b) = Bounds::of(clipped) {
                    let at = chart.backend_coord(&(0.5 * (b.x0 + b.x1), 0.5 * (b.y0 + b.y1)));
                    let wide = chart.backend_coord(&(b.x1, b.y0)).0 - chart.backend_coord(&(b.x0, b.y0)).0;
                    if wide > 7 * label.len() as i32 {
                        let style = (FONT, 13)
                            .into_font()
                            .color(&WHITE)
                            .pos(plotters::style::text_anchor::Pos::new(
                                plotters::style::text_anchor::HPos::Center,
                                plotters::style::text_anchor::VPos::Center,
                            ));
                        area.draw(&Text::new(label.clone(), in_area(area, at), style))?;
                    }
                }
            }
        }
        for walk in &self.walks {
            for run in runs_inside(walk, &shown) {
                style::draw_line(&mut chart, run, WALK)?;
            }
        }
        for run in runs_inside(&self.truth, &shown) {
            style::draw_line(&mut chart, run, TRUTH)?;
        }
        for run in runs_inside(&self.estimate, &shown) {
            style::draw_line(&mut chart, run, ESTIMATE)?;
        }
        for (label, wx, wy) in &self.waypoints {
            if !shown.contains((*wx, *wy)) {
                continue;
            }
            let at = in_area(area, chart.backend_coord(&(*wx, *wy)));
            draw_marker(area, MarkerKind::Square, WAYPOINT, at)?;
            area.draw(&Text::new(
                label.clone(),
                (at.0 + 8, at.1 - 20),
                (FONT, 14).into_font().color(&WAYPOINT),
            ))?;
        }
        for (i, s) in self.switches.iter().enumerate() {
            if !shown.contains((s.x, s.y)) {
                continue;
            }
            let (kind, colour) = if s.to_dead_reckoning {
                (MarkerKind::Cross, LOST)
            } else {
                (MarkerKind::Circle, REGAINED)
            };
            let at = in_area(area, chart.backend_coord(&(s.x, s.y)));
            draw_marker(area, kind, colour, at)?;
            if labels {
                // Outbound switches to the east of the track, the return's to the west, clear of the lines.
                let dx = if s.x >= 0.0 { 10 } else { -22 };
                area.draw(&Text::new(
                    Self::switch_letter(i),
                    (at.0 + dx, at.1 - 8),
                    (FONT, 16).into_font().color(&colour),
                ))?;
            }
        }
        for &c in &self.collisions {
            if shown.contains(c) {
                let at = in_area(area, chart.backend_coord(&c));
                area.draw(&Circle::new(at, 6, COLLISION.filled()))?;
            }
        }
        Ok(())
    }

    fn legend(&self) -> Vec<Entry> {
        let mut entries = vec![
            Entry::new(Sample::Line(TRUTH), "ground truth"),
            Entry::new(Sample::Line(ESTIMATE), "estimate steered on (global pose)"),
            Entry::new(Sample::Marker(MarkerKind::Square, WAYPOINT), "waypoint"),
            Entry::new(Sample::Marker(MarkerKind::Cross, LOST), "switch to dead reckoning"),
            Entry::new(Sample::Marker(MarkerKind::Circle, REGAINED), "switch back to GPS"),
        ];
        let kinds = [
            (AreaKind::GpsOutage, "GPS outage (no solution)"),
            (AreaKind::GpsDegraded, "GPS degraded"),
            (AreaKind::GpsMultipath, "GPS multipath (reflections)"),
            (AreaKind::Structure, "building"),
            (AreaKind::Vehicle, "parked car"),
        ];
        for (kind, text) in kinds {
            if self.areas.iter().any(|a| a.kind == kind) {
                entries.push(Entry::new(Sample::Band(area_fill(kind)), text));
            }
        }
        if !self.walks.is_empty() {
            entries.push(Entry::new(Sample::Line(WALK), "pedestrian's path"));
        }
        if !self.collisions.is_empty() {
            entries.push(Entry::new(Sample::Marker(MarkerKind::Dot, COLLISION), "collision"));
        }
        entries
    }
}

/// A backend pixel (what `backend_coord` gives) in `area`'s own pixels, which its `draw` takes.
fn in_area<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, at: (i32, i32)) -> (i32, i32) {
    let base = area.get_base_pixel();
    (at.0 - base.0, at.1 - base.1)
}

/// `text` broken at spaces into lines of at most `width` characters (a longer word keeps its own line).
fn wrapped(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(line) if line.len() + 1 + word.len() <= width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

impl Figure for RouteFigure {
    fn size(&self) -> (u32, u32) {
        (WIDTH, HEIGHT)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (plots, key) = style::layout(root, &self.title, LEGEND)?;
        let overview = self.overview();
        match self.enlarged() {
            Some(enlarged) => {
                let (w, _) = plots.dim_in_pixel();
                let (left, right) = plots.split_horizontally(w * 2 / 5);
                self.draw_panel(&left, overview, "the whole route", false)?;
                self.draw_panel(&right, enlarged, "where the controller switches", true)?;
            }
            None => self.draw_panel(&plots, overview, "the whole route", true)?,
        }
        legend::draw(&key, MARGIN as i32, &self.legend())?;
        let text = (FONT, 13).into_font().color(&TEXT);
        let top = MARGIN as i32 + 24 * self.legend().len() as i32 + 16;
        // About 7 pixels a character at this size.
        let width = (LEGEND as usize - 16) / 7;
        let lines = self.notes.iter().flat_map(|n| wrapped(n, width));
        for (i, line) in lines.enumerate() {
            key.draw(&Text::new(line, (8, top + 19 * i as i32), text.clone()))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygons_are_clipped_to_the_view() {
        let view = Bounds {
            x0: 0.0,
            x1: 10.0,
            y0: 0.0,
            y1: 10.0,
        };
        let square = [(-5.0, 2.0), (5.0, 2.0), (5.0, 8.0), (-5.0, 8.0)];
        let clipped = clip_polygon(&square, &view);
        let b = Bounds::of(clipped.iter().copied()).unwrap();
        assert_eq!((b.x0, b.x1, b.y0, b.y1), (0.0, 5.0, 2.0, 8.0));
        assert!(clip_polygon(&[(20.0, 20.0), (30.0, 20.0), (30.0, 30.0)], &view).is_empty());
    }

    #[test]
    fn notes_are_wrapped_at_spaces() {
        assert_eq!(
            wrapped("aborted: position uncertainty 3.00 m", 20),
            ["aborted: position", "uncertainty 3.00 m"]
        );
    }

    #[test]
    fn tracks_are_cut_where_they_leave_the_view() {
        let view = Bounds {
            x0: 0.0,
            x1: 10.0,
            y0: 0.0,
            y1: 10.0,
        };
        let track: Vec<(f64, f64)> = (0..30).map(|i| (5.0, i as f64 - 10.0)).collect();
        let runs = runs_inside(&track, &view);
        assert_eq!(runs.len(), 1);
        assert_eq!((runs[0][0], *runs[0].last().unwrap()), ((5.0, 0.0), (5.0, 10.0)));
    }

    #[test]
    fn the_axes_have_equal_metres_per_pixel() {
        let view = Bounds {
            x0: -5.0,
            x1: 5.0,
            y0: 0.0,
            y1: 100.0,
        };
        let (x, y) = view.axes(300.0, 900.0);
        let (mx, my) = ((x.hi - x.lo) / 300.0, (y.hi - y.lo) / 900.0);
        assert!((mx - my).abs() < 1e-12, "{mx} {my}");
        assert!(x.lo <= -5.0 && x.hi >= 5.0 && y.lo <= 0.0 && y.hi >= 100.0);
    }

    #[test]
    fn writes_a_png_with_the_switch_letters() {
        let figure = RouteFigure {
            title: "route".into(),
            truth: (0..100).map(|i| (0.0, i as f64)).collect(),
            estimate: (0..100).map(|i| (0.02 * i as f64, i as f64)).collect(),
            waypoints: vec![("A".into(), 0.0, 0.0), ("B".into(), 0.0, 99.0)],
            switches: vec![
                SwitchPoint {
                    x: 0.5,
                    y: 40.0,
                    to_dead_reckoning: true,
                },
                SwitchPoint {
                    x: 1.0,
                    y: 70.0,
                    to_dead_reckoning: false,
                },
            ],
            areas: vec![Area {
                kind: AreaKind::GpsOutage,
                label: Some("outage".into()),
                polygon: vec![(-6.0, 46.0), (6.0, 46.0), (6.0, 64.0), (-6.0, 64.0)],
            }],
            walks: vec![vec![(-6.0, 90.0), (8.0, 90.0)]],
            collisions: Vec::new(),
            notes: vec!["arrivals 0.5 m".into()],
        };
        let dir = std::env::temp_dir().join(format!("locd-route-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let svg = dir.join("route.svg");
        super::super::save(&figure, &svg).unwrap();
        super::super::save(&figure, &dir.join("route.png")).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        let texts: Vec<&str> = text
            .split('>')
            .filter_map(|s| s.split('<').next())
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .collect();
        for wanted in [
            "a",
            "b",
            "A",
            "B",
            "switch to dead reckoning",
            "GPS outage (no solution)",
        ] {
            assert!(texts.contains(&wanted), "{wanted} in {texts:?}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
