//! A floor map's views rendered a column at a time, one worker per strip of columns.
//!
//! Neighbouring views of one grid column share most of their floor tiles, and so do
//! neighbouring columns. So each worker starts on its own contiguous strip of a chunk's
//! columns (balanced by views) and renders it column after column with its own tile cache,
//! which is sized to hold two columns' tiles. A worker whose strip is done takes columns from
//! the far end of the strip with the most columns left, walking back towards its owner, so the
//! columns it renders stay neighbours. The caches persist across chunks: worker `w` starts
//! each chunk on strip `w`, near the stretch of floor it rendered in the chunk before.
//!
//! A cache changes speed, never values, so which worker renders which view does not show in
//! the results: they come back in the columns' order.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex, PoisonError};

use koala_synth::camera::Camera;
use koala_synth::{Floor, TileCache};

use crate::error::Result;

/// The tallest span of view centres the caches of two workers are sized for, metres: about 21
/// rows of the paper camera's views (18.4 mm apart), under 1 GB of tiles a worker. With more
/// workers each cache gets its share of twice this, so the caches stay under about 2 GB
/// together. A chunk's column taller than its span still renders, reusing fewer of the
/// previous column's tiles.
pub(super) const MAX_SPAN_M: f64 = 0.4;

/// Tile caches, one per worker of the current rayon pool, kept across calls.
pub(super) struct StripPool<'a> {
    camera: &'a Camera,
    floor: &'a Arc<Floor>,
    /// What each cache must hold besides one view: the centres of two columns of views.
    extent_m: [f64; 2],
    caches: Vec<Mutex<Option<TileCache>>>,
    /// Tiles drawn by every cache, counted as each column is done.
    tiles_drawn: AtomicU64,
}

impl<'a> StripPool<'a> {
    /// Caches for views `step_m` apart whose chunks hold up to `rows` views of one column.
    pub(super) fn new(camera: &'a Camera, floor: &'a Arc<Floor>, step_m: [f64; 2], rows: u64) -> Self {
        let threads = rayon::current_num_threads().max(1);
        let span_y =
            (rows.saturating_sub(1) as f64 * step_m[1]).min(MAX_SPAN_M * 2.0 / threads.max(2) as f64);
        Self {
            camera,
            floor,
            extent_m: [step_m[0], span_y],
            caches: (0..threads).map(|_| Mutex::new(None)).collect(),
            tiles_drawn: AtomicU64::new(0),
        }
    }

    /// Floor tiles drawn so far by every cache, up to the last column done.
    pub(super) fn tiles_drawn(&self) -> u64 {
        self.tiles_drawn.load(Relaxed)
    }

    /// `render(cache, view)` of every view of `columns` (each a grid column's views in the
    /// order to render them, the columns in band order), one result a view in the same layout.
    /// `done(n)` is called as each column's `n` views are done. After a failure the workers
    /// stop taking columns (one taken at that moment still renders), and the error returned is
    /// that of the first failing column, in `columns`' order, among those that ran: with two
    /// failing columns, which one ran can depend on the scheduling.
    pub(super) fn map<T: Send>(
        &self,
        columns: &[Vec<u64>],
        render: impl Fn(&mut TileCache, u64) -> Result<T> + Sync,
        done: &(dyn Fn(u64) + Sync),
    ) -> Result<Vec<Vec<T>>> {
        let workers = self.caches.len().min(columns.len()).max(1);
        let strips = Mutex::new(strips(columns, workers));
        let failed = AtomicBool::new(false);
        let results: Vec<Mutex<Option<Result<Vec<T>>>>> = columns.iter().map(|_| Mutex::new(None)).collect();
        rayon::scope(|s| {
            for w in 0..workers {
                let (strips, failed, results, render) = (&strips, &failed, &results, &render);
                s.spawn(move |_| {
                    let mut guard = self.caches[w].lock().unwrap_or_else(PoisonError::into_inner);
                    let cache = guard.get_or_insert_with(|| {
                        self.camera.tile_cache_spanning(Arc::clone(self.floor), self.extent_m)
                    });
                    while !failed.load(Relaxed) {
                        let Some(c) = take(&mut strips.lock().unwrap_or_else(PoisonError::into_inner), w)
                        else {
                            break;
                        };
                        let before = cache.tiles_drawn();
                        let r = columns[c].iter().map(|&v| render(cache, v)).collect::<Result<Vec<T>>>();
                        self.tiles_drawn.fetch_add(cache.tiles_drawn() - before, Relaxed);
                        if r.is_err() {
                            failed.store(true, Relaxed);
                        } else {
                            done(columns[c].len() as u64);
                        }
                        *results[c].lock().unwrap_or_else(PoisonError::into_inner) = Some(r);
                    }
                });
            }
        });
        let mut out = Vec::with_capacity(columns.len());
        for r in results {
            match r.into_inner().unwrap_or_else(PoisonError::into_inner) {
                Some(Ok(views)) => out.push(views),
                Some(Err(e)) => return Err(e),
                // Not started: only after a failure, whose error comes later in this loop.
                None => {}
            }
        }
        assert_eq!(out.len(), columns.len(), "a column was left out with no column failing");
        Ok(out)
    }
}

/// `columns` cut into `workers` contiguous strips `[lo, hi)` with about as many views each.
fn strips(columns: &[Vec<u64>], workers: usize) -> Vec<(usize, usize)> {
    let total: usize = columns.iter().map(Vec::len).sum();
    let mut bounds = vec![0usize];
    let mut sum = 0usize;
    for (c, column) in columns.iter().enumerate() {
        sum += column.len();
        // Close strip k after the column that brings the views to k/workers of the total.
        while bounds.len() < workers && sum * workers >= total * bounds.len() {
            bounds.push(c + 1);
        }
    }
    while bounds.len() <= workers {
        bounds.push(columns.len());
    }
    bounds.windows(2).map(|b| (b[0], b[1])).collect()
}

/// The next column for worker `w`: the near end of its own strip, else the far end of the
/// strip with the most columns left (the lowest such strip on ties); `None` when all are done.
fn take(strips: &mut [(usize, usize)], w: usize) -> Option<usize> {
    let (lo, hi) = strips[w];
    if lo < hi {
        strips[w].0 += 1;
        return Some(lo);
    }
    let (victim, &(lo, hi)) =
        strips.iter().enumerate().max_by_key(|&(i, &(lo, hi))| (hi - lo, std::cmp::Reverse(i)))?;
    (lo < hi).then(|| {
        strips[victim].1 -= 1;
        hi - 1
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn columns(sizes: &[usize]) -> Vec<Vec<u64>> {
        let mut v = 0;
        sizes
            .iter()
            .map(|&n| {
                let c = (v..v + n as u64).collect();
                v += n as u64;
                c
            })
            .collect()
    }

    #[test]
    fn a_tall_chunk_draws_each_floor_tile_about_once() {
        use crate::from_floor::ViewGrid;
        let scenario = crate::load("ci-small").unwrap();
        let world = crate::synth::World::new(&scenario).unwrap();
        let cal = crate::localization::pixel_calibration(&world.camera.calibration());
        let region = [0.0, 0.0, 0.3, 0.2];
        let grid = ViewGrid::new(region, &cal).unwrap();
        let views: Vec<u64> = (0..grid.views()).collect();
        let columns = grid.band_columns(&views);
        let g = &world.camera.config().geometry;
        let half = [g.footprint_width_m / 2.0, g.footprint_height_m / 2.0];
        // Two workers, as on the 2-core machines the floor maps are built on.
        let threads = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (out, drawn) = threads.install(|| {
            let pool = StripPool::new(&world.camera, &world.floor, grid.step_m, grid.cells[1]);
            let out = pool
                .map(
                    &columns,
                    |cache, v| {
                        let c = grid.centre(v);
                        cache.prefetch([c[0] - half[0], c[1] - half[1]], [c[0] + half[0], c[1] + half[1]]);
                        Ok(v)
                    },
                    &|_| {},
                )
                .unwrap();
            (out, pool.tiles_drawn())
        });
        assert_eq!(out, columns, "the results come back in the columns' layout");
        // Every tile under the views' footprints, each drawn once.
        let tile_m = world.camera.texel_m() * koala_synth::camera::TILE_PX as f64;
        let span = |lo: f64, hi: f64| (hi / tile_m).floor() - (lo / tile_m).floor() + 1.0;
        let (first, last) = (grid.centre(0), grid.centre(grid.views() - 1));
        let least = span(first[0] - half[0], last[0] + half[0]) * span(first[1] - half[1], last[1] + half[1]);
        // The figure docs/from-floor-maps.md quotes (`-- a_tall_chunk --nocapture`).
        eprintln!("{drawn} tiles drawn, {least} under the views, {:.3}×", drawn as f64 / least);
        assert!(
            (drawn as f64) <= 1.12 * least,
            "{drawn} tiles drawn for {} views, {least} under their footprints",
            grid.views()
        );
    }

    #[test]
    fn strips_cover_every_column_once_with_about_equal_views() {
        for (sizes, workers) in [
            (vec![2, 2, 2, 2, 2, 2], 2),
            (vec![1, 2, 1, 2, 1, 2, 1], 2),
            (vec![5], 3),
            (vec![3, 3, 3, 3, 3, 3, 3, 3, 3, 3], 4),
            (vec![], 2),
        ] {
            let s = strips(&columns(&sizes), workers);
            assert_eq!(s.len(), workers, "{sizes:?}");
            assert_eq!(s[0].0, 0);
            assert_eq!(s[workers - 1].1, sizes.len());
            assert!(s.windows(2).all(|p| p[0].1 == p[1].0), "{s:?}");
            let views: Vec<usize> = s.iter().map(|&(lo, hi)| sizes[lo..hi].iter().sum()).collect();
            let total: usize = sizes.iter().sum();
            let most = sizes.iter().copied().max().unwrap_or(0);
            for n in &views {
                assert!(n.abs_diff(total / workers) <= most, "{sizes:?} {views:?}");
            }
        }
    }

    #[test]
    fn a_worker_done_with_its_strip_walks_back_from_the_far_end_of_the_fullest() {
        let mut s = vec![(0, 2), (2, 7), (7, 8)];
        let order0: Vec<_> = std::iter::from_fn(|| take(&mut s, 0)).take(4).collect();
        assert_eq!(order0, vec![0, 1, 6, 5]);
        assert_eq!(take(&mut s, 2), Some(7));
        assert_eq!(take(&mut s, 1), Some(2));
        assert_eq!(take(&mut s, 1), Some(3));
        assert_eq!(take(&mut s, 2), Some(4));
        assert_eq!(take(&mut s, 0), None);
        assert_eq!(take(&mut s, 1), None);
    }
}
