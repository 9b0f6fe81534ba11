//! The folder layout's streaming reader: `frames.csv`, `poses.csv`, the mocap files and the
//! metadata parsed with every field checked, the images read as the frames are asked for.

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

use super::super::codec::{self, IdTable};
use super::super::proto::quaternion_yaw;
use super::super::{EncodedImage, FramePoses, FrameRecord, ImageFormat, MocapRecord, RunKind, RunMeta};
use super::{FRAMES_HEADER, MOCAP_HEADER, POSES_HEADER, label_stem};
use crate::camera::Calibration;
use crate::error::{Result, SynthError};

// ---------------------------------------------------------------------------------------------
// Reader

struct FrameRow {
    index: u64,
    t_s: f64,
    file: String,
}

/// Reads a small text file that may be absent.
fn read_optional(path: &Path) -> Result<Option<String>> {
    match std::fs::read_to_string(path) {
        Ok(s) => Ok(Some(s)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(SynthError::io(path, e)),
    }
}

/// Data rows of a CSV with the given header (extra trailing columns are allowed and ignored).
fn csv_rows<'a>(
    root: &'a Path,
    name: &'a str,
    text: &'a str,
    header: &str,
) -> Result<impl Iterator<Item = (usize, Vec<&'a str>)> + 'a> {
    let mut lines = text.lines().enumerate();
    let first = lines.next().map(|(_, l)| l.trim()).unwrap_or("");
    let want: Vec<&str> = header.split(',').collect();
    let got: Vec<&str> = first.split(',').map(str::trim).collect();
    if got.len() < want.len() || got[..want.len()] != want[..] {
        return Err(SynthError::dataset(root, format!("{name}: header `{first}`, expected `{header}`")));
    }
    Ok(lines
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| (n + 1, l.split(',').map(str::trim).collect())))
}

fn parse_num<T: std::str::FromStr>(
    root: &Path,
    name: &str,
    line: usize,
    col: &str,
    s: Option<&&str>,
) -> Result<T>
where
    T::Err: std::fmt::Display,
{
    let s =
        s.ok_or_else(|| SynthError::dataset(root, format!("{name} line {line}: column `{col}` missing")))?;
    s.parse::<T>()
        .map_err(|e| SynthError::dataset(root, format!("{name} line {line}: column `{col}` = `{s}`: {e}")))
}

/// [`parse_num`] for an `f64` that must be finite (times, poses).
fn parse_finite(root: &Path, name: &str, line: usize, col: &str, s: Option<&&str>) -> Result<f64> {
    let v: f64 = parse_num(root, name, line, col, s)?;
    if !v.is_finite() {
        return Err(SynthError::dataset(
            root,
            format!("{name} line {line}: column `{col}` = `{v}` is not finite"),
        ));
    }
    Ok(v)
}

fn parse_frames(root: &Path, text: &str) -> Result<Vec<FrameRow>> {
    let mut rows: Vec<FrameRow> = Vec::new();
    for (line, cols) in csv_rows(root, "frames.csv", text, FRAMES_HEADER)? {
        let index: u64 = parse_num(root, "frames.csv", line, "index", cols.first())?;
        let t_s = parse_finite(root, "frames.csv", line, "t_s", cols.get(1))?;
        let file = cols.get(2).copied().unwrap_or("").to_string();
        let rel = Path::new(&file);
        if file.is_empty() || !rel.components().all(|c| matches!(c, Component::Normal(_))) {
            return Err(SynthError::dataset(
                root,
                format!("frames.csv line {line}: file `{file}` must be a relative path inside the run"),
            ));
        }
        if !t_s.is_finite() {
            return Err(SynthError::dataset(
                root,
                format!("frames.csv line {line}: t_s `{t_s}` is not finite"),
            ));
        }
        if let Some(prev) = rows.last() {
            if index <= prev.index {
                return Err(SynthError::dataset(
                    root,
                    format!(
                        "frames.csv line {line}: index {index} does not follow {} (non-monotonic)",
                        prev.index
                    ),
                ));
            }
            if t_s <= prev.t_s {
                return Err(SynthError::dataset(
                    root,
                    format!("frames.csv line {line}: t_s {t_s} is not after {} (non-monotonic)", prev.t_s),
                ));
            }
        }
        rows.push(FrameRow { index, t_s, file });
    }
    if rows.is_empty() {
        return Err(SynthError::dataset(root, "frames.csv: no frames"));
    }
    Ok(rows)
}

fn parse_poses(
    root: &Path,
    name: &str,
    text: &str,
    frames: &BTreeMap<u64, f64>,
) -> Result<BTreeMap<u64, [f64; 3]>> {
    let mut out = BTreeMap::new();
    for (line, cols) in csv_rows(root, name, text, POSES_HEADER)? {
        let index: u64 = parse_num(root, name, line, "index", cols.first())?;
        let t_s = parse_finite(root, name, line, "t_s", cols.get(1))?;
        let x = parse_finite(root, name, line, "x_m", cols.get(2))?;
        let y = parse_finite(root, name, line, "y_m", cols.get(3))?;
        let yaw = parse_finite(root, name, line, "yaw_rad", cols.get(4))?;
        match frames.get(&index) {
            None => {
                return Err(SynthError::dataset(
                    root,
                    format!("{name} line {line}: index {index} is not in frames.csv"),
                ));
            }
            Some(&ft) if ft != t_s => {
                return Err(SynthError::dataset(
                    root,
                    format!("{name} line {line}: t_s {t_s} differs from frame {index}'s {ft} in frames.csv"),
                ));
            }
            _ => {}
        }
        if out.insert(index, [x, y, yaw]).is_some() {
            return Err(SynthError::dataset(
                root,
                format!("{name} line {line}: second row for frame {index}"),
            ));
        }
    }
    Ok(out)
}

fn parse_mocap_csv(root: &Path, text: &str) -> Result<Vec<MocapRecord>> {
    let name = "mocap.csv";
    let mut out: Vec<MocapRecord> = Vec::new();
    for (line, cols) in csv_rows(root, name, text, MOCAP_HEADER)? {
        let m = MocapRecord {
            t_s: parse_finite(root, name, line, "t_s", cols.first())?,
            x_m: parse_finite(root, name, line, "x_m", cols.get(1))?,
            y_m: parse_finite(root, name, line, "y_m", cols.get(2))?,
            yaw_rad: parse_finite(root, name, line, "yaw_rad", cols.get(3))?,
        };
        check_mocap_order(root, name, line, out.last(), &m)?;
        out.push(m);
    }
    Ok(out)
}

fn check_mocap_order(
    root: &Path,
    name: &str,
    line: usize,
    prev: Option<&MocapRecord>,
    m: &MocapRecord,
) -> Result<()> {
    if !m.t_s.is_finite() || prev.is_some_and(|p| m.t_s <= p.t_s) {
        return Err(SynthError::dataset(root, format!("{name} line {line}: t_s {} is non-monotonic", m.t_s)));
    }
    Ok(())
}

fn parse_mocap_tum(root: &Path, text: &str) -> Result<Vec<MocapRecord>> {
    let name = "mocap_tum.txt";
    let mut out: Vec<MocapRecord> = Vec::new();
    for (n, l) in text.lines().enumerate() {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let line = n + 1;
        let cols: Vec<&str> = l.split_whitespace().collect();
        let v = |i: usize, col: &str| parse_num::<f64>(root, name, line, col, cols.get(i));
        let q = [v(4, "qx")?, v(5, "qy")?, v(6, "qz")?, v(7, "qw")?];
        let m =
            MocapRecord { t_s: v(0, "t")?, x_m: v(1, "tx")?, y_m: v(2, "ty")?, yaw_rad: quaternion_yaw(q) };
        check_mocap_order(root, name, line, out.last(), &m)?;
        out.push(m);
    }
    Ok(out)
}

fn format_of(root: &Path, file: &str) -> Result<ImageFormat> {
    let ext = Path::new(file).extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("png") => Ok(ImageFormat::Png),
        Some("jpg" | "jpeg") => Ok(ImageFormat::Jpeg { quality: 0 }),
        Some("rgb") => Ok(ImageFormat::Raw),
        _ => Err(SynthError::dataset(root, format!("frames.csv: `{file}` is not .png, .jpg/.jpeg or .rgb"))),
    }
}

fn same_kind(a: ImageFormat, b: ImageFormat) -> bool {
    std::mem::discriminant(&a) == std::mem::discriminant(&b)
}

/// An opened koala (or foreign) run folder.
pub(crate) struct FolderRunReader {
    root: PathBuf,
    meta: RunMeta,
    rows: Vec<FrameRow>,
    exact: Option<BTreeMap<u64, [f64; 3]>>,
    recorded: Option<BTreeMap<u64, [f64; 3]>>,
    mocap: Vec<MocapRecord>,
    poses: Vec<FramePoses>,
}

impl FolderRunReader {
    pub fn open(root: &Path) -> Result<Self> {
        let calib_path = root.join("calibration.json");
        let calib_text = std::fs::read_to_string(&calib_path)
            .map_err(|e| SynthError::dataset(root, format!("calibration.json (required): {e}")))?;
        let calibration: Calibration = serde_json::from_str(&calib_text)
            .map_err(|e| SynthError::dataset(root, format!("calibration.json: {e}")))?;
        super::super::validate_calibration(&calibration, "calibration")
            .map_err(|e| SynthError::dataset(root, format!("calibration.json: {e}")))?;
        let frames_text = std::fs::read_to_string(root.join("frames.csv"))
            .map_err(|e| SynthError::dataset(root, format!("frames.csv (required): {e}")))?;
        let rows = parse_frames(root, &frames_text)?;
        let format = format_of(root, &rows[0].file)?;
        for r in &rows {
            if !same_kind(format_of(root, &r.file)?, format) {
                return Err(SynthError::dataset(
                    root,
                    format!("frames.csv: `{}` mixes image formats", r.file),
                ));
            }
        }
        let times: BTreeMap<u64, f64> = rows.iter().map(|r| (r.index, r.t_s)).collect();
        let exact = read_optional(&root.join("exact.csv"))?
            .map(|t| parse_poses(root, "exact.csv", &t, &times))
            .transpose()?;
        let recorded = read_optional(&root.join("poses.csv"))?
            .map(|t| parse_poses(root, "poses.csv", &t, &times))
            .transpose()?;
        if let Some(exact) = &exact
            && let Some(r) = rows.iter().find(|r| !exact.contains_key(&r.index))
        {
            return Err(SynthError::dataset(root, format!("exact.csv: frame {} has no pose", r.index)));
        }
        let mocap = match read_optional(&root.join("mocap.csv"))? {
            Some(t) => parse_mocap_csv(root, &t)?,
            None => match read_optional(&root.join("mocap_tum.txt"))? {
                Some(t) => parse_mocap_tum(root, &t)?,
                None => Vec::new(),
            },
        };
        let meta = match read_optional(&root.join("meta.json"))? {
            Some(text) => {
                let meta: RunMeta = serde_json::from_str(&text)
                    .map_err(|e| SynthError::dataset(root, format!("meta.json: {e}")))?;
                meta.validate().map_err(|e| SynthError::dataset(root, format!("meta.json: {e}")))?;
                if meta.calibration != calibration {
                    return Err(SynthError::dataset(
                        root,
                        "meta.json: calibration differs from calibration.json",
                    ));
                }
                if !same_kind(meta.image_format, format) {
                    return Err(SynthError::dataset(
                        root,
                        format!(
                            "meta.json: image_format {:?} but frames are .{}",
                            meta.image_format,
                            format.extension()
                        ),
                    ));
                }
                meta
            }
            None => {
                let span = rows[rows.len() - 1].t_s - rows[0].t_s;
                let rate = crate::dataset::estimated_rate_hz;
                let mocap_rate_hz = match (mocap.first(), mocap.last()) {
                    (Some(a), Some(b)) if mocap.len() > 1 => rate(mocap.len(), b.t_s - a.t_s),
                    _ => 0.0,
                };
                RunMeta {
                    run_name: root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                    run_kind: RunKind::Imported,
                    scenario_toml: read_optional(&root.join("scenario.toml"))?.unwrap_or_default(),
                    koala_version: String::new(),
                    seed: 0,
                    fps: rate(rows.len(), span),
                    mocap_rate_hz,
                    image_format: format,
                    calibration,
                }
            }
        };
        let poses = rows
            .iter()
            .map(|row| {
                let recorded = recorded.as_ref().and_then(|m| m.get(&row.index).copied());
                FramePoses {
                    index: row.index,
                    t_s: row.t_s,
                    // exact.csv covers every frame (checked above).
                    world_from_camera_exact: match &exact {
                        Some(m) => m.get(&row.index).copied().unwrap_or([f64::NAN; 3]),
                        None => recorded.unwrap_or([f64::NAN; 3]),
                    },
                    world_from_camera_recorded: recorded,
                }
            })
            .collect();
        Ok(Self { root: root.to_path_buf(), meta, rows, exact, recorded, mocap, poses })
    }

    pub fn poses(&self) -> &[FramePoses] {
        &self.poses
    }

    pub fn meta(&self) -> &RunMeta {
        &self.meta
    }

    pub fn mocap(&self) -> &[MocapRecord] {
        &self.mocap
    }

    pub fn frame_count(&self) -> usize {
        self.rows.len()
    }

    pub fn frames(&self) -> impl Iterator<Item = Result<FrameRecord>> + Send + '_ {
        self.rows.iter().map(move |row| self.read_frame(row))
    }

    fn read_frame(&self, row: &FrameRow) -> Result<FrameRecord> {
        let root = &self.root;
        let c = &self.meta.calibration;
        let (w, h) = (c.width_px, c.height_px);
        let err =
            |what: String| SynthError::dataset(root, format!("frame {} (`{}`): {what}", row.index, row.file));
        let data = std::fs::read(root.join(&row.file)).map_err(|e| err(e.to_string()))?;
        let mut image = EncodedImage { format: self.meta.image_format, width: w, height: h, data };
        let (iw, ih) = codec::encoded_dimensions(&image).map_err(|e| err(e.to_string()))?;
        if (iw, ih) != (w, h) {
            return Err(err(format!("image is {iw}x{ih}, calibration.json says {w}x{h}")));
        }
        image.width = iw;
        image.height = ih;
        let recorded = self.recorded.as_ref().and_then(|m| m.get(&row.index).copied());
        let exact = match &self.exact {
            Some(m) => m.get(&row.index).copied().ok_or_else(|| err("no row in exact.csv".into()))?,
            None => recorded.unwrap_or([f64::NAN; 3]),
        };
        let stem = label_stem(row.index);
        let class_path = root.join("labels/class").join(format!("{stem}.png"));
        let class_mask = match std::fs::read(&class_path) {
            Ok(png) => {
                Some(codec::decode_class_mask(&png, w, h).map_err(|e| err(format!("labels/class: {e}")))?)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(SynthError::io(class_path, e)),
        };
        let id_png_path = root.join("labels/id").join(format!("{stem}.png"));
        let id_mask = match std::fs::read(&id_png_path) {
            Ok(png) => {
                let table_path = root.join("labels/id").join(format!("{stem}.json"));
                let table =
                    std::fs::read(&table_path).map_err(|e| err(format!("labels/id/{stem}.json: {e}")))?;
                let table: IdTable =
                    serde_json::from_slice(&table).map_err(|e| err(format!("labels/id/{stem}.json: {e}")))?;
                if table.index != row.index {
                    return Err(err(format!("labels/id/{stem}.json is for frame {}", table.index)));
                }
                Some(codec::decode_id_mask(&png, &table, w, h).map_err(|e| err(format!("labels/id: {e}")))?)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(SynthError::io(id_png_path, e)),
        };
        Ok(FrameRecord {
            index: row.index,
            t_s: row.t_s,
            image,
            world_from_camera_exact: exact,
            world_from_camera_recorded: recorded,
            class_mask,
            id_mask,
        })
    }
}
