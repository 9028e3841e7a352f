//! The map of one evaluation, as the paper's Figure 4: the truth and each technique's track on equal axes, and,
//! where GPS was used, the fixes, the stretches dead-reckoned through an outage and the switch points; the
//! scenario's waypoints and the run's marks where given. The key sits in a column to the right of the data.

use super::legend::{self, Entry, Sample};
use super::style::{
    self, draw_marker, technique_look, Axis, MarkerKind, GPS_GOOD, GPS_POOR, LOST, MARGIN, MARK, OUTAGE, REGAINED,
    TITLE, TRUTH, WAYPOINT, X_LABEL_AREA, Y_LABEL_AREA,
};
use super::{Figure, FONT};
use crate::fusion::EstimatorConfig;
use crate::geodesy::{Datum, Geodetic, LocalFrame};
use crate::measurement::{GpsQuality, Measurement};
use crate::offline::eval::{Evaluation, Technique};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A GPS fix placed in the datum's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixPoint {
    pub x: f64,
    pub y: f64,
    /// the receiver called it good (it may still fail the estimator's sigma or satellite test)
    pub good: bool,
}

/// The fixes among `measurements` with a position (quality good or degraded) in the frame of `cfg`'s datum; none
/// without a datum (there is no frame to put them in that the truth shares) and none when no fix was good (GPS was
/// not used).
pub fn fixes_in_datum_frame(cfg: &EstimatorConfig, measurements: &[Measurement]) -> Vec<FixPoint> {
    let Some(d) = cfg.datum else {
        return Vec::new();
    };
    let good = |m: &Measurement| matches!(m, Measurement::Gps(f) if f.quality == GpsQuality::Good);
    if !measurements.iter().any(good) {
        return Vec::new();
    }
    let frame = LocalFrame::new(Datum {
        origin: Geodetic {
            lat: d.lat,
            lon: d.lon,
            height: d.height,
        },
        y_axis_bearing_deg: d.bearing_deg_or_north(),
    });
    measurements
        .iter()
        .filter_map(|m| match m {
            Measurement::Gps(f) if f.quality != GpsQuality::None => {
                let p = frame.to_local(&Geodetic {
                    lat: f.lat,
                    lon: f.lon,
                    height: f.height.unwrap_or(d.height),
                });
                Some(FixPoint {
                    x: p.x,
                    y: p.y,
                    good: f.quality == GpsQuality::Good,
                })
            }
            _ => None,
        })
        .collect()
}

/// The map figure.
#[derive(Clone, Debug)]
pub struct MapFigure<'a> {
    pub eval: &'a Evaluation,
    pub title: String,
    /// The fixes the techniques were given; empty when they ran without GPS, and then no GPS is drawn.
    pub gps_fixes: Vec<FixPoint>,
    /// (x, y) metres in the truth's frame
    pub waypoints: Vec<(f64, f64)>,
    /// (label, x, y)
    pub marks: Vec<(String, f64, f64)>,
}

const WIDTH: u32 = 1100;
const HEIGHT: u32 = 800;
const LEGEND: u32 = 340;

impl MapFigure<'_> {
    fn gps_used(&self) -> bool {
        !self.gps_fixes.is_empty()
    }

    /// The run whose switches and outages are drawn: the Kalman filter's.
    fn switching_run(&self) -> Option<&crate::offline::eval::Run> {
        self.eval.runs.iter().find(|r| r.technique == Technique::KalmanFilter)
    }

    /// The truth's positions while the switching run was dead reckoning after having had GPS, one list per outage.
    fn outages(&self) -> Vec<Vec<(f64, f64)>> {
        let Some(run) = self.switching_run() else {
            return Vec::new();
        };
        let mut spans = Vec::new();
        let mut lost_at = None;
        for &(t, _, _, gps) in &run.switches {
            match (gps, lost_at) {
                (false, None) => lost_at = Some(t),
                (true, Some(t0)) => {
                    spans.push((t0, t));
                    lost_at = None;
                }
                _ => {}
            }
        }
        if let Some(t0) = lost_at {
            spans.push((t0, f64::INFINITY));
        }
        spans
            .into_iter()
            .map(|(t0, t1)| {
                self.eval
                    .truth
                    .iter()
                    .filter(|s| s.t >= t0 && s.t <= t1)
                    .map(|s| (s.x, s.y))
                    .collect()
            })
            .collect()
    }

    /// The axes: every drawn point inside, padded, and metres per pixel equal on both.
    fn axes(&self) -> (Axis, Axis) {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let tracks = self
            .eval
            .distinct_runs()
            .flat_map(|r| r.track.iter().map(|&(_, x, y)| (x, y)));
        let truth = self.eval.truth.iter().map(|t| (t.x, t.y));
        let fixes = self.gps_fixes.iter().map(|f| (f.x, f.y));
        let others = self
            .waypoints
            .iter()
            .copied()
            .chain(self.marks.iter().map(|m| (m.1, m.2)));
        for (x, y) in tracks.chain(truth).chain(fixes).chain(others) {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
        }
        let plot_w = (WIDTH - LEGEND - 2 * MARGIN - Y_LABEL_AREA) as f64;
        let plot_h = (HEIGHT - TITLE - 2 * MARGIN - X_LABEL_AREA) as f64;
        let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
        let (w, h) = (x1 - x0 + 2.0 * pad, y1 - y0 + 2.0 * pad);
        let metres_per_px = (w / plot_w).max(h / plot_h);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let (hw, hh) = (0.5 * metres_per_px * plot_w, 0.5 * metres_per_px * plot_h);
        let ticks_x = (plot_w / 90.0) as usize;
        let ticks_y = (plot_h / 90.0) as usize;
        (
            Axis::new(cx - hw, cx + hw, ticks_x, "x (m)"),
            Axis::new(cy - hh, cy + hh, ticks_y, "y (m)"),
        )
    }

    fn legend(&self) -> Vec<Entry> {
        let mut entries =
            vec![Entry::new(Sample::Line(TRUTH), "ground truth")
                .detail(format!("{:.1} m travelled", self.eval.distance))];
        for r in self.eval.distinct_runs() {
            entries.push(
                Entry::new(Sample::Line(technique_look(r.technique)), r.technique.name()).detail(format!(
                    "final error {:.2} m, {:.2} % of distance",
                    r.final_error,
                    100.0 * r.relative_error(self.eval.distance)
                )),
            );
        }
        if self.gps_used() {
            entries.push(Entry::new(
                Sample::Marker(MarkerKind::Dot, GPS_GOOD),
                "GPS fix, receiver: good",
            ));
            if self.gps_fixes.iter().any(|f| !f.good) {
                entries.push(Entry::new(
                    Sample::Marker(MarkerKind::Dot, GPS_POOR),
                    "GPS fix, receiver: degraded",
                ));
            }
            entries.push(Entry::new(Sample::Band(OUTAGE), "dead reckoning through an outage"));
            entries.push(Entry::new(
                Sample::Marker(MarkerKind::Cross, LOST),
                "GPS lost (Kalman filter)",
            ));
            entries.push(Entry::new(
                Sample::Marker(MarkerKind::Circle, REGAINED),
                "GPS (re)gained (Kalman filter)",
            ));
        }
        if !self.waypoints.is_empty() {
            entries.push(Entry::new(Sample::Marker(MarkerKind::Square, WAYPOINT), "waypoint"));
        }
        if !self.marks.is_empty() {
            entries.push(Entry::new(Sample::Marker(MarkerKind::Diamond, MARK), "mark"));
        }
        entries
    }
}

impl Figure for MapFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, HEIGHT)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (plot, key) = style::layout(root, &self.title, LEGEND)?;
        let (x, y) = self.axes();
        let mut chart = style::chart(&plot, &x, &y)?;
        if self.gps_used() {
            for outage in self.outages() {
                chart.draw_series(LineSeries::new(outage, OUTAGE.stroke_width(14)))?;
            }
        }
        style::draw_line(
            &mut chart,
            style::thinned(&self.eval.truth, 4000).map(|t| (t.x, t.y)),
            TRUTH,
        )?;
        if self.gps_used() {
            let fixes = style::thinned(&self.gps_fixes, 3000);
            chart.draw_series(fixes.map(|f| {
                let colour = if f.good { GPS_GOOD } else { GPS_POOR };
                Circle::new((f.x, f.y), 2, colour.filled())
            }))?;
        }
        for r in self.eval.distinct_runs() {
            let track = r.track.iter().map(|&(_, x, y)| (x, y));
            style::draw_line(&mut chart, track, technique_look(r.technique))?;
        }
        if self.gps_used() {
            if let Some(run) = self.switching_run() {
                for &(_, sx, sy, gps) in &run.switches {
                    let (kind, colour) = if gps {
                        (MarkerKind::Circle, REGAINED)
                    } else {
                        (MarkerKind::Cross, LOST)
                    };
                    draw_marker(root, kind, colour, chart.backend_coord(&(sx, sy)))?;
                }
            }
        }
        for &(wx, wy) in &self.waypoints {
            draw_marker(root, MarkerKind::Square, WAYPOINT, chart.backend_coord(&(wx, wy)))?;
        }
        for (label, mx, my) in &self.marks {
            let at = chart.backend_coord(&(*mx, *my));
            draw_marker(root, MarkerKind::Diamond, MARK, at)?;
            root.draw(&Text::new(
                label.clone(),
                (at.0 + 9, at.1 - 18),
                (FONT, 14).into_font().color(&MARK),
            ))?;
        }
        legend::draw(&key, MARGIN as i32, &self.legend())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::{GpsFix, WheelSpeeds};
    use crate::offline::eval::evaluate;
    use locd_types::{Datum as ConfigDatum, Truth};

    /// 20 s straight along +y at 0.5 m/s, wheels every 0.1 s, truth every 0.1 s.
    fn straight_run() -> (Vec<Measurement>, Vec<Truth>) {
        let mut ms = Vec::new();
        let mut truth = Vec::new();
        for i in 0..=200 {
            let t = 0.1 * i as f64;
            ms.push(Measurement::Wheels(WheelSpeeds {
                t,
                left: 500.0,
                right: 500.0,
                odometry: None,
            }));
            truth.push(Truth {
                t,
                y: 0.5 * t,
                v_left: 0.5,
                v_right: 0.5,
                speed: 0.5,
                distance: 0.5 * t,
                ..Truth::default()
            });
        }
        (ms, truth)
    }

    fn map_of(eval: &Evaluation) -> MapFigure<'_> {
        MapFigure {
            eval,
            title: "straight".into(),
            gps_fixes: Vec::new(),
            waypoints: Vec::new(),
            marks: Vec::new(),
        }
    }

    #[test]
    fn the_map_has_equal_metres_per_pixel_on_both_axes() {
        let (ms, truth) = straight_run();
        let eval = evaluate(&EstimatorConfig::default(), &ms, truth, 1.0).unwrap();
        let map = map_of(&eval);
        let (x, y) = map.axes();
        let plot_w = (WIDTH - LEGEND - 2 * MARGIN - Y_LABEL_AREA) as f64;
        let plot_h = (HEIGHT - TITLE - 2 * MARGIN - X_LABEL_AREA) as f64;
        let (mx, my) = ((x.hi - x.lo) / plot_w, (y.hi - y.lo) / plot_h);
        assert!((mx - my).abs() < 1e-9 * mx, "{mx} m/px across, {my} m/px up");
        assert!(y.lo < 0.0 && y.hi > 10.0, "{}..{}", y.lo, y.hi);
    }

    #[test]
    fn gps_appears_in_the_key_only_when_fixes_were_used() {
        let (ms, truth) = straight_run();
        let eval = evaluate(&EstimatorConfig::default(), &ms, truth, 1.0).unwrap();
        let mut map = map_of(&eval);
        let texts = |m: &MapFigure| m.legend().into_iter().map(|e| e.text).collect::<Vec<_>>();
        assert!(!texts(&map).iter().any(|t| t.contains("GPS")), "{:?}", texts(&map));
        map.gps_fixes = vec![FixPoint {
            x: 0.0,
            y: 1.0,
            good: true,
        }];
        assert!(texts(&map).iter().any(|t| t.contains("GPS fix")), "{:?}", texts(&map));
    }

    #[test]
    fn fixes_are_placed_in_the_datum_frame_and_none_without_one() {
        let fix = |lat: f64| Measurement::Gps(GpsFix::position(0.0, lat, 8.0, 0.8, GpsQuality::Good));
        let mut ms = vec![fix(47.0), fix(47.0 + 10.0 / 111_200.0)];
        assert!(fixes_in_datum_frame(&EstimatorConfig::default(), &ms).is_empty());
        let cfg = EstimatorConfig {
            datum: Some(ConfigDatum {
                lat: 47.0,
                lon: 8.0,
                height: 0.0,
                y_axis_bearing_deg: Some(0.0),
            }),
            ..EstimatorConfig::default()
        };
        let points = fixes_in_datum_frame(&cfg, &ms);
        ms.push(Measurement::Gps(GpsFix::position(
            1.0,
            0.0,
            0.0,
            15.0,
            GpsQuality::None,
        )));
        assert_eq!(
            fixes_in_datum_frame(&cfg, &ms),
            points,
            "a fix without a position is not drawn"
        );
        let indoor = [Measurement::Gps(GpsFix::position(
            1.0,
            47.0,
            8.0,
            15.0,
            GpsQuality::Degraded,
        ))];
        assert!(
            fixes_in_datum_frame(&cfg, &indoor).is_empty(),
            "no good fix: GPS was not used"
        );
        assert_eq!(points.len(), 2);
        assert!(points[0].x.abs() < 1e-6 && points[0].y.abs() < 1e-6, "{:?}", points[0]);
        assert!(
            (points[1].y - 10.0).abs() < 0.05 && points[1].x.abs() < 1e-3,
            "{:?}",
            points[1]
        );
    }

    #[test]
    fn writes_svg_and_png_with_clean_tick_labels() {
        let (ms, truth) = straight_run();
        let eval = evaluate(&EstimatorConfig::default(), &ms, truth, 1.0).unwrap();
        let map = MapFigure {
            waypoints: vec![(0.0, 10.0)],
            marks: vec![("door".into(), 0.0, 5.0)],
            ..map_of(&eval)
        };
        let dir = std::env::temp_dir().join(format!("locd-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let svg = dir.join("map.svg");
        let png = dir.join("map.png");
        super::super::save(&map, &svg).unwrap();
        super::super::save(&map, &png).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        let labels: Vec<&str> = text
            .split('>')
            .filter_map(|s| s.split('<').next())
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .collect();
        assert!(labels.contains(&"door"), "the mark's label is drawn: {labels:?}");
        assert!(labels.contains(&"10"), "a tick at 10 m: {labels:?}");
        let noisy = labels
            .iter()
            .filter(|l| l.contains("0000") || l.contains("9999"))
            .count();
        assert_eq!(noisy, 0, "float noise in labels: {labels:?}");
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(matches!(
            super::super::save(&map, &dir.join("map.gif")),
            Err(super::super::PlotError::Format(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
