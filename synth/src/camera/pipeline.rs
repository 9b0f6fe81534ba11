//! The tables a camera precomputes once (rays, gain maps, the undistortion remap, the gamma
//! table) and the pose geometry the per-frame stages share: the exposure (`exposure.rs`) and
//! the development (`develop.rs`).

use super::CameraConfig;
use super::optics;
use crate::pose::RobotPose;

/// Border the demosaic and the bilinear remap need around the output area, photosites.
const RAW_BORDER_PX: usize = 4;
/// Entries of the linear → sRGB gamma table over [0, 1].
pub(super) const GAMMA_LUT_SIZE: usize = 16384;

/// A 3×3 homography from ideal normalised coordinates (x_n, y_n, 1) to world floor metres.
pub(super) type Homography = [[f64; 3]; 3];

/// One output pixel's bilinear tap into the raw grid.
#[derive(Clone, Copy)]
pub(crate) struct Tap {
    /// Raw index of the top-left sample.
    pub(crate) index: u32,
    /// Horizontal weight of the right samples, in [0, 1].
    pub(crate) wx: f32,
    /// Vertical weight of the lower samples, in [0, 1].
    pub(crate) wy: f32,
}

/// Everything that depends only on the configuration.
pub(crate) struct Tables {
    pub(crate) fx: f64,
    pub(crate) fy: f64,
    pub(crate) cx: f64,
    pub(crate) cy: f64,
    pub(crate) raw_w: usize,
    pub(crate) raw_h: usize,
    pub(crate) margin_x: usize,
    pub(crate) margin_y: usize,
    /// Largest ratio of the raw grid to the output along a side.
    pub(crate) raw_scale: f64,
    /// Ideal normalised coordinates of each raw photosite's ray, row-major.
    pub(super) rays: Vec<[f64; 2]>,
    /// The same rays in single precision, split by photosite parity (the affine inner loop's
    /// input): per raw row, x of the even photosites, y of the even ones, then x and y of the odd
    /// ones, `raw_w / 2` each.
    pub(super) rays_split: Vec<f32>,
    /// Per raw row: [x_min, x_max, y_min, y_max] of its rays.
    pub(super) row_bounds: Vec<[f64; 4]>,
    /// Lens relative illumination per photosite (1 with vignetting off).
    pub(crate) lens: Vec<f32>,
    /// `1 / lens` per photosite (the lens-shading correction).
    pub(super) inv_lens: Vec<f32>,
    /// LED irradiance per photosite, normalised at the centre (1 with the falloff off).
    pub(crate) led: Vec<f32>,
    /// Unit specular lobe per photosite (0 with glare off).
    pub(super) glare: Vec<f32>,
    /// Per output pixel: bilinear tap into the raw grid.
    pub(super) remap: Vec<Tap>,
    /// Per output pixel: the raw row its content comes from (for the label time).
    pub(super) label_row: Vec<u32>,
    /// Linear [0, 1] → 8-bit sRGB.
    pub(super) gamma: Vec<u8>,
    pub(super) led_positions: Vec<[f64; 2]>,
}

impl std::fmt::Debug for Tables {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tables")
            .field("fx", &self.fx)
            .field("fy", &self.fy)
            .field("raw_w", &self.raw_w)
            .field("raw_h", &self.raw_h)
            .finish_non_exhaustive()
    }
}

fn srgb_encode(linear: f64) -> f64 {
    if linear <= 0.003_130_8 { 12.92 * linear } else { 1.055 * linear.powf(1.0 / 2.4) - 0.055 }
}

impl Tables {
    pub(crate) fn new(config: &CameraConfig) -> Self {
        let g = &config.geometry;
        let (w, h) = (g.width_px as usize, g.height_px as usize);
        let fx = g.height_m / g.m_per_px_x();
        let fy = g.height_m / g.m_per_px_y();
        let cx = w as f64 / 2.0;
        let cy = h as f64 / 2.0;
        let distortion = config.effects.distortion;
        let optics_cfg = &config.optics;
        let to_distorted_px = |p: [f64; 2]| -> [f64; 2] {
            if !distortion {
                return p;
            }
            let d = optics::distort(optics_cfg, [(p[0] - cx) / fx, (p[1] - cy) / fy]);
            [d[0] * fx + cx, d[1] * fy + cy]
        };

        // Margins: how far the output's border lands outside the output rectangle once distorted.
        let (mut excess_x, mut excess_y) = (0.0_f64, 0.0_f64);
        let border = (0..=w)
            .flat_map(|u| [[u as f64, 0.0], [u as f64, h as f64]])
            .chain((0..=h).flat_map(|v| [[0.0, v as f64], [w as f64, v as f64]]));
        for p in border {
            let d = to_distorted_px(p);
            excess_x = excess_x.max(-d[0]).max(d[0] - w as f64);
            excess_y = excess_y.max(-d[1]).max(d[1] - h as f64);
        }
        let even = |m: usize| m + (m % 2);
        let margin_x = even(excess_x.ceil() as usize + RAW_BORDER_PX);
        let margin_y = even(excess_y.ceil() as usize + RAW_BORDER_PX);
        let raw_w = w + 2 * margin_x;
        let raw_h = h + 2 * margin_y;
        let raw_scale = (raw_w as f64 / w as f64).max(raw_h as f64 / h as f64);

        // Per-photosite rays: the raw photosite centre is a distorted output position.
        let mut rays = Vec::with_capacity(raw_w * raw_h);
        let mut row_bounds = Vec::with_capacity(raw_h);
        for j in 0..raw_h {
            let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
            for i in 0..raw_w {
                let xd = (i as f64 + 0.5 - margin_x as f64 - cx) / fx;
                let yd = (j as f64 + 0.5 - margin_y as f64 - cy) / fy;
                let q = if distortion { optics::undistort(optics_cfg, [xd, yd]) } else { [xd, yd] };
                b = [b[0].min(q[0]), b[1].max(q[0]), b[2].min(q[1]), b[3].max(q[1])];
                rays.push(q);
            }
            row_bounds.push(b);
        }

        // Gain maps.
        let r_corner = (cx / fx).hypot(cy / fy);
        let h_led = g.height_m + config.leds.height_offset_m;
        // The exposure is calibrated for the whole ring; failed LEDs only take their light away.
        let e_centre =
            optics::led_irradiance(&config.leds, &optics::led_positions(&config.leds), h_led, [0.0, 0.0]);
        let led_positions = optics::lit_led_positions(&config.leds);
        let mut lens = Vec::with_capacity(rays.len());
        let mut led = Vec::with_capacity(rays.len());
        let mut glare = Vec::with_capacity(rays.len());
        for q in &rays {
            let floor_p = [g.height_m * q[0], -g.height_m * q[1]];
            lens.push(if config.effects.vignetting {
                optics::vignetting(optics_cfg, *q, r_corner) as f32
            } else {
                1.0
            });
            led.push(if config.effects.led_falloff {
                (optics::led_irradiance(&config.leds, &led_positions, h_led, floor_p) / e_centre) as f32
            } else {
                1.0
            });
            glare.push(if config.effects.glare {
                optics::glare_lobe(&led_positions, g.height_m, h_led, optics_cfg.glare_lobe_sigma_m, floor_p)
                    as f32
            } else {
                0.0
            });
        }

        // Undistortion remap and label rows.
        let mut remap = Vec::with_capacity(w * h);
        let mut label_row = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let d = to_distorted_px([u as f64 + 0.5, v as f64 + 0.5]);
                let xr = (d[0] - 0.5 + margin_x as f64).clamp(0.0, (raw_w - 1) as f64);
                let yr = (d[1] - 0.5 + margin_y as f64).clamp(0.0, (raw_h - 1) as f64);
                let x0 = (xr.floor() as usize).min(raw_w - 2);
                let y0 = (yr.floor() as usize).min(raw_h - 2);
                remap.push(Tap {
                    index: (y0 * raw_w + x0) as u32,
                    wx: (xr - x0 as f64) as f32,
                    wy: (yr - y0 as f64) as f32,
                });
                label_row.push(yr.round() as u32);
            }
        }

        let gamma = (0..GAMMA_LUT_SIZE)
            .map(|i| {
                let lin = i as f64 / (GAMMA_LUT_SIZE - 1) as f64;
                (srgb_encode(lin) * 255.0).round().clamp(0.0, 255.0) as u8
            })
            .collect();

        Self {
            fx,
            fy,
            cx,
            cy,
            raw_w,
            raw_h,
            margin_x,
            margin_y,
            raw_scale,
            rays_split: split_rays(&rays, raw_w),
            rays,
            row_bounds,
            inv_lens: lens.iter().map(|&l| 1.0 / l).collect(),
            lens,
            led,
            glare,
            remap,
            label_row,
            gamma,
            led_positions,
        }
    }

    pub(crate) fn distort_px(&self, config: &CameraConfig, p: [f64; 2]) -> [f64; 2] {
        if !config.effects.distortion {
            return p;
        }
        let d = optics::distort(&config.optics, [(p[0] - self.cx) / self.fx, (p[1] - self.cy) / self.fy]);
        [d[0] * self.fx + self.cx, d[1] * self.fy + self.cy]
    }

    pub(crate) fn undistort_px(&self, config: &CameraConfig, p: [f64; 2]) -> [f64; 2] {
        if !config.effects.distortion {
            return p;
        }
        let q = optics::undistort(&config.optics, [(p[0] - self.cx) / self.fx, (p[1] - self.cy) / self.fy]);
        [q[0] * self.fx + self.cx, q[1] * self.fy + self.cy]
    }

    /// Start of exposure of raw row `r` of frame `index`, seconds.
    pub(super) fn row_start_s(&self, config: &CameraConfig, index: u64, r: usize) -> f64 {
        let t_k = index as f64 / config.timing.fps;
        let line = config.timing.line_time_s;
        if config.effects.rolling_shutter {
            t_k + (r as f64 - self.margin_y as f64) * line
        } else {
            t_k + (self.cy - 0.5) * line
        }
    }

    /// Mid-exposure of the centre row (the row whose centre is the principal point).
    pub(crate) fn centre_time_s(&self, config: &CameraConfig, index: u64) -> f64 {
        index as f64 / config.timing.fps
            + (self.cy - 0.5) * config.timing.line_time_s
            + 0.5 * config.timing.exposure_s
    }
}

/// The rays in single precision, split by photosite parity per row (see `Tables::rays_split`).
fn split_rays(rays: &[[f64; 2]], raw_w: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rays.len() * 2);
    for row in rays.chunks_exact(raw_w) {
        for parity in 0..2 {
            for axis in 0..2 {
                out.extend(row.iter().skip(parity).step_by(2).map(|q| q[axis] as f32));
            }
        }
    }
    out
}

/// The exact ray–plane homography of a camera pose: ideal normalised coordinates to world
/// floor metres. The camera's orientation is `Rz(yaw) · Ry(pitch) · Rx(roll) · Rz(mount yaw)`
/// about the lens; its centre sits at the mounting offset at height `height_m + dz_m` (the small
/// horizontal shift a tilt gives the lens is neglected).
pub(super) fn homography(config: &CameraConfig, pose: &RobotPose) -> Homography {
    let g = &config.geometry;
    let [mx, my, myaw] = g.robot_from_camera;
    let (sy, cy) = pose.yaw_rad.sin_cos();
    let pos = [pose.x_m + cy * mx - sy * my, pose.y_m + sy * mx + cy * my];
    let h_cam = g.height_m + pose.dz_m;
    let rz = |a: f64| {
        let (s, c) = a.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    };
    let (sp, cp) = pose.pitch_rad.sin_cos();
    let (sr, cr) = pose.roll_rad.sin_cos();
    let ry = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
    let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
    let r = mat_mul(&mat_mul(&mat_mul(&rz(pose.yaw_rad), &ry), &rx), &rz(myaw));
    // M = R · diag(1, −1, −1): the ray of (x_n, y_n) is (x_n, −y_n, −1) in the camera frame.
    let m = [[r[0][0], -r[0][1], -r[0][2]], [r[1][0], -r[1][1], -r[1][2]], [r[2][0], -r[2][1], -r[2][2]]];
    let mut hm = [[0.0; 3]; 3];
    for k in 0..3 {
        hm[0][k] = h_cam * m[0][k] - pos[0] * m[2][k];
        hm[1][k] = h_cam * m[1][k] - pos[1] * m[2][k];
        hm[2][k] = -m[2][k];
    }
    hm
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

#[inline(always)]
pub(super) fn apply(hm: &Homography, q: [f64; 2]) -> [f64; 2] {
    let w = hm[2][0] * q[0] + hm[2][1] * q[1] + hm[2][2];
    let inv = 1.0 / w;
    [
        (hm[0][0] * q[0] + hm[0][1] * q[1] + hm[0][2]) * inv,
        (hm[1][0] * q[0] + hm[1][1] * q[1] + hm[1][2]) * inv,
    ]
}

/// The planar camera pose `world_from_camera` [x_m, y_m, yaw_rad] of a robot pose.
pub(crate) fn world_from_camera(config: &CameraConfig, pose: &RobotPose) -> [f64; 3] {
    let [mx, my, myaw] = config.geometry.robot_from_camera;
    let (s, c) = pose.yaw_rad.sin_cos();
    [pose.x_m + c * mx - s * my, pose.y_m + s * mx + c * my, pose.yaw_rad + myaw]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_pixels_into_the_camera_floor_frame() {
        let config = CameraConfig::default();
        let pose = RobotPose::planar(1.0, 2.0, 0.5);
        let hm = homography(&config, &pose);
        let h = config.geometry.height_m;
        let q = [0.2, 0.1];
        // Camera floor frame: x = h·x_n, y = −h·y_n, then rotate by yaw and translate.
        let (s, c) = 0.5_f64.sin_cos();
        let (x, y) = (h * q[0], -h * q[1]);
        let p = apply(&hm, q);
        assert!((p[0] - (1.0 + c * x - s * y)).abs() < 1e-12);
        assert!((p[1] - (2.0 + s * x + c * y)).abs() < 1e-12);
        // A height change scales the footprint about the centre.
        let far = homography(&config, &RobotPose { dz_m: 0.004, ..pose });
        let pf = apply(&far, q);
        let ratio = (pf[0] - 1.0).hypot(pf[1] - 2.0) / (p[0] - 1.0).hypot(p[1] - 2.0);
        assert!((ratio - 0.048 / 0.044).abs() < 1e-9);
        // Pitch tilts the view: the centre ray hits the floor off the nadir by h·tan(pitch).
        let tilted = homography(&config, &RobotPose { pitch_rad: 0.05, ..RobotPose::planar(0.0, 0.0, 0.0) });
        let pc = apply(&tilted, [0.0, 0.0]);
        assert!((pc[0].hypot(pc[1]) - h * 0.05_f64.tan()).abs() < 1e-9, "{pc:?}");
    }
}
