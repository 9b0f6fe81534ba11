//! How two maps' keypoints compare (`koala map compare`): counts, the keypoints of each that
//! have a partner in the other within a radius, and the position error of the partners. For a
//! floor map against a frame-built map of the same floor (docs/from-floor-maps.md).

use koala_localize::Map;
use koala_localize::geometry::Grid2;
use serde::Serialize;

/// The default radius within which two keypoints are partners: 1 mm, a fifth of the
/// clustering radius.
pub const DEFAULT_MATCH_RADIUS_M: f64 = 1e-3;

/// The comparison of map `a` with map `b`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapComparison {
    /// Keypoints of `a` and of `b` (inside `region_m` when one was given).
    pub keypoints: [u64; 2],
    /// Where each map's keypoints came from ([`koala_localize::MapSource::name`]).
    pub sources: [String; 2],
    /// The partner radius, metres.
    pub radius_m: f64,
    /// Keypoints of `a` with a keypoint of `b` within the radius, and of `b` with one of `a`.
    pub matched: [u64; 2],
    /// Of `a`'s matched keypoints, the distance to the nearest of `b`: median, 90th percentile
    /// and mean, metres.
    pub position_error_m: Option<[f64; 3]>,
    /// Only keypoints inside this rectangle were compared, `[x_min, y_min, x_max, y_max]`.
    pub region_m: Option<[f64; 4]>,
}

fn inside(region: Option<[f64; 4]>, p: [f64; 2]) -> bool {
    region.is_none_or(|r| p[0] >= r[0] && p[0] < r[2] && p[1] >= r[1] && p[1] < r[3])
}

/// For each of `from`, the distance to the nearest of `to` within `radius`.
fn nearest(from: &[[f64; 2]], to: &[[f64; 2]], radius: f64) -> Vec<Option<f64>> {
    let grid = Grid2::new(to, radius);
    from.iter()
        .map(|p| {
            let mut best: Option<f64> = None;
            grid.for_each_candidate(*p, |i| {
                let q = to[i as usize];
                let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                if d <= radius && best.is_none_or(|b| d < b) {
                    best = Some(d);
                }
            });
            best
        })
        .collect()
}

/// Compares the keypoints of `a` and `b` inside `region_m` (all when `None`), partners within
/// `radius_m` (> 0).
pub fn compare_maps(a: &Map, b: &Map, radius_m: f64, region_m: Option<[f64; 4]>) -> MapComparison {
    let points = |m: &Map| -> Vec<[f64; 2]> {
        m.keypoints.iter().map(|k| k.position_in_world_m).filter(|p| inside(region_m, *p)).collect()
    };
    let (pa, pb) = (points(a), points(b));
    let ab = nearest(&pa, &pb, radius_m);
    let ba = nearest(&pb, &pa, radius_m);
    let mut d: Vec<f64> = ab.iter().flatten().copied().collect();
    d.sort_by(f64::total_cmp);
    let position_error_m = (!d.is_empty()).then(|| {
        let at = |q: f64| d[((d.len() - 1) as f64 * q).round() as usize];
        [at(0.5), at(0.9), d.iter().sum::<f64>() / d.len() as f64]
    });
    MapComparison {
        keypoints: [pa.len() as u64, pb.len() as u64],
        sources: [a.stats.source.name().to_owned(), b.stats.source.name().to_owned()],
        radius_m,
        matched: [ab.iter().flatten().count() as u64, ba.iter().flatten().count() as u64],
        position_error_m,
        region_m,
    }
}

impl MapComparison {
    /// A Markdown table of the comparison, the maps named `names`.
    pub fn to_markdown(&self, names: [&str; 2]) -> String {
        let pct = |m: u64, n: u64| if n == 0 { 0.0 } else { 100.0 * m as f64 / n as f64 };
        let mut s = String::from(
            "| map | built from | keypoints | with a partner in the other | share |\n|---|---|---:|---:|---:|\n",
        );
        for (((name, source), &n), &m) in
            names.iter().zip(&self.sources).zip(&self.keypoints).zip(&self.matched)
        {
            s.push_str(&format!("| {name} | {source} | {n} | {m} | {:.1} % |\n", pct(m, n)));
        }
        s.push_str(&format!("\nPartners: the nearest keypoint within {:.2} mm", 1e3 * self.radius_m));
        if let Some(r) = self.region_m {
            s.push_str(&format!(", inside [{}, {}] × [{}, {}] m", r[0], r[2], r[1], r[3]));
        }
        match self.position_error_m {
            Some([median, p90, mean]) => s.push_str(&format!(
                ". Position error of the first map's partners: median {:.3} mm, p90 {:.3} mm, mean {:.3} mm.\n",
                1e3 * median,
                1e3 * p90,
                1e3 * mean
            )),
            None => s.push_str(". No partners.\n"),
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use koala_localize::{
        DescriptorKind, DescriptorSet, MapConfig, MapKeypoint, MapStats, Method, PixelCalibration,
    };

    fn map(points: &[[f64; 2]]) -> Map {
        Map {
            method: Method::SegSim3,
            calibration: PixelCalibration::paper(),
            keypoints: points
                .iter()
                .map(|&p| MapKeypoint { position_in_world_m: p, member_count: 4, spread_m: 0.0 })
                .collect(),
            descriptors: DescriptorSet { kind: DescriptorKind::Sim, data: vec![0.0; 30 * points.len()] },
            stats: MapStats::default(),
            config: MapConfig::default(),
            models: Vec::new(),
        }
    }

    #[test]
    fn partners_counts_and_errors() {
        let a = map(&[[0.0, 0.0], [0.01, 0.0], [0.5, 0.5]]);
        let b = map(&[[0.0003, 0.0004], [0.0102, 0.0], [0.0105, 0.0], [0.2, 0.2]]);
        let c = compare_maps(&a, &b, 1e-3, None);
        assert_eq!(c.keypoints, [3, 4]);
        assert_eq!(c.matched, [2, 3]);
        let [median, p90, mean] = c.position_error_m.unwrap();
        // Errors 0.2 mm and 0.5 mm: the nearest partner counts.
        assert!((mean - 0.35e-3).abs() < 1e-12 && median > 0.0 && p90 >= median, "{c:?}");
        let md = c.to_markdown(["a", "b"]);
        assert!(md.contains("| a | frames | 3 | 2 | 66.7 % |"), "{md}");
        // A region leaves out what lies outside it.
        let c = compare_maps(&a, &b, 1e-3, Some([-1.0, -1.0, 0.1, 0.1]));
        assert_eq!(c.keypoints, [2, 3]);
    }
}
