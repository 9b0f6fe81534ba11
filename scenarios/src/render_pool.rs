//! The one parallel render loop: a run's frames on the rayon pool, [`FRAMES_PER_TASK`]
//! consecutive frames a task, each worker thread keeping its tile cache across tasks and
//! calls. `koala synth` writes what it renders; the runner's in-memory front end localizes it.
//! A cache changes speed, never values, so which worker renders which frame does not show.

use std::sync::{Arc, Mutex};

use koala_synth::camera::Camera;
use koala_synth::{Floor, TileCache};
use rayon::prelude::*;

use crate::error::Result;

/// Consecutive frames one worker renders with one tile cache (they share most floor tiles).
pub(crate) const FRAMES_PER_TASK: usize = 24;

/// Tile caches for one floor, one per worker thread of the pool it is used on.
pub(crate) struct RenderPool<'a> {
    camera: &'a Camera,
    floor: &'a Arc<Floor>,
    caches: Vec<Mutex<Option<TileCache>>>,
}

impl<'a> RenderPool<'a> {
    /// Caches for the current rayon pool's threads; none is filled before it is needed.
    pub(crate) fn new(camera: &'a Camera, floor: &'a Arc<Floor>) -> Self {
        let threads = rayon::current_num_threads().max(1);
        Self { camera, floor, caches: (0..threads).map(|_| Mutex::new(None)).collect() }
    }

    /// `render(cache, index)` of every index, in parallel, the results in index order.
    pub(crate) fn map<T: Send>(
        &self,
        indices: &[u64],
        render: impl Fn(&mut TileCache, u64) -> Result<T> + Sync,
    ) -> Result<Vec<T>> {
        Ok(indices
            .par_chunks(FRAMES_PER_TASK)
            .map(|task| {
                // A worker waiting inside a nested parallel call (the floor draws tiles in
                // parallel) may pick up another task: its own cache is then busy, and that task
                // renders with a fresh one instead of deadlocking on the lock.
                let slot = rayon::current_thread_index().unwrap_or(0) % self.caches.len();
                let mut fresh = None;
                let mut guard = self.caches[slot].try_lock().ok();
                let cache = match guard.as_deref_mut() {
                    Some(held) => held.get_or_insert_with(|| self.camera.tile_cache(Arc::clone(self.floor))),
                    None => fresh.insert(self.camera.tile_cache(Arc::clone(self.floor))),
                };
                task.iter().map(|&k| render(cache, k)).collect::<Result<Vec<_>>>()
            })
            .collect::<Result<Vec<Vec<T>>>>()?
            .into_iter()
            .flatten()
            .collect())
    }
}
