//! The plots of a run: a trajectory plot per evaluation run, a map view and the confidence curve.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use koala_localize::geometry::MetricsConfig;
use koala_localize::{PixelCalibration, Pose2};

use super::localizing::TruthRow;
use super::run::RunOutput;
use crate::error::Result;
use crate::plot::{FrameMark, MapViewFrame};
use crate::predictions::PredictionRow;
use crate::synth::pose3;

/// The four image corners of a frame in the world, for footprint plots.
pub fn footprint(cal: &PixelCalibration, world_from_camera: &Pose2) -> [[f64; 2]; 4] {
    let (w, h) = (f64::from(cal.width_px) - 0.5, f64::from(cal.height_px) - 0.5);
    [[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]].map(|px| {
        let p = cal.pixel_to_camera(px);
        let q = world_from_camera * nalgebra::Point2::new(p[0], p[1]);
        [q.x, q.y]
    })
}

/// Writes the plots of a run, each as PNG and SVG: one trajectory plot per evaluation run
/// (`trajectory-RUN`), a map view of the first localized frame (`map-view`) and the confidence
/// curve (`confidence`, see [`crate::plot::confidence_curve`]). Returns the files written.
pub fn plot_run(out_dir: &Path, output: &RunOutput) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let method = &output.report.method;
    let metrics = MetricsConfig::default();
    let mut runs: Vec<&str> = output.truth.iter().map(|t| t.run.as_str()).collect();
    runs.dedup();
    let by_key: BTreeMap<(&str, u64), &PredictionRow> =
        output.predictions.iter().map(|r| ((r.run.as_str(), r.index), r)).collect();
    for run in &runs {
        let rows: Vec<&TruthRow> = output.truth.iter().filter(|t| t.run == *run).collect();
        let truth: Vec<[f64; 2]> =
            rows.iter().map(|t| [t.truth.translation.x, t.truth.translation.y]).collect();
        let marks: Vec<FrameMark> = rows
            .iter()
            .map(|t| match by_key.get(&(t.run.as_str(), t.index)).and_then(|r| r.predicted) {
                None => FrameMark::Missing,
                Some(p) if metrics.is_true_success(&pose3(p), &t.truth) => FrameMark::Success([p[0], p[1]]),
                Some(p) => FrameMark::Wrong([p[0], p[1]]),
            })
            .collect();
        let path = out_dir.join(format!("trajectory-{run}.png"));
        let title = format!("{run}: {method}, predictions against the ground truth");
        written.extend(crate::plot::trajectory(&path, &title, &truth, &marks)?);
    }
    let map = output.map();
    let shown = output
        .truth
        .iter()
        .find(|t| by_key.get(&(t.run.as_str(), t.index)).is_some_and(|r| r.predicted.is_some()))
        .or_else(|| output.truth.first());
    if let Some(t) = shown {
        let points: Vec<[f64; 2]> = map.keypoints.iter().map(|k| k.position_in_world_m).collect();
        let row = by_key.get(&(t.run.as_str(), t.index));
        let estimate = row.and_then(|r| r.predicted).map(pose3);
        let placed = estimate.unwrap_or(t.truth);
        let frame = MapViewFrame {
            keypoints: row
                .map(|r| {
                    r.keypoints_in_camera_m
                        .iter()
                        .map(|c| {
                            let q = placed * nalgebra::Point2::new(c[0], c[1]);
                            [q.x, q.y]
                        })
                        .collect()
                })
                .unwrap_or_default(),
            matches: row.map(|r| r.matched_map_points.clone()).unwrap_or_default(),
            inliers: row
                .map(|r| {
                    r.matched_map_points
                        .iter()
                        .zip(&r.inlier_mask)
                        .filter(|(_, k)| **k)
                        .map(|(p, _)| *p)
                        .collect()
                })
                .unwrap_or_default(),
            estimated_footprint: estimate.map(|e| footprint(&map.calibration, &e)),
            true_footprint: footprint(&map.calibration, &t.truth),
        };
        let path = out_dir.join("map-view.png");
        let title = format!("{} frame {}: {method}, the map around it", t.run, t.index);
        written.extend(crate::plot::map_view(&path, &title, &points, &frame)?);
    }
    let curve = &output.report.confidence;
    let point = |p: &koala_localize::geometry::ConfidencePoint| [p.wrong_points(), 100.0 * p.tsr];
    let path = out_dir.join("confidence.png");
    let title = format!("{method}: TSR against wrong answers, by RANSAC inlier threshold");
    written.extend(crate::plot::confidence_curve(
        &path,
        &title,
        &curve.points.iter().map(point).collect::<Vec<_>>(),
        curve.threshold.as_ref().map(|p| (point(p), p.min_inliers)),
    )?);
    Ok(written)
}
