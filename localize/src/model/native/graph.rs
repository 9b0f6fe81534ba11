//! From an ONNX graph to the native backend's plan: the nodes it supports, checked and with
//! their weights repacked, and every value's shape for one image of the batch.
//!
//! Supported (what koala's SEG and SIM networks use, docs/onnx-models.md): `Conv` (2-D, group 1
//! or depthwise, any kernel, stride and padding, dilation 1), `ConvTranspose` (group 1, kernel =
//! stride, no padding), `Relu`, `MaxPool` (2-D, any padding, no ceil mode), `Resize` (nearest,
//! asymmetric, floor, whole factors), `Flatten` (axis 1), `Gemm` (alpha = beta = 1, `transA`
//! 0), `ReduceL2` (axis 1, keepdims), `LpNormalization` (p = 2, axis 1), and the element-wise
//! `Add`, `Sub`, `Mul`, `Div`, `Max`, `Min` with NumPy broadcasting. Every op works on each
//! image of a batch alone. Anything else is [`Unsupported`], naming the node.

use std::collections::HashMap;

use tract_onnx::pb;

use super::kernels::{self, ConvGeom};

/// Why the native backend cannot run a graph (the loader then falls back or reports it).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Unsupported(pub String);

type Plan<T> = std::result::Result<T, Unsupported>;

fn unsupported<T>(node: &pb::NodeProto, why: impl std::fmt::Display) -> Plan<T> {
    Err(Unsupported(format!("node `{}` ({}): {why}", node.name, node.op_type)))
}

/// Where a step reads an input: a value computed by an earlier step (or the graph input), or a
/// constant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Src {
    Value(usize),
    Const(usize),
}

/// An element-wise binary op.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Max,
    Min,
}

impl Binary {
    pub fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Self::Add => a + b,
            Self::Sub => a - b,
            Self::Mul => a * b,
            Self::Div => a / b,
            // ONNX Max/Min propagate NaN.
            Self::Max => {
                if a.is_nan() || b.is_nan() {
                    f32::NAN
                } else {
                    a.max(b)
                }
            }
            Self::Min => {
                if a.is_nan() || b.is_nan() {
                    f32::NAN
                } else {
                    a.min(b)
                }
            }
        }
    }
}

/// One step of the plan.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Op {
    /// Group 1; weights packed by [`kernels::pack_conv_weights`].
    Conv {
        geom: ConvGeom,
        packed: Vec<f32>,
        bias: Vec<f32>,
    },
    /// Group = channels; weights `[c, kh, kw]`.
    Depthwise {
        geom: ConvGeom,
        weights: Vec<f32>,
        bias: Vec<f32>,
    },
    /// Kernel = stride, no padding: one 1×1 convolution (`geom`) per kernel tap, each packed,
    /// scattered to its place in the output.
    ConvTranspose {
        geom: ConvGeom,
        kernel: [usize; 2],
        packed: Vec<Vec<f32>>,
        bias: Vec<f32>,
    },
    Relu,
    MaxPool {
        geom: ConvGeom,
    },
    /// Nearest-neighbour upsampling by whole factors (H, W).
    Upsample {
        factor: [usize; 2],
    },
    /// `x / ‖x‖₂` over axis 1.
    LpNorm,
    /// A reshape that keeps the data: only the shape changes.
    Flatten,
    /// `w` is `[k, n]`.
    Gemm {
        w: Vec<f32>,
        bias: Vec<f32>,
    },
    ReduceL2,
    Binary(Binary),
}

#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Step {
    pub op: Op,
    pub inputs: Vec<Src>,
    /// The value it writes.
    pub output: usize,
}

/// A planned graph for one image `[1, C, H, W]`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Graph {
    pub steps: Vec<Step>,
    /// Shape of every value, batch axis 1; value 0 is the graph input.
    pub shapes: Vec<Vec<usize>>,
    /// Constants: shape and data.
    pub consts: Vec<(Vec<usize>, Vec<f32>)>,
    /// The value the graph outputs.
    pub output: usize,
    /// The step after which each value is no longer read (`None`: the output, or never read).
    pub last_use: Vec<Option<usize>>,
}

fn ints<'a>(node: &'a pb::NodeProto, name: &str) -> Option<&'a [i64]> {
    node.attribute.iter().find(|a| a.name == name).map(|a| a.ints.as_slice())
}

fn int(node: &pb::NodeProto, name: &str) -> Option<i64> {
    node.attribute.iter().find(|a| a.name == name).map(|a| a.i)
}

fn float(node: &pb::NodeProto, name: &str) -> Option<f32> {
    node.attribute.iter().find(|a| a.name == name).map(|a| a.f)
}

fn string(node: &pb::NodeProto, name: &str) -> Option<String> {
    node.attribute.iter().find(|a| a.name == name).map(|a| String::from_utf8_lossy(&a.s).into_owned())
}

/// Float data of an initializer (raw little-endian bytes or `float_data`).
fn tensor_data(t: &pb::TensorProto) -> std::result::Result<(Vec<usize>, Vec<f32>), String> {
    const FLOAT: i32 = 1;
    if t.data_type != FLOAT {
        return Err(format!("initializer `{}` is not float32 (data type {})", t.name, t.data_type));
    }
    if !t.external_data.is_empty() {
        return Err(format!("initializer `{}` is stored outside the file", t.name));
    }
    let shape: Vec<usize> = t.dims.iter().map(|&d| usize::try_from(d).unwrap_or(usize::MAX)).collect();
    let count = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d));
    let data: Vec<f32> = if t.raw_data.is_empty() {
        t.float_data.clone()
    } else {
        t.raw_data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    };
    if count != Some(data.len()) || (!t.raw_data.is_empty() && !t.raw_data.len().is_multiple_of(4)) {
        return Err(format!("initializer `{}` holds {} values for the shape {shape:?}", t.name, data.len()));
    }
    Ok((shape, data))
}

/// The NumPy broadcast of two shapes.
fn broadcast(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let rank = a.len().max(b.len());
    let dim = |s: &[usize], i: usize| if i + s.len() < rank { 1 } else { s[i + s.len() - rank] };
    (0..rank)
        .map(|i| match (dim(a, i), dim(b, i)) {
            (x, y) if x == y => Some(x),
            (1, y) => Some(y),
            (x, 1) => Some(x),
            _ => None,
        })
        .collect()
}

struct Builder<'a> {
    graph: Graph,
    names: HashMap<&'a str, Src>,
}

impl<'a> Builder<'a> {
    fn src(&self, node: &pb::NodeProto, i: usize) -> Plan<Src> {
        let Some(name) = node.input.get(i).filter(|n| !n.is_empty()) else {
            return unsupported(node, format!("input {i} is missing"));
        };
        match self.names.get(name.as_str()) {
            Some(&s) => Ok(s),
            None => {
                unsupported(node, format!("input `{name}` is neither an earlier output nor an initializer"))
            }
        }
    }

    fn shape(&self, s: Src) -> &[usize] {
        match s {
            Src::Value(v) => &self.graph.shapes[v],
            Src::Const(c) => &self.graph.consts[c].0,
        }
    }

    fn constant(&self, node: &pb::NodeProto, i: usize) -> Plan<&(Vec<usize>, Vec<f32>)> {
        match self.src(node, i)? {
            Src::Const(c) => Ok(&self.graph.consts[c]),
            Src::Value(_) => unsupported(node, format!("input {i} must be an initializer")),
        }
    }

    /// The one value input of a unary op.
    fn value(&self, node: &pb::NodeProto) -> Plan<(usize, Vec<usize>)> {
        match self.src(node, 0)? {
            Src::Value(v) => Ok((v, self.graph.shapes[v].clone())),
            Src::Const(_) => unsupported(node, "the data input is a constant"),
        }
    }

    fn push(&mut self, node: &'a pb::NodeProto, op: Op, inputs: Vec<Src>, shape: Vec<usize>) -> Plan<()> {
        let Some(out) = node.output.first().filter(|n| !n.is_empty()) else {
            return unsupported(node, "no output");
        };
        if node.output.len() != 1 {
            return unsupported(node, "more than one output");
        }
        let output = self.graph.shapes.len();
        self.graph.shapes.push(shape);
        self.graph.steps.push(Step { op, inputs, output });
        self.names.insert(out.as_str(), Src::Value(output));
        Ok(())
    }

    fn node(&mut self, node: &'a pb::NodeProto) -> Plan<()> {
        if !node.domain.is_empty() && node.domain != "ai.onnx" {
            return unsupported(node, format!("domain `{}`", node.domain));
        }
        match node.op_type.as_str() {
            "Conv" => self.conv(node),
            "Relu" => {
                let (v, shape) = self.value(node)?;
                self.push(node, Op::Relu, vec![Src::Value(v)], shape)
            }
            "MaxPool" => self.max_pool(node),
            "Flatten" => {
                let (v, shape) = self.value(node)?;
                if int(node, "axis").unwrap_or(1) != 1 {
                    return unsupported(node, "axis other than 1");
                }
                let rest = shape[1..].iter().product();
                self.push(node, Op::Flatten, vec![Src::Value(v)], vec![shape[0], rest])
            }
            "Gemm" => self.gemm(node),
            "ConvTranspose" => self.conv_transpose(node),
            "Resize" => self.resize(node),
            "LpNormalization" => {
                let (v, shape) = self.value(node)?;
                if int(node, "axis").unwrap_or(-1) != 1
                    || int(node, "p").unwrap_or(2) != 2
                    || shape.len() != 2
                {
                    return unsupported(node, "only p = 2 over axis 1 of a [N, D] input");
                }
                self.push(node, Op::LpNorm, vec![Src::Value(v)], shape)
            }
            "ReduceL2" => {
                let (v, shape) = self.value(node)?;
                if node.input.len() > 1
                    || ints(node, "axes") != Some(&[1])
                    || int(node, "keepdims").unwrap_or(1) != 1
                {
                    return unsupported(node, "only axes = [1] with keepdims = 1");
                }
                if shape.len() != 2 {
                    return unsupported(node, format!("input of rank {} (needs 2)", shape.len()));
                }
                self.push(node, Op::ReduceL2, vec![Src::Value(v)], vec![shape[0], 1])
            }
            op @ ("Add" | "Sub" | "Mul" | "Div" | "Max" | "Min") => {
                let kind = match op {
                    "Add" => Binary::Add,
                    "Sub" => Binary::Sub,
                    "Mul" => Binary::Mul,
                    "Div" => Binary::Div,
                    "Max" => Binary::Max,
                    _ => Binary::Min,
                };
                if node.input.len() != 2 {
                    return unsupported(node, "needs exactly two inputs");
                }
                let (a, b) = (self.src(node, 0)?, self.src(node, 1)?);
                let Some(shape) = broadcast(self.shape(a), self.shape(b)) else {
                    return unsupported(node, "shapes that do not broadcast");
                };
                if shape.first().is_some_and(|&n| n != 1) {
                    return unsupported(node, "a constant with a batch axis");
                }
                self.push(node, Op::Binary(kind), vec![a, b], shape)
            }
            other => unsupported(node, format!("`{other}` is not an op the native backend runs")),
        }
    }

    fn conv(&mut self, node: &'a pb::NodeProto) -> Plan<()> {
        let (v, shape) = self.value(node)?;
        let (wshape, w) = self.constant(node, 1)?.clone();
        if shape.len() != 4 || wshape.len() != 4 {
            return unsupported(node, "only 2-D convolutions");
        }
        if ints(node, "dilations").is_some_and(|d| d.iter().any(|&x| x != 1)) {
            return unsupported(node, "dilation other than 1");
        }
        let group = int(node, "group").unwrap_or(1);
        let (cout, cin_per_group, kh, kw) = (wshape[0], wshape[1], wshape[2], wshape[3]);
        let cin = shape[1];
        let depthwise = group > 1 && group as usize == cin && cout == cin && cin_per_group == 1;
        if group != 1 && !depthwise {
            return unsupported(node, format!("group {group} (only 1, or depthwise)"));
        }
        if group == 1 && cin_per_group != cin {
            return unsupported(node, format!("weights {wshape:?} for an input {shape:?}"));
        }
        let geom = self.window(node, &shape, cout, [kh, kw])?;
        let bias = self.bias(node, 2, cout)?;
        let out = vec![shape[0], cout, geom.ho(), geom.wo()];
        let op = if depthwise {
            Op::Depthwise { geom, weights: w, bias }
        } else {
            Op::Conv { geom, packed: kernels::pack_conv_weights(&geom, &w), bias }
        };
        self.push(node, op, vec![Src::Value(v)], out)
    }

    /// The window of a convolution or pooling node over `shape`: its strides and pads checked.
    fn window(
        &self,
        node: &pb::NodeProto,
        shape: &[usize],
        cout: usize,
        kernel: [usize; 2],
    ) -> Plan<ConvGeom> {
        if string(node, "auto_pad").is_some_and(|p| p != "NOTSET") {
            return unsupported(node, "auto_pad");
        }
        let strides = ints(node, "strides").unwrap_or(&[1, 1]);
        let pads = ints(node, "pads").unwrap_or(&[0, 0, 0, 0]);
        let (Ok(st), Ok(p)) = (<[i64; 2]>::try_from(strides), <[i64; 4]>::try_from(pads)) else {
            return unsupported(node, "strides or pads of rank other than 2");
        };
        if st.iter().any(|&x| x < 1) || p.iter().any(|&x| x < 0) {
            return unsupported(node, "strides below 1 or negative pads");
        }
        // ONNX pads: [top, left, bottom, right].
        let geom = ConvGeom {
            cin: shape[1],
            h: shape[2],
            w: shape[3],
            cout,
            kh: kernel[0],
            kw: kernel[1],
            stride: st.map(|x| x as usize),
            pads: p.map(|x| x as usize),
        };
        if !geom.valid() {
            return unsupported(node, "a kernel larger than the padded input");
        }
        Ok(geom)
    }

    /// Input `i` as a bias of `n` values (zeros when the input is absent).
    fn bias(&self, node: &pb::NodeProto, i: usize, n: usize) -> Plan<Vec<f32>> {
        match node.input.get(i).filter(|x| !x.is_empty()) {
            Some(_) => {
                let (bshape, b) = self.constant(node, i)?;
                if bshape != &[n] {
                    return unsupported(node, format!("bias of shape {bshape:?}"));
                }
                Ok(b.clone())
            }
            None => Ok(vec![0.0; n]),
        }
    }

    fn conv_transpose(&mut self, node: &'a pb::NodeProto) -> Plan<()> {
        let (v, shape) = self.value(node)?;
        let (wshape, w) = self.constant(node, 1)?.clone();
        if shape.len() != 4 || wshape.len() != 4 || wshape[0] != shape[1] {
            return unsupported(node, format!("weights {wshape:?} for an input {shape:?}"));
        }
        let (cin, cout, kh, kw) = (wshape[0], wshape[1], wshape[2], wshape[3]);
        let strides = ints(node, "strides").unwrap_or(&[1, 1]);
        let zero = |name: &str| ints(node, name).is_none_or(|p| p.iter().all(|&x| x == 0));
        let one = |name: &str| ints(node, name).is_none_or(|p| p.iter().all(|&x| x == 1));
        if int(node, "group").unwrap_or(1) != 1
            || strides != [kh as i64, kw as i64]
            || !zero("pads")
            || !zero("output_padding")
            || !one("dilations")
            || ints(node, "output_shape").is_some()
            || string(node, "auto_pad").is_some_and(|p| p != "NOTSET")
        {
            return unsupported(node, "only group 1, kernel = stride, no padding");
        }
        let geom =
            ConvGeom { cin, h: shape[2], w: shape[3], cout, kh: 1, kw: 1, stride: [1, 1], pads: [0; 4] };
        // Tap (ky, kx) as a 1×1 convolution: OIHW weights [cout, cin, 1, 1] from [cin, cout, kh, kw].
        let packed = (0..kh * kw)
            .map(|t| {
                let oihw: Vec<f32> =
                    (0..cout * cin).map(|j| w[((j % cin) * cout + j / cin) * kh * kw + t]).collect();
                kernels::pack_conv_weights(&geom, &oihw)
            })
            .collect();
        let bias = self.bias(node, 2, cout)?;
        let out = vec![shape[0], cout, shape[2] * kh, shape[3] * kw];
        self.push(node, Op::ConvTranspose { geom, kernel: [kh, kw], packed, bias }, vec![Src::Value(v)], out)
    }

    fn resize(&mut self, node: &'a pb::NodeProto) -> Plan<()> {
        let (v, shape) = self.value(node)?;
        let mode = string(node, "mode").unwrap_or_else(|| "nearest".to_owned());
        let ctm = string(node, "coordinate_transformation_mode").unwrap_or_else(|| "half_pixel".to_owned());
        let nearest = string(node, "nearest_mode").unwrap_or_else(|| "round_prefer_floor".to_owned());
        if mode != "nearest" || ctm != "asymmetric" || nearest != "floor" || shape.len() != 4 {
            return unsupported(node, "only 2-D nearest, asymmetric, floor resizing");
        }
        if node.input.get(1).is_some_and(|r| !r.is_empty()) || node.input.len() != 3 {
            return unsupported(node, "only scales (no roi, no sizes)");
        }
        let (sshape, scales) = self.constant(node, 2)?;
        if sshape != &[4] || scales[0] != 1.0 || scales[1] != 1.0 {
            return unsupported(node, format!("scales {scales:?}"));
        }
        let whole = |f: f32| (f >= 1.0 && f.fract() == 0.0 && f <= 64.0).then_some(f as usize);
        let (Some(fy), Some(fx)) = (whole(scales[2]), whole(scales[3])) else {
            return unsupported(node, format!("scales {scales:?} (only whole factors)"));
        };
        let out = vec![shape[0], shape[1], shape[2] * fy, shape[3] * fx];
        self.push(node, Op::Upsample { factor: [fy, fx] }, vec![Src::Value(v)], out)
    }

    fn max_pool(&mut self, node: &'a pb::NodeProto) -> Plan<()> {
        let (v, shape) = self.value(node)?;
        let Some(k) = ints(node, "kernel_shape") else {
            return unsupported(node, "no kernel_shape");
        };
        let dil_one = ints(node, "dilations").is_none_or(|d| d.iter().all(|&x| x == 1));
        if shape.len() != 4 || k.len() != 2 || k.iter().any(|&x| x < 1) || !dil_one {
            return unsupported(node, "only 2-D pooling without dilation");
        }
        if int(node, "ceil_mode").unwrap_or(0) != 0
            || int(node, "storage_order").unwrap_or(0) != 0
            || node.output.len() != 1
        {
            return unsupported(node, "ceil_mode, storage_order or indices");
        }
        let geom = self.window(node, &shape, shape[1], [k[0] as usize, k[1] as usize])?;
        let out = vec![shape[0], shape[1], geom.ho(), geom.wo()];
        self.push(node, Op::MaxPool { geom }, vec![Src::Value(v)], out)
    }

    fn gemm(&mut self, node: &'a pb::NodeProto) -> Plan<()> {
        let (v, shape) = self.value(node)?;
        let (wshape, w) = self.constant(node, 1)?.clone();
        if float(node, "alpha").unwrap_or(1.0) != 1.0 || float(node, "beta").unwrap_or(1.0) != 1.0 {
            return unsupported(node, "alpha or beta other than 1");
        }
        if int(node, "transA").unwrap_or(0) != 0 || shape.len() != 2 || wshape.len() != 2 {
            return unsupported(node, "only a [1, K] input, transA = 0 and a 2-D weight");
        }
        let trans_b = int(node, "transB").unwrap_or(0) != 0;
        let (k, n) = if trans_b { (wshape[1], wshape[0]) } else { (wshape[0], wshape[1]) };
        if k != shape[1] {
            return unsupported(node, format!("weights {wshape:?} for an input {shape:?}"));
        }
        let w = if trans_b { (0..k * n).map(|i| w[(i % n) * k + i / n]).collect() } else { w };
        let bias = match node.input.get(2).filter(|n| !n.is_empty()) {
            Some(_) => {
                let (bshape, b) = self.constant(node, 2)?;
                match bshape.as_slice() {
                    [m] if *m == n => b.clone(),
                    [1, m] if *m == n => b.clone(),
                    [] | [1] | [1, 1] => vec![b[0]; n],
                    _ => return unsupported(node, format!("bias of shape {bshape:?}")),
                }
            }
            None => vec![0.0; n],
        };
        self.push(node, Op::Gemm { w, bias }, vec![Src::Value(v)], vec![shape[0], n])
    }
}

/// Plans `graph` for one image of `input` = `[C, H, W]` (the batch axis is 1 throughout).
pub(crate) fn plan(graph: &pb::GraphProto, input: [usize; 3]) -> Plan<Graph> {
    let initialized: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let inputs: Vec<&pb::ValueInfoProto> =
        graph.input.iter().filter(|i| !initialized.contains(&i.name.as_str())).collect();
    let [only] = inputs.as_slice() else {
        return Err(Unsupported(format!("{} graph inputs (needs 1)", inputs.len())));
    };
    let [c, h, w] = input;
    let mut b = Builder {
        graph: Graph {
            steps: Vec::new(),
            shapes: vec![vec![1, c, h, w]],
            consts: Vec::new(),
            output: 0,
            last_use: Vec::new(),
        },
        names: HashMap::new(),
    };
    b.names.insert(only.name.as_str(), Src::Value(0));
    for t in &graph.initializer {
        let data = tensor_data(t).map_err(Unsupported)?;
        b.names.insert(t.name.as_str(), Src::Const(b.graph.consts.len()));
        b.graph.consts.push(data);
    }
    for node in &graph.node {
        b.node(node)?;
    }
    let [out] = graph.output.as_slice() else {
        return Err(Unsupported(format!("{} graph outputs (needs 1)", graph.output.len())));
    };
    let Some(&Src::Value(output)) = b.names.get(out.name.as_str()) else {
        return Err(Unsupported(format!("the output `{}` is not computed by a node", out.name)));
    };
    let mut g = b.graph;
    g.output = output;
    g.last_use = vec![None; g.shapes.len()];
    for (i, step) in g.steps.iter().enumerate() {
        for s in &step.inputs {
            if let Src::Value(v) = *s {
                g.last_use[v] = Some(i);
            }
        }
    }
    g.last_use[output] = None;
    Ok(g)
}
