//! Tests of the floor: determinism, coverage statistics, geometry, wear and the tile cache.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use super::*;

fn floor(seed: u64) -> Floor {
    match Floor::new(seed, FloorRecipe::default()) {
        Ok(f) => f,
        Err(e) => panic!("default recipe refused: {e}"),
    }
}

fn floor_with(seed: u64, recipe: FloorRecipe) -> Floor {
    match Floor::new(seed, recipe) {
        Ok(f) => f,
        Err(e) => panic!("recipe refused: {e}"),
    }
}

fn window(x: f64, y: f64, w: usize, h: usize, m: f64) -> FloorWindow {
    FloorWindow { origin_m: [x, y], width_px: w, height_px: h, m_per_px: m }
}

/// Compares the overlap of two rasters on the same pixel lattice, bit for bit.
fn assert_overlap_identical(a: &FloorRaster, b: &FloorRaster, di: usize, dj: usize) {
    // b's pixel (i, j) is a's pixel (i + di, j + dj).
    let (wa, wb) = (a.window.width_px, b.window.width_px);
    let mut compared = 0;
    for j in 0..b.window.height_px {
        for i in 0..wb {
            let (ia, ja) = (i + di, j + dj);
            if ia >= wa || ja >= a.window.height_px {
                continue;
            }
            let (pa, pb) = (ja * wa + ia, j * wb + i);
            assert_eq!(a.class[pa], b.class[pb], "class at a({ia},{ja})");
            assert_eq!(a.granule_id[pa], b.granule_id[pb], "id at a({ia},{ja})");
            for c in 0..3 {
                assert_eq!(
                    a.reflectance[pa][c].to_bits(),
                    b.reflectance[pb][c].to_bits(),
                    "refl at a({ia},{ja})"
                );
            }
            compared += 1;
        }
    }
    assert!(compared > 1000, "overlap too small: {compared}");
}

fn coloured_pixels(r: &FloorRaster) -> usize {
    r.class.iter().filter(|&&c| c != 0).count()
}

#[test]
fn aligned_windows_agree_bitwise_in_any_order() {
    let f = floor(5).with_wear(9, WearRecipe::default()).unwrap_or_else(|e| panic!("{e}"));
    let m = 4e-5;
    for (x0, y0) in [(0.013, -0.021), (5000.0, -7000.0), (-100.0, 100.0)] {
        let a = window(x0, y0, 300, 220, m);
        let (di, dj) = (37usize, 23usize);
        let b = window(x0 + di as f64 * m, y0 + dj as f64 * m, 250, 210, m);
        let rb = f.render(&b);
        let ra = f.render(&a);
        assert!(coloured_pixels(&ra) > 0, "no granule at ({x0}, {y0})");
        assert_overlap_identical(&ra, &rb, di, dj);
        // Drawing again, in the other order, gives the same bytes.
        assert_eq!(f.render(&b), rb);
        assert_eq!(f.render(&a), ra);
    }
}

#[test]
fn render_labels_match_point_queries_at_pixel_centres() {
    let f = floor(8).with_wear(2, WearRecipe::default()).unwrap_or_else(|e| panic!("{e}"));
    for (x0, y0) in [(1.0, 2.0), (5000.0, -7000.0)] {
        let m = 5e-5;
        let w = window(x0, y0, 240, 160, m);
        let r = f.render(&w);
        let mut coloured = 0;
        for j in 0..w.height_px {
            for i in 0..w.width_px {
                let p = [x0 + (i as f64 + 0.5) * m, y0 + (j as f64 + 0.5) * m];
                let s = f.sample(p);
                let k = j * w.width_px + i;
                assert_eq!(s.class as u8, r.class[k], "class at ({i},{j})");
                assert_eq!(s.granule_id, r.granule_id[k], "id at ({i},{j})");
                if s.granule_id != 0 {
                    coloured += 1;
                }
            }
        }
        assert!(coloured > 100, "too few coloured pixels: {coloured}");
    }
}

#[test]
fn fully_covered_pixels_carry_the_granule_reflectance() {
    let f = floor(12);
    let m = 3e-5;
    let w = window(0.2, 0.3, 300, 300, m);
    let r = f.render(&w);
    let (mut interior, mut exact) = (0, 0);
    for j in 1..w.height_px - 1 {
        for i in 1..w.width_px - 1 {
            let k = j * w.width_px + i;
            let id = r.granule_id[k];
            let same = [k - 1, k + 1, k - w.width_px, k + w.width_px].iter().all(|&n| r.granule_id[n] == id);
            if id != 0 && same {
                interior += 1;
                let s = f.sample([0.2 + (i as f64 + 0.5) * m, 0.3 + (j as f64 + 0.5) * m]);
                if s.reflectance == r.reflectance[k] {
                    exact += 1;
                }
            }
        }
    }
    assert!(interior > 1000, "{interior}");
    assert!(exact as f64 > 0.98 * interior as f64, "{exact} of {interior}");
}

/// Coloured area fraction over `n` windows of 10 × 10 cm at 100 µm.
fn measured_fraction(f: &Floor, n: usize) -> f64 {
    let mut coloured = 0usize;
    let mut total = 0usize;
    for k in 0..n {
        let r = f.render(&window(k as f64 * 0.37 - 3.0, 1.5 - k as f64 * 0.21, 1000, 1000, 1e-4));
        coloured += coloured_pixels(&r);
        total += r.class.len();
    }
    coloured as f64 / total as f64
}

#[test]
fn coloured_fraction_matches_recipe() {
    // 400 cm² per value: about 1400 granules at φ = 0.10, so the relative standard error of the
    // measured fraction is about 3 %; the tolerance is 10 % relative.
    for phi in [0.10, 0.30] {
        let f = floor_with(21, FloorRecipe { coloured_fraction: phi, ..FloorRecipe::default() });
        let measured = measured_fraction(&f, 4);
        assert!((measured / phi - 1.0).abs() < 0.10, "phi {phi}: measured {measured}");
    }
}

#[test]
fn colour_mix_matches_weights() {
    for weights in [[1.0, 1.0, 1.0, 1.0], [3.0, 1.0, 1.0, 0.0]] {
        let f = floor_with(4, FloorRecipe { colour_weights: weights, ..FloorRecipe::default() });
        let gs = f.granules_in([0.0, 0.0], [0.2, 0.2]);
        assert!(gs.len() > 1000, "{}", gs.len());
        let mut counts = [0usize; 4];
        for g in &gs {
            assert_ne!(g.class, FloorClass::Black);
            counts[g.class as usize - 1] += 1;
        }
        let total_w: f64 = weights.iter().sum();
        for c in 0..4 {
            let expected = weights[c] / total_w * gs.len() as f64;
            let sd = (expected * (1.0 - weights[c] / total_w)).sqrt();
            assert!(
                (counts[c] as f64 - expected).abs() <= 4.0 * sd + 1e-9,
                "class {c}: {counts:?} for {weights:?}"
            );
        }
    }
}

#[test]
fn granule_count_matches_boolean_density() {
    let f = floor(30);
    let lambda = f.granule_density_per_m2();
    // φ = 1 − exp(−λ E[A]) with E[A] ≈ π/4 · (2 mm)² · 1.1 ⇒ λ ≈ 0.03 /mm².
    assert!(lambda > 2.0e4 && lambda < 4.0e4, "lambda {lambda} /m²");
    // Granules whose centroid lies in a 20 × 20 cm square.
    let gs = f.granules_in([0.0, 0.0], [0.2, 0.2]);
    let inside =
        gs.iter().filter(|g| (0.0..0.2).contains(&g.centroid_m[0]) && (0.0..0.2).contains(&g.centroid_m[1]));
    let n = inside.count() as f64;
    let expected = lambda * 0.04;
    assert!((n - expected).abs() < 4.0 * expected.sqrt(), "{n} vs {expected}");
}

#[test]
fn zero_fraction_has_no_granules_and_zero_contrast_is_uniform() {
    let recipe =
        FloorRecipe { coloured_fraction: 0.0, matrix_texture_contrast: 0.0, ..FloorRecipe::default() };
    let f = floor_with(3, recipe.clone());
    assert!(f.granules_in([-1.0, -1.0], [1.0, 1.0]).is_empty());
    let r = f.render(&window(-0.01, 0.02, 200, 100, 5e-5));
    assert!(r.class.iter().all(|&c| c == 0));
    assert!(r.granule_id.iter().all(|&g| g == 0));
    assert!(r.reflectance.iter().all(|&p| p == recipe.matrix_reflectance));
    assert_eq!(f.sample([0.3, 0.4]).reflectance, recipe.matrix_reflectance);
    // With the default contrast the matrix is textured, yet stays dark and low-contrast.
    let g = floor_with(3, FloorRecipe { coloured_fraction: 0.0, ..FloorRecipe::default() });
    let r = g.render(&window(-0.01, 0.02, 400, 400, 5e-5));
    let lum: Vec<f32> = r.reflectance.iter().map(|p| p[1]).collect();
    let mean = lum.iter().sum::<f32>() / lum.len() as f32;
    let var = lum.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / lum.len() as f32;
    let rel_sd = var.sqrt() / mean;
    assert!((mean - 0.04).abs() < 0.006, "mean {mean}");
    assert!(rel_sd > 0.04 && rel_sd < 0.3, "relative sd {rel_sd}");
}

#[test]
fn granule_ids_are_unique_nonzero_and_stable() {
    let a = floor(77).granules_in([-0.1, -0.1], [0.1, 0.1]);
    let b = floor(77).granules_in([-0.1, -0.1], [0.1, 0.1]);
    assert_eq!(a, b);
    let ids: HashSet<u64> = a.iter().map(|g| g.id).collect();
    assert_eq!(ids.len(), a.len());
    assert!(!ids.contains(&0));
    assert!(a.windows(2).all(|w| w[0].id < w[1].id), "not sorted by id");
    // Another seed gives other granules.
    let c = floor(78).granules_in([-0.1, -0.1], [0.1, 0.1]);
    assert!(c.iter().all(|g| !ids.contains(&g.id)));
    // A sub-rectangle lists a subset with identical granules.
    let sub = floor(77).granules_in([0.0, 0.0], [0.03, 0.02]);
    assert!(!sub.is_empty());
    assert!(sub.iter().all(|g| a.contains(g)));
}

#[test]
fn granule_geometry_matches_id_mask_and_sieve() {
    let f = floor(13);
    let recipe = f.recipe().clone();
    let (x0, y0, m) = (0.5, -0.5, 1e-5);
    let w = window(x0, y0, 1500, 1500, m);
    let r = f.render(&w);
    let all = f.granules_in([x0, y0], [x0 + 0.015, y0 + 0.015]);
    let mut pixels: HashMap<u64, (f64, f64, f64)> = HashMap::new();
    for j in 0..w.height_px {
        for i in 0..w.width_px {
            let id = r.granule_id[j * w.width_px + i];
            if id != 0 {
                let e = pixels.entry(id).or_insert((0.0, 0.0, 0.0));
                e.0 += 1.0;
                e.1 += x0 + (i as f64 + 0.5) * m;
                e.2 += y0 + (j as f64 + 0.5) * m;
            }
        }
    }
    let mut checked = 0;
    for g in &all {
        let d_eq = (4.0 * g.area_m2 / std::f64::consts::PI).sqrt();
        assert!(
            d_eq >= recipe.granule_sieve_min_m * (1.0 - 1e-9)
                && d_eq <= recipe.granule_sieve_max_m * (1.0 + 1e-9),
            "equivalent diameter {d_eq}"
        );
        assert!(g.vertices_m.len() >= 6 && g.vertices_m.len() <= 10);
        // Only isolated granules fully inside the window (no other polygon overlaps its box).
        let (lo, hi) = bbox(&g.vertices_m);
        let inside = lo[0] > x0 && lo[1] > y0 && hi[0] < x0 + 0.015 && hi[1] < y0 + 0.015;
        let isolated = all.iter().all(|o| {
            let (olo, ohi) = bbox(&o.vertices_m);
            o.id == g.id || olo[0] > hi[0] || ohi[0] < lo[0] || olo[1] > hi[1] || ohi[1] < lo[1]
        });
        if !(inside && isolated) {
            continue;
        }
        let Some(&(count, sx, sy)) = pixels.get(&g.id) else { panic!("granule {} not drawn", g.id) };
        let area = count * m * m;
        assert!((area / g.area_m2 - 1.0).abs() < 0.02, "area {area} vs {}", g.area_m2);
        let c = [sx / count, sy / count];
        assert!(
            (c[0] - g.centroid_m[0]).hypot(c[1] - g.centroid_m[1]) < 2e-6,
            "centroid {c:?} vs {:?}",
            g.centroid_m
        );
        checked += 1;
    }
    assert!(checked >= 2, "only {checked} isolated granules checked");
}

fn bbox(v: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in v {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    (lo, hi)
}

#[test]
fn zero_wear_is_bit_identical() {
    let f = floor(40);
    let zero = WearRecipe { dust_opacity: 0.1, fade_saturation_loss: 0.9, ..WearRecipe::none() };
    let worn = f.clone().with_wear(3, zero).unwrap_or_else(|e| panic!("{e}"));
    let w = window(0.01, 0.02, 300, 200, 4e-5);
    assert_eq!(f.render(&w), worn.render(&w));
    assert_eq!(f.granules_in([0.0, 0.0], [0.05, 0.05]), worn.granules_in([0.0, 0.0], [0.05, 0.05]));
}

#[test]
fn wear_removes_fades_and_keeps_survivors() {
    let f = floor(41);
    let wear = WearRecipe { missing_fraction: 0.3, faded_fraction: 0.5, ..WearRecipe::default() };
    let worn = f.clone().with_wear(17, wear).unwrap_or_else(|e| panic!("{e}"));
    let (lo, hi) = ([0.0, 0.0], [0.1, 0.1]);
    let before = f.granules_in(lo, hi);
    let after = worn.granules_in(lo, hi);
    let by_id: HashMap<u64, &Granule> = before.iter().map(|g| (g.id, g)).collect();
    let mut faded = 0;
    for g in &after {
        let Some(b) = by_id.get(&g.id) else { panic!("worn floor invented granule {}", g.id) };
        assert_eq!(g.vertices_m, b.vertices_m);
        assert_eq!(g.class, b.class);
        if g.reflectance != b.reflectance {
            faded += 1;
            let sat = |c: [f32; 3]| {
                c.iter().cloned().fold(f32::MIN, f32::max) - c.iter().cloned().fold(f32::MAX, f32::min)
            };
            assert!(sat(g.reflectance) <= sat(b.reflectance) + 1e-6);
        }
    }
    let missing = before.len() - after.len();
    let frac = missing as f64 / before.len() as f64;
    assert!((frac - 0.3).abs() < 0.06, "missing fraction {frac}");
    let fade_frac = faded as f64 / after.len() as f64;
    assert!((fade_frac - 0.5).abs() < 0.08, "faded fraction {fade_frac}");
    // Missing granules vanish from the masks too; survivors keep their pixels' ids.
    let w = window(0.0, 0.0, 500, 500, 4e-5);
    let (rb, ra) = (f.render(&w), worn.render(&w));
    let survivors: HashSet<u64> = after.iter().map(|g| g.id).collect();
    assert!(ra.granule_id.iter().all(|&id| id == 0 || survivors.contains(&id)));
    let kept = rb.granule_id.iter().filter(|&&id| survivors.contains(&id)).count();
    let kept_after = ra.granule_id.iter().filter(|&&id| survivors.contains(&id)).count();
    assert!(kept > 0 && kept_after >= kept, "{kept} {kept_after}");
    assert!(ra.class.iter().zip(&ra.granule_id).all(|(&c, &id)| (c == 0) == (id == 0)));
}

#[test]
fn dust_and_scratches_lighten_the_matrix_only() {
    let recipe = FloorRecipe { coloured_fraction: 0.0, ..FloorRecipe::default() };
    let f = floor_with(50, recipe);
    let wear =
        WearRecipe { dust_density_per_m2: 2e5, scratch_density_per_m2: 2000.0, ..WearRecipe::default() };
    let worn = f.clone().with_wear(5, wear).unwrap_or_else(|e| panic!("{e}"));
    let w = window(0.0, 0.0, 500, 500, 3e-5);
    let (rb, ra) = (f.render(&w), worn.render(&w));
    let lighter = rb.reflectance.iter().zip(&ra.reflectance).filter(|(b, a)| a[1] > b[1] + 0.01).count();
    let darker = rb.reflectance.iter().zip(&ra.reflectance).filter(|(b, a)| a[1] < b[1]).count();
    assert!(lighter > 100, "{lighter}");
    assert_eq!(darker, 0);
    assert!(ra.class.iter().all(|&c| c == 0));
}

#[test]
fn tile_cache_matches_render_at_texel_centres_and_across_borders() {
    let f = Arc::new(floor(60).with_wear(1, WearRecipe::default()).unwrap_or_else(|e| panic!("{e}")));
    let m = 3e-5;
    let tile = 64;
    let mut cache = TileCache::new(f.clone(), m, tile, 16);
    // A lattice-aligned window straddling tile borders, at negative coordinates.
    let (k0, l0) = (-1000i64 - 37, 5000i64 + 11);
    let w = window(k0 as f64 * m, l0 as f64 * m, 150, 140, m);
    let r = f.render(&w);
    cache.prefetch([w.origin_m[0], w.origin_m[1]], [w.origin_m[0] + 150.0 * m, w.origin_m[1] + 140.0 * m]);
    let drawn = cache.tiles_drawn();
    for j in 0..w.height_px - 1 {
        for i in 0..w.width_px - 1 {
            let p = [(k0 + i as i64) as f64 * m + 0.5 * m, (l0 + j as i64) as f64 * m + 0.5 * m];
            let k = j * w.width_px + i;
            let rgb = cache.sample_rgb(p);
            for (c, &v) in rgb.iter().enumerate() {
                assert!((v - r.reflectance[k][c]).abs() < 1e-5, "({i},{j}) c{c}");
                assert_eq!(cache.sample_channel(p, c).to_bits(), v.to_bits());
            }
            let (class, id) = cache.sample_label(p);
            assert_eq!((class as u8, id), (r.class[k], r.granule_id[k]), "label at ({i},{j})");
            // Halfway to the next texel in x: the mean of the two (bilinear).
            let q = [p[0] + 0.5 * m, p[1]];
            let expect = 0.5 * (r.reflectance[k][1] + r.reflectance[k + 1][1]);
            assert!((cache.sample_channel(q, 1) - expect).abs() < 1e-5, "midpoint ({i},{j})");
        }
    }
    assert_eq!(cache.tiles_drawn(), drawn, "sampling inside the prefetched rectangle drew tiles");
    assert!(drawn >= 9, "{drawn}");
}

#[test]
fn tile_cache_evicts_and_redraws_identically() {
    let f = Arc::new(floor(61));
    let mut cache = TileCache::new(f.clone(), 4e-5, 32, 2);
    let p = [0.0123, -0.0456];
    let first = (cache.sample_rgb(p), cache.sample_label(p));
    for k in 0..10 {
        let _ = cache.sample_rgb([p[0] + 0.01 * (k + 1) as f64, p[1]]);
    }
    let drawn = cache.tiles_drawn();
    assert_eq!((cache.sample_rgb(p), cache.sample_label(p)), first);
    assert_eq!(cache.tiles_drawn(), drawn + 1, "evicted tile was not redrawn");
}

#[test]
fn validation_names_the_field() {
    let field = |r: Result<()>| match r {
        Err(SynthError::InvalidParameter { field, .. }) => field,
        other => panic!("expected InvalidParameter, got {other:?}"),
    };
    assert!(FloorRecipe::default().validate().is_ok());
    assert!(WearRecipe::default().validate().is_ok());
    assert!(WearRecipe::none().validate().is_ok());
    let bad = FloorRecipe { coloured_fraction: 1.5, ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.coloured_fraction");
    let bad = FloorRecipe { coloured_fraction: f64::NAN, ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.coloured_fraction");
    let bad = FloorRecipe { granule_sieve_min_m: 4e-3, ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.granule_sieve_min_m");
    let bad = FloorRecipe { colour_weights: [0.0; 4], ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.colour_weights");
    let bad = FloorRecipe { matrix_texture_contrast: -0.1, ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.matrix_texture_contrast");
    let bad = FloorRecipe { granule_vertices_min: 3, granule_angular_jitter: 0.3, ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.granule_angular_jitter");
    let bad = FloorRecipe { granule_reflectance: [[0.5, 1.2, 0.0]; 4], ..FloorRecipe::default() };
    assert_eq!(field(bad.validate()), "floor.granule_reflectance[0][1]");
    let bad = WearRecipe { missing_fraction: 2.0, ..WearRecipe::default() };
    assert_eq!(field(bad.validate()), "wear.missing_fraction");
    let bad = WearRecipe { dust_radius_max_m: 1e-6, ..WearRecipe::default() };
    assert_eq!(field(bad.validate()), "wear.dust_radius_max_m");
    assert!(Floor::new(1, FloorRecipe { gloss: 2.0, ..FloorRecipe::default() }).is_err());
    assert!(floor(1).with_wear(1, WearRecipe { dust_opacity: -1.0, ..WearRecipe::default() }).is_err());
}

#[test]
fn recipes_round_trip_through_serde_and_refuse_unknown_fields() {
    let r = FloorRecipe { coloured_fraction: 0.2, ..FloorRecipe::default() };
    let json = serde_json::to_string(&r).unwrap_or_else(|e| panic!("{e}"));
    let back: FloorRecipe = serde_json::from_str(&json).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back, r);
    let partial: FloorRecipe = serde_json::from_str(r#"{"gloss": 0.3}"#).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(partial, FloorRecipe { gloss: 0.3, ..FloorRecipe::default() });
    assert!(serde_json::from_str::<FloorRecipe>(r#"{"glos": 0.3}"#).is_err());
    assert!(serde_json::from_str::<WearRecipe>(r#"{"dust": 1}"#).is_err());
}

#[test]
fn degenerate_windows_do_not_panic() {
    let f = floor(2);
    assert!(f.render(&window(0.0, 0.0, 0, 10, 1e-4)).class.is_empty());
    let r = f.render(&window(0.0, 0.0, 3, 2, f64::NAN));
    assert_eq!(r.class, vec![0; 6]);
    let _ = f.sample([f64::NAN, 1.0]);
    assert!(f.granules_in([f64::INFINITY, 0.0], [1.0, 1.0]).is_empty());
    let mut cache = TileCache::new(Arc::new(f), -1.0, 0, 0);
    let _ = cache.sample_rgb([f64::NAN, 1e300]);
    let _ = cache.sample_channel([0.0, 0.0], 7);
    assert!(cache.m_per_px() > 0.0);
}

#[test]
fn large_windows_render_in_parallel_bands_identically_on_any_thread_count() {
    let f = floor(70).with_wear(4, WearRecipe::default()).unwrap_or_else(|e| panic!("{e}"));
    let m = 5e-5;
    let big = window(-0.02, 0.031, 1024, 600, m);
    let pool = |threads| {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap_or_else(|e| panic!("{e}"))
    };
    let one = pool(1).install(|| f.render(&big));
    let many = pool(3).install(|| f.render(&big));
    assert_eq!(one, many);
    // A small (sequential) window inside it, crossing a band border, agrees bit for bit.
    let (di, dj) = (300usize, 40usize);
    let small = f.render(&window(-0.02 + di as f64 * m, 0.031 + dj as f64 * m, 200, 100, m));
    assert_overlap_identical(&one, &small, di, dj);
}

#[test]
fn anti_aliasing_stays_within_one_pixel_of_granule_edges() {
    // Matrix pixels away from every granule carry the unblurred matrix value, and pixels deep
    // inside a granule its own colour: edges are sharp, at most one pixel of mixing.
    let f = floor(90);
    let m = 4e-5;
    let (x0, y0) = (-0.3, 0.7);
    let w = window(x0, y0, 400, 300, m);
    let r = f.render(&w);
    let (mut far, mut exact, mut mixed) = (0, 0, 0);
    for j in 1..w.height_px - 1 {
        for i in 1..w.width_px - 1 {
            let k = j * w.width_px + i;
            let around =
                [k - 1, k + 1, k - w.width_px, k + w.width_px, k - w.width_px - 1, k + w.width_px + 1];
            let s = f.sample([x0 + (i as f64 + 0.5) * m, y0 + (j as f64 + 0.5) * m]);
            if r.granule_id[k] == 0 && around.iter().all(|&n| r.granule_id[n] == 0) {
                far += 1;
                if s.reflectance == r.reflectance[k] {
                    exact += 1;
                }
            }
            if r.granule_id[k] != 0 && s.reflectance != r.reflectance[k] {
                mixed += 1;
            }
        }
    }
    assert!(far > 50_000, "{far}");
    assert!(exact as f64 > 0.995 * far as f64, "{exact} of {far}");
    // Mixed granule pixels are edge pixels only: a small fraction of the coloured area.
    let coloured = coloured_pixels(&r);
    assert!(coloured > 1000 && (mixed as f64) < 0.35 * coloured as f64, "{mixed} of {coloured}");
}
