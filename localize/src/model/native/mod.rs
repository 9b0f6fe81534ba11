//! The native backend: koala's own loops for the small convolutional networks of SEG and SIM,
//! run one image of a batch at a time.
//!
//! tract runs a 3×3 convolution as im2col plus a matrix product; with SIM's 4 to 16 channels
//! the packing costs more than the products (about 55 % of its time in
//! `LazyIm2colInput::write`, 20 % in its matrix kernels, measured with `perf` on `sim-3`). Here
//! each convolution is a register-blocked direct loop ([`kernels`]) that reads every input
//! once per block of four output channels, with AVX2 chosen at run time ([`crate::simd`]).
//!
//! [`graph::plan`] accepts a graph only when every node is one it runs (see [`graph`]);
//! otherwise the loader uses another backend. The results equal tract's and ONNX Runtime's to
//! float rounding (tested against tract on the committed and shipped models); they do not
//! depend on the batch, the thread or the CPU.

mod graph;
pub(crate) mod kernels;

use std::path::Path;

use tract_onnx::pb;

use crate::error::{LocalizeError, Result};
pub(crate) use graph::Unsupported;
use graph::{Graph, Op, Src};

pub use crate::simd::isa as native_isa;

/// A planned graph, shared by every thread (each call has its own buffers).
pub(crate) struct NativeEngine {
    graph: Graph,
    /// `[C, H, W]` of one image.
    input: [usize; 3],
}

impl NativeEngine {
    /// Plans `proto`'s graph for images `[C, H, W]` = `input`, or says why it cannot.
    pub fn new(proto: &pb::ModelProto, input: [usize; 3]) -> std::result::Result<Self, Unsupported> {
        let graph = proto.graph.as_ref().ok_or_else(|| Unsupported("no graph".to_owned()))?;
        Ok(Self { graph: graph::plan(graph, input)?, input })
    }

    /// Runs the graph on `shape` = `[N, C, H, W]`; returns the output's shape (`N` first) and
    /// values.
    pub fn run(&self, path: &Path, shape: &[usize], data: &[f32]) -> Result<(Vec<usize>, Vec<f32>)> {
        let [c, h, w] = self.input;
        let per = c * h * w;
        if shape.len() != 4 || shape[1..] != self.input[..] || data.len() != shape[0] * per {
            return Err(LocalizeError::Inference {
                path: path.to_path_buf(),
                backend: "native".to_owned(),
                reason: format!(
                    "an input of shape {shape:?} ({} values) for a plan of [N, {c}, {h}, {w}]",
                    data.len()
                ),
            });
        }
        let out_shape = &self.graph.shapes[self.graph.output];
        let out_per: usize = out_shape.iter().product();
        let mut out = Vec::with_capacity(shape[0] * out_per);
        SCRATCH.with_borrow_mut(|scratch| {
            for image in data.chunks_exact(per) {
                let result = self.run_one(image, scratch);
                out.extend_from_slice(&result);
                scratch.give(result);
            }
        });
        let mut full = out_shape.clone();
        full[0] = shape[0];
        Ok((full, out))
    }

    /// The output of one image.
    fn run_one(&self, image: &[f32], scratch: &mut Scratch) -> Vec<f32> {
        let g = &self.graph;
        let mut values: Vec<Option<Vec<f32>>> = vec![None; g.shapes.len()];
        let mut first = scratch.take(image.len());
        first.copy_from_slice(image);
        values[0] = Some(first);
        for (i, step) in g.steps.iter().enumerate() {
            let shape = &g.shapes[step.output];
            let n: usize = shape.iter().product();
            // The first input, moved out when this step is its last reader, else copied.
            let owned = |values: &mut [Option<Vec<f32>>], scratch: &mut Scratch| -> Vec<f32> {
                match step.inputs[0] {
                    Src::Value(v) if g.last_use[v] == Some(i) => values[v].take().unwrap_or_default(),
                    s => {
                        let src = self.read(values, s);
                        let mut copy = scratch.take(src.len());
                        copy.copy_from_slice(src);
                        copy
                    }
                }
            };
            let result = match &step.op {
                Op::Conv { geom, packed, bias } => {
                    let mut out = scratch.take(n);
                    kernels::conv_best(
                        geom,
                        self.read(&values, step.inputs[0]),
                        packed,
                        bias,
                        &mut out,
                        &mut scratch.padded,
                    );
                    out
                }
                Op::Relu => {
                    let mut v = owned(&mut values, scratch);
                    v.iter_mut().for_each(|e| *e = if *e < 0.0 { 0.0 } else { *e });
                    v
                }
                Op::Depthwise { geom, weights, bias } => {
                    let mut out = scratch.take(n);
                    kernels::depthwise_best(
                        geom,
                        self.read(&values, step.inputs[0]),
                        weights,
                        bias,
                        &mut out,
                        &mut scratch.padded,
                    );
                    out
                }
                Op::ConvTranspose { geom, kernel, packed, bias } => {
                    let mut out = scratch.take(n);
                    let mut tap = scratch.take(geom.cout * geom.h * geom.w);
                    let input = self.read(&values, step.inputs[0]);
                    for (t, weights) in packed.iter().enumerate() {
                        kernels::conv_best(geom, input, weights, bias, &mut tap, &mut scratch.padded);
                        scatter(&tap, geom, *kernel, [t / kernel[1], t % kernel[1]], &mut out);
                    }
                    scratch.give(tap);
                    out
                }
                Op::MaxPool { geom } => {
                    let mut out = scratch.take(n);
                    kernels::max_pool_best(
                        geom,
                        self.read(&values, step.inputs[0]),
                        &mut out,
                        &mut scratch.padded,
                    );
                    out
                }
                Op::Upsample { factor } => {
                    let mut out = scratch.take(n);
                    upsample(
                        self.read(&values, step.inputs[0]),
                        self.shape_of(step.inputs[0]),
                        *factor,
                        &mut out,
                    );
                    out
                }
                Op::LpNorm => {
                    let mut v = owned(&mut values, scratch);
                    let norm = v.iter().map(|e| e * e).sum::<f32>().sqrt();
                    v.iter_mut().for_each(|e| *e /= norm);
                    v
                }
                Op::Flatten => owned(&mut values, scratch),
                Op::Gemm { w, bias } => {
                    let mut out = scratch.take(n);
                    kernels::dense_best(self.read(&values, step.inputs[0]), w, bias, &mut out);
                    out
                }
                Op::ReduceL2 => {
                    let v = self.read(&values, step.inputs[0]);
                    vec![v.iter().map(|e| e * e).sum::<f32>().sqrt()]
                }
                Op::Binary(kind) => {
                    let (a, b) = (step.inputs[0], step.inputs[1]);
                    let mut out = scratch.take(n);
                    let (va, vb) = (self.read(&values, a), self.read(&values, b));
                    binary(*kind, va, self.shape_of(a), vb, self.shape_of(b), shape, &mut out);
                    out
                }
            };
            values[step.output] = Some(result);
            for s in &step.inputs {
                if let Src::Value(v) = *s
                    && g.last_use[v] == Some(i)
                    && let Some(buf) = values[v].take()
                {
                    scratch.give(buf);
                }
            }
        }
        values[g.output].take().unwrap_or_default()
    }

    /// The data of an input.
    fn read<'v>(&'v self, values: &'v [Option<Vec<f32>>], s: Src) -> &'v [f32] {
        match s {
            Src::Value(v) => values[v].as_deref().unwrap_or(&[]),
            Src::Const(k) => &self.graph.consts[k].1,
        }
    }

    fn shape_of(&self, s: Src) -> &[usize] {
        match s {
            Src::Value(v) => &self.graph.shapes[v],
            Src::Const(k) => &self.graph.consts[k].0,
        }
    }
}

/// Buffers reused across the steps and images of one call.
#[derive(Default)]
struct Scratch {
    padded: Vec<f32>,
    free: Vec<Vec<f32>>,
}

thread_local! {
    /// Each thread's buffers, kept across calls: a SEG frame needs about 30 MB of them, which
    /// would otherwise be fresh pages (faulted in and zeroed) on every frame. What they hold
    /// never reaches an output: every step writes all of its buffer.
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

impl Scratch {
    /// A buffer of `n` values (contents unspecified: the caller overwrites all of them): the
    /// smallest free one that holds `n`, else the largest, grown.
    fn take(&mut self, n: usize) -> Vec<f32> {
        let fits = (0..self.free.len())
            .filter(|&i| self.free[i].capacity() >= n)
            .min_by_key(|&i| self.free[i].capacity());
        let pick = fits.or_else(|| (0..self.free.len()).max_by_key(|&i| self.free[i].capacity()));
        let mut v = pick.map(|i| self.free.swap_remove(i)).unwrap_or_default();
        v.resize(n, 0.0);
        v
    }

    fn give(&mut self, v: Vec<f32>) {
        self.free.push(v);
    }
}

/// Writes one kernel tap's outputs `tap` `[cout, h, w]` of a transposed convolution (kernel =
/// stride = `kernel`) to their places `[y * kh + ky, x * kw + kx]` in `out`.
fn scatter(tap: &[f32], g: &kernels::ConvGeom, kernel: [usize; 2], at: [usize; 2], out: &mut [f32]) {
    let (h, w) = (g.h, g.w);
    let (ho, wo) = (h * kernel[0], w * kernel[1]);
    for o in 0..g.cout {
        for y in 0..h {
            let src = &tap[(o * h + y) * w..][..w];
            let row = &mut out[(o * ho + y * kernel[0] + at[0]) * wo..][..wo];
            for (dst, &v) in row.chunks_exact_mut(kernel[1]).zip(src) {
                dst[at[1]] = v;
            }
        }
    }
}

/// Nearest-neighbour upsampling of `input` `[1, C, H, W]` by whole `factor`s.
fn upsample(input: &[f32], from: &[usize], factor: [usize; 2], out: &mut [f32]) {
    let (c, h, w) = (from[1], from[2], from[3]);
    let wo = w * factor[1];
    for ch in 0..c {
        for y in 0..h {
            let src = &input[(ch * h + y) * w..][..w];
            let first = (ch * h * factor[0] + y * factor[0]) * wo;
            {
                let row = &mut out[first..first + wo];
                for (dst, &v) in row.chunks_exact_mut(factor[1]).zip(src) {
                    dst.fill(v);
                }
            }
            for r in 1..factor[0] {
                out.copy_within(first..first + wo, first + r * wo);
            }
        }
    }
}

/// An element-wise op with NumPy broadcasting from shapes `sa`, `sb` to `to`.
fn binary(
    kind: graph::Binary,
    a: &[f32],
    sa: &[usize],
    b: &[f32],
    sb: &[usize],
    to: &[usize],
    out: &mut [f32],
) {
    if sa == to && sb == to {
        // One loop per op, so that each is vectorised.
        fn each(out: &mut [f32], a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) {
            for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                *o = f(x, y);
            }
        }
        match kind {
            graph::Binary::Add => each(out, a, b, |x, y| x + y),
            graph::Binary::Sub => each(out, a, b, |x, y| x - y),
            graph::Binary::Mul => each(out, a, b, |x, y| x * y),
            graph::Binary::Div => each(out, a, b, |x, y| x / y),
            other => each(out, a, b, |x, y| other.apply(x, y)),
        }
        return;
    }
    if sa == to && b.len() == 1 {
        for (o, &x) in out.iter_mut().zip(a) {
            *o = kind.apply(x, b[0]);
        }
        return;
    }
    // The general case: strides of each operand over the output's axes (0 where broadcast).
    let strides = |s: &[usize]| -> Vec<usize> {
        let pad = to.len() - s.len();
        let mut st = vec![0usize; to.len()];
        let mut acc = 1;
        for i in (0..s.len()).rev() {
            st[pad + i] = if s[i] == 1 { 0 } else { acc };
            acc *= s[i];
        }
        st
    };
    let (ta, tb) = (strides(sa), strides(sb));
    for (flat, o) in out.iter_mut().enumerate() {
        *o = {
            let (mut rem, mut ia, mut ib) = (flat, 0, 0);
            for axis in (0..to.len()).rev() {
                let i = rem % to[axis];
                rem /= to[axis];
                ia += i * ta[axis];
                ib += i * tb[axis];
            }
            kind.apply(a[ia], b[ib])
        };
    }
}

#[cfg(test)]
mod tests;
