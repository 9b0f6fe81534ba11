//! The bi-level star filters, the scales OpenCV's StarDetector picks for them, and the per-pixel
//! best response and scale.

use super::integral::Integrals;

/// Half-sizes `n` of the star shapes: a `(2n+1)²` square plus a diamond of radius `n + n/2`.
const STAR_HALF_SIZES: [usize; 17] = [1, 2, 3, 4, 6, 8, 11, 12, 16, 22, 23, 32, 45, 46, 64, 90, 128];

/// `(outer, inner)` indices into [`STAR_HALF_SIZES`] of the bi-level filters, smallest first. A
/// filter's response is the inner star's mean minus the mean of the ring between the two.
const FILTER_PAIRS: [(usize, usize); 12] =
    [(1, 0), (3, 1), (4, 2), (5, 3), (7, 4), (8, 5), (9, 6), (11, 8), (13, 10), (14, 11), (15, 12), (16, 14)];

/// The largest `max_size` that keeps [`FILTER_PAIRS`] from running out.
pub(crate) const MAX_SIZE_LIMIT: u32 = 128;
/// The smallest `max_size` that leaves at least one filter.
pub(crate) const MAX_SIZE_MIN: u32 = 3;

/// The star shape's half-size and diamond radius.
fn shape(index: usize) -> (usize, usize) {
    let n = STAR_HALF_SIZES[index];
    (n, n + n / 2)
}

/// Pixels in star `index`, the square's and the diamond's overlap counted twice.
fn star_area(index: usize) -> usize {
    let (n, t) = shape(index);
    (2 * n + 1) * (2 * n + 1) + t * t + (t + 1) * (t + 1)
}

/// One bi-level filter.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Filter {
    outer: usize,
    inner: usize,
    inv_inner_area: f32,
    inv_ring_area: f32,
}

/// The filters used for one image size and `max_size`, as OpenCV chooses them.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct FilterPlan {
    filters: Vec<Filter>,
    /// Star shapes to evaluate (indices into [`STAR_HALF_SIZES`]), ascending.
    shapes: Vec<usize>,
    /// Width of the frame border where no response is computed, pixels.
    pub(crate) border: usize,
    /// The size written to the size map when filter `k` wins, by outer shape index. Negative
    /// for the two smallest shapes and the largest evaluated one, so that those scales can never
    /// make a keypoint (OpenCV's "negate end points of the size range").
    reported_size: [i16; STAR_HALF_SIZES.len()],
}

impl FilterPlan {
    /// The plan for a `width × height` image, or `None` when the image is too small for any
    /// filter. `max_size` must lie in `[MAX_SIZE_MIN, MAX_SIZE_LIMIT]`.
    ///
    /// Filters are taken smallest first while the outer star is smaller than `max_size` and
    /// the next outer star's diamond (1.5 × its half-size) is smaller than the image's shorter
    /// side; then one more filter is appended, whose scale is evaluated but never reported.
    pub(crate) fn new(max_size: u32, width: usize, height: usize) -> Option<Self> {
        let min_side = width.min(height);
        let max_size = max_size as usize;
        let mut count = 0;
        while count + 1 < FILTER_PAIRS.len() {
            let outer = STAR_HALF_SIZES[FILTER_PAIRS[count].0];
            let next = STAR_HALF_SIZES[FILTER_PAIRS[count + 1].0];
            if outer >= max_size || next + next / 2 >= min_side {
                break;
            }
            count += 1;
        }
        if count == 0 {
            return None;
        }
        let used = &FILTER_PAIRS[..=count];
        let max_index = used[count].0;
        let filters = used
            .iter()
            .map(|&(outer, inner)| {
                let inner_area = star_area(inner);
                let ring_area = star_area(outer) - inner_area;
                Filter {
                    outer,
                    inner,
                    inv_inner_area: 1.0 / inner_area as f32,
                    inv_ring_area: 1.0 / ring_area as f32,
                }
            })
            .collect();
        let mut shapes: Vec<usize> = used.iter().flat_map(|&(o, i)| [o, i]).collect();
        shapes.sort_unstable();
        shapes.dedup();
        let mut reported_size = [0i16; STAR_HALF_SIZES.len()];
        for (i, s) in reported_size.iter_mut().enumerate().take(max_index + 1) {
            let n = STAR_HALF_SIZES[i] as i16;
            *s = if i <= 1 || i == max_index { -n } else { n };
        }
        let (n_max, _) = shape(max_index);
        Some(Self { filters, shapes, border: n_max + n_max / 2, reported_size })
    }

    /// Number of filters.
    #[cfg(test)]
    pub(crate) fn filter_count(&self) -> usize {
        self.filters.len()
    }

    /// Half-sizes of the outer stars, one per filter, as reported (negative: never reported).
    #[cfg(test)]
    pub(crate) fn reported_sizes(&self) -> Vec<i16> {
        self.filters.iter().map(|f| self.reported_size[f.outer]).collect()
    }
}

/// Per-pixel best filter response and its scale.
pub(crate) struct ResponseMaps {
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// Signed response of the filter with the largest |response|, zero in the border.
    pub(crate) response: Vec<f32>,
    /// That filter's reported size (see [`FilterPlan`]), zero in the border.
    pub(crate) size: Vec<i16>,
}

impl ResponseMaps {
    /// Computes the maps of a grayscale image with `plan`. The baseline copy of
    /// [`response_maps_best`].
    #[inline(always)]
    pub(crate) fn new(plan: &FilterPlan, width: usize, height: usize, gray: &[u8]) -> Self {
        let mut response = vec![0f32; width * height];
        let mut size = vec![0i16; width * height];
        let border = plan.border;
        if 2 * border < width && 2 * border < height {
            let ii = Integrals::new(width, height, gray);
            let n = width - 2 * border;
            let mut sums = vec![vec![0u32; n]; STAR_HALF_SIZES.len()];
            for y in border..height - border {
                for &s in &plan.shapes {
                    let (u, t) = shape(s);
                    ii.star_row(y, border, u, t, &mut sums[s]);
                }
                let row_resp = &mut response[y * width + border..][..n];
                let row_size = &mut size[y * width + border..][..n];
                for f in &plan.filters {
                    let reported = plan.reported_size[f.outer];
                    let pixels = sums[f.outer]
                        .iter()
                        .zip(&sums[f.inner])
                        .zip(row_resp.iter_mut().zip(row_size.iter_mut()));
                    for ((&outer, &inner), (best, best_size)) in pixels {
                        let inner_sum = inner as i32;
                        let ring_sum = outer.wrapping_sub(inner) as i32;
                        let r = inner_sum as f32 * f.inv_inner_area - ring_sum as f32 * f.inv_ring_area;
                        let better = r.abs() > best.abs();
                        *best = if better { r } else { *best };
                        *best_size = if better { reported } else { *best_size };
                    }
                }
            }
        }
        Self { width, height, response, size }
    }
}

crate::simd::dispatched!(
    /// [`ResponseMaps::new`] (CenSure's star filters over the integral images) on the best copy
    /// for this CPU.
    response_maps_best, response_maps_avx2, ResponseMaps::new,
    (plan: &FilterPlan, width: usize, height: usize, gray: &[u8]) -> ResponseMaps
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_frame_uses_nine_filters_up_to_46_with_border_69() {
        let plan = FilterPlan::new(45, 632, 480).unwrap();
        assert_eq!(plan.filter_count(), 9);
        assert_eq!(plan.border, 69);
        assert_eq!(plan.reported_sizes(), vec![-2, 4, 6, 8, 12, 16, 22, 32, -46]);
        assert_eq!(plan.shapes, vec![0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 13]);
    }

    #[test]
    fn filter_choice_follows_max_size_and_image_size() {
        // max_size 16: filters up to outer 16, plus the one with outer 22 (never reported).
        let plan = FilterPlan::new(16, 632, 480).unwrap();
        assert_eq!(plan.reported_sizes(), vec![-2, 4, 6, 8, 12, -16]);
        assert_eq!(plan.border, 24);
        // A 40-pixel-high image stops before outer 32 (32 + 16 >= 40).
        let plan = FilterPlan::new(45, 632, 40).unwrap();
        assert_eq!(plan.reported_sizes(), vec![-2, 4, 6, 8, 12, 16, -22]);
        // The largest max_size uses every filter.
        assert_eq!(FilterPlan::new(MAX_SIZE_LIMIT, 2000, 2000).unwrap().filter_count(), 12);
        // Too small for any filter.
        assert!(FilterPlan::new(45, 6, 100).is_none());
    }

    #[test]
    fn bright_disc_responds_positively_at_its_scale() {
        // A bright disc of radius 5 on black, at the centre of a 200×200 image.
        let (w, h) = (200, 200);
        let mut gray = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (dy, dx) = (y as f64 - 100.0, x as f64 - 100.0);
                if dx * dx + dy * dy <= 25.0 {
                    gray[y * w + x] = 200;
                }
            }
        }
        let plan = FilterPlan::new(45, w, h).unwrap();
        let maps = ResponseMaps::new(&plan, w, h, &gray);
        let c = 100 * w + 100;
        assert!(maps.response[c] > 50.0, "response {}", maps.response[c]);
        assert!((4..=8).contains(&maps.size[c]), "size {}", maps.size[c]);
        // The border is zero.
        assert_eq!(maps.response[10 * w + 10], 0.0);
        assert_eq!(maps.size[10 * w + 150], 0);
        // Inverted image gives the negated response.
        let inv: Vec<u8> = gray.iter().map(|&v| 200 - v).collect();
        let maps_inv = ResponseMaps::new(&plan, w, h, &inv);
        assert!((maps_inv.response[c] + maps.response[c]).abs() < 1e-3);
    }
}
