//! Integral images for CenSure's star shapes: an upright summed-area table for the squares and
//! two 45°-tilted tables for the diamonds.
//!
//! A star of scale `n` is the sum over a `(2n+1)²` square plus the sum over a diamond
//! `|dy| + |dx| <= t` with `t = n + n/2`, both centred on the pixel (the overlap counts twice,
//! as in OpenCV's StarDetector). Each is four table look-ups.
//!
//! All sums use wrapping `u32` arithmetic: the tables themselves may overflow on a large image,
//! but every box or diamond sum is a signed combination of four entries whose true value fits
//! in 32 bits, so the wrapped result is exact.

/// The three tables of one grayscale image.
///
/// - `sat[(y) * (w+1) + x]`: sum of `I[r][c]` for `r < y`, `c < x`, with `y ∈ [0, h]`,
///   `x ∈ [0, w]`.
/// - `tri[(y+1) * w + x]` = `Tri(y, x)`: sum over the upward triangle whose apex is the single
///   pixel `(y, x)`: rows `r <= y`, columns `|c − x| <= y − r` (clipped to the image), for
///   `y ∈ [−1, h−1]`, `x ∈ [0, w)`.
/// - `ftri[y * (w+1) + x]` = `FTri(y, x)`: the same with a two-pixel apex `(y, x−1)`,`(y, x)`:
///   rows `r <= y`, columns `x − 1 − (y − r) <= c <= x + (y − r)`, for `y ∈ [0, h)`,
///   `x ∈ [0, w]`.
///
/// The diamond `|r − y| + |c − x| <= t` (unclipped) is then
/// `Tri(y+t, x) − FTri(y−1, x−t) − FTri(y−1, x+t+1) + Tri(y−t−1, x)`: the big triangle minus
/// the two flat-topped side triangles plus the small triangle where those two overlap.
pub(crate) struct Integrals {
    pub(crate) width: usize,
    pub(crate) sat: Vec<u32>,
    pub(crate) tri: Vec<u32>,
    pub(crate) ftri: Vec<u32>,
}

impl Integrals {
    /// Builds the tables of a `width × height` grayscale image (`gray.len() == width * height`);
    /// an empty image gives tables of zeros.
    pub(crate) fn new(width: usize, height: usize, gray: &[u8]) -> Self {
        if width == 0 || height == 0 {
            return Self { width, sat: vec![0; width + 1], tri: vec![0; width], ftri: Vec::new() };
        }
        let w = width;
        let h = height;
        let sw = w + 1;
        let mut sat = vec![0u32; (h + 1) * sw];
        let mut tri = vec![0u32; (h + 1) * w];
        let mut ftri = vec![0u32; h * sw];
        // Diagonal running sums of the previous and current row:
        // dl[x] = Σ_k I[y−k][x−k] (up-left), dr[x] = Σ_k I[y−k][x+k] (up-right).
        let mut dl_prev = vec![0u32; w];
        let mut dr_prev = vec![0u32; w];
        let mut dl = vec![0u32; w];
        let mut dr = vec![0u32; w];
        for y in 0..h {
            let row = &gray[y * w..(y + 1) * w];

            // Upright table, row y + 1.
            let (above, below) = sat.split_at_mut((y + 1) * sw);
            let sat_prev = &above[y * sw..];
            let sat_cur = &mut below[..sw];
            let mut run = 0u32;
            for x in 0..w {
                run = run.wrapping_add(u32::from(row[x]));
                sat_cur[x + 1] = sat_prev[x + 1].wrapping_add(run);
            }

            // Diagonals: DL(y, x) = I[y][x] + DL(y−1, x−1), DR(y, x) = I[y][x] + DR(y−1, x+1),
            // zero outside the image.
            dl[0] = u32::from(row[0]);
            for ((d, &v), &p) in dl[1..].iter_mut().zip(&row[1..]).zip(&dl_prev[..w - 1]) {
                *d = u32::from(v).wrapping_add(p);
            }
            for ((d, &v), &p) in dr[..w - 1].iter_mut().zip(&row[..w - 1]).zip(&dr_prev[1..]) {
                *d = u32::from(v).wrapping_add(p);
            }
            dr[w - 1] = u32::from(row[w - 1]);

            // Tri(y, x) = Tri(y−1, x) + DL(y, x) + DR(y, x) − I[y][x].
            let (above, below) = tri.split_at_mut((y + 1) * w);
            let tri_prev = &above[y * w..];
            let tri_cur = &mut below[..w];
            for ((((t, &p), &l), &r), &v) in tri_cur.iter_mut().zip(tri_prev).zip(&dl).zip(&dr).zip(row) {
                *t = p.wrapping_add(l).wrapping_add(r).wrapping_sub(u32::from(v));
            }

            // FTri(y, x) = FTri(y−1, x) + DL(y, x−1) + DR(y, x), with DL(y, −1) = DR(y, w) = 0
            // and FTri(−1, ·) = 0.
            let (above, below) = ftri.split_at_mut(y * sw);
            let ftri_cur = &mut below[..sw];
            if y == 0 {
                ftri_cur.fill(0);
            } else {
                ftri_cur.copy_from_slice(&above[(y - 1) * sw..]);
            }
            ftri_cur[0] = ftri_cur[0].wrapping_add(dr[0]);
            for ((f, &l), &r) in ftri_cur[1..w].iter_mut().zip(&dl[..w - 1]).zip(&dr[1..]) {
                *f = f.wrapping_add(l).wrapping_add(r);
            }
            ftri_cur[w] = ftri_cur[w].wrapping_add(dl[w - 1]);

            std::mem::swap(&mut dl, &mut dl_prev);
            std::mem::swap(&mut dr, &mut dr_prev);
        }
        Self { width, sat, tri, ftri }
    }

    /// Sum over the `(2u+1)²` square centred on `(y, x)`; the square must lie inside the image.
    #[cfg(test)]
    pub(crate) fn square_sum(&self, y: usize, x: usize, u: usize) -> u32 {
        let sw = self.width + 1;
        let top = (y - u) * sw;
        let bottom = (y + u + 1) * sw;
        let (left, right) = (x - u, x + u + 1);
        self.sat[bottom + right]
            .wrapping_sub(self.sat[top + right])
            .wrapping_sub(self.sat[bottom + left])
            .wrapping_add(self.sat[top + left])
    }

    /// Sum over the diamond `|dy| + |dx| <= t` centred on `(y, x)`; it must lie inside the image.
    #[cfg(test)]
    pub(crate) fn diamond_sum(&self, y: usize, x: usize, t: usize) -> u32 {
        let w = self.width;
        let sw = w + 1;
        // tri row index is y + 1 for Tri(y, ·).
        let big = self.tri[(y + t + 1) * w + x];
        let small = self.tri[(y - t) * w + x];
        let side = (y - 1) * sw;
        big.wrapping_sub(self.ftri[side + x - t])
            .wrapping_sub(self.ftri[side + x + t + 1])
            .wrapping_add(small)
    }

    /// Star sums `square(u) + diamond(t)` for the pixels `(y, x0..x0 + out.len())`, written to
    /// `out`. Every star must lie inside the image.
    #[inline(always)]
    pub(crate) fn star_row(&self, y: usize, x0: usize, u: usize, t: usize, out: &mut [u32]) {
        let n = out.len();
        let w = self.width;
        let sw = w + 1;
        let top = (y - u) * sw;
        let bottom = (y + u + 1) * sw;
        let s_br = &self.sat[bottom + x0 + u + 1..][..n];
        let s_tr = &self.sat[top + x0 + u + 1..][..n];
        let s_bl = &self.sat[bottom + x0 - u..][..n];
        let s_tl = &self.sat[top + x0 - u..][..n];
        let t_big = &self.tri[(y + t + 1) * w + x0..][..n];
        let t_small = &self.tri[(y - t) * w + x0..][..n];
        let side = (y - 1) * sw;
        let f_left = &self.ftri[side + x0 - t..][..n];
        let f_right = &self.ftri[side + x0 + t + 1..][..n];
        let corners = s_br.iter().zip(s_tr).zip(s_bl.iter().zip(s_tl));
        for (o, ((&br, &tr), (&bl, &tl))) in out.iter_mut().zip(corners) {
            *o = br.wrapping_sub(tr).wrapping_sub(bl).wrapping_add(tl);
        }
        let corners = t_big.iter().zip(t_small).zip(f_left.iter().zip(f_right));
        for (o, ((&big, &small), (&left, &right))) in out.iter_mut().zip(corners) {
            *o = o.wrapping_add(big.wrapping_sub(left).wrapping_sub(right).wrapping_add(small));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_image(w: usize, h: usize, seed: u64) -> Vec<u8> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..w * h).map(|_| rng.random::<u8>()).collect()
    }

    fn brute(gray: &[u8], w: usize, y: usize, x: usize, inside: impl Fn(i64, i64) -> bool) -> u32 {
        let h = gray.len() / w;
        let mut s = 0u32;
        for r in 0..h {
            for c in 0..w {
                if inside(r as i64 - y as i64, c as i64 - x as i64) {
                    s += u32::from(gray[r * w + c]);
                }
            }
        }
        s
    }

    #[test]
    fn square_and_diamond_sums_match_brute_force() {
        let (w, h) = (23, 19);
        let gray = random_image(w, h, 7);
        let ii = Integrals::new(w, h, &gray);
        let mut checked = 0;
        for t in 0..=9usize {
            // diamond_sum reads FTri(y − 1, ·), so y >= 1 (the detector's border is wider).
            for y in t.max(1)..h - t {
                for x in t..w - t {
                    let want = brute(&gray, w, y, x, |dy, dx| dy.abs() + dx.abs() <= t as i64);
                    assert_eq!(ii.diamond_sum(y, x, t), want, "diamond t={t} at ({y},{x})");
                    let want = brute(&gray, w, y, x, |dy, dx| dy.abs() <= t as i64 && dx.abs() <= t as i64);
                    assert_eq!(ii.square_sum(y, x, t), want, "square u={t} at ({y},{x})");
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn star_row_is_square_plus_diamond() {
        let (w, h) = (40, 31);
        let gray = random_image(w, h, 11);
        let ii = Integrals::new(w, h, &gray);
        let (u, t) = (4, 6);
        let y = 12;
        let mut out = vec![0u32; w - 2 * t];
        ii.star_row(y, t, u, t, &mut out);
        for (i, &v) in out.iter().enumerate() {
            let x = t + i;
            assert_eq!(v, ii.square_sum(y, x, u) + ii.diamond_sum(y, x, t), "x={x}");
        }
    }

    #[test]
    fn wrapping_tables_still_give_exact_sums() {
        // 255 everywhere on 4200×4200: the whole-image sum 255 · 4200² ≈ 4.5e9 overflows u32.
        let (w, h) = (4200, 4200);
        let gray = vec![255u8; w * h];
        let ii = Integrals::new(w, h, &gray);
        let total = 255u64 * (w * h) as u64;
        assert!(total > u64::from(u32::MAX));
        assert_eq!(u64::from(ii.sat[h * (w + 1) + w]), total % (1u64 << 32));
        let (y, x, t) = (h - 80, w - 80, 69);
        assert_eq!(ii.diamond_sum(y, x, t), 255 * (t * t + (t + 1) * (t + 1)) as u32);
        assert_eq!(ii.square_sum(y, x, 46), 255 * 93 * 93);
    }
}
