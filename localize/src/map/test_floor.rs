//! A synthetic floor for the crate's own tests (the crate must not depend on the simulator):
//! coloured granules on a dark, slightly textured background, with a known metric scale,
//! rendered through the paper's anisotropic calibration at any pose.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::calibration::{PixelCalibration, Pose2};

/// Canvas resolution, metres per canvas pixel (finer than the camera's 58–78 µm/px).
pub(crate) const CANVAS_M_PER_PX: f64 = 40e-6;
/// Granules per square metre (about 0.034 per mm², as the floor notes estimate).
const GRANULES_PER_M2: f64 = 34_000.0;

/// An RGB canvas in the world's floor plane: canvas pixel (u, v) has its centre at world
/// ((u + 0.5)·s, (v + 0.5)·s), s = [`CANVAS_M_PER_PX`].
pub(crate) struct TestFloor {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl TestFloor {
    /// A floor over [0, width_m] × [0, height_m].
    pub(crate) fn new(seed: u64, width_m: f64, height_m: f64) -> Self {
        let width = (width_m / CANVAS_M_PER_PX).ceil() as usize;
        let height = (height_m / CANVAS_M_PER_PX).ceil() as usize;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut rgb = vec![0u8; width * height * 3];
        // Background: dark rubber with a little grain.
        for px in rgb.chunks_exact_mut(3) {
            let v = 14 + rng.random_range(0..10u8);
            px.copy_from_slice(&[v, v, v + 2]);
        }
        const PALETTE: [[f32; 3]; 6] = [
            [230.0, 40.0, 30.0],
            [40.0, 200.0, 60.0],
            [40.0, 80.0, 230.0],
            [235.0, 220.0, 40.0],
            [240.0, 240.0, 235.0],
            [240.0, 130.0, 30.0],
        ];
        let count = (GRANULES_PER_M2 * width_m * height_m).round() as usize;
        for _ in 0..count {
            let cx = rng.random::<f64>() * width as f64;
            let cy = rng.random::<f64>() * height as f64;
            let base = PALETTE[rng.random_range(0..PALETTE.len())];
            let gain = 0.6 + 0.4 * rng.random::<f32>();
            let colour = base.map(|c| c * gain);
            // An irregular granule: one to three overlapping discs of 0.3–1.1 mm radius.
            let parts = rng.random_range(1..=3);
            for p in 0..parts {
                let r = (0.3e-3 + rng.random::<f64>() * 0.8e-3) / CANVAS_M_PER_PX;
                let (ox, oy) = if p == 0 {
                    (0.0, 0.0)
                } else {
                    let a = rng.random::<f64>() * std::f64::consts::TAU;
                    let d = r * (0.5 + 0.5 * rng.random::<f64>());
                    (d * a.cos(), d * a.sin())
                };
                paint_disc(&mut rgb, width, height, cx + ox, cy + oy, r, colour);
            }
        }
        Self { width, height, rgb }
    }

    /// The corrected camera image at `world_from_camera` (bilinear samples of the canvas at the
    /// calibration's pixel grid, black off the canvas) plus uniform noise of ±`noise` levels
    /// from `noise_seed`.
    pub(crate) fn render(
        &self,
        cal: &PixelCalibration,
        world_from_camera: &Pose2,
        noise: u8,
        noise_seed: u64,
    ) -> Vec<u8> {
        let (w, h) = (cal.width_px as usize, cal.height_px as usize);
        let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
        let mut out = vec![0u8; w * h * 3];
        for r in 0..h {
            for c in 0..w {
                let p = cal.pixel_to_camera([c as f64, r as f64]);
                let q = world_from_camera * nalgebra::Point2::new(p[0], p[1]);
                let v = self.sample(q.x / CANVAS_M_PER_PX - 0.5, q.y / CANVAS_M_PER_PX - 0.5);
                let o = 3 * (r * w + c);
                for ch in 0..3 {
                    let n = if noise > 0 { rng.random_range(-(noise as i32)..=noise as i32) } else { 0 };
                    out[o + ch] = (v[ch] + n as f32).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        out
    }

    fn texel(&self, u: isize, v: isize) -> [f32; 3] {
        if u < 0 || v < 0 || u as usize >= self.width || v as usize >= self.height {
            return [0.0; 3];
        }
        let o = 3 * (v as usize * self.width + u as usize);
        [self.rgb[o] as f32, self.rgb[o + 1] as f32, self.rgb[o + 2] as f32]
    }

    fn sample(&self, u: f64, v: f64) -> [f32; 3] {
        let (u0, v0) = (u.floor(), v.floor());
        let (fu, fv) = ((u - u0) as f32, (v - v0) as f32);
        let (u0, v0) = (u0 as isize, v0 as isize);
        let (a, b) = (self.texel(u0, v0), self.texel(u0 + 1, v0));
        let (c, d) = (self.texel(u0, v0 + 1), self.texel(u0 + 1, v0 + 1));
        std::array::from_fn(|i| {
            let top = a[i] + (b[i] - a[i]) * fu;
            let bottom = c[i] + (d[i] - c[i]) * fu;
            top + (bottom - top) * fv
        })
    }
}

/// Paints an anti-aliased disc (coverage from the distance to the edge).
fn paint_disc(rgb: &mut [u8], width: usize, height: usize, cx: f64, cy: f64, r: f64, colour: [f32; 3]) {
    let x0 = (cx - r - 1.0).floor().max(0.0) as usize;
    let y0 = (cy - r - 1.0).floor().max(0.0) as usize;
    let x1 = ((cx + r + 1.0).ceil() as usize).min(width);
    let y1 = ((cy + r + 1.0).ceil() as usize).min(height);
    for y in y0..y1 {
        for x in x0..x1 {
            let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
            let a = (r - d + 0.5).clamp(0.0, 1.0) as f32;
            if a > 0.0 {
                let o = 3 * (y * width + x);
                for ch in 0..3 {
                    rgb[o + ch] = (rgb[o + ch] as f32 * (1.0 - a) + colour[ch] * a).round() as u8;
                }
            }
        }
    }
}

/// A zig-zag of mapping poses over `[x0, x1] × [y0, y1]` (centres), `step_x_m` / `step_y_m`
/// apart, heading 0 on even rows and π on odd ones plus a small seeded yaw wobble (±3°), as
/// the paper's mapping runs drive.
pub(crate) fn zigzag_poses(x: [f64; 2], y: [f64; 2], step_x_m: f64, step_y_m: f64, seed: u64) -> Vec<Pose2> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    let ny = ((y[1] - y[0]) / step_y_m).round() as usize + 1;
    let nx = ((x[1] - x[0]) / step_x_m).round() as usize + 1;
    for j in 0..ny {
        for i in 0..nx {
            let i = if j % 2 == 0 { i } else { nx - 1 - i };
            let heading = if j % 2 == 0 { 0.0 } else { std::f64::consts::PI };
            let wobble = (rng.random::<f64>() - 0.5) * 6f64.to_radians();
            out.push(Pose2::new(
                nalgebra::Vector2::new(x[0] + i as f64 * step_x_m, y[0] + j as f64 * step_y_m),
                heading + wobble,
            ));
        }
    }
    out
}
