//! What every figure of the umbrella shares: the bundled font (the PNG's text is drawn
//! with DejaVu Sans, so no system font is looked up), the palette, and writing one
//! drawing as PNG and SVG, each atomically. `nrvlm ablate` and `nrvlm plot` draw with it.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &[u8] = include_bytes!("../data/fonts/DejaVuSans.ttf");
pub const FAMILY: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled file is a valid TrueType font; a failure would show as missing text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

pub type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// A figure that can draw itself on any plotters backend.
pub trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// Draws `figure` into `dir/name.png` and `dir/name.svg`; returns both paths.
pub fn write_png_svg(dir: &Path, name: &str, size: (u32, u32), figure: &impl Figure) -> Result<[PathBuf; 2]> {
    register_font();
    let png = dir.join(format!("{name}.png"));
    nrvlm_core::fs::write_atomic_via(&png, |tmp| -> Result<()> {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        figure
            .draw(&root)
            .map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
        Ok(())
    })?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        figure
            .draw(&root)
            .map_err(|e| anyhow!("drawing {name}.svg: {e}"))?;
        root.present().map_err(|e| anyhow!("drawing {name}.svg: {e}"))?;
    }
    let svg = dir.join(format!("{name}.svg"));
    nrvlm_core::fs::write_atomic(&svg, text.as_bytes())?;
    Ok([png, svg])
}

/// An axis range around `lo..hi` with 8% room on each side, not below 0.
pub fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let span = (hi - lo).max(1.0);
    ((lo - 0.08 * span).max(0.0), hi + 0.08 * span)
}
