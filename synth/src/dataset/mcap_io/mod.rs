//! MCAP writer and streaming reader (uncompressed chunks, Foxglove protobuf schemas): the
//! topics, schemas and metadata both sides share. The writer is in [`writer`], the reader in
//! [`reader`].

mod file;
mod reader;
#[cfg(test)]
mod tests;
mod writer;

use std::collections::BTreeMap;
use std::path::Path;

use super::proto::{CameraCalibration, Timestamp};
use super::{ImageFormat, RunKind, RunMeta};
use crate::camera::Calibration;
use crate::error::{Result, SynthError};

pub(crate) use self::file::{MocapQueue, PartialMcap};
pub(crate) use self::reader::{McapRunReader, RecordStream, read_mcap_meta, read_mcap_meta_if_any};
pub(crate) use self::writer::McapRunWriter;

/// Topic of the frame images.
pub const TOPIC_IMAGE: &str = "/camera/image";
/// Topic of the per-frame camera calibration.
pub const TOPIC_CALIBRATION: &str = "/camera/calibration";
/// Topic of the exact per-frame camera pose.
pub const TOPIC_POSE_EXACT: &str = "/camera/pose_exact";
/// Topic of the recorded (mocap-interpolated) per-frame camera pose.
pub const TOPIC_POSE_RECORDED: &str = "/camera/pose_recorded";
/// Topic of the motion-capture samples.
pub const TOPIC_MOCAP: &str = "/mocap/pose";
/// Topic of the class masks.
pub const TOPIC_CLASS_MASK: &str = "/labels/class_mask";
/// Topic of the id masks (16-bit local indices).
pub const TOPIC_ID_MASK: &str = "/labels/id_mask";
/// Topic of the per-frame id tables (JSON).
pub const TOPIC_ID_TABLE: &str = "/labels/id_table";

/// Frame id of images and calibration.
const CAMERA_FRAME_ID: &str = "camera";
/// Frame id of poses.
const WORLD_FRAME_ID: &str = "world";
/// Schema name of the id-table JSON channel.
const ID_TABLE_SCHEMA: &str = "koala.IdTable";
/// JSON Schema of the id-table messages.
const ID_TABLE_JSON_SCHEMA: &str = r#"{"type":"object","properties":{"index":{"type":"integer"},"ids":{"type":"array","items":{"type":"string"}}},"required":["index","ids"]}"#;

/// Per-frame topics, in the order a frame's messages are written. Index = slot in a join.
const FRAME_TOPICS: [&str; 7] = [
    TOPIC_CALIBRATION,
    TOPIC_POSE_EXACT,
    TOPIC_POSE_RECORDED,
    TOPIC_CLASS_MASK,
    TOPIC_ID_MASK,
    TOPIC_ID_TABLE,
    TOPIC_IMAGE,
];
const SLOT_CALIBRATION: usize = 0;
const SLOT_POSE_EXACT: usize = 1;
const SLOT_POSE_RECORDED: usize = 2;
const SLOT_CLASS_MASK: usize = 3;
const SLOT_ID_MASK: usize = 4;
const SLOT_ID_TABLE: usize = 5;
const SLOT_IMAGE: usize = 6;

/// (schema name, schema encoding, message encoding) every koala topic must have.
fn expected_schema(
    topic: &str,
    image_format: ImageFormat,
) -> Option<(&'static str, &'static str, &'static str)> {
    Some(match topic {
        TOPIC_IMAGE if image_format == ImageFormat::Raw => ("foxglove.RawImage", "protobuf", "protobuf"),
        TOPIC_IMAGE | TOPIC_CLASS_MASK | TOPIC_ID_MASK => {
            ("foxglove.CompressedImage", "protobuf", "protobuf")
        }
        TOPIC_CALIBRATION => ("foxglove.CameraCalibration", "protobuf", "protobuf"),
        TOPIC_POSE_EXACT | TOPIC_POSE_RECORDED | TOPIC_MOCAP => {
            ("foxglove.PoseInFrame", "protobuf", "protobuf")
        }
        TOPIC_ID_TABLE => (ID_TABLE_SCHEMA, "jsonschema", "json"),
        _ => return None,
    })
}

/// An MCAP error, with the I/O error inside it when there is one (the crate's own message for
/// an I/O error names no cause: a full disk must say ENOSPC).
pub(crate) fn mcap_err(path: &Path, what: &str, e: mcap::McapError) -> SynthError {
    match e {
        mcap::McapError::Io(io) => SynthError::io(path, io),
        e => SynthError::dataset(path, format!("MCAP {what}: {e}")),
    }
}

// ---------------------------------------------------------------------------------------------
// Metadata

fn to_json<T: serde::Serialize>(value: &T) -> Result<String> {
    serde_json::to_string(value).map_err(|e| SynthError::invalid("meta", e.to_string()))
}

pub(crate) fn meta_to_map(meta: &RunMeta) -> Result<BTreeMap<String, String>> {
    let mut m = BTreeMap::new();
    m.insert("run_name".into(), meta.run_name.clone());
    m.insert("run_kind".into(), meta.run_kind.as_str().into());
    m.insert("scenario_toml".into(), meta.scenario_toml.clone());
    m.insert("koala_version".into(), meta.koala_version.clone());
    m.insert("seed".into(), meta.seed.to_string());
    m.insert("fps".into(), meta.fps.to_string());
    m.insert("mocap_rate_hz".into(), meta.mocap_rate_hz.to_string());
    m.insert("image_format".into(), to_json(&meta.image_format)?);
    m.insert("calibration".into(), to_json(&meta.calibration)?);
    Ok(m)
}

fn meta_from_map(path: &Path, m: &BTreeMap<String, String>) -> Result<RunMeta> {
    let get = |key: &str| {
        m.get(key).ok_or_else(|| {
            SynthError::dataset(
                path,
                format!("metadata `{}`: key `{key}` missing", super::MCAP_METADATA_NAME),
            )
        })
    };
    let bad = |key: &str, e: &dyn std::fmt::Display| {
        SynthError::dataset(path, format!("metadata `{}`: key `{key}`: {e}", super::MCAP_METADATA_NAME))
    };
    let run_kind_s = get("run_kind")?;
    let meta = RunMeta {
        run_name: get("run_name")?.clone(),
        run_kind: RunKind::parse(run_kind_s)
            .ok_or_else(|| bad("run_kind", &format!("unknown kind `{run_kind_s}`")))?,
        scenario_toml: get("scenario_toml")?.clone(),
        koala_version: get("koala_version")?.clone(),
        seed: get("seed")?.parse().map_err(|e| bad("seed", &e))?,
        fps: get("fps")?.parse().map_err(|e| bad("fps", &e))?,
        mocap_rate_hz: get("mocap_rate_hz")?.parse().map_err(|e| bad("mocap_rate_hz", &e))?,
        image_format: serde_json::from_str(get("image_format")?).map_err(|e| bad("image_format", &e))?,
        calibration: serde_json::from_str::<Calibration>(get("calibration")?)
            .map_err(|e| bad("calibration", &e))?,
    };
    meta.validate().map_err(|e| bad("value", &e))?;
    Ok(meta)
}

/// The camera matrices both MCAP formats store for `c` (its images are already undistorted):
/// K = `[fx 0 cx; 0 fy cy; 0 0 1]`, R = identity, P = `[K | 0]`.
pub(crate) fn pinhole_matrices(c: &Calibration) -> ([f64; 9], [f64; 9], [f64; 12]) {
    (
        [c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        [c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
}

fn calibration_message(c: &Calibration, ns: u64) -> CameraCalibration {
    let (k, r, p) = pinhole_matrices(c);
    CameraCalibration {
        timestamp: Some(Timestamp::from_ns(ns)),
        frame_id: CAMERA_FRAME_ID.into(),
        width: c.width_px,
        height: c.height_px,
        distortion_model: "plumb_bob".into(),
        d: c.distortion.to_vec(),
        k: k.to_vec(),
        r: r.to_vec(),
        p: p.to_vec(),
    }
}
