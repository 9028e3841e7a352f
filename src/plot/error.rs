//! Each technique's position error against the true distance travelled, over the band of twice the uncertainty its
//! covariance reported: a consistent estimator's error stays mostly inside its band. One panel per technique, so
//! the filter's centimetres are not flattened by the odometries' metres.

use super::legend::{self, Entry, Sample};
use super::style::{self, technique_look, Axis, MARGIN, TITLE};
use super::Figure;
use crate::offline::eval::Evaluation;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The error figure of one evaluation.
#[derive(Clone, Debug)]
pub struct ErrorFigure<'a> {
    pub eval: &'a Evaluation,
    pub title: String,
}

const WIDTH: u32 = 1100;
const PANEL: u32 = 240;
const LEGEND: u32 = 340;

impl Figure for ErrorFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, TITLE + PANEL * self.eval.distinct_runs().count().max(1) as u32)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (plots, key) = style::layout(root, &self.title, LEGEND)?;
        let runs: Vec<_> = self.eval.distinct_runs().collect();
        let distance = Axis::new(0.0, self.eval.distance, 10, "distance travelled (m)");
        let mut entries = Vec::new();
        let areas = plots.split_evenly((runs.len().max(1), 1));
        for (run, area) in runs.iter().zip(&areas) {
            let look = technique_look(run.technique);
            let band: Vec<(f64, f64)> = style::thinned(&run.error_band, 4000)
                .map(|s| (s.distance, s.two_sigma))
                .collect();
            let error: Vec<(f64, f64)> = style::thinned(&run.error_band, 4000)
                .map(|s| (s.distance, s.error))
                .collect();
            let top = band
                .iter()
                .chain(&error)
                .map(|p| p.1)
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            let value = Axis::new(0.0, (1.1 * top).max(0.01), 4, "error (m)");
            let mut chart = style::chart(area, &distance, &value)?;
            let fill = look.colour.mix(0.15);
            chart.draw_series(AreaSeries::new(band, 0.0, fill).border_style(look.colour.mix(0.4)))?;
            style::draw_line(&mut chart, error, look)?;
            entries.push(Entry::new(Sample::Line(look), run.technique.name()).detail(format!(
                "final error {:.2} m, {:.2} %",
                run.final_error,
                100.0 * run.relative_error(self.eval.distance)
            )));
            entries.push(Entry::new(Sample::Band(fill), "its 2-sigma band").detail("2 sqrt(var x + var y)"));
        }
        // Each panel's key entries beside it.
        for (i, pair) in entries.chunks(2).enumerate() {
            legend::draw(&key, MARGIN as i32 + i as i32 * PANEL as i32, pair)?;
        }
        Ok(())
    }
}
