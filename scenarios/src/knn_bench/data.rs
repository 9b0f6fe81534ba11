//! The data sets of `koala bench knn`: random unit vectors, `.npy` files, and the descriptors
//! of a scenario's frames rendered here (SIFT or SIM-3).

use std::path::Path;
use std::sync::Arc;

use koala_localize::geometry::normalize;
use koala_localize::{Extractor, Method, PixelCalibration, RgbImageView};
use koala_synth::dataset::RunKind;
use koala_synth::rng::{derive_seed, hash_unit, mix64};
use rayon::prelude::*;

use super::Progress;
use crate::render_pool::RenderPool;
use crate::synth::{PreparedRun, World};
use crate::{Result, ScenarioError};

/// Frames rendered and described at once (bounds memory).
const RENDER_BATCH: usize = 64;

/// One data set: index rows and queries.
pub struct DataSet {
    /// Name in the report, e.g. `random`, `ci-small SIFT`, a file name.
    pub name: String,
    /// `random`, `real`, or `real + bootstrap`.
    pub source: &'static str,
    /// Dimension of every row.
    pub dim: usize,
    /// Index rows, `n × dim`.
    pub rows: Vec<f32>,
    /// Query rows, `m × dim`.
    pub queries: Vec<f32>,
}

impl DataSet {
    /// Index rows.
    pub fn len(&self) -> usize {
        self.rows.len() / self.dim
    }

    /// Whether there are no index rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The first `n` index rows (all when there are fewer), the same queries.
    pub fn prefix(&self, n: usize) -> DataSet {
        DataSet {
            name: self.name.clone(),
            source: self.source,
            dim: self.dim,
            rows: self.rows[..n.min(self.len()) * self.dim].to_vec(),
            queries: self.queries.clone(),
        }
    }
}

/// `n` unit vectors of dimension `dim`: Gaussian components (Box–Muller on counter hashes of
/// the seed, the stream and the element index), normalised. The same for any thread count.
pub fn random_unit_rows(n: usize, dim: usize, seed: u64, stream: &str) -> Vec<f32> {
    let base = derive_seed(seed, stream, &[dim as u64]);
    let mut v = vec![0.0f32; n * dim];
    v.par_chunks_mut(dim).enumerate().for_each(|(i, row)| {
        for (d, x) in row.iter_mut().enumerate() {
            *x = gaussian(base, (i * dim + d) as u64) as f32;
        }
        normalize(row);
    });
    v
}

/// A standard normal value, from counter hashes of `base` and `index` (Box–Muller).
fn gaussian(base: u64, index: u64) -> f64 {
    let h = mix64(base ^ mix64(index));
    let u1 = 1.0 - hash_unit(h);
    let u2 = hash_unit(mix64(h ^ 0x5bd1_e995));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Rows whose nearest-neighbour distance sets the bootstrap's noise (a seeded sample).
const BOOTSTRAP_SAMPLE: usize = 500;

/// `set` extended to `n` rows by a smoothed bootstrap: after its own rows, row `r` is row
/// `(r - len) mod len` plus Gaussian noise, renormalised. The noise has σ = d̃ / √dim per
/// component, where d̃ is the median Euclidean distance from a sampled row to its nearest
/// other row, so a copy lies about as far from its source as the source's nearest real
/// neighbour: the copies fill the space between the real rows at the real rows' own scale
/// instead of stacking on them. The queries are unchanged. Returns the set and d̃.
pub fn bootstrap(
    set: &DataSet,
    n: usize,
    seed: u64,
) -> std::result::Result<(DataSet, f64), koala_localize::LocalizeError> {
    use koala_localize::geometry::{BruteForceIndex, KnnIndex};
    let (dim, len) = (set.dim, set.len());
    let picked =
        sample_indices(len, BOOTSTRAP_SAMPLE.min(len), derive_seed(seed, "bench-knn-bootstrap", &[]));
    let probe = gather(&set.rows, dim, &picked);
    let found = BruteForceIndex::new(&set.rows, dim)?.search(&probe, 2)?;
    let mut nn: Vec<f64> = found
        .iter()
        .zip(&picked)
        .filter_map(|(hits, &i)| hits.iter().find(|h| h.0 as usize != i).map(|h| h.0 as usize))
        .zip(&picked)
        .map(|(j, &i)| {
            let (a, b) = (&set.rows[i * dim..(i + 1) * dim], &set.rows[j * dim..(j + 1) * dim]);
            a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    nn.sort_by(f64::total_cmp);
    let spread = nn.get(nn.len() / 2).copied().unwrap_or(0.0);
    let sigma = spread / (dim as f64).sqrt();
    let base = derive_seed(seed, "bench-knn-bootstrap-noise", &[dim as u64]);
    let mut rows = set.rows.clone();
    let extra = n.saturating_sub(len);
    rows.resize((len + extra) * dim, 0.0);
    rows[len * dim..].par_chunks_mut(dim).enumerate().for_each(|(e, row)| {
        let src = e % len.max(1);
        let r = (len + e) as u64;
        for (d, x) in row.iter_mut().enumerate() {
            *x = (f64::from(set.rows[src * dim + d]) + sigma * gaussian(base, r * dim as u64 + d as u64))
                as f32;
        }
        normalize(row);
    });
    let name = format!("{} + bootstrap", set.name);
    Ok((DataSet { name, source: "real + bootstrap", dim, rows, queries: set.queries.clone() }, spread))
}

/// Splits `n` rows into index rows and `min(queries, n / 2)` held-out query rows (a seeded
/// sample); the index keeps the others in file order.
pub fn held_out(path: &Path, data: Vec<f32>, dim: usize, queries: usize, seed: u64) -> Result<DataSet> {
    let n = data.len() / dim;
    if n < 2 {
        return Err(ScenarioError::Invalid {
            path: path.to_path_buf(),
            field: "shape".into(),
            reason: format!("{n} rows; at least 2 are needed (index and queries)"),
        });
    }
    let m = queries.min(n / 2);
    let picked = sample_indices(n, m, derive_seed(seed, "bench-knn-held-out", &[]));
    let mut is_query = vec![false; n];
    for &i in &picked {
        is_query[i] = true;
    }
    let mut rows = Vec::with_capacity((n - m) * dim);
    for (i, r) in data.chunks_exact(dim).enumerate() {
        if !is_query[i] {
            rows.extend_from_slice(r);
        }
    }
    let q = gather(&data, dim, &picked);
    Ok(DataSet { name: file_name(path), source: "real", dim, rows, queries: q })
}

/// The file name of `path` for the report.
pub fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |f| f.to_string_lossy().into_owned())
}

/// Rows `picked` of `data`, in that order.
fn gather(data: &[f32], dim: usize, picked: &[usize]) -> Vec<f32> {
    let mut q = Vec::with_capacity(picked.len() * dim);
    for &i in picked {
        q.extend_from_slice(&data[i * dim..(i + 1) * dim]);
    }
    q
}

/// `m` distinct indices of `0..n` (a partial Fisher–Yates shuffle on counter hashes), in
/// sample order.
pub fn sample_indices(n: usize, m: usize, seed: u64) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..n).collect();
    for i in 0..m.min(n) {
        let j = i + (mix64(seed ^ mix64(i as u64)) % (n - i) as u64) as usize;
        perm.swap(i, j);
    }
    perm.truncate(m.min(n));
    perm
}

/// Which descriptor a scenario data set uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneDescriptor {
    /// sift-sift's SIFT (128-d, at most 70 a frame).
    Sift,
    /// seg-sim-3's SEG keypoints and SIM-3 descriptors (30-d), on the auto ONNX backend.
    SegSim3,
}

impl SceneDescriptor {
    fn method(self) -> Method {
        match self {
            SceneDescriptor::Sift => Method::SiftSift,
            SceneDescriptor::SegSim3 => Method::SegSim3,
        }
    }

    fn label(self) -> &'static str {
        match self {
            SceneDescriptor::Sift => "SIFT",
            SceneDescriptor::SegSim3 => "SIM-3",
        }
    }
}

/// Descriptors of a scenario's frames rendered here: every mapping frame's as the index, and
/// as queries a seeded sample of the descriptors of evenly spaced evaluation frames. Returns
/// the set and a note for the report.
pub fn scenario_descriptors(
    name: &str,
    describer: SceneDescriptor,
    options: &koala_localize::ExtractorOptions,
    queries: usize,
    seed: u64,
    progress: &dyn Progress,
) -> Result<(DataSet, String)> {
    let scenario = crate::load(name)?;
    let world = World::new(&scenario)?;
    let method = describer.method();
    let extractor = method
        .extractor_with(&PixelCalibration::paper(), options)
        .map_err(|e| ScenarioError::Localize { context: format!("bench knn: {method}"), source: e })?;
    let mut map_frames = Vec::new();
    let mut eval_frames = Vec::new();
    let mut eval_names = Vec::new();
    for plan in scenario.runs()? {
        let kind = plan.kind;
        if kind == RunKind::Evaluation {
            eval_names.push(plan.name.clone());
        }
        let run = Arc::new(PreparedRun::new(&scenario, &world.camera, plan)?);
        for &k in &run.frame_indices {
            match kind {
                RunKind::Mapping => map_frames.push((Arc::clone(&run), k)),
                RunKind::Evaluation => eval_frames.push((Arc::clone(&run), k)),
                RunKind::Imported => {}
            }
        }
    }
    if map_frames.is_empty() || eval_frames.is_empty() {
        return Err(ScenarioError::Bench(format!(
            "scenario `{}` needs mapping and evaluation runs for `koala bench knn`",
            scenario.name
        )));
    }
    // Render about twice the evaluation frames the queries need (SEG and SIFT find 30-70
    // keypoints a frame), evenly spaced.
    let wanted = queries.div_ceil(35).clamp(1, eval_frames.len());
    let eval_pick: Vec<_> =
        (0..wanted).map(|j| eval_frames[j * eval_frames.len() / wanted].clone()).collect();
    progress.start(&format!("{} frames", scenario.name), (map_frames.len() + wanted) as u64);
    let rows = describe_frames(&world, &extractor, &map_frames, progress)?;
    let pool_q = describe_frames(&world, &extractor, &eval_pick, progress)?;
    progress.finish();
    let dim = match describer {
        SceneDescriptor::Sift => 128,
        SceneDescriptor::SegSim3 => 30,
    };
    let available = pool_q.len() / dim;
    if rows.is_empty() || available == 0 {
        return Err(ScenarioError::Bench(format!(
            "scenario `{}`: {method} found no keypoints in its frames",
            scenario.name
        )));
    }
    let picked =
        sample_indices(available, queries.min(available), derive_seed(seed, "bench-knn-queries", &[]));
    let q = gather(&pool_q, dim, &picked);
    let label = describer.label();
    let note = format!(
        "{} {label}: real descriptors of frames rendered here ({method}'s): {} rows from all {} mapping \
         frames; {} queries sampled from the {available} descriptors of {wanted} evenly spaced evaluation \
         frames (runs {}).",
        scenario.name,
        rows.len() / dim,
        map_frames.len(),
        picked.len(),
        eval_names.join(", ")
    );
    Ok((DataSet { name: format!("{} {label}", scenario.name), source: "real", dim, rows, queries: q }, note))
}

/// Renders and describes frames in parallel, in order; the descriptors of all, row-major. The
/// frames are rendered by the runner's and `koala synth`'s loop ([`RenderPool`]), one pool per
/// run of consecutive frames.
fn describe_frames(
    world: &World,
    extractor: &Extractor,
    frames: &[(Arc<PreparedRun>, u64)],
    progress: &dyn Progress,
) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    for group in frames.chunk_by(|a, b| Arc::ptr_eq(&a.0, &b.0)) {
        let run = &group[0].0;
        let pool = RenderPool::new(&world.camera, world.floor_for(&run.plan));
        let indices: Vec<u64> = group.iter().map(|(_, k)| *k).collect();
        for batch in indices.chunks(RENDER_BATCH) {
            let described = pool.map(batch, |tiles, k| -> Result<Vec<f32>> {
                let frame = run.render_frame_with(&world.camera, tiles, k, false);
                let mut d = Vec::new();
                if let Some(view) = RgbImageView::new(frame.width_px, frame.height_px, &frame.rgb) {
                    let (_, desc) = extractor.extract(view).map_err(|e| ScenarioError::Localize {
                        context: format!("bench knn: {} frame {k}", run.plan.name),
                        source: e,
                    })?;
                    d = desc.data;
                }
                progress.inc();
                Ok(d)
            })?;
            out.extend(described.into_iter().flatten());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_rows_are_unit_and_seeded_and_samples_distinct() {
        let a = random_unit_rows(50, 7, 1, "s");
        assert_eq!(a, random_unit_rows(50, 7, 1, "s"));
        assert_ne!(a, random_unit_rows(50, 7, 2, "s"));
        for r in a.chunks_exact(7) {
            let n: f32 = r.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-5);
        }
        let mut s = sample_indices(100, 40, 9);
        assert_eq!(s, sample_indices(100, 40, 9));
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 40);
    }

    #[test]
    fn bootstrap_keeps_the_rows_and_adds_unit_copies_near_their_source() {
        let rows = random_unit_rows(300, 6, 3, "b");
        let set = DataSet {
            name: "x".into(),
            source: "real",
            dim: 6,
            rows: rows.clone(),
            queries: rows[..12].to_vec(),
        };
        let (big, spread) = bootstrap(&set, 1000, 1).unwrap();
        assert_eq!(big.len(), 1000);
        assert_eq!(&big.rows[..rows.len()], &rows[..]);
        assert!(spread > 0.0);
        for (e, r) in big.rows[rows.len()..].chunks_exact(6).enumerate() {
            let n: f32 = r.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-5);
            let src = &rows[(e % 300) * 6..(e % 300 + 1) * 6];
            let d: f32 = r.iter().zip(src).map(|(a, b)| (a - b).powi(2)).sum::<f32>().sqrt();
            assert!(d > 0.0 && f64::from(d) < 4.0 * spread, "copy {e}: {d} vs {spread}");
        }
        assert_eq!(bootstrap(&set, 1000, 1).unwrap().0.rows, big.rows);
    }

    #[test]
    fn held_out_queries_leave_the_index() {
        let data: Vec<f32> = (0..20).map(|v| v as f32).collect();
        let set = held_out(Path::new("x.npy"), data, 2, 3, 5).unwrap();
        assert_eq!((set.len(), set.queries.len() / 2), (7, 3));
        for q in set.queries.chunks_exact(2) {
            assert!(!set.rows.chunks_exact(2).any(|r| r == q));
        }
        assert!(held_out(Path::new("x.npy"), vec![1.0, 2.0], 2, 3, 5).is_err());
    }
}
