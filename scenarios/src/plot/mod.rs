//! The plots of a localization run, drawn with `plotters`: the trajectory against the ground
//! truth (the paper's Figure 9), the map around one frame (its Figure 7) and the confidence
//! curve. Each is written twice, as PNG and as SVG beside it, with a title, axis labels with
//! units and a legend. Text comes from the DejaVu Sans font shipped in `scenarios/fonts/`
//! (registered once; never a system font), so the same data draw the same bytes anywhere.

mod figures;
mod sweep;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

pub use self::figures::{FrameMark, MapViewFrame, confidence_curve, map_view, trajectory};
pub use self::sweep::{SweepLine, sweep_plot};
use crate::error::{Result, ScenarioError};
use crate::outputs::write_atomic;

/// Plot size, pixels.
const SIZE_PX: (u32, u32) = (900, 900);
/// The font every plot writes with.
const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../fonts/DejaVuSans.ttf");

/// Ground truth (the paper's red).
pub const TRUTH: RGBColor = RGBColor(215, 40, 40);
/// Predictions (the paper's blue).
pub const PREDICTED: RGBColor = RGBColor(30, 90, 220);
/// Wrong predictions (Okabe–Ito orange).
pub const WRONG: RGBColor = RGBColor(230, 159, 0);
/// Frames without a prediction.
pub const MISSING: RGBColor = RGBColor(140, 140, 140);
/// Map keypoints (red dots in the paper's Figure 7).
pub const MAP_POINT: RGBColor = RGBColor(230, 150, 150);
/// Queried matches (green in Figure 7).
pub const MATCH: RGBColor = RGBColor(30, 170, 60);
/// The frame's own keypoints.
pub const KEYPOINT: RGBColor = RGBColor(20, 20, 20);
/// True footprint (cyan in Figure 7).
pub const TRUE_FOOTPRINT: RGBColor = RGBColor(0, 190, 210);

/// Why a figure did not draw (a backend error, as text).
type DrawResult = std::result::Result<(), String>;

/// Something drawable on any backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult;
}

fn font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font (tested); a failure would only lose text.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// Draws `figure` to `png` and to the SVG beside it; returns both paths.
fn render(png: &Path, figure: &impl Figure) -> Result<Vec<PathBuf>> {
    font();
    let err = |e: String| ScenarioError::Write { path: png.to_path_buf(), reason: format!("plot: {e}") };
    let (w, h) = SIZE_PX;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE_PX).into_drawing_area();
        figure.draw(&root).map_err(err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).expect("the buffer is w · h · 3 bytes");
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| koala_synth::SynthError::Image(e.to_string()))?;
    write_atomic(png, &bytes)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        figure.draw(&root).map_err(err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let svg_path = png.with_extension("svg");
    write_atomic(&svg_path, svg.as_bytes())?;
    Ok(vec![png.to_path_buf(), svg_path])
}

/// The box around `points` (finite ones only), padded by `pad` on each side; a unit box when
/// there are none.
fn bounds<'a>(points: impl Iterator<Item = &'a [f64; 2]>, pad: f64) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if !lo[0].is_finite() {
        return ([0.0, 0.0], [1.0, 1.0]);
    }
    ([lo[0] - pad, lo[1] - pad], [hi[0] + pad, hi[1] + pad])
}

/// Margin around a chart, pixels.
const MARGIN: u32 = 18;
/// Room for the x ticks and label, pixels.
const X_LABELS: u32 = 56;
/// Room for the y ticks and label, pixels.
const Y_LABELS: u32 = 84;

/// `[lo, hi]` grown about its centre so that a plot `w` × `h` pixels shows metres equal on both
/// axes.
fn equal_scale(lo: [f64; 2], hi: [f64; 2], (w, h): (u32, u32)) -> ([f64; 2], [f64; 2]) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let per_px = ((hi[0] - lo[0]) / w).max((hi[1] - lo[1]) / h).max(1e-9);
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let half = [per_px * w / 2.0, per_px * h / 2.0];
    ([c[0] - half[0], c[1] - half[1]], [c[0] + half[0], c[1] + half[1]])
}

/// An area of a backend, and the pixel size of the plot a chart on it will have.
type Titled<DB> = (DrawingArea<DB, Shift>, (u32, u32));

/// The titled area below `title`, and the size its chart's plotting area will have.
fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> std::result::Result<Titled<DB>, String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let area = root.titled(title, (FONT, 24)).map_err(|e| e.to_string())?;
    let (w, h) = area.dim_in_pixel();
    Ok((area, (w.saturating_sub(2 * MARGIN + Y_LABELS), h.saturating_sub(2 * MARGIN + X_LABELS))))
}

/// The chart's legend at `position`, in the plots' font at `size`, on a light box.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    size: u32,
) -> DrawResult {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, size))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(120, 120, 120))
        .draw()
        .map_err(|e| e.to_string())
}

fn inside(p: &[f64; 2], lo: [f64; 2], hi: [f64; 2]) -> bool {
    p[0] >= lo[0] && p[1] >= lo[1] && p[0] <= hi[0] && p[1] <= hi[1]
}
