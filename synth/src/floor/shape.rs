//! Polygon geometry shared by the point query and the rasteriser.
//!
//! Invariant: the point-in-polygon predicate of [`contains`] and the scanline spans of
//! [`crossings`] are the same predicate (crossing number, half-open on x), computed with the same
//! arithmetic, so a pixel centre labelled by the rasteriser is labelled identically by the point
//! query.

/// `x.floor() as i64` without the libm call (the baseline x86-64 target has no `roundsd`).
/// Equal to it for every |x| < 2⁶³; NaN gives 0.
#[inline(always)]
pub(super) fn floor_i64(x: f64) -> i64 {
    let k = x as i64;
    k - ((k as f64) > x) as i64
}

/// Most vertices a granule polygon may have.
pub(super) const MAX_VERTICES: usize = 16;

/// Sorted x coordinates where the horizontal line at `y` crosses the polygon's edges.
///
/// A point `(x, y)` is inside iff it lies in a span `[xs[2k], xs[2k+1])`.
#[inline]
pub(super) fn crossings(vertices: &[[f64; 2]], y: f64, out: &mut [f64; MAX_VERTICES]) -> usize {
    let n = vertices.len();
    let mut count = 0;
    let mut prev = vertices[n - 1];
    for &cur in vertices {
        if (prev[1] <= y) != (cur[1] <= y) {
            out[count] = edge_x(prev, cur, y);
            count += 1;
        }
        prev = cur;
    }
    // Insertion sort: at most MAX_VERTICES values, usually 2.
    for i in 1..count {
        let v = out[i];
        let mut j = i;
        while j > 0 && out[j - 1] > v {
            out[j] = out[j - 1];
            j -= 1;
        }
        out[j] = v;
    }
    count
}

/// x of the edge `a → b` at height `y` (the edge crosses `y`).
#[inline]
fn edge_x(a: [f64; 2], b: [f64; 2], y: f64) -> f64 {
    a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
}

/// Crossing-number point-in-polygon test, consistent with [`crossings`].
pub(super) fn contains(vertices: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut xs = [0.0; MAX_VERTICES];
    let n = crossings(vertices, p[1], &mut xs);
    let mut inside = false;
    let mut k = 0;
    while k + 1 < n {
        if p[0] >= xs[k] && p[0] < xs[k + 1] {
            inside = true;
        }
        k += 2;
    }
    inside
}

/// Signed area (counter-clockwise positive) and area centroid of a simple polygon. Computed
/// relative to the first vertex, so that far-away coordinates keep their precision.
pub(super) fn area_centroid(vertices: &[[f64; 2]]) -> (f64, [f64; 2]) {
    let o = vertices[0];
    let mut twice_area = 0.0;
    let mut cx = 0.0;
    let mut cy = 0.0;
    let n = vertices.len();
    for i in 0..n {
        let a = [vertices[i][0] - o[0], vertices[i][1] - o[1]];
        let b = [vertices[(i + 1) % n][0] - o[0], vertices[(i + 1) % n][1] - o[1]];
        let cross = a[0] * b[1] - b[0] * a[1];
        twice_area += cross;
        cx += (a[0] + b[0]) * cross;
        cy += (a[1] + b[1]) * cross;
    }
    let area = 0.5 * twice_area;
    if area.abs() < f64::MIN_POSITIVE {
        return (0.0, o);
    }
    (area, [o[0] + cx / (6.0 * area), o[1] + cy / (6.0 * area)])
}

/// Whether a simple polygon intersects the closed rectangle `[min, max]` (Sutherland–Hodgman
/// clipping; touching counts).
pub(super) fn intersects_rect(vertices: &[[f64; 2]], min: [f64; 2], max: [f64; 2]) -> bool {
    let mut poly: Vec<[f64; 2]> = vertices.to_vec();
    // (axis, bound, keep_greater)
    let planes = [(0usize, min[0], true), (0, max[0], false), (1, min[1], true), (1, max[1], false)];
    for (axis, bound, keep_greater) in planes {
        if poly.is_empty() {
            return false;
        }
        let inside = |p: &[f64; 2]| if keep_greater { p[axis] >= bound } else { p[axis] <= bound };
        let mut out = Vec::with_capacity(poly.len() + 4);
        let mut prev = poly[poly.len() - 1];
        for &cur in &poly {
            let (ci, pi) = (inside(&cur), inside(&prev));
            if ci != pi {
                let t = (bound - prev[axis]) / (cur[axis] - prev[axis]);
                let mut q = [prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])];
                q[axis] = bound;
                out.push(q);
            }
            if ci {
                out.push(cur);
            }
            prev = cur;
        }
        poly = out;
    }
    !poly.is_empty()
}

/// Squared distance from `p` to the segment `a → b`.
#[inline]
pub(super) fn segment_distance2(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t =
        if len2 > 0.0 { (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let q = [a[0] + t * d[0] - p[0], a[1] + t * d[1] - p[1]];
    q[0] * q[0] + q[1] * q[1]
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE: [[f64; 2]; 4] = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];

    #[test]
    fn square_area_centroid_and_containment() {
        let (a, c) = area_centroid(&SQUARE);
        assert!((a - 4.0).abs() < 1e-12);
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
        assert!(contains(&SQUARE, [1.0, 1.0]));
        assert!(!contains(&SQUARE, [2.5, 1.0]));
        assert!(!contains(&SQUARE, [-0.1, 1.0]));
        // Half-open on x: the left edge is inside, the right edge is not.
        assert!(contains(&SQUARE, [0.0, 1.0]));
        assert!(!contains(&SQUARE, [2.0, 1.0]));
    }

    #[test]
    fn concave_polygon_has_two_spans() {
        // A "U" shape.
        let u =
            [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [2.0, 3.0], [2.0, 1.0], [1.0, 1.0], [1.0, 3.0], [0.0, 3.0]];
        let mut xs = [0.0; MAX_VERTICES];
        assert_eq!(crossings(&u, 2.0, &mut xs), 4);
        assert_eq!(&xs[..4], &[0.0, 1.0, 2.0, 3.0]);
        assert!(!contains(&u, [1.5, 2.0]));
        assert!(contains(&u, [1.5, 0.5]));
    }

    #[test]
    fn rect_intersection() {
        assert!(intersects_rect(&SQUARE, [1.0, 1.0], [5.0, 5.0]));
        assert!(intersects_rect(&SQUARE, [0.5, 0.5], [0.6, 0.6]));
        assert!(!intersects_rect(&SQUARE, [2.5, 0.0], [5.0, 5.0]));
        let diamond = [[1.0, 0.0], [2.0, 1.0], [1.0, 2.0], [0.0, 1.0]];
        // The rectangle's corner region is outside the diamond although the bounding boxes overlap.
        assert!(!intersects_rect(&diamond, [1.7, 1.7], [3.0, 3.0]));
    }

    #[test]
    fn fast_floor_matches_floor() {
        for &x in
            &[-2.5, -2.0, -1e-300, -0.0, 0.0, 0.3, 1.0, 7.999_999_999, -7.000_000_001, 1e15 + 0.5, -3e17]
        {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        assert_eq!(floor_i64(f64::NAN), 0);
    }

    #[test]
    fn segment_distance() {
        assert!((segment_distance2([1.0, 1.0], [0.0, 0.0], [2.0, 0.0]) - 1.0).abs() < 1e-12);
        assert!((segment_distance2([3.0, 0.0], [0.0, 0.0], [2.0, 0.0]) - 1.0).abs() < 1e-12);
    }
}
