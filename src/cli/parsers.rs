//! The value parsers of the typed flags, and the small types they give.

use clap::ValueEnum;
use koala_localize::Method;
use koala_scenarios::synth::Shard;
use koala_synth::RobotPose;

/// The most worker threads `--jobs` accepts.
pub const MAX_JOBS: usize = 1024;

/// A count of at least 1 (`--frame-step`): 0 is refused, not read as 1.
pub(super) fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// `--jobs`: 1 to [`MAX_JOBS`] worker threads.
pub(super) fn job_count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=MAX_JOBS).contains(&n) => Ok(n),
        Ok(n) => Err(format!("{n} threads: give 1 to {MAX_JOBS}")),
        Err(e) => Err(e.to_string()),
    }
}

/// `--method` with one method (see `koala methods`).
pub(super) fn one_method(s: &str) -> Result<Method, String> {
    s.trim().parse::<Method>().map_err(|e| e.to_string())
}

/// The methods of `koala run --method`, in the order given.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MethodList(pub Vec<Method>);

/// `--method` of `koala run`: one method, several comma-separated, or `all`; each at most once.
pub(super) fn method_list(s: &str) -> Result<MethodList, String> {
    if s.trim() == "all" {
        return Ok(MethodList(Method::ALL.to_vec()));
    }
    let mut out: Vec<Method> = Vec::new();
    for name in s.split(',') {
        let m = one_method(name)?;
        if out.contains(&m) {
            return Err(format!("`{m}` is given twice"));
        }
        out.push(m);
    }
    Ok(MethodList(out))
}

/// `--shard I/N`.
pub(super) fn shard(s: &str) -> Result<Shard, String> {
    s.parse::<Shard>().map_err(|e| e.to_string())
}

/// `--pose x,y,yaw` in metres, metres and degrees, at rest on the floor.
pub(super) fn pose(text: &str) -> Result<RobotPose, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, yaw] = parts.as_slice() else {
        return Err(format!("`{text}`: expected x,y,yaw (metres, metres, degrees), e.g. 1.0,2.5,30"));
    };
    let num = |s: &str, what: &str| -> Result<f64, String> {
        let v: f64 = s.parse().map_err(|_| format!("{what} `{s}` is not a number"))?;
        if !v.is_finite() {
            return Err(format!("{what} `{s}` must be finite"));
        }
        if what != "yaw" && v.abs() > koala_synth::MAX_FLOOR_COORD_M {
            return Err(format!(
                "{what} `{s}` lies beyond the floor's ±{:.0e} m",
                koala_synth::MAX_FLOOR_COORD_M
            ));
        }
        Ok(v)
    };
    Ok(RobotPose::planar(num(x, "x")?, num(y, "y")?, num(yaw, "yaw")?.to_radians()))
}

/// The descriptor whose clusters label SIM's training patches (`--from`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SimFrom {
    /// SIFT descriptors: gives SIM-1.
    Sift,
    /// SIM-1: gives SIM-2.
    #[value(name = "sim-1")]
    Sim1,
    /// SIM-2: gives SIM-3.
    #[value(name = "sim-2")]
    Sim2,
}

impl SimFrom {
    /// The name on the command line (and of the model file, `sim-1.onnx`).
    pub fn name(self) -> &'static str {
        match self {
            SimFrom::Sift => "sift",
            SimFrom::Sim1 => "sim-1",
            SimFrom::Sim2 => "sim-2",
        }
    }
}

/// `--region x_min,y_min,x_max,y_max` in metres, inside the floor, max above min.
pub(super) fn region(text: &str) -> Result<Region, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [a, b, c, d] = parts.as_slice() else {
        return Err(format!("`{text}`: expected x_min,y_min,x_max,y_max in metres, e.g. 0,0,2,2"));
    };
    let mut v = [0.0; 4];
    for (out, (s, what)) in v.iter_mut().zip([(a, "x_min"), (b, "y_min"), (c, "x_max"), (d, "y_max")]) {
        let x: f64 = s.parse().map_err(|_| format!("{what} `{s}` is not a number"))?;
        if !x.is_finite() || x.abs() > koala_synth::MAX_FLOOR_COORD_M {
            return Err(format!(
                "{what} `{s}` must be finite and within the floor's ±{:.0e} m",
                koala_synth::MAX_FLOOR_COORD_M
            ));
        }
        *out = x;
    }
    if v[2] <= v[0] || v[3] <= v[1] {
        return Err(format!("`{text}`: x_max and y_max must be above x_min and y_min"));
    }
    Ok(Region(v))
}

/// A rectangle of the floor, `[x_min, y_min, x_max, y_max]` metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region(pub [f64; 4]);
