//! The sweep plot: TSR, PSR and the mean position error against the swept value, one line per
//! method, in three panels sharing the x axis.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, FONT, Figure, MARGIN, X_LABELS, Y_LABELS, legend, render};
use crate::error::Result;

/// Line colours, one per method in order (Okabe–Ito, then repeating).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

/// One method's curves: `(x, y)` points in x order.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepLine {
    /// The method, for the legend.
    pub method: String,
    /// TSR, %.
    pub tsr: Vec<(f64, f64)>,
    /// PSR, %.
    pub psr: Vec<(f64, f64)>,
    /// Mean position error of the true successes, mm.
    pub error_mm: Vec<(f64, f64)>,
}

/// Which curve of a line a panel shows.
type Series = fn(&SweepLine) -> &Vec<(f64, f64)>;

struct Sweep<'a> {
    title: &'a str,
    x_desc: &'a str,
    lines: &'a [SweepLine],
}

impl Figure for Sweep<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let area = root.titled(self.title, (FONT, 22)).map_err(|e| e.to_string())?;
        let panels = area.split_evenly((3, 1));
        let xs = self.lines.iter().flat_map(|l| l.tsr.iter().chain(&l.psr).chain(&l.error_mm)).map(|p| p.0);
        let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        let (x0, x1) = if x0.is_finite() && x1 > x0 { (x0, x1) } else { (x0.min(0.0), x0.max(0.0) + 1.0) };
        let pad = 0.03 * (x1 - x0);
        let max_err = self.lines.iter().flat_map(|l| &l.error_mm).map(|p| p.1).fold(0.0, f64::max);
        let rows: [(&str, f64, Series); 3] = [
            ("TSR (%)", 100.0, |l| &l.tsr),
            ("PSR (%)", 100.0, |l| &l.psr),
            ("mean position error (mm)", (max_err * 1.15).max(0.1), |l| &l.error_mm),
        ];
        for (k, (panel, (y_desc, y_max, series))) in panels.iter().zip(rows).enumerate() {
            let mut chart = ChartBuilder::on(panel)
                .margin(MARGIN / 2)
                .x_label_area_size(X_LABELS * 3 / 4)
                .y_label_area_size(Y_LABELS)
                .build_cartesian_2d(x0 - pad..x1 + pad, 0.0..y_max)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc(if k == 2 { self.x_desc } else { "" })
                .y_desc(y_desc)
                .label_style((FONT, 13))
                .axis_desc_style((FONT, 15))
                .light_line_style(RGBColor(238, 238, 238))
                .draw()
                .map_err(|e| e.to_string())?;
            for (i, line) in self.lines.iter().enumerate() {
                let c = PALETTE[i % PALETTE.len()];
                let pts = series(line).clone();
                let drawn = chart
                    .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)).point_size(3))
                    .map_err(|e| e.to_string())?;
                if k == 0 {
                    drawn
                        .label(line.method.clone())
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
                }
            }
            if k == 0 {
                legend(&mut chart, SeriesLabelPosition::LowerLeft, 13)?;
            }
        }
        Ok(())
    }
}

/// The sweep plot (see the module docs), as `path` (PNG) and the SVG beside it.
pub fn sweep_plot(path: &Path, title: &str, x_desc: &str, lines: &[SweepLine]) -> Result<Vec<PathBuf>> {
    render(path, &Sweep { title, x_desc, lines })
}
