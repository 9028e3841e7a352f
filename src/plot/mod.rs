//! Figures of an evaluation, drawn with `plotters`: the map of the tracks (the paper's Figure 4), the filter's
//! inputs against its state, and the error against distance with the reported uncertainty. Each is written as SVG
//! or PNG by the path's extension; text is set in the Noto Sans face compiled into the binary, so no system font is
//! looked up.

pub mod error;
pub mod figures;
pub mod legend;
pub mod map;
pub mod route;
pub mod signals;
pub mod style;
pub mod ticks;

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum PlotError {
    #[error("{}: a figure is written as .svg or .png", .0.display())]
    Format(PathBuf),
    #[error("{}: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("the font compiled into the binary does not load")]
    Font,
}

/// A figure of a fixed size that draws itself on any plotters backend.
pub trait Figure {
    /// Width and height, pixels.
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// Writes `figure` to `path`, SVG or PNG by the extension.
pub fn save(figure: &impl Figure, path: &Path) -> Result<(), PlotError> {
    register_font()?;
    let draw_error = |message: String| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    let size = figure.size();
    match path.extension().and_then(|e| e.to_str()) {
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            figure.draw(&root).map_err(|e| draw_error(e.to_string()))?;
            root.present().map_err(|e| draw_error(e.to_string()))
        }
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            figure.draw(&root).map_err(|e| draw_error(e.to_string()))?;
            root.present().map_err(|e| draw_error(e.to_string()))
        }
        _ => Err(PlotError::Format(path.to_path_buf())),
    }
}

/// The family every figure's text uses, registered once per process.
pub const FONT: &str = "sans-serif";

fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let loaded = REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR).is_ok());
    if *loaded {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}
