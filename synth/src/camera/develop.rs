//! Stages 7–9 of a frame and its labels: ISP (black level, lens shading, white balance,
//! demosaic, gamma), the undistortion remap, and the class and granule-id masks.

use std::time::Instant;

use super::pipeline::{GAMMA_LUT_SIZE, Homography, Tables, Tap, apply, homography, world_from_camera};
use super::{CameraConfig, Frame, FrameRequest, RawFrame, StageTimes};
use crate::floor::TileCache;
use crate::pose::Motion;

/// Stages 7–9 and the labels: ISP, undistortion remap, masks.
pub(crate) fn develop(
    config: &CameraConfig,
    tables: &Tables,
    cache: &mut TileCache,
    motion: &dyn Motion,
    request: &FrameRequest,
    raw: &RawFrame,
    times: &mut StageTimes,
) -> Frame {
    let clock = Instant::now();
    let rgb_raw = isp(config, tables, raw);
    times.isp += clock.elapsed();

    let clock = Instant::now();
    let rgb = remap(tables, &rgb_raw);
    times.undistort += clock.elapsed();

    let clock = Instant::now();
    let (class_mask, id_mask) = if request.labels {
        let (c, i) = labels(config, tables, cache, motion, request.index);
        (Some(c), Some(i))
    } else {
        (None, None)
    };
    times.labels += clock.elapsed();

    let t_s = tables.centre_time_s(config, request.index);
    Frame {
        index: request.index,
        t_s,
        width_px: config.geometry.width_px,
        height_px: config.geometry.height_px,
        rgb,
        class_mask,
        id_mask,
        world_from_camera: world_from_camera(config, &motion.pose_at(t_s)),
    }
}

/// Black level, lens shading, white balance, demosaic, gamma: 8-bit sRGB on the raw grid.
fn isp(config: &CameraConfig, tables: &Tables, raw: &RawFrame) -> Vec<u8> {
    let (w, h) = (tables.raw_w, tables.raw_h);
    let s = &config.sensor;
    let a = s.analog_gain / s.e_per_dn;
    let signal_e = s.centre_white_e_per_ms * config.timing.exposure_s * 1e3;
    let norm = config.isp.digital_gain / (a * signal_e);
    let k = config.isp.white_balance.map(|wb| (wb * norm) as f32);
    let black = s.black_level_dn as f32;
    let lsc = config.isp.lens_shading_correction;
    let lut_scale = (GAMMA_LUT_SIZE - 1) as f32;
    let encode = |lin: f32| -> u8 {
        // In [0, 16383.5] (NaN gives 0), so the u32 truncation is the usize one.
        let idx = (lin.clamp(0.0, 1.0) * lut_scale + 0.5) as u32 as usize;
        tables.gamma[idx.min(GAMMA_LUT_SIZE - 1)]
    };
    let mut out = vec![0_u8; w * h * 3];
    if raw.channels == 3 {
        for (i, (px, o)) in raw.dn.chunks_exact(3).zip(out.chunks_exact_mut(3)).enumerate() {
            let shade = if lsc { tables.inv_lens[i] } else { 1.0 };
            for c in 0..3 {
                o[c] = encode((px[c] - black) * k[c] * shade);
            }
        }
        return out;
    }
    // Linear, white-balanced mosaic (row by row: the Bayer channel alternates along a row).
    let mut lin = vec![0.0_f32; w * h];
    for (y, (row, (dn, inv_lens))) in
        lin.chunks_exact_mut(w).zip(raw.dn.chunks_exact(w).zip(tables.inv_lens.chunks_exact(w))).enumerate()
    {
        let (k0, k1) = (k[bayer_channel(0, y)], k[bayer_channel(1, y)]);
        for (x, (o, (&dn, &inv))) in row.iter_mut().zip(dn.iter().zip(inv_lens)).enumerate() {
            let kc = if x % 2 == 0 { k0 } else { k1 };
            let shade = if lsc { inv } else { 1.0 };
            *o = (dn - black) * kc * shade;
        }
    }
    // Bilinear demosaic: each missing colour is the mean of the same-colour photosites in the
    // 3×3 neighbourhood (clamped at the border). The interior uses the closed forms of that mean.
    // The interior of a row is `w - 2` photosites, an even number: `w` is even.
    let mut row_rgb = vec![0.0_f32; (w - 2) * 3];
    for (y, o_row) in out.chunks_exact_mut(w * 3).enumerate() {
        if y == 0 || y + 1 == h {
            for (x, o) in o_row.chunks_exact_mut(3).enumerate() {
                let rgb = demosaic_border(&lin, w, h, x, y);
                o.copy_from_slice(&rgb.map(encode));
            }
            continue;
        }
        let (first, last) = (demosaic_border(&lin, w, h, 0, y), demosaic_border(&lin, w, h, w - 1, y));
        o_row[..3].copy_from_slice(&first.map(encode));
        o_row[(w - 1) * 3..].copy_from_slice(&last.map(encode));
        let (up, mid, down) =
            (&lin[(y - 1) * w..y * w], &lin[y * w..(y + 1) * w], &lin[(y + 1) * w..(y + 2) * w]);
        // The interior a pair of photosites (odd x, then even x) at a time, each with its own
        // closed form (no per-pixel branch), into linear RGB; then the row through the gamma
        // table in one pass.
        let cross = |x: usize| 0.25 * (up[x] + down[x] + mid[x + 1] + mid[x - 1]);
        let diagonal = |x: usize| 0.25 * (up[x - 1] + up[x + 1] + down[x - 1] + down[x + 1]);
        let across = |x: usize| 0.5 * (mid[x + 1] + mid[x - 1]);
        let vertical = |x: usize| 0.5 * (up[x] + down[x]);
        let even_row = y % 2 == 0;
        for (pair, o) in row_rgb.chunks_exact_mut(6).enumerate() {
            let (x_odd, x_even) = (2 * pair + 1, 2 * pair + 2);
            let (odd, even) = if even_row {
                ([across(x_odd), mid[x_odd], vertical(x_odd)], [mid[x_even], cross(x_even), diagonal(x_even)])
            } else {
                ([diagonal(x_odd), cross(x_odd), mid[x_odd]], [vertical(x_even), mid[x_even], across(x_even)])
            };
            o[..3].copy_from_slice(&odd);
            o[3..].copy_from_slice(&even);
        }
        for (o, &v) in o_row[3..(w - 1) * 3].iter_mut().zip(&row_rgb) {
            *o = encode(v);
        }
    }
    out
}

/// The bilinear demosaic at a border photosite: the mean of the same-colour photosites of the
/// 3×3 neighbourhood that exist.
fn demosaic_border(lin: &[f32], w: usize, h: usize, x: usize, y: usize) -> [f32; 3] {
    let own = bayer_channel(x, y);
    let mut sum = [0.0_f32; 3];
    let mut count = [0_u32; 3];
    for dy in -1_i64..=1 {
        for dx in -1_i64..=1 {
            let (xx, yy) = (x as i64 + dx, y as i64 + dy);
            if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                continue;
            }
            let c = bayer_channel(xx as usize, yy as usize);
            if c == own && (dx != 0 || dy != 0) {
                continue;
            }
            sum[c] += lin[yy as usize * w + xx as usize];
            count[c] += 1;
        }
    }
    [0, 1, 2].map(|c| if count[c] > 0 { sum[c] / count[c] as f32 } else { 0.0 })
}

/// RGGB: photosite (0, 0) is red, (1, 1) blue.
#[inline(always)]
fn bayer_channel(x: usize, y: usize) -> usize {
    match (y % 2, x % 2) {
        (0, 0) => 0,
        (1, 1) => 2,
        _ => 1,
    }
}

/// Bilinear undistortion remap from the raw grid to the output (on the best copy of
/// [`remap_into`] for this CPU).
fn remap(tables: &Tables, rgb_raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0_u8; tables.remap.len() * 3];
    remap_best(&tables.remap, tables.raw_w, rgb_raw, &mut out);
    out
}

/// The undistortion remap's loop: each output pixel the bilinear mix of its tap's four raw
/// pixels, rounded half up (`out` holds three bytes per tap).
#[inline(always)]
pub(crate) fn remap_into(taps: &[Tap], w: usize, rgb_raw: &[u8], out: &mut [u8]) {
    for (tap, o) in taps.iter().zip(out.chunks_exact_mut(3)) {
        let i = tap.index as usize * 3;
        let (wx, wy) = (tap.wx, tap.wy);
        let (w00, w10, w01, w11) = ((1.0 - wx) * (1.0 - wy), wx * (1.0 - wy), (1.0 - wx) * wy, wx * wy);
        let (top, bottom) = (&rgb_raw[i..i + 6], &rgb_raw[i + w * 3..i + w * 3 + 6]);
        for c in 0..3 {
            let v = w00 * f32::from(top[c])
                + w10 * f32::from(top[c + 3])
                + w01 * f32::from(bottom[c])
                + w11 * f32::from(bottom[c + 3]);
            o[c] = (v + 0.5).min(255.0) as u8;
        }
    }
}

/// Class and granule-id masks aligned with the output: each output pixel centre through the
/// ideal geometry at the mid-exposure pose of the raw row its content comes from.
fn labels(
    config: &CameraConfig,
    tables: &Tables,
    cache: &mut TileCache,
    motion: &dyn Motion,
    index: u64,
) -> (Vec<u8>, Vec<u64>) {
    let (w, h) = (config.geometry.width_px as usize, config.geometry.height_px as usize);
    let mids: Vec<Homography> = (0..tables.raw_h)
        .map(|r| {
            let t = tables.row_start_s(config, index, r) + 0.5 * config.timing.exposure_s;
            homography(config, &motion.pose_at(t))
        })
        .collect();
    // A planar pose's homography has the last row (0, 0, 1), so `apply`'s divisor is exactly 1
    // for finite rays and the division can go: the same bits, without two f64 divisions per
    // pixel (the other is the ray's x, the same for every row).
    let affine: Vec<bool> = mids.iter().map(|hm| hm[2] == [0.0, 0.0, 1.0]).collect();
    let xns: Vec<f64> = (0..w).map(|u| (u as f64 + 0.5 - tables.cx) / tables.fx).collect();
    let mut class = Vec::with_capacity(w * h);
    let mut ids = Vec::with_capacity(w * h);
    for v in 0..h {
        let yn = (v as f64 + 0.5 - tables.cy) / tables.fy;
        for (u, &xn) in xns.iter().enumerate() {
            let row = tables.label_row[v * w + u] as usize;
            let hm = &mids[row];
            let p = if affine[row] {
                [hm[0][0] * xn + hm[0][1] * yn + hm[0][2], hm[1][0] * xn + hm[1][1] * yn + hm[1][2]]
            } else {
                apply(hm, [xn, yn])
            };
            let (c, id) = cache.sample_label(p);
            class.push(c as u8);
            ids.push(id);
        }
    }
    (class, ids)
}

crate::simd::dispatched!(
    /// [`remap_into`] (the undistortion remap) on the best copy for this CPU.
    remap_best, remap_avx2, remap_into,
    (taps: &[Tap], w: usize, rgb_raw: &[u8], out: &mut [u8])
);

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// The AVX2 copy of the undistortion remap gives the baseline loop's bits.
    #[test]
    fn the_dispatched_remap_gives_the_baseline_bits() {
        let mut rng = crate::rng::stream_rng(8, "simd-test", &[]);
        let (w, h) = (40_usize, 30_usize);
        let raw: Vec<u8> = (0..w * h * 3).map(|_| rng.random::<u8>()).collect();
        let taps: Vec<Tap> = (0..997)
            .map(|k| Tap {
                index: ((rng.random::<u32>() as usize % (h - 1)) * w + rng.random::<u32>() as usize % (w - 1))
                    as u32,
                wx: if k % 7 == 0 { 0.0 } else { rng.random::<f32>() },
                wy: if k % 5 == 0 { 1.0 } else { rng.random::<f32>() },
            })
            .collect();
        let (mut base, mut best) = (vec![0_u8; taps.len() * 3], vec![0_u8; taps.len() * 3]);
        remap_into(&taps, w, &raw, &mut base);
        remap_best(&taps, w, &raw, &mut best);
        assert_eq!(base, best, "on {}", crate::simd::isa());
    }

    #[test]
    fn bayer_pattern_is_rggb() {
        assert_eq!(
            [bayer_channel(0, 0), bayer_channel(1, 0), bayer_channel(0, 1), bayer_channel(1, 1)],
            [0, 1, 1, 2]
        );
    }
}
