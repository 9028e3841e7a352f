//! The key beside the data: a column of samples with their text, drawn in its own area so it never covers a track
//! or a tick label.

use super::style::{draw_marker, LineLook, MarkerKind, MUTED, TEXT};
use super::FONT;
use plotters::coord::Shift;
use plotters::prelude::*;

/// What an entry shows next to its text.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sample {
    Line(LineLook),
    Band(RGBAColor),
    Marker(MarkerKind, RGBColor),
}

/// One entry: a sample, its text and an optional second line in grey (a figure, a unit).
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub sample: Sample,
    pub text: String,
    pub detail: Option<String>,
}

impl Entry {
    pub fn new(sample: Sample, text: impl Into<String>) -> Entry {
        Entry {
            sample,
            text: text.into(),
            detail: None,
        }
    }

    pub fn detail(mut self, detail: impl Into<String>) -> Entry {
        self.detail = Some(detail.into());
        self
    }
}

/// Draws `entries` top down from `top` pixels into `area`.
pub fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    top: i32,
    entries: &[Entry],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let text_style = (FONT, 14).into_font().color(&TEXT);
    let detail_style = (FONT, 13).into_font().color(&MUTED);
    let mut y = top;
    for e in entries {
        let mid = y + 8;
        match e.sample {
            Sample::Line(look) => {
                let style = look.colour.stroke_width(look.width);
                let (x0, x1) = (8, 52);
                match look.dash {
                    None => area.draw(&PathElement::new(vec![(x0, mid), (x1, mid)], style))?,
                    Some((dash, gap)) => {
                        let mut x = x0;
                        while x < x1 {
                            let end = (x + dash as i32).min(x1);
                            area.draw(&PathElement::new(vec![(x, mid), (end, mid)], style))?;
                            x = end + gap as i32;
                        }
                    }
                }
            }
            Sample::Band(colour) => area.draw(&Rectangle::new([(8, mid - 6), (52, mid + 6)], colour.filled()))?,
            Sample::Marker(kind, colour) => draw_marker(area, kind, colour, (30, mid))?,
        }
        area.draw(&Text::new(e.text.clone(), (60, y), text_style.clone()))?;
        y += 20;
        if let Some(d) = &e.detail {
            area.draw(&Text::new(d.clone(), (60, y), detail_style.clone()))?;
            y += 20;
        }
        y += 4;
    }
    Ok(())
}
