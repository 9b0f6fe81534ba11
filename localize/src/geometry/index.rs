//! The choice of a map's kNN index: the exact [`BruteForceIndex`] or the approximate
//! [`IvfIndex`] ([`IndexConfig`], [`MapIndex`]), and the automatic setting by map size.

use serde::{Deserialize, Serialize};

use super::ivf::{IvfIndex, IvfParams, MAX_NLIST};
use super::knn::{BruteForceIndex, KnnIndex, Neighbor};
use crate::error::Result;

/// Maps of at most this many rows get the exact index under [`IndexConfig::Auto`]: there a
/// frame's 70 queries take about 50 ms (128-d), no more than extracting them, and results stay
/// those of exact search.
pub const AUTO_EXACT_MAX_ROWS: usize = 100_000;
/// [`IndexConfig::Auto`] above [`AUTO_EXACT_MAX_ROWS`]: `nlist = AUTO_NLIST_PER_SQRT_ROWS · √n`.
pub const AUTO_NLIST_PER_SQRT_ROWS: f64 = 2.0;
/// [`IndexConfig::Auto`] above [`AUTO_EXACT_MAX_ROWS`]: lists scanned per query.
pub const AUTO_NPROBE: usize = 24;

/// The IVF setting that [`IndexConfig::Auto`] uses for `rows` rows (whatever their number):
/// `nlist = round(AUTO_NLIST_PER_SQRT_ROWS · √rows)` (at least 1), `nprobe =
/// min(AUTO_NPROBE, nlist)`, the default seed.
pub fn auto_ivf_params(rows: usize) -> IvfParams {
    let nlist = ((AUTO_NLIST_PER_SQRT_ROWS * (rows as f64).sqrt()).round() as usize).clamp(1, MAX_NLIST);
    IvfParams::new(nlist, AUTO_NPROBE.min(nlist))
}

/// Which kNN index is built over a map's descriptors. In TOML (under `[estimate]`):
/// `index = { kind = "auto" }`, `{ kind = "exact" }` or `{ kind = "ivf", nlist = 2000,
/// nprobe = 24 }` (optional `seed`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum IndexConfig {
    /// The default: exact search up to [`AUTO_EXACT_MAX_ROWS`] rows, IVF with
    /// [`auto_ivf_params`] above (the paper also retrieves its neighbours approximately).
    #[default]
    Auto,
    /// Always [`BruteForceIndex`].
    Exact,
    /// Always [`IvfIndex`] with these settings.
    Ivf(IvfParams),
}

impl IndexConfig {
    /// Checks the IVF settings; errors name `index.nlist` or `index.nprobe`.
    pub fn validate(&self) -> Result<()> {
        match self {
            IndexConfig::Ivf(p) => p.validate(),
            IndexConfig::Auto | IndexConfig::Exact => Ok(()),
        }
    }

    /// The concrete choice for an index of `rows` rows: `Exact` or `Ivf`, never `Auto`.
    pub fn resolve(&self, rows: usize) -> IndexConfig {
        match self {
            IndexConfig::Auto if rows <= AUTO_EXACT_MAX_ROWS => IndexConfig::Exact,
            IndexConfig::Auto => IndexConfig::Ivf(auto_ivf_params(rows)),
            other => *other,
        }
    }

    /// Builds the index over `data` (`n × dim`, row-major; normalised on the way in).
    pub fn build(&self, data: &[f32], dim: usize) -> Result<MapIndex> {
        self.validate()?;
        let rows = data.len().checked_div(dim).unwrap_or(0);
        match self.resolve(rows) {
            IndexConfig::Ivf(p) => Ok(MapIndex::Ivf(IvfIndex::new(data, dim, p)?)),
            _ => Ok(MapIndex::Exact(BruteForceIndex::new(data, dim)?)),
        }
    }
}

/// The index a [`crate::Localizer`] searches: the one [`IndexConfig::build`] chose.
#[derive(Clone, Debug)]
pub enum MapIndex {
    /// Exact search.
    Exact(BruteForceIndex),
    /// IVF-Flat.
    Ivf(IvfIndex),
}

impl MapIndex {
    /// The concrete setting (`Exact` or `Ivf`).
    pub fn config(&self) -> IndexConfig {
        match self {
            MapIndex::Exact(_) => IndexConfig::Exact,
            MapIndex::Ivf(i) => IndexConfig::Ivf(i.params()),
        }
    }
}

impl KnnIndex for MapIndex {
    fn dim(&self) -> usize {
        match self {
            MapIndex::Exact(i) => i.dim(),
            MapIndex::Ivf(i) => i.dim(),
        }
    }

    fn len(&self) -> usize {
        match self {
            MapIndex::Exact(i) => i.len(),
            MapIndex::Ivf(i) => i.len(),
        }
    }

    fn search(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbor>>> {
        match self {
            MapIndex::Exact(i) => i.search(queries, k),
            MapIndex::Ivf(i) => i.search(queries, k),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::LocalizeError;

    #[test]
    fn index_config_serde_round_trip_resolution_and_validation() {
        for c in [IndexConfig::Auto, IndexConfig::Exact, IndexConfig::Ivf(IvfParams::new(300, 12))] {
            let text = serde_json::to_string(&c).unwrap();
            assert_eq!(serde_json::from_str::<IndexConfig>(&text).unwrap(), c, "{text}");
        }
        assert_eq!(serde_json::to_string(&IndexConfig::Auto).unwrap(), r#"{"kind":"auto"}"#);
        // The seed is optional.
        let c: IndexConfig = serde_json::from_str(r#"{"kind":"ivf","nlist":8,"nprobe":2}"#).unwrap();
        assert_eq!(c, IndexConfig::Ivf(IvfParams::new(8, 2)));
        assert!(serde_json::from_str::<IndexConfig>(r#"{"kind":"ivf","nlist":8}"#).is_err());
        assert!(serde_json::from_str::<IndexConfig>(r#"{"kind":"ivf","nlist":8,"nprobe":2,"x":1}"#).is_err());
        assert!(serde_json::from_str::<IndexConfig>(r#"{"kind":"hnsw"}"#).is_err());
        let field = |c: IndexConfig| match c.validate() {
            Err(LocalizeError::InvalidParameter { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(IndexConfig::Ivf(IvfParams::new(0, 0))), "index.nlist");
        assert_eq!(field(IndexConfig::Ivf(IvfParams::new(4, 5))), "index.nprobe");
        assert!(IndexConfig::Ivf(IvfParams::new(4, 5)).build(&[1.0; 8], 2).is_err());
        // Auto: exact up to the threshold, IVF above.
        assert_eq!(IndexConfig::Auto.resolve(AUTO_EXACT_MAX_ROWS), IndexConfig::Exact);
        let above = IndexConfig::Auto.resolve(AUTO_EXACT_MAX_ROWS + 1);
        assert_eq!(above, IndexConfig::Ivf(auto_ivf_params(AUTO_EXACT_MAX_ROWS + 1)));
        assert_eq!(auto_ivf_params(1_000_000), IvfParams::new(2000, AUTO_NPROBE));
        assert_eq!(auto_ivf_params(0), IvfParams::new(1, 1));
        assert_eq!(IndexConfig::Exact.resolve(10_000_000), IndexConfig::Exact);
        let built = IndexConfig::Auto
            .build(&(0..400).map(|i| ((i * 37) % 11) as f32 - 5.0).collect::<Vec<_>>(), 4)
            .unwrap();
        assert_eq!(built.config(), IndexConfig::Exact);
        assert_eq!((built.len(), built.dim()), (100, 4));
    }
}
