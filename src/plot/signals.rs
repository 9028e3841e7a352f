//! The filter's inputs against its state over time: left and right wheel speeds and the yaw rate, each as the
//! device reported it, as the Kalman filter estimated it, and as it truly was.

use super::legend::{self, Entry, Sample};
use super::style::{self, Axis, LineLook, MARGIN, TITLE};
use super::Figure;
use crate::offline::signals::Signals;
use locd_types::Truth;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The signals figure of one run.
#[derive(Clone, Debug)]
pub struct SignalsFigure<'a> {
    pub signals: &'a Signals,
    pub truth: &'a [Truth],
    pub title: String,
}

const WIDTH: u32 = 1100;
const PANEL: u32 = 260;
const LEGEND: u32 = 300;
/// Points per series and panel: more than the pixels across, fewer than would bloat the SVG.
const POINTS: usize = 4000;

const MEASURED: LineLook = LineLook {
    colour: RGBColor(240, 150, 60),
    width: 1,
    dash: None,
};
const FILTERED: LineLook = LineLook {
    colour: RGBColor(20, 60, 160),
    width: 2,
    dash: None,
};
const TRUE: LineLook = LineLook {
    colour: RGBColor(40, 40, 40),
    width: 1,
    dash: Some((6, 4)),
};

struct Panel {
    title: &'static str,
    measured: Vec<(f64, f64)>,
    filtered: Vec<(f64, f64)>,
    truth: Vec<(f64, f64)>,
}

impl SignalsFigure<'_> {
    fn panels(&self) -> [Panel; 3] {
        let s = self.signals;
        let truth = |f: fn(&Truth) -> f64| style::thinned(self.truth, POINTS).map(|t| (t.t, f(&t))).collect();
        [
            Panel {
                title: "left wheels (mm/s)",
                measured: style::thinned(&s.wheels, POINTS).map(|w| (w.0, w.1)).collect(),
                filtered: style::thinned(&s.filtered, POINTS).map(|f| (f.0, f.1)).collect(),
                truth: truth(|t| 1e3 * t.v_left),
            },
            Panel {
                title: "right wheels (mm/s)",
                measured: style::thinned(&s.wheels, POINTS).map(|w| (w.0, w.2)).collect(),
                filtered: style::thinned(&s.filtered, POINTS).map(|f| (f.0, f.2)).collect(),
                truth: truth(|t| 1e3 * t.v_right),
            },
            Panel {
                title: "yaw rate (deg/s)",
                measured: style::thinned(&s.gyro, POINTS).collect(),
                filtered: style::thinned(&s.filtered, POINTS).map(|f| (f.0, f.3)).collect(),
                truth: truth(|t| t.yaw_rate.to_degrees()),
            },
        ]
    }

    fn time_range(&self) -> (f64, f64) {
        let s = self.signals;
        let times = s
            .wheels
            .iter()
            .map(|w| w.0)
            .chain(s.gyro.iter().map(|g| g.0))
            .chain(self.truth.iter().map(|t| t.t));
        times.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| (lo.min(t), hi.max(t)))
    }
}

impl Figure for SignalsFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, TITLE + 3 * PANEL)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (plots, key) = style::layout(root, &self.title, LEGEND)?;
        let (t0, t1) = self.time_range();
        let time = Axis::new(t0, t1, 10, "time (s)");
        for (panel, area) in self.panels().into_iter().zip(plots.split_evenly((3, 1))) {
            let values = panel
                .measured
                .iter()
                .chain(&panel.filtered)
                .chain(&panel.truth)
                .map(|p| p.1);
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
            let value = Axis::padded(lo, hi, 0.08, 5, panel.title);
            let mut chart = style::chart(&area, &time, &value)?;
            style::draw_line(&mut chart, panel.measured, MEASURED)?;
            style::draw_line(&mut chart, panel.truth, TRUE)?;
            style::draw_line(&mut chart, panel.filtered, FILTERED)?;
        }
        let entries = [
            Entry::new(Sample::Line(MEASURED), "as the device reported it")
                .detail("encoders before alpha; gyro with its bias"),
            Entry::new(Sample::Line(FILTERED), "Kalman filter state").detail("calibrated, bias removed"),
            Entry::new(Sample::Line(TRUE), "truth"),
        ];
        legend::draw(&key, MARGIN as i32, &entries)
    }
}
