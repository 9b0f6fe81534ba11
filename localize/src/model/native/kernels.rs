//! The native backend's loops, written so that the compiler vectorises them: fixed-size
//! register blocks of [`OUT_BLOCK`] output channels × [`LANES`] output columns for the
//! convolution, a row update for the dense layer.
//!
//! Every function here is `#[inline(always)]` and free of `unsafe`: [`crate::simd`] compiles
//! each one twice, for the baseline target and inside a function with AVX2 enabled, and picks
//! one at run time. Both copies do the same IEEE operations in the same order (a product and a
//! sum, never a fused multiply-add), so they give the same bits.

/// Output channels one register block computes.
pub(crate) const OUT_BLOCK: usize = 4;
/// Output columns one register block computes.
pub(crate) const LANES: usize = 16;

/// The shape of one convolution (or pooling window) of one image (NCHW, batch 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ConvGeom {
    /// Input channels, height and width.
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel height and width.
    pub kh: usize,
    pub kw: usize,
    /// Stride along H and W.
    pub stride: [usize; 2],
    /// Padding: top, left, bottom, right.
    pub pads: [usize; 4],
}

impl ConvGeom {
    /// Output height.
    pub fn ho(&self) -> usize {
        (self.h + self.pads[0] + self.pads[2] - self.kh) / self.stride[0] + 1
    }

    /// Output width.
    pub fn wo(&self) -> usize {
        (self.w + self.pads[1] + self.pads[3] - self.kw) / self.stride[1] + 1
    }

    /// Whether the kernel fits the padded input and the stride is not zero.
    pub fn valid(&self) -> bool {
        self.kh > 0
            && self.kw > 0
            && !self.stride.contains(&0)
            && self.h + self.pads[0] + self.pads[2] >= self.kh
            && self.w + self.pads[1] + self.pads[3] >= self.kw
    }

    /// Output channels rounded up to whole register blocks (the packed weights' stride).
    pub fn cout_blocks(&self) -> usize {
        self.cout.div_ceil(OUT_BLOCK) * OUT_BLOCK
    }

    /// Rows of the padded input.
    fn padded_rows(&self) -> usize {
        self.h + self.pads[0] + self.pads[2]
    }

    /// Length of one phase of a padded row: whole [`LANES`] blocks of output plus the kernel's
    /// reach, so that every block reads inside the row.
    fn phase_len(&self) -> usize {
        self.wo().div_ceil(LANES) * LANES + (self.kw - 1) / self.stride[1]
    }

    /// Values of one padded row: its `stride[1]` phases.
    fn padded_row(&self) -> usize {
        self.stride[1] * self.phase_len()
    }
}

/// Weights `[cout, cin, kh, kw]` (ONNX OIHW) repacked as `[cin, kh, kw, cout_blocks]`, the
/// missing output channels zero: one tap's weights for a register block are contiguous.
pub(crate) fn pack_conv_weights(g: &ConvGeom, oihw: &[f32]) -> Vec<f32> {
    let taps = g.kh * g.kw;
    let stride = g.cout_blocks();
    let mut packed = vec![0.0f32; g.cin * taps * stride];
    for o in 0..g.cout {
        for i in 0..g.cin {
            for t in 0..taps {
                packed[(i * taps + t) * stride + o] = oihw[(o * g.cin + i) * taps + t];
            }
        }
    }
    packed
}

/// Copies `input` `[cin, h, w]` into `padded`, surrounded by `fill`: each padded row split into
/// `stride[1]` phases (column `c` goes to phase `c % stride`, place `c / stride`), so that a
/// kernel column reads [`LANES`] consecutive values for [`LANES`] consecutive outputs. Input
/// columns no output reads are left out.
#[inline(always)]
fn pad_input(g: &ConvGeom, input: &[f32], padded: &mut Vec<f32>, fill: f32) {
    let (rows, row, len, sx) = (g.padded_rows(), g.padded_row(), g.phase_len(), g.stride[1]);
    padded.clear();
    padded.resize(g.cin * rows * row, fill);
    for i in 0..g.cin {
        for y in 0..g.h {
            let src = &input[(i * g.h + y) * g.w..][..g.w];
            let dst = &mut padded[(i * rows + y + g.pads[0]) * row..][..row];
            if sx == 1 {
                let n = g.w.min(len - g.pads[1]);
                dst[g.pads[1]..g.pads[1] + n].copy_from_slice(&src[..n]);
            } else {
                // Phase p holds padded columns p, p + sx, …; input column x is padded column
                // x + pads[1].
                for (p, phase) in dst.chunks_exact_mut(len).enumerate() {
                    // The first place whose column is an input column, and that column.
                    let first = (g.pads[1].saturating_sub(p)).div_ceil(sx);
                    let x0 = first * sx + p - g.pads[1];
                    if x0 >= g.w || first >= len {
                        continue;
                    }
                    let count = ((g.w - x0).div_ceil(sx)).min(len - first);
                    for (d, &v) in phase[first..first + count].iter_mut().zip(src[x0..].iter().step_by(sx)) {
                        *d = v;
                    }
                }
            }
        }
    }
}

/// Where each kernel tap (input channel, kernel row, kernel column: in that order) of output
/// row 0, column 0 reads in the padded input; output row `y`, column `xc` adds `y *` the
/// returned row step `+ xc`.
fn tap_offsets(g: &ConvGeom) -> (Vec<usize>, usize) {
    let (rows, row, len, sx) = (g.padded_rows(), g.padded_row(), g.phase_len(), g.stride[1]);
    let mut off = Vec::with_capacity(g.cin * g.kh * g.kw);
    for i in 0..g.cin {
        for ky in 0..g.kh {
            for kx in 0..g.kw {
                off.push((i * rows + ky) * row + (kx % sx) * len + kx / sx);
            }
        }
    }
    (off, g.stride[0] * row)
}

/// [`LANES`] values from `at`.
#[inline(always)]
fn lanes(padded: &[f32], at: usize) -> [f32; LANES] {
    padded[at..at + LANES].try_into().expect("LANES")
}

/// A group-1 convolution of one image: `out` `[cout, ho, wo]` = `bias` + the correlation of
/// `input` `[cin, h, w]` with the packed weights. Each output is its bias plus the products
/// summed over input channel, kernel row and kernel column, in that order. `padded` is scratch.
#[inline(always)]
pub(crate) fn conv(
    g: &ConvGeom,
    input: &[f32],
    packed: &[f32],
    bias: &[f32],
    out: &mut [f32],
    padded: &mut Vec<f32>,
) {
    if g.kh == 1 && g.kw == 1 && g.stride == [1, 1] && g.pads == [0; 4] {
        return pointwise(g, input, packed, bias, out);
    }
    pad_input(g, input, padded, 0.0);
    let (ho, wo, cb) = (g.ho(), g.wo(), g.cout_blocks());
    let (offsets, row_step) = tap_offsets(g);
    for og in (0..g.cout).step_by(OUT_BLOCK) {
        let used = OUT_BLOCK.min(g.cout - og);
        let block: Vec<[f32; OUT_BLOCK]> = (0..offsets.len())
            .map(|t| packed[t * cb + og..][..OUT_BLOCK].try_into().expect("block"))
            .collect();
        let mut start = [0.0f32; OUT_BLOCK];
        for (o, b) in start.iter_mut().enumerate() {
            *b = bias.get(og + o).copied().unwrap_or(0.0);
        }
        for y in 0..ho {
            for xc in (0..wo).step_by(LANES) {
                let mut acc = [[0.0f32; LANES]; OUT_BLOCK];
                for (a, b) in acc.iter_mut().zip(start) {
                    *a = [b; LANES];
                }
                let base = y * row_step + xc;
                for (&off, &k) in offsets.iter().zip(block.iter()) {
                    let s = lanes(padded, base + off);
                    for o in 0..OUT_BLOCK {
                        for l in 0..LANES {
                            acc[o][l] += k[o] * s[l];
                        }
                    }
                }
                let n = LANES.min(wo - xc);
                for (o, a) in acc.iter().enumerate().take(used) {
                    out[((og + o) * ho + y) * wo + xc..][..n].copy_from_slice(&a[..n]);
                }
            }
        }
    }
}

/// [`conv`] for a 1×1 kernel with stride 1 and no padding: every channel is one row of
/// `h × w` values, read in place (no padded copy); the last partial block of a channel is read
/// through a zero-filled copy. Same sums in the same order as [`conv`].
#[inline(always)]
fn pointwise(g: &ConvGeom, input: &[f32], packed: &[f32], bias: &[f32], out: &mut [f32]) {
    let (n, cb) = (g.h * g.w, g.cout_blocks());
    for og in (0..g.cout).step_by(OUT_BLOCK) {
        let used = OUT_BLOCK.min(g.cout - og);
        let block: Vec<[f32; OUT_BLOCK]> =
            (0..g.cin).map(|i| packed[i * cb + og..][..OUT_BLOCK].try_into().expect("block")).collect();
        let mut start = [0.0f32; OUT_BLOCK];
        for (o, b) in start.iter_mut().enumerate() {
            *b = bias.get(og + o).copied().unwrap_or(0.0);
        }
        for xc in (0..n).step_by(LANES) {
            let m = LANES.min(n - xc);
            let mut acc = [[0.0f32; LANES]; OUT_BLOCK];
            for (a, b) in acc.iter_mut().zip(start) {
                *a = [b; LANES];
            }
            for (i, &k) in block.iter().enumerate() {
                let s: [f32; LANES] = if m == LANES {
                    lanes(input, i * n + xc)
                } else {
                    let mut t = [0.0f32; LANES];
                    t[..m].copy_from_slice(&input[i * n + xc..][..m]);
                    t
                };
                for o in 0..OUT_BLOCK {
                    for l in 0..LANES {
                        acc[o][l] += k[o] * s[l];
                    }
                }
            }
            for (o, a) in acc.iter().enumerate().take(used) {
                out[(og + o) * n + xc..][..m].copy_from_slice(&a[..m]);
            }
        }
    }
}

/// A depthwise convolution (group = cin = cout) of one image: channel `c` of `out` is `bias[c]`
/// plus the correlation of input channel `c` with `weights[c]` `[kh, kw]`, summed over kernel
/// row and column in that order.
#[inline(always)]
pub(crate) fn depthwise(
    g: &ConvGeom,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    out: &mut [f32],
    padded: &mut Vec<f32>,
) {
    pad_input(g, input, padded, 0.0);
    let (ho, wo) = (g.ho(), g.wo());
    let taps = g.kh * g.kw;
    let (offsets, row_step) = tap_offsets(g);
    for c in 0..g.cin {
        let k = &weights[c * taps..][..taps];
        let off = &offsets[c * taps..][..taps];
        for y in 0..ho {
            for xc in (0..wo).step_by(LANES) {
                let mut acc = [bias[c]; LANES];
                let base = y * row_step + xc;
                for (&o, &w) in off.iter().zip(k) {
                    let s = lanes(padded, base + o);
                    for l in 0..LANES {
                        acc[l] += w * s[l];
                    }
                }
                let n = LANES.min(wo - xc);
                out[(c * ho + y) * wo + xc..][..n].copy_from_slice(&acc[..n]);
            }
        }
    }
}

/// Max pooling of one image (`cout` = `cin`): padding counts as smaller than any value; a NaN
/// in a window gives NaN (as ONNX Runtime and tract do).
#[inline(always)]
pub(crate) fn max_pool(g: &ConvGeom, input: &[f32], out: &mut [f32], padded: &mut Vec<f32>) {
    pad_input(g, input, padded, f32::NEG_INFINITY);
    let (ho, wo) = (g.ho(), g.wo());
    let taps = g.kh * g.kw;
    let (offsets, row_step) = tap_offsets(g);
    for c in 0..g.cin {
        let off = &offsets[c * taps..][..taps];
        for y in 0..ho {
            for xc in (0..wo).step_by(LANES) {
                let mut m = [f32::NEG_INFINITY; LANES];
                let base = y * row_step + xc;
                for &o in off {
                    let s = lanes(padded, base + o);
                    for l in 0..LANES {
                        m[l] = if s[l].is_nan() || s[l] > m[l] { s[l] } else { m[l] };
                    }
                }
                let n = LANES.min(wo - xc);
                out[(c * ho + y) * wo + xc..][..n].copy_from_slice(&m[..n]);
            }
        }
    }
}

/// A dense layer of one row: `out[n] = Σ_k x[k] · w[k][n]` (k ascending) `+ bias[n]`, with `w`
/// `[k, n]` row-major.
#[inline(always)]
pub(crate) fn dense(x: &[f32], w: &[f32], bias: &[f32], out: &mut [f32]) {
    let n = bias.len();
    out.fill(0.0);
    for (xk, row) in x.iter().zip(w.chunks_exact(n)) {
        for (o, wk) in out.iter_mut().zip(row) {
            *o += xk * wk;
        }
    }
    for (o, b) in out.iter_mut().zip(bias) {
        *o += b;
    }
}

crate::simd::dispatched!(
    /// [`conv`] on the best copy for this CPU.
    conv_best, conv_avx2, conv,
    (g: &ConvGeom, input: &[f32], packed: &[f32], bias: &[f32], out: &mut [f32], padded: &mut Vec<f32>)
);

crate::simd::dispatched!(
    /// [`depthwise`] on the best copy for this CPU.
    depthwise_best, depthwise_avx2, depthwise,
    (g: &ConvGeom, input: &[f32], weights: &[f32], bias: &[f32], out: &mut [f32], padded: &mut Vec<f32>)
);

crate::simd::dispatched!(
    /// [`max_pool`] on the best copy for this CPU.
    max_pool_best, max_pool_avx2, max_pool,
    (g: &ConvGeom, input: &[f32], out: &mut [f32], padded: &mut Vec<f32>)
);

crate::simd::dispatched!(
    /// [`dense`] on the best copy for this CPU.
    dense_best, dense_avx2, dense,
    (x: &[f32], w: &[f32], bias: &[f32], out: &mut [f32])
);

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn the_dispatched_copies_give_the_baseline_bits() {
        let g = ConvGeom { cin: 8, h: 32, w: 40, cout: 12, kh: 3, kw: 3, stride: [1, 1], pads: [1, 1, 1, 1] };
        let input = values(g.cin * g.h * g.w, 4);
        let packed = pack_conv_weights(&g, &values(g.cout * g.cin * 9, 5));
        let bias = values(g.cout, 6);
        let n = g.cout * g.ho() * g.wo();
        let isa = crate::simd::isa();
        let (mut base, mut best) = (vec![0.0f32; n], vec![0.0f32; n]);
        conv(&g, &input, &packed, &bias, &mut base, &mut Vec::new());
        conv_best(&g, &input, &packed, &bias, &mut best, &mut Vec::new());
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "conv on {isa}");

        let dw = ConvGeom { cout: 8, stride: [2, 2], ..g };
        let weights = values(8 * 9, 10);
        let n = 8 * dw.ho() * dw.wo();
        let (mut base, mut best) = (vec![0.0f32; n], vec![0.0f32; n]);
        depthwise(&dw, &input, &weights, &bias, &mut base, &mut Vec::new());
        depthwise_best(&dw, &input, &weights, &bias, &mut best, &mut Vec::new());
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "depthwise on {isa}");
        max_pool(&dw, &input, &mut base, &mut Vec::new());
        max_pool_best(&dw, &input, &mut best, &mut Vec::new());
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "max pool on {isa}");

        let (x, w, b) = (values(300, 7), values(300 * 30, 8), values(30, 9));
        let (mut base, mut best) = ([0.0f32; 30], [0.0f32; 30]);
        dense(&x, &w, &b, &mut base);
        dense_best(&x, &w, &b, &mut best);
        assert!(base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()), "dense on {isa}");
    }

    /// The convolution by its definition, one output at a time, summed in the kernel's order.
    fn reference(g: &ConvGeom, input: &[f32], oihw: &[f32], bias: &[f32]) -> Vec<f32> {
        let (ho, wo) = (g.ho(), g.wo());
        let mut out = vec![0.0f32; g.cout * ho * wo];
        for o in 0..g.cout {
            for y in 0..ho {
                for x in 0..wo {
                    let mut acc = bias[o];
                    for i in 0..g.cin {
                        for ky in 0..g.kh {
                            for kx in 0..g.kw {
                                let iy = (y * g.stride[0] + ky) as isize - g.pads[0] as isize;
                                let ix = (x * g.stride[1] + kx) as isize - g.pads[1] as isize;
                                let v = if iy < 0 || ix < 0 || iy >= g.h as isize || ix >= g.w as isize {
                                    0.0
                                } else {
                                    input[(i * g.h + iy as usize) * g.w + ix as usize]
                                };
                                acc += oihw[((o * g.cin + i) * g.kh + ky) * g.kw + kx] * v;
                            }
                        }
                    }
                    out[(o * ho + y) * wo + x] = acc;
                }
            }
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn geom(
        cin: usize,
        h: usize,
        w: usize,
        cout: usize,
        kh: usize,
        kw: usize,
        stride: [usize; 2],
        pads: [usize; 4],
    ) -> ConvGeom {
        ConvGeom { cin, h, w, cout, kh, kw, stride, pads }
    }

    /// A scratch buffer left over from a larger call: the kernels must write all they read.
    fn stale() -> Vec<f32> {
        vec![f32::NAN; 200_000]
    }

    /// Deterministic values in [−0.5, 0.5), exact in f32.
    pub(crate) fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / 16_777_216.0 - 0.5
            })
            .collect()
    }

    #[test]
    fn the_blocked_convolution_equals_the_definition_bit_for_bit() {
        // Odd sizes: partial output blocks, partial column blocks, asymmetric padding, 1x1.
        for g in [
            geom(4, 64, 64, 8, 3, 3, [1, 1], [1, 1, 1, 1]),
            geom(3, 7, 21, 5, 3, 3, [1, 1], [1, 1, 1, 1]),
            geom(2, 9, 17, 6, 3, 2, [1, 1], [0, 1, 2, 0]),
            geom(5, 4, 33, 3, 1, 1, [1, 1], [0, 0, 0, 0]),
            // Strided, as SEG's entry and shortcut convolutions.
            geom(3, 15, 37, 8, 3, 3, [2, 2], [1, 1, 1, 1]),
            geom(4, 10, 19, 4, 1, 1, [2, 2], [0, 0, 0, 0]),
            geom(2, 11, 23, 3, 3, 3, [2, 3], [1, 0, 0, 2]),
        ] {
            let input = values(g.cin * g.h * g.w, 1);
            let w = values(g.cout * g.cin * g.kh * g.kw, 2);
            let b = values(g.cout, 3);
            let want = reference(&g, &input, &w, &b);
            let mut out = vec![f32::NAN; want.len()];
            conv(&g, &input, &pack_conv_weights(&g, &w), &b, &mut out, &mut stale());
            let same = out.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{g:?}");
        }
    }

    #[test]
    fn depthwise_convolution_and_max_pooling_equal_their_definitions() {
        for g in
            [geom(8, 13, 35, 8, 3, 3, [1, 1], [1, 1, 1, 1]), geom(3, 9, 20, 3, 3, 3, [2, 2], [1, 1, 1, 1])]
        {
            let input = values(g.cin * g.h * g.w, 11);
            let w = values(g.cin * 9, 12);
            let b = values(g.cin, 13);
            let (ho, wo) = (g.ho(), g.wo());
            let mut out = vec![f32::NAN; g.cin * ho * wo];
            depthwise(&g, &input, &w, &b, &mut out, &mut stale());
            for c in 0..g.cin {
                let one = ConvGeom { cin: 1, cout: 1, ..g };
                let want =
                    reference(&one, &input[c * g.h * g.w..][..g.h * g.w], &w[c * 9..][..9], &b[c..c + 1]);
                let got = &out[c * ho * wo..][..ho * wo];
                assert!(got.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "{g:?} channel {c}");
            }

            let mut pooled = vec![0.0f32; g.cin * ho * wo];
            max_pool(&g, &input, &mut pooled, &mut stale());
            for c in 0..g.cin {
                for y in 0..ho {
                    for x in 0..wo {
                        let mut m = f32::NEG_INFINITY;
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let iy = (y * g.stride[0] + ky) as isize - 1;
                                let ix = (x * g.stride[1] + kx) as isize - 1;
                                if iy >= 0 && ix >= 0 && (iy as usize) < g.h && (ix as usize) < g.w {
                                    m = m.max(input[(c * g.h + iy as usize) * g.w + ix as usize]);
                                }
                            }
                        }
                        assert_eq!(pooled[(c * ho + y) * wo + x], m, "{g:?} at {c} {y} {x}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_dense_layer_sums_in_order_and_adds_the_bias() {
        let x = [1.0f32, 2.0, -1.0];
        let w = [1.0f32, 0.5, 2.0, -1.0, 0.25, 4.0];
        let mut out = [0.0f32; 2];
        dense(&x, &w, &[10.0, 20.0], &mut out);
        assert_eq!(out, [1.0 + 4.0 - 0.25 + 10.0, 0.5 - 2.0 - 4.0 + 20.0]);
    }
}
