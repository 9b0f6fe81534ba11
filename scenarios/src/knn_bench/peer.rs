//! The peer reference of `koala bench knn`: usearch's HNSW (f32 and i8), run through its Python
//! package by `scripts/usearch_knn_reference.py` on the same rows and queries.

use std::path::Path;

use koala_localize::geometry::Neighbor;
use serde::Deserialize;

use super::DataSet;

/// The script, built in so that the bench runs from any folder.
const SCRIPT: &str = include_str!("../../../scripts/usearch_knn_reference.py");

/// One index setting the peer measured.
pub struct PeerRow {
    /// `usearch-hnsw-f32` or `usearch-hnsw-i8`.
    pub index: String,
    /// `expansion_search`.
    pub ef: usize,
    /// Build seconds.
    pub build_s: f64,
    /// Median latency per query, µs.
    pub median_us: f64,
    /// 95th percentile latency, µs.
    pub p95_us: f64,
    /// µs per query when all are searched in one call on one thread.
    pub batch_us: f64,
    /// The rows found for each query (distances are not compared, so they are 0).
    pub neighbors: Vec<Vec<Neighbor>>,
}

#[derive(Deserialize)]
struct Output {
    version: String,
    runs: Vec<Run>,
}

#[derive(Deserialize)]
struct Run {
    index: String,
    ef: usize,
    build_s: f64,
    median_us: f64,
    p95_us: f64,
    batch_us: f64,
    keys: Vec<Vec<u64>>,
}

/// Runs the script with `python` on `set`; the rows and the usearch version. Errors are one
/// line for the report's notes (no usearch installed, the script failed).
pub fn usearch(
    python: &Path,
    set: &DataSet,
    k: usize,
    efs: &[usize],
    threads: usize,
) -> std::result::Result<(Vec<PeerRow>, String), String> {
    if efs.is_empty() {
        return Err("no --peer-ef values".into());
    }
    let dir = tempfile::tempdir().map_err(|e| format!("temporary folder: {e}"))?;
    let rows = dir.path().join("rows.npy");
    let queries = dir.path().join("queries.npy");
    let script = dir.path().join("usearch_knn_reference.py");
    crate::npy::write(&rows, &[set.len(), set.dim], &set.rows).map_err(|e| e.to_string())?;
    crate::npy::write(&queries, &[set.queries.len() / set.dim, set.dim], &set.queries)
        .map_err(|e| e.to_string())?;
    std::fs::write(&script, SCRIPT).map_err(|e| format!("{}: {e}", script.display()))?;
    let efs = efs.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    let out = std::process::Command::new(python)
        .arg(&script)
        .arg(&rows)
        .arg(&queries)
        .arg(k.to_string())
        .arg(threads.max(1).to_string())
        .arg(efs)
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!("{} failed: {}", python.display(), err.lines().last().unwrap_or("")));
    }
    let parsed: Output = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("{} printed no report: {e}", python.display()))?;
    let rows = parsed
        .runs
        .into_iter()
        .map(|r| PeerRow {
            index: r.index,
            ef: r.ef,
            build_s: r.build_s,
            median_us: r.median_us,
            p95_us: r.p95_us,
            batch_us: r.batch_us,
            // usearch pads a short answer with the max key; those never match a row.
            neighbors: r
                .keys
                .into_iter()
                .map(|ks| ks.into_iter().filter_map(|v| u32::try_from(v).ok()).map(|v| (v, 0.0)).collect())
                .collect(),
        })
        .collect();
    Ok((rows, parsed.version))
}
