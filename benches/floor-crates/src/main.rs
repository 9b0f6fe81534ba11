//! tiny-skia and noise against koala's hand-written floor raster, for speed and for the
//! exactness of the class and id masks (issue 12 item 1; the results are in
//! docs/floor-crates.md).
//!
//! Every variant draws the same camera tiles (257 × 257 texels of 29.2 µm, what koala's tile
//! cache draws) at the same places on the default floor, one thread:
//!
//! - koala: `Floor::render` with the full recipe, with the matrix texture only
//!   (`coloured_fraction = 0`) and with the granules only (`matrix_texture_contrast = 0`);
//! - tiny-skia: the same granules (`Floor::granules_in`, ascending id so that the highest id is
//!   on top, as koala composites them) filled as anti-aliased paths into an RGBA8 pixmap over
//!   the plain matrix, plus a second, aliased fill with each granule's index as its colour for
//!   the id mask;
//! - noise: a Worley cell value and a value-noise octave per texel (`NoiseFn::get`), the same
//!   structure as koala's matrix texture (cell brightness times fine noise) without the seam,
//!   which needs the second-nearest feature that `noise::Worley` does not return.

use std::hint::black_box;
use std::time::Instant;

use koala_synth::{Floor, FloorRaster, FloorRecipe, FloorWindow};
use noise::core::worley::ReturnType;
use noise::{NoiseFn, Value, Worley};
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Transform};

/// Texels a tile side (koala's `TILE_PX` plus its one-texel apron).
const TILE: usize = 257;
/// koala's texel: half the camera's smaller pixel pitch (28.0 mm over 480 rows).
const TEXEL_M: f64 = 0.5 * 0.028 / 480.0;
/// Tiles drawn a round.
const TILES: usize = 64;
/// Rounds; each figure is the median round.
const ROUNDS: usize = 7;
const FLOOR_SEED: u64 = 7;

fn main() {
    let origins = tile_origins();
    if std::env::args().nth(1).as_deref() == Some("profile-matrix") {
        // For `perf record`: koala's matrix texture alone, for a while.
        let floor = Floor::new(FLOOR_SEED, FloorRecipe { coloured_fraction: 0.0, ..FloorRecipe::default() })
            .expect("matrix-only recipe");
        for _ in 0..40 {
            for o in &origins {
                black_box(floor.render(&window(o)));
            }
        }
        return;
    }
    let full = Floor::new(FLOOR_SEED, FloorRecipe::default()).expect("default recipe");
    let matrix_only =
        Floor::new(FLOOR_SEED, FloorRecipe { coloured_fraction: 0.0, ..FloorRecipe::default() })
            .expect("matrix-only recipe");
    let granules_only =
        Floor::new(FLOOR_SEED, FloorRecipe { matrix_texture_contrast: 0.0, ..FloorRecipe::default() })
            .expect("granules-only recipe");

    println!(
        "# {TILES} tiles of {TILE} × {TILE} texels ({:.1} µm), one thread, median of {ROUNDS} rounds\n",
        TEXEL_M * 1e6
    );
    println!("| variant | ms a tile | ns a texel | against koala's same work |");
    println!("|---|---:|---:|---:|");
    let texels = (TILE * TILE) as f64;
    let row = |name: &str, ms: f64, base: Option<f64>| {
        let ratio = base.map_or(String::new(), |b| format!("{:.2}×", ms / b));
        println!("| {name} | {ms:.3} | {:.1} | {ratio} |", ms * 1e6 / texels);
    };

    let koala_full = time_tiles(&origins, |o| black_box(full.render(&window(o))).reflectance.len());
    row("koala, full tile (matrix texture, wear off, granules, labels)", koala_full, None);
    let koala_matrix = time_tiles(&origins, |o| black_box(matrix_only.render(&window(o))).reflectance.len());
    row("koala, matrix texture only (Worley grains + seams + fine noise)", koala_matrix, None);
    let koala_granules =
        time_tiles(&origins, |o| black_box(granules_only.render(&window(o))).reflectance.len());
    row("koala, granules only (4 × 4 coverage, highest id on top, labels at centres)", koala_granules, None);

    let empty = Floor::new(
        FLOOR_SEED,
        FloorRecipe { coloured_fraction: 0.0, matrix_texture_contrast: 0.0, ..FloorRecipe::default() },
    )
    .expect("plain recipe");
    let koala_empty = time_tiles(&origins, |o| black_box(empty.render(&window(o))).reflectance.len());
    row("koala, plain tile (no texture, no granules: the raster's fixed cost)", koala_empty, None);
    let query = time_tiles(&origins, |o| black_box(granules_only.granules_in(*o, far_corner(o))).len());
    row("  of which the granule query alone (`Floor::granules_in`)", query, Some(koala_granules));
    let skia_empty = time_tiles(&origins, |o| black_box(skia_tile(&empty, o, true)).reflectance.data().len());
    row("tiny-skia, two plain pixmaps (its fixed cost)", skia_empty, Some(koala_empty));
    let skia_aa =
        time_tiles(&origins, |o| black_box(skia_tile(&granules_only, o, false)).reflectance.data().len());
    row("tiny-skia, granules anti-aliased (query included)", skia_aa, Some(koala_granules));
    let skia_both =
        time_tiles(&origins, |o| black_box(skia_tile(&granules_only, o, true)).reflectance.data().len());
    row(
        "tiny-skia, granules anti-aliased + aliased id fill (query included)",
        skia_both,
        Some(koala_granules),
    );

    let noise_matrix = NoiseMatrix::new(&FloorRecipe::default());
    let noise_ms = time_tiles(&origins, |o| black_box(noise_matrix.tile(o)).len());
    row("noise, Worley value + value noise per texel (no seams)", noise_ms, Some(koala_matrix));
    let worley_only = time_tiles(&origins, |o| black_box(noise_matrix.worley_only(o)));
    row("  of which noise's Worley alone", worley_only, Some(koala_matrix));

    println!();
    exactness(&granules_only, &origins);
}

/// Tile origins: whole tiles at scattered places of a 1 m square (a fixed LCG).
fn tile_origins() -> Vec<[f64; 2]> {
    let tile_m = (TILE - 1) as f64 * TEXEL_M;
    let mut s = 0x9e37_79b9_7f4a_7c15_u64;
    let mut next = || {
        s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (s >> 33) % 130
    };
    (0..TILES).map(|_| [next() as f64 * tile_m, next() as f64 * tile_m]).collect()
}

fn window(origin: &[f64; 2]) -> FloorWindow {
    FloorWindow { origin_m: *origin, width_px: TILE, height_px: TILE, m_per_px: TEXEL_M }
}

fn far_corner(origin: &[f64; 2]) -> [f64; 2] {
    [origin[0] + TILE as f64 * TEXEL_M, origin[1] + TILE as f64 * TEXEL_M]
}

/// Median over [`ROUNDS`] of the ms a tile that `draw` takes over every origin.
fn time_tiles(origins: &[[f64; 2]], mut draw: impl FnMut(&[f64; 2]) -> usize) -> f64 {
    for o in origins.iter().take(4) {
        black_box(draw(o));
    }
    let mut rounds: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let t = Instant::now();
            for o in origins {
                black_box(draw(o));
            }
            t.elapsed().as_secs_f64() * 1e3 / origins.len() as f64
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    rounds[ROUNDS / 2]
}

/// A tile drawn by tiny-skia: the reflectance pixmap, and the id pixmap when asked for.
struct SkiaTile {
    reflectance: Pixmap,
    ids: Option<Pixmap>,
    granule_ids: Vec<u64>,
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

fn skia_tile(floor: &Floor, origin: &[f64; 2], with_ids: bool) -> SkiaTile {
    let base = floor.recipe().matrix_reflectance;
    let mut reflectance = Pixmap::new(TILE as u32, TILE as u32).expect("tile pixmap");
    reflectance.fill(Color::from_rgba8(to_u8(base[0]), to_u8(base[1]), to_u8(base[2]), 255));
    let mut ids = with_ids.then(|| Pixmap::new(TILE as u32, TILE as u32).expect("id pixmap"));
    let mut granules = floor.granules_in(*origin, far_corner(origin));
    granules.sort_by_key(|g| g.id);
    let mut paint = Paint::default();
    for (index, g) in granules.iter().enumerate() {
        let mut pb = PathBuilder::new();
        for (k, v) in g.vertices_m.iter().enumerate() {
            let (x, y) = (((v[0] - origin[0]) / TEXEL_M) as f32, ((v[1] - origin[1]) / TEXEL_M) as f32);
            if k == 0 { pb.move_to(x, y) } else { pb.line_to(x, y) }
        }
        pb.close();
        let Some(path) = pb.finish() else { continue };
        let r = g.reflectance;
        paint.set_color_rgba8(to_u8(r[0]), to_u8(r[1]), to_u8(r[2]), 255);
        paint.anti_alias = true;
        reflectance.fill_path(&path, &paint, FillRule::Winding, Transform::identity(), None);
        if let Some(ids) = ids.as_mut() {
            let i = (index + 1) as u32;
            paint.set_color_rgba8((i & 0xff) as u8, ((i >> 8) & 0xff) as u8, ((i >> 16) & 0xff) as u8, 255);
            paint.anti_alias = false;
            ids.fill_path(&path, &paint, FillRule::Winding, Transform::identity(), None);
        }
    }
    SkiaTile { reflectance, ids, granule_ids: granules.iter().map(|g| g.id).collect() }
}

/// The matrix texture's structure on `noise`'s generators.
struct NoiseMatrix {
    worley: Worley,
    value: Value,
    base: [f32; 3],
    inv_grain_m: f64,
    inv_noise_m: f64,
    contrast: f64,
    fine: f64,
}

impl NoiseMatrix {
    fn new(r: &FloorRecipe) -> Self {
        Self {
            worley: Worley::new(FLOOR_SEED as u32).set_return_type(ReturnType::Value),
            value: Value::new(FLOOR_SEED as u32 + 1),
            base: r.matrix_reflectance,
            inv_grain_m: 1.0 / r.matrix_grain_size_m,
            inv_noise_m: 1.0 / r.matrix_fine_noise_scale_m,
            contrast: f64::from(r.matrix_texture_contrast),
            fine: f64::from(r.matrix_fine_noise_ratio * r.matrix_texture_contrast),
        }
    }

    fn tile(&self, origin: &[f64; 2]) -> Vec<[f32; 3]> {
        let mut out = Vec::with_capacity(TILE * TILE);
        for j in 0..TILE {
            let y = origin[1] + (j as f64 + 0.5) * TEXEL_M;
            for i in 0..TILE {
                let x = origin[0] + (i as f64 + 0.5) * TEXEL_M;
                let w = self.worley.get([x * self.inv_grain_m, y * self.inv_grain_m]);
                let n = self.value.get([x * self.inv_noise_m, y * self.inv_noise_m]);
                let t = ((1.0 + self.contrast * w) * (1.0 + self.fine * n)).max(0.0) as f32;
                out.push([self.base[0] * t, self.base[1] * t, self.base[2] * t]);
            }
        }
        out
    }

    fn worley_only(&self, origin: &[f64; 2]) -> usize {
        let mut acc = 0.0;
        for j in 0..TILE {
            let y = origin[1] + (j as f64 + 0.5) * TEXEL_M;
            for i in 0..TILE {
                let x = origin[0] + (i as f64 + 0.5) * TEXEL_M;
                acc += self.worley.get([x * self.inv_grain_m, y * self.inv_grain_m]);
            }
        }
        acc.to_bits() as usize & 1
    }
}

/// How far tiny-skia's masks and reflectance are from koala's on the same granules.
fn exactness(floor: &Floor, origins: &[[f64; 2]]) {
    let (mut texels, mut id_wrong, mut granule_texels) = (0u64, 0u64, 0u64);
    let (mut sq, mut max_err, mut beyond_step) = (0.0f64, 0.0f64, 0u64);
    let (mut edge, mut edge_beyond) = (0u64, 0u64);
    for o in origins {
        let koala: FloorRaster = floor.render(&window(o));
        let skia = skia_tile(floor, o, true);
        let ids = skia.ids.as_ref().expect("ids asked for");
        for (p, (px, idpx)) in skia.reflectance.pixels().iter().zip(ids.pixels()).enumerate() {
            // The pixmap's row 0 is the window's first row (y grows with the row in both).
            let local = u32::from(idpx.red()) | u32::from(idpx.green()) << 8 | u32::from(idpx.blue()) << 16;
            let id = if local == 0 { 0 } else { skia.granule_ids[local as usize - 1] };
            texels += 1;
            if koala.granule_id[p] != 0 {
                granule_texels += 1;
            }
            if id != koala.granule_id[p] {
                id_wrong += 1;
            }
            let k = koala.reflectance[p];
            let s = [px.red(), px.green(), px.blue()];
            let quantised: [u8; 3] = [to_u8(k[0]), to_u8(k[1]), to_u8(k[2])];
            // Covered at least in part by a granule (the matrix here is uniform).
            let is_edge = k != floor.recipe().matrix_reflectance;
            for c in 0..3 {
                let e = (f64::from(s[c]) / 255.0 - f64::from(k[c])).abs();
                sq += e * e;
                max_err = max_err.max(e);
                if s[c].abs_diff(quantised[c]) > 1 {
                    beyond_step += 1;
                    if is_edge {
                        edge_beyond += 1;
                    }
                }
            }
            if is_edge {
                edge += 1;
            }
        }
    }
    let channels = (texels * 3) as f64;
    println!("# exactness of tiny-skia's granules against koala's, {TILES} tiles");
    println!();
    println!("| | |");
    println!("|---|---:|");
    println!("| texels | {texels} |");
    println!("| texels on a granule (koala's id mask) | {granule_texels} |");
    println!(
        "| id mask: texels whose id differs | {id_wrong} ({:.3} % of all, {:.2} % of granule texels) |",
        100.0 * id_wrong as f64 / texels as f64,
        100.0 * id_wrong as f64 / granule_texels.max(1) as f64
    );
    println!("| reflectance: RMS error (linear, of 1) | {:.5} |", (sq / channels).sqrt());
    println!("| reflectance: largest error | {max_err:.4} |");
    println!(
        "| channels more than one 8-bit step from koala's value rounded to 8 bits | {beyond_step} ({:.3} %) |",
        100.0 * beyond_step as f64 / channels
    );
    println!(
        "| of them on texels a granule covers at least in part | {edge_beyond} (of {edge} such texels) |"
    );
    println!("| 8-bit step at the matrix's reflectance 0.04 | {:.1} % of the value |", 100.0 / 255.0 / 0.04);
}
