//! Non-maximum suppression over the response map and the two line (edge) tests.

use super::response::ResponseMaps;
use crate::Keypoint;

/// The smallest reported size that can make a keypoint (smaller scales are too noisy).
const MIN_FEATURE_SIZE: i16 = 4;

/// Thresholds of the suppression stage (see `CensureConfig`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct SuppressParams {
    pub(crate) response_threshold: u32,
    pub(crate) line_threshold_projected: u32,
    pub(crate) line_threshold_binarized: u32,
    pub(crate) suppress_nonmax_size: u32,
}

impl ResponseMaps {
    fn response_at(&self, y: isize, x: isize) -> f32 {
        if y < 0 || x < 0 || y as usize >= self.height || x as usize >= self.width {
            return 0.0;
        }
        self.response[y as usize * self.width + x as usize]
    }

    fn size_at(&self, y: isize, x: isize) -> i16 {
        if y < 0 || x < 0 || y as usize >= self.height || x as usize >= self.width {
            return 0;
        }
        self.size[y as usize * self.width + x as usize]
    }

    /// True when the point lies on a line rather than a blob. Two tests on a 9×9 grid of
    /// samples spaced `size/4` apart around the point, each a Harris-like ratio
    /// `trace² / det` of the 2×2 gradient moment matrix:
    /// - projected: gradients of the response map itself, against `line_threshold_projected`;
    /// - binarized: gradients of the indicator "the best scale here equals the point's scale",
    ///   against `line_threshold_binarized`.
    ///
    /// Either ratio at or above its threshold marks a line.
    fn is_line(&self, y: usize, x: usize, params: &SuppressParams) -> bool {
        let (y, x) = (y as isize, x as isize);
        let size = self.size_at(y, x);
        let step = (size / 4) as isize;
        let radius = step * 4;
        if step <= 0 {
            return false;
        }

        let (mut lxx, mut lyy, mut lxy) = (0f32, 0f32, 0f32);
        for sy in (y - radius..=y + radius).step_by(step as usize) {
            for sx in (x - radius..=x + radius).step_by(step as usize) {
                let lx = self.response_at(sy, sx + 1) - self.response_at(sy, sx - 1);
                let ly = self.response_at(sy + 1, sx) - self.response_at(sy - 1, sx);
                lxx += lx * lx;
                lyy += ly * ly;
                lxy += lx * ly;
            }
        }
        let trace = lxx + lyy;
        if trace * trace >= params.line_threshold_projected as f32 * (lxx * lyy - lxy * lxy) {
            return true;
        }

        let same = |sy: isize, sx: isize| i64::from(self.size_at(sy, sx) == size);
        let (mut bxx, mut byy, mut bxy) = (0i64, 0i64, 0i64);
        for sy in (y - radius..=y + radius).step_by(step as usize) {
            for sx in (x - radius..=x + radius).step_by(step as usize) {
                let bx = same(sy, sx + 1) - same(sy, sx - 1);
                let by = same(sy + 1, sx) - same(sy - 1, sx);
                bxx += bx * bx;
                byy += by * by;
                bxy += bx * by;
            }
        }
        let trace = bxx + byy;
        trace * trace >= i64::from(params.line_threshold_binarized) * (bxx * byy - bxy * bxy)
    }

    /// True when no other pixel within `half` (Chebyshev) of `(y, x)` beats `value` (for
    /// maxima) or undercuts it (for minima); ties count as beaten.
    fn is_strict_extremum(&self, y: usize, x: usize, half: usize, value: f32, maximum: bool) -> bool {
        let (yi, xi, h) = (y as isize, x as isize, half as isize);
        for ny in yi - h..=yi + h {
            for nx in xi - h..=xi + h {
                if ny == yi && nx == xi {
                    continue;
                }
                let v = self.response_at(ny, nx);
                if (maximum && v >= value) || (!maximum && v <= value) {
                    return false;
                }
            }
        }
        true
    }

    /// Keypoints of the maps: the image interior (inside `border`) is cut into tiles of
    /// `suppress_nonmax_size/2 + 1` pixels; in each tile the largest response above the
    /// threshold and the smallest below minus the threshold are candidates; a candidate is kept
    /// when it is a strict extremum over `±suppress_nonmax_size/2`, its scale is at least
    /// [`MIN_FEATURE_SIZE`], and it is not on a line.
    ///
    /// As OpenCV does, a dark blob (a minimum) reports the tile's maximum response (or the
    /// threshold when the tile had no maximum above it), not its own.
    pub(crate) fn keypoints(&self, border: usize, params: &SuppressParams) -> Vec<Keypoint> {
        let mut out = Vec::new();
        let (w, h) = (self.width, self.height);
        if 2 * border >= w || 2 * border >= h {
            return out;
        }
        let half = (params.suppress_nonmax_size / 2) as usize;
        let threshold = params.response_threshold as f32;
        let keypoint = |y: usize, x: usize, size: i16, response: f32| Keypoint {
            x_px: x as f32,
            y_px: y as f32,
            size_px: f32::from(size),
            angle_deg: -1.0,
            response,
            octave: 0,
        };
        for ty in (border..h - border).step_by(half + 1) {
            for tx in (border..w - border).step_by(half + 1) {
                let (mut max_r, mut min_r) = (threshold, -threshold);
                let (mut max_pt, mut min_pt) = (None, None);
                for y in ty..=(ty + half).min(h - border - 1) {
                    for x in tx..=(tx + half).min(w - border - 1) {
                        let v = self.response[y * w + x];
                        if max_r < v {
                            max_r = v;
                            max_pt = Some((y, x));
                        } else if min_r > v {
                            min_r = v;
                            min_pt = Some((y, x));
                        }
                    }
                }
                let candidates = [(max_pt, max_r, true), (min_pt, min_r, false)];
                for (pt, value, maximum) in candidates {
                    let Some((y, x)) = pt else { continue };
                    if !self.is_strict_extremum(y, x, half, value, maximum) {
                        continue;
                    }
                    let size = self.size[y * w + x];
                    if size >= MIN_FEATURE_SIZE && !self.is_line(y, x, params) {
                        out.push(keypoint(y, x, size, max_r));
                    }
                }
            }
        }
        out
    }
}
