//! How each thing is drawn: one look per technique (the paper's dashes), the truth, GPS, markers; and the chart
//! frame every figure shares (axes on 1-2-5 ticks, labels outside the data).

use super::ticks::Ticks;
use super::FONT;
use crate::offline::eval::Technique;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;

/// A line's colour, width and dash pattern (dash, gap in pixels; none for solid).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineLook {
    pub colour: RGBColor,
    pub width: u32,
    pub dash: Option<(u32, u32)>,
}

pub const TRUTH: LineLook = LineLook {
    colour: RGBColor(160, 160, 160),
    width: 4,
    dash: None,
};
pub const GPS_GOOD: RGBColor = RGBColor(0, 150, 200);
pub const GPS_POOR: RGBColor = RGBColor(230, 140, 0);
pub const OUTAGE: RGBAColor = RGBAColor(220, 40, 40, 0.18);
pub const LOST: RGBColor = RGBColor(210, 0, 0);
pub const REGAINED: RGBColor = RGBColor(0, 150, 0);
pub const WAYPOINT: RGBColor = RGBColor(90, 60, 160);
pub const MARK: RGBColor = RGBColor(200, 0, 160);
pub const TEXT: RGBColor = RGBColor(40, 40, 40);
pub const MUTED: RGBColor = RGBColor(110, 110, 110);

/// The paper's Figure 4: uncalibrated odometry dashed, calibrated dash-dotted (here short dashes), the Kalman filter
/// solid; the fused mode, which the paper does not have, solid orange.
pub fn technique_look(t: Technique) -> LineLook {
    match t {
        Technique::SimpleOdometry => LineLook {
            colour: RGBColor(31, 78, 156),
            width: 2,
            dash: Some((10, 6)),
        },
        Technique::CalibratedOdometry => LineLook {
            colour: RGBColor(42, 138, 42),
            width: 2,
            dash: Some((4, 4)),
        },
        Technique::KalmanFilter => LineLook {
            colour: BLACK,
            width: 2,
            dash: None,
        },
        Technique::Fused => LineLook {
            colour: RGBColor(200, 90, 0),
            width: 2,
            dash: None,
        },
    }
}

/// Which markers the figures use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkerKind {
    Dot,
    Cross,
    Circle,
    Square,
    Diamond,
}

/// Draws a marker centred on the pixel `at` of `area`.
pub fn draw_marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    kind: MarkerKind,
    colour: RGBColor,
    at: (i32, i32),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x, y) = at;
    let stroke = colour.stroke_width(2);
    match kind {
        MarkerKind::Dot => area.draw(&Circle::new(at, 2, colour.filled())),
        MarkerKind::Cross => {
            area.draw(&PathElement::new(vec![(x - 6, y - 6), (x + 6, y + 6)], stroke))?;
            area.draw(&PathElement::new(vec![(x - 6, y + 6), (x + 6, y - 6)], stroke))
        }
        MarkerKind::Circle => area.draw(&Circle::new(at, 7, stroke)),
        MarkerKind::Square => area.draw(&Rectangle::new([(x - 5, y - 5), (x + 5, y + 5)], stroke)),
        MarkerKind::Diamond => area.draw(&Polygon::new(
            vec![(x, y - 7), (x + 7, y), (x, y + 7), (x - 7, y)],
            colour.filled(),
        )),
    }
}

/// One axis: its range, ticks and title.
#[derive(Clone, Debug)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub ticks: Ticks,
    pub title: String,
}

impl Axis {
    /// `[lo, hi]` with about `ticks` ticks; an empty or degenerate range is widened to show something.
    pub fn new(lo: f64, hi: f64, ticks: usize, title: &str) -> Axis {
        let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo {
            (lo, hi)
        } else if lo.is_finite() {
            (lo - 0.5, lo + 0.5)
        } else {
            (0.0, 1.0)
        };
        Axis {
            lo,
            hi,
            ticks: Ticks::new(lo, hi, ticks),
            title: title.to_string(),
        }
    }

    /// The range grown by `fraction` of its span on each side.
    pub fn padded(lo: f64, hi: f64, fraction: f64, ticks: usize, title: &str) -> Axis {
        let pad = (hi - lo).abs() * fraction;
        Axis::new(lo - pad, hi + pad, ticks, title)
    }

    fn coord(&self) -> TickedRange {
        TickedRange {
            linear: (self.lo..self.hi).into(),
            ticks: self.ticks.values.clone(),
        }
    }
}

/// A linear f64 axis whose grid lines and labels sit exactly on the [`Ticks`], not where plotters would put them.
#[derive(Clone)]
pub struct TickedRange {
    linear: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ranged for TickedRange {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.linear.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        self.ticks.clone()
    }

    fn range(&self) -> Range<f64> {
        self.linear.range()
    }
}

pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<TickedRange, TickedRange>>;

/// Space for the tick labels and axis titles, pixels.
pub const X_LABEL_AREA: u32 = 44;
pub const Y_LABEL_AREA: u32 = 64;
pub const MARGIN: u32 = 12;

/// A chart on `area` with the axes' ticks, a light grid and the titles.
pub fn chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    x: &Axis,
    y: &Axis,
) -> Result<Chart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x.coord(), y.coord())?;
    let x_label = |v: &f64| x.ticks.label(*v);
    let y_label = |v: &f64| y.ticks.label(*v);
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(TRANSPARENT)
        .axis_style(MUTED)
        .label_style((FONT, 14).into_font().color(&TEXT))
        .axis_desc_style((FONT, 15).into_font().color(&TEXT))
        .x_label_formatter(&x_label)
        .y_label_formatter(&y_label)
        .x_desc(x.title.as_str())
        .y_desc(y.title.as_str())
        .draw()?;
    Ok(chart)
}

/// Draws `points` on `chart` in `look`, leaving out points that are not finite (a pose the estimator could not
/// give has no place on a chart).
///
/// A line wider than a pixel is drawn as runs that never turn back sharply: plotters joins the segments of a wide
/// line with unlimited mitres, so where a noisy line doubles back within a pixel column (as an error curve does at a
/// jump) the bitmap shows a spike far outside the data.
pub fn draw_line<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    points: impl IntoIterator<Item = (f64, f64)>,
    look: LineLook,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let style = look.colour.stroke_width(look.width);
    let points: Vec<(f64, f64)> = points
        .into_iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let runs = if look.width > 1 {
        let pixels: Vec<(i32, i32)> = points.iter().map(|p| chart.backend_coord(p)).collect();
        without_sharp_turns(&points, &pixels)
    } else {
        vec![points]
    };
    for run in runs {
        match look.dash {
            None => chart.draw_series(LineSeries::new(run, style))?,
            Some((dash, gap)) => chart.draw_series(DashedLineSeries::new(run, dash, gap, style))?,
        };
    }
    Ok(())
}

/// `points` (at `pixels` on the backend) as runs that each go on at every point within 120 degrees of the way they
/// came; points on the pixel of the one before are left out, and each run starts where the one before ended.
fn without_sharp_turns(points: &[(f64, f64)], pixels: &[(i32, i32)]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut run: Vec<(f64, f64)> = Vec::new();
    let mut run_pixels: Vec<(i32, i32)> = Vec::new();
    for (&point, &pixel) in points.iter().zip(pixels) {
        if run_pixels.last() == Some(&pixel) {
            continue;
        }
        if let [.., a, b] = run_pixels[..] {
            let (d1, d2) = ((b.0 - a.0, b.1 - a.1), (pixel.0 - b.0, pixel.1 - b.1));
            let dot = f64::from(d1.0 * d2.0 + d1.1 * d2.1);
            let lengths = f64::from(d1.0 * d1.0 + d1.1 * d1.1).sqrt() * f64::from(d2.0 * d2.0 + d2.1 * d2.1).sqrt();
            // The turn is sharper than 120 degrees: the way on points back within 60 degrees of the way it came.
            if dot < -0.5 * lengths {
                let last = *run.last().expect("two pixels, two points");
                runs.push(std::mem::replace(&mut run, vec![last]));
                run_pixels = vec![b];
            }
        }
        run.push(point);
        run_pixels.push(pixel);
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

/// At most about `max` of `items`, evenly spaced, the last always kept: long runs stay small files.
pub fn thinned<T: Copy>(items: &[T], max: usize) -> impl Iterator<Item = T> + '_ {
    let step = items.len().div_ceil(max.max(1)).max(1);
    let last = items.len().checked_sub(1).filter(|i| i % step != 0);
    items.iter().step_by(step).chain(last.map(|i| &items[i])).copied()
}

/// A figure's drawing area, in pixels from its top left.
pub type Area<DB> = DrawingArea<DB, Shift>;

/// What drawing on a backend `DB` gives.
pub type Drawn<T, DB> = Result<T, DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Height of the title strip, pixels.
pub const TITLE: u32 = 40;

/// Clears `root`, writes `title` across its top and returns the area for the data and the key column `legend`
/// pixels wide at the right.
pub fn layout<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    legend: u32,
) -> Drawn<(Area<DB>, Area<DB>), DB> {
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(TITLE);
    draw_title(&top, title)?;
    let width = root.dim_in_pixel().0;
    Ok(body.split_horizontally(width.saturating_sub(legend)))
}

/// The title across the top of a figure.
fn draw_title<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    area.draw(&Text::new(
        title.to_string(),
        (MARGIN as i32, 10),
        (FONT, 19).into_font().color(&TEXT),
    ))
}

#[cfg(test)]
mod tests {
    use super::without_sharp_turns;

    fn runs_of(pixels: &[(i32, i32)]) -> Vec<Vec<(f64, f64)>> {
        let points: Vec<(f64, f64)> = pixels.iter().map(|&(x, y)| (f64::from(x), f64::from(y))).collect();
        without_sharp_turns(&points, pixels)
    }

    #[test]
    fn a_line_that_doubles_back_is_cut_where_it_turns_and_the_runs_join() {
        // Right along a row, up a column, back down the same column, on to the right.
        let runs = runs_of(&[(0, 10), (1, 10), (1, 10), (2, 10), (3, 0), (3, 5), (4, 6)]);
        assert_eq!(
            runs,
            [
                vec![(0.0, 10.0), (1.0, 10.0), (2.0, 10.0), (3.0, 0.0)],
                vec![(3.0, 0.0), (3.0, 5.0), (4.0, 6.0)],
            ]
        );
    }

    #[test]
    fn gentle_turns_and_right_angles_stay_one_run() {
        let runs = runs_of(&[(0, 0), (5, 0), (5, 5), (9, 8), (12, 14)]);
        assert_eq!(runs.len(), 1, "{runs:?}");
        assert_eq!(runs[0].len(), 5);
        assert!(runs_of(&[]).is_empty());
    }
}
