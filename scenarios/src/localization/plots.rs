//! The plots of a run: a trajectory plot per evaluation run and a map view.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use koala_localize::{PixelCalibration, Pose2};

use super::localizing::TruthRow;
use super::run::RunOutput;
use crate::error::Result;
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

/// Writes the plots of a run: one trajectory plot per evaluation run (`trajectory-RUN.png`),
/// a map view of the first localized frame (`map-view.png`) and the confidence curve
/// (`confidence.png`, see [`crate::plot::confidence_curve`]). Returns the files written.
pub fn plot_run(out_dir: &Path, output: &RunOutput) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mut runs: Vec<&str> = output.truth.iter().map(|t| t.run.as_str()).collect();
    runs.dedup();
    let by_key: BTreeMap<(&str, u64), &PredictionRow> =
        output.predictions.iter().map(|r| ((r.run.as_str(), r.index), r)).collect();
    for run in &runs {
        let rows: Vec<&TruthRow> = output.truth.iter().filter(|t| t.run == *run).collect();
        let truth: Vec<[f64; 2]> =
            rows.iter().map(|t| [t.truth.translation.x, t.truth.translation.y]).collect();
        let predicted: Vec<Option<[f64; 2]>> = rows
            .iter()
            .map(|t| by_key.get(&(t.run.as_str(), t.index)).and_then(|r| r.predicted).map(|p| [p[0], p[1]]))
            .collect();
        let path = out_dir.join(format!("trajectory-{run}.png"));
        crate::plot::trajectory(&path, &truth, &predicted)?;
        written.push(path);
    }
    let map = output.map();
    let shown = output
        .truth
        .iter()
        .find(|t| by_key.get(&(t.run.as_str(), t.index)).is_some_and(|r| r.predicted.is_some()))
        .or_else(|| output.truth.first());
    if let Some(t) = shown {
        let points: Vec<[f64; 2]> = map.keypoints.iter().map(|k| k.position_in_world_m).collect();
        let estimate = by_key.get(&(t.run.as_str(), t.index)).and_then(|r| r.predicted).map(pose3);
        let matches =
            by_key.get(&(t.run.as_str(), t.index)).map(|r| r.matched_map_points.clone()).unwrap_or_default();
        let path = out_dir.join("map-view.png");
        crate::plot::map_view(
            &path,
            &points,
            &matches,
            estimate.map(|e| footprint(&map.calibration, &e)),
            footprint(&map.calibration, &t.truth),
        )?;
        written.push(path);
    }
    let curve = &output.report.confidence;
    let point = |p: &koala_localize::geometry::ConfidencePoint| [p.wrong_points(), 100.0 * p.tsr];
    let path = out_dir.join("confidence.png");
    crate::plot::confidence_curve(
        &path,
        &curve.points.iter().map(point).collect::<Vec<_>>(),
        curve.threshold.as_ref().map(point),
    )?;
    written.push(path);
    Ok(written)
}
