//! The three figures: what each shows, in which marks.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{
    DrawResult, FONT, Figure, KEYPOINT, MAP_POINT, MARGIN, MATCH, MISSING, PREDICTED, TRUE_FOOTPRINT, TRUTH,
    WRONG, X_LABELS, Y_LABELS, bounds, equal_scale, inside, legend, render, titled,
};
use crate::error::Result;

/// What became of one evaluation frame, for the trajectory plot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameMark {
    /// Predicted within the metric's limits, at this position.
    Success([f64; 2]),
    /// Predicted outside them, at this position.
    Wrong([f64; 2]),
    /// No prediction.
    Missing,
}

/// A chart on `area` over `[lo, hi]` with metre axes, its mesh drawn.
fn metre_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    lo: [f64; 2],
    hi: [f64; 2],
    x_desc: &str,
    y_desc: &str,
) -> std::result::Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    String,
> {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(lo[0]..hi[0], lo[1]..hi[1])
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

struct Trajectory<'a> {
    title: &'a str,
    truth: &'a [[f64; 2]],
    frames: &'a [FrameMark],
}

impl Figure for Trajectory<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let (area, size) = titled(root, self.title)?;
        let (lo, hi) = bounds(self.truth.iter(), 0.05);
        let (lo, hi) = equal_scale(lo, hi, size);
        let mut chart = metre_chart(&area, lo, hi, "x (m)", "y (m)")?;
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let count = |f: fn(&FrameMark) -> bool| self.frames.iter().filter(|m| f(m)).count();
        chart
            .draw_series(LineSeries::new(self.truth.iter().map(|p| (p[0], p[1])), TRUTH.stroke_width(2)))
            .map_err(e)?
            .label("ground truth")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], TRUTH.stroke_width(2)));
        let at = |f: fn(&FrameMark) -> Option<[f64; 2]>| {
            self.frames
                .iter()
                .filter_map(f)
                .filter(|p| inside(p, lo, hi))
                .map(|p| (p[0], p[1]))
                .collect::<Vec<_>>()
        };
        let ok = at(|m| if let FrameMark::Success(p) = m { Some(*p) } else { None });
        let n_ok = count(|m| matches!(m, FrameMark::Success(_)));
        chart
            .draw_series(ok.iter().map(|&p| Circle::new(p, 3, PREDICTED.filled())))
            .map_err(e)?
            .label(format!("true success ({n_ok})"))
            .legend(|(x, y)| Circle::new((x + 10, y), 4, PREDICTED.filled()));
        let wrong = at(|m| if let FrameMark::Wrong(p) = m { Some(*p) } else { None });
        let n_wrong = count(|m| matches!(m, FrameMark::Wrong(_)));
        let outside = n_wrong - wrong.len();
        let label = if outside > 0 {
            format!("wrong prediction ({n_wrong}, {outside} off the plot)")
        } else {
            format!("wrong prediction ({n_wrong})")
        };
        chart
            .draw_series(wrong.iter().map(|&p| Cross::new(p, 5, WRONG.stroke_width(2))))
            .map_err(e)?
            .label(label)
            .legend(|(x, y)| Cross::new((x + 10, y), 5, WRONG.stroke_width(2)));
        // A frame without a prediction is marked on the truth where it was taken.
        let missing: Vec<(f64, f64)> = self
            .frames
            .iter()
            .zip(self.truth)
            .filter(|(m, _)| **m == FrameMark::Missing)
            .map(|(_, p)| (p[0], p[1]))
            .collect();
        chart
            .draw_series(missing.iter().map(|&p| TriangleMarker::new(p, 5, MISSING.filled())))
            .map_err(e)?
            .label(format!("no prediction ({})", missing.len()))
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, MISSING.filled()));
        legend(&mut chart, SeriesLabelPosition::UpperRight, 15)
    }
}

/// The trajectory of a run, like the paper's Figure 9: the ground truth as a red line, each
/// frame's outcome in its own mark (true success: blue dot at the prediction; wrong: orange
/// cross at the prediction; none: grey triangle on the truth), counts in the legend. The plot
/// shows the truth's extent with metres equal on both axes; wrong predictions beyond it are
/// counted as off the plot. `frames[i]` belongs to `truth[i]`. Writes `path` (PNG) and the SVG
/// beside it, and returns both.
pub fn trajectory(
    path: &Path,
    title: &str,
    truth: &[[f64; 2]],
    frames: &[FrameMark],
) -> Result<Vec<PathBuf>> {
    render(path, &Trajectory { title, truth, frames })
}

/// One frame of the map view, in world metres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MapViewFrame {
    /// The frame's keypoints, placed by its estimated pose (else its true pose).
    pub keypoints: Vec<[f64; 2]>,
    /// The map points its matches point to (after the match filter).
    pub matches: Vec<[f64; 2]>,
    /// The subset of `matches` RANSAC kept as inliers.
    pub inliers: Vec<[f64; 2]>,
    /// The four image corners at the estimated pose, when there is one.
    pub estimated_footprint: Option<[[f64; 2]; 4]>,
    /// The four image corners at the true pose.
    pub true_footprint: [[f64; 2]; 4],
}

struct MapView<'a> {
    title: &'a str,
    map_points: &'a [[f64; 2]],
    frame: &'a MapViewFrame,
}

impl Figure for MapView<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let (area, size) = titled(root, self.title)?;
        let f = self.frame;
        let (lo, hi) = bounds(f.true_footprint.iter(), 0.015);
        let (lo, hi) = equal_scale(lo, hi, size);
        let mut chart = metre_chart(&area, lo, hi, "x (m)", "y (m)")?;
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let within = |ps: &[[f64; 2]]| {
            ps.iter().filter(|p| inside(p, lo, hi)).map(|p| (p[0], p[1])).collect::<Vec<_>>()
        };
        chart
            .draw_series(within(self.map_points).into_iter().map(|p| Circle::new(p, 2, MAP_POINT.filled())))
            .map_err(e)?
            .label("map keypoints")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, MAP_POINT.filled()));
        let ring = |c: &[[f64; 2]; 4]| c.iter().chain(&c[..1]).map(|p| (p[0], p[1])).collect::<Vec<_>>();
        chart
            .draw_series(std::iter::once(PathElement::new(
                ring(&f.true_footprint),
                TRUE_FOOTPRINT.stroke_width(3),
            )))
            .map_err(e)?
            .label("true footprint")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], TRUE_FOOTPRINT.stroke_width(3)));
        if let Some(fp) = &f.estimated_footprint {
            chart
                .draw_series(std::iter::once(PathElement::new(ring(fp), PREDICTED.stroke_width(2))))
                .map_err(e)?
                .label("estimated footprint")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], PREDICTED.stroke_width(2)));
        }
        chart
            .draw_series(within(&f.matches).into_iter().map(|p| Circle::new(p, 6, MATCH.stroke_width(2))))
            .map_err(e)?
            .label(format!("matched map points ({})", f.matches.len()))
            .legend(|(x, y)| Circle::new((x + 10, y), 6, MATCH.stroke_width(2)));
        chart
            .draw_series(within(&f.inliers).into_iter().map(|p| Circle::new(p, 4, MATCH.filled())))
            .map_err(e)?
            .label(format!("RANSAC inliers ({})", f.inliers.len()))
            .legend(|(x, y)| Circle::new((x + 10, y), 4, MATCH.filled()));
        chart
            .draw_series(within(&f.keypoints).into_iter().map(|p| Cross::new(p, 4, KEYPOINT.stroke_width(1))))
            .map_err(e)?
            .label(format!("frame keypoints ({})", f.keypoints.len()))
            .legend(|(x, y)| Cross::new((x + 10, y), 4, KEYPOINT.stroke_width(1)));
        legend(&mut chart, SeriesLabelPosition::UpperRight, 15)
    }
}

/// The map around one frame, like the paper's Figure 7: map keypoints (light red dots), the
/// frame's keypoints (black crosses), the map points its matches point to (green rings), the
/// RANSAC inliers among them (green dots), and the true (cyan) and estimated (blue) footprints.
/// Writes `path` (PNG) and the SVG beside it, and returns both.
pub fn map_view(
    path: &Path,
    title: &str,
    map_points: &[[f64; 2]],
    frame: &MapViewFrame,
) -> Result<Vec<PathBuf>> {
    render(path, &MapView { title, map_points, frame })
}

struct Confidence<'a> {
    title: &'a str,
    points: &'a [[f64; 2]],
    chosen: Option<([f64; 2], usize)>,
}

impl Figure for Confidence<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult {
        let (area, _) = titled(root, self.title)?;
        let mut chart = metre_chart(&area, [0.0, 0.0], [100.0, 100.0], "PSR − TSR (points)", "TSR (%)")?;
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let pts: Vec<(f64, f64)> = self.points.iter().map(|p| (p[0], p[1])).collect();
        chart.draw_series(LineSeries::new(pts.iter().copied(), PREDICTED.stroke_width(2))).map_err(e)?;
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, PREDICTED.filled())))
            .map_err(e)?
            .label("inlier thresholds")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, PREDICTED.filled()));
        if let Some((p, inliers)) = self.chosen {
            chart
                .draw_series(std::iter::once(Circle::new((p[0], p[1]), 7, TRUTH.filled())))
                .map_err(e)?
                .label(format!("chosen threshold ({inliers} inliers)"))
                .legend(|(x, y)| Circle::new((x + 10, y), 6, TRUTH.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, 15)
    }
}

/// The confidence curve of a run: TSR (%) against PSR − TSR (points), one blue dot per
/// threshold on the RANSAC inliers, joined in threshold order, the chosen threshold (with its
/// inlier count) as a red dot. Both axes 0–100 on one scale, so the two costs read alike.
/// Writes `path` (PNG) and the SVG beside it, and returns both.
pub fn confidence_curve(
    path: &Path,
    title: &str,
    points: &[[f64; 2]],
    chosen: Option<([f64; 2], usize)>,
) -> Result<Vec<PathBuf>> {
    render(path, &Confidence { title, points, chosen })
}
