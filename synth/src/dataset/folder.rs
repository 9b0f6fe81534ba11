//! The folder layout: writer and streaming reader (layout documented in FORMAT.md).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use super::codec::{self, IdTable};
use super::proto::{quaternion_yaw, yaw_quaternion};
use super::{
    EncodedImage, EncodedLabels, FramePoses, FrameRecord, ImageFormat, MocapRecord, RunKind, RunMeta,
};
use crate::camera::Calibration;
use crate::error::{Result, SynthError};

/// Header of `frames.csv`.
const FRAMES_HEADER: &str = "index,t_s,file";
/// Header of `poses.csv` and `exact.csv`.
const POSES_HEADER: &str = "index,t_s,x_m,y_m,yaw_rad";
/// Header of `mocap.csv`.
const MOCAP_HEADER: &str = "t_s,x_m,y_m,yaw_rad";
/// Header comment of the TUM files.
const TUM_HEADER: &str = "# t tx ty tz qx qy qz qw";

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |e| SynthError::io(path, e)
}

fn write_file(path: &Path, data: &[u8]) -> Result<()> {
    std::fs::write(path, data).map_err(io(path))
}

fn tum_line(out: &mut String, t_s: f64, p: [f64; 3]) {
    let [qx, qy, qz, qw] = yaw_quaternion(p[2]);
    let _ = writeln!(out, "{t_s} {} {} 0 {qx} {qy} {qz} {qw}", p[0], p[1]);
}

fn label_stem(index: u64) -> String {
    format!("{index:06}")
}

/// Writes one run into its own `.RUN.<pid>.<random>.partial/`, renamed to RUN on
/// [`FolderRunWriter::finish`].
pub(crate) struct FolderRunWriter {
    partial: PathBuf,
    final_path: PathBuf,
    meta: RunMeta,
    mocap: Vec<MocapRecord>,
    frames_csv: String,
    exact_csv: String,
    exact_tum: String,
    poses_csv: String,
    poses_tum: String,
    any_recorded: bool,
    finished: bool,
}

impl FolderRunWriter {
    pub fn create(path: &Path, meta: &RunMeta, mocap: &[MocapRecord]) -> Result<Self> {
        let partial = super::create_partial_dir(path)?;
        std::fs::create_dir_all(partial.join("frames")).map_err(io(&partial))?;
        Ok(Self {
            partial,
            final_path: path.to_path_buf(),
            meta: meta.clone(),
            mocap: mocap.to_vec(),
            frames_csv: format!("{FRAMES_HEADER}\n"),
            exact_csv: format!("{POSES_HEADER}\n"),
            exact_tum: format!("{TUM_HEADER}\n"),
            poses_csv: format!("{POSES_HEADER}\n"),
            poses_tum: format!("{TUM_HEADER}\n"),
            any_recorded: false,
            finished: false,
        })
    }

    pub fn write_frame(&mut self, frame: &FrameRecord, labels: EncodedLabels) -> Result<()> {
        let stem = label_stem(frame.index);
        let file = format!("frames/{stem}.{}", frame.image.format.extension());
        write_file(&self.partial.join(&file), &frame.image.data)?;
        let (i, t) = (frame.index, frame.t_s);
        let _ = writeln!(self.frames_csv, "{i},{t},{file}");
        let [x, y, yaw] = frame.world_from_camera_exact;
        let _ = writeln!(self.exact_csv, "{i},{t},{x},{y},{yaw}");
        tum_line(&mut self.exact_tum, t, frame.world_from_camera_exact);
        if let Some(p) = frame.world_from_camera_recorded {
            let [x, y, yaw] = p;
            let _ = writeln!(self.poses_csv, "{i},{t},{x},{y},{yaw}");
            tum_line(&mut self.poses_tum, t, p);
            self.any_recorded = true;
        }
        if let Some(png) = labels.class_png {
            let dir = self.partial.join("labels/class");
            std::fs::create_dir_all(&dir).map_err(io(&dir))?;
            write_file(&dir.join(format!("{stem}.png")), &png)?;
        }
        if let Some((png, table)) = labels.id {
            let dir = self.partial.join("labels/id");
            std::fs::create_dir_all(&dir).map_err(io(&dir))?;
            write_file(&dir.join(format!("{stem}.png")), &png)?;
            let json =
                serde_json::to_vec(&table).map_err(|e| SynthError::invalid("id_table", e.to_string()))?;
            write_file(&dir.join(format!("{stem}.json")), &json)?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<PathBuf> {
        let p = self.partial.clone();
        write_file(&p.join("meta.json"), pretty(&self.meta)?.as_bytes())?;
        write_file(&p.join("calibration.json"), pretty(&self.meta.calibration)?.as_bytes())?;
        write_file(&p.join("scenario.toml"), self.meta.scenario_toml.as_bytes())?;
        write_file(&p.join("frames.csv"), self.frames_csv.as_bytes())?;
        write_file(&p.join("exact.csv"), self.exact_csv.as_bytes())?;
        write_file(&p.join("exact_tum.txt"), self.exact_tum.as_bytes())?;
        if self.any_recorded {
            write_file(&p.join("poses.csv"), self.poses_csv.as_bytes())?;
            write_file(&p.join("poses_tum.txt"), self.poses_tum.as_bytes())?;
        }
        if !self.mocap.is_empty() {
            let mut csv = format!("{MOCAP_HEADER}\n");
            let mut tum = format!("{TUM_HEADER}\n");
            for m in &self.mocap {
                let _ = writeln!(csv, "{},{},{},{}", m.t_s, m.x_m, m.y_m, m.yaw_rad);
                tum_line(&mut tum, m.t_s, [m.x_m, m.y_m, m.yaw_rad]);
            }
            write_file(&p.join("mocap.csv"), csv.as_bytes())?;
            write_file(&p.join("mocap_tum.txt"), tum.as_bytes())?;
        }
        std::fs::rename(&p, &self.final_path).map_err(io(&self.final_path))?;
        self.finished = true;
        Ok(self.final_path.clone())
    }
}

impl Drop for FolderRunWriter {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_dir_all(&self.partial);
        }
    }
}

fn pretty<T: serde::Serialize>(value: &T) -> Result<String> {
    let mut s =
        serde_json::to_string_pretty(value).map_err(|e| SynthError::invalid("meta", e.to_string()))?;
    s.push('\n');
    Ok(s)
}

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
        super::validate_calibration(&calibration, "calibration")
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
                let rate =
                    |n: usize, span: f64| if n > 1 && span > 0.0 { (n - 1) as f64 / span } else { 1.0 };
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

#[cfg(test)]
mod tests {
    use super::super::tests::{dataset_reason, frames, meta, mocap, read_everything, write};
    use super::super::{DatasetFormat, DatasetReader, encode_rgb};
    use super::*;

    fn written(dir: &Path) -> PathBuf {
        let path = dir.join("RUN");
        write(
            &path,
            DatasetFormat::Folder,
            &meta(ImageFormat::Png),
            &mocap(20),
            &frames(ImageFormat::Png, 4, true),
        );
        path
    }

    fn edit(path: &Path, f: impl FnOnce(String) -> String) {
        let text = std::fs::read_to_string(path).unwrap();
        std::fs::write(path, f(text)).unwrap();
    }

    #[test]
    fn layout_has_the_documented_files() {
        let dir = tempfile::tempdir().unwrap();
        let run = written(dir.path());
        for f in [
            "meta.json",
            "scenario.toml",
            "calibration.json",
            "frames.csv",
            "frames/000003.png",
            "exact.csv",
            "exact_tum.txt",
            "poses.csv",
            "poses_tum.txt",
            "mocap.csv",
            "mocap_tum.txt",
            "labels/class/000003.png",
            "labels/id/000003.png",
            "labels/id/000003.json",
        ] {
            assert!(run.join(f).is_file(), "{f}");
        }
        let frames_csv = std::fs::read_to_string(run.join("frames.csv")).unwrap();
        assert!(frames_csv.starts_with("index,t_s,file\n3,0.01,frames/000003.png\n"), "{frames_csv}");
        let tum = std::fs::read_to_string(run.join("mocap_tum.txt")).unwrap();
        let line: Vec<f64> = tum.lines().nth(2).unwrap().split(' ').map(|v| v.parse().unwrap()).collect();
        assert_eq!(line.len(), 8);
        assert_eq!(line[0], 0.005);
        assert!((line[6] - (0.5 * (0.5 - 0.7 * 0.005f64)).sin()).abs() < 1e-15);
    }

    #[test]
    fn foreign_data_needs_only_calibration_frames_and_images() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("floor-recording");
        std::fs::create_dir_all(run.join("img")).unwrap();
        let c = meta(ImageFormat::Png).calibration;
        std::fs::write(run.join("calibration.json"), serde_json::to_string(&c).unwrap()).unwrap();
        let mut csv = String::from("index,t_s,file,exposure_ms\n");
        for i in 0..3u64 {
            let img = encode_rgb(
                &vec![i as u8; (c.width_px * c.height_px * 3) as usize],
                c.width_px,
                c.height_px,
                ImageFormat::Jpeg { quality: 90 },
            )
            .unwrap();
            std::fs::write(run.join(format!("img/{i}.jpg")), &img.data).unwrap();
            csv += &format!("{i},{},img/{i}.jpg,1.0\n", 0.5 + i as f64 * 0.02);
        }
        std::fs::write(run.join("frames.csv"), csv).unwrap();
        let r = DatasetReader::open(&run).unwrap();
        let m = r.meta();
        assert_eq!((m.run_kind, m.run_name.as_str()), (RunKind::Imported, "floor-recording"));
        assert_eq!(m.image_format, ImageFormat::Jpeg { quality: 0 });
        assert!((m.fps - 50.0).abs() < 1e-9, "{}", m.fps);
        assert!(r.mocap().unwrap().is_empty());
        let frames: Vec<FrameRecord> = r.frames().collect::<Result<_>>().unwrap();
        assert_eq!(frames.len(), 3);
        assert!(frames[1].world_from_camera_exact[0].is_nan());
        assert_eq!(frames[1].world_from_camera_recorded, None);
        // Recorded poses alone stand in for the exact ones.
        std::fs::write(run.join("poses.csv"), "index,t_s,x_m,y_m,yaw_rad\n1,0.52,3,4,0.5\n").unwrap();
        let r = DatasetReader::open(&run).unwrap();
        let f1 = r.frames().nth(1).unwrap().unwrap();
        assert_eq!(f1.world_from_camera_exact, [3.0, 4.0, 0.5]);
        assert_eq!(f1.world_from_camera_recorded, Some([3.0, 4.0, 0.5]));
    }

    /// `text` with field `col` of line `line` (0: the header) replaced by `value`.
    fn set_field(text: &str, line: usize, col: usize, value: &str) -> String {
        text.lines()
            .enumerate()
            .map(|(i, l)| {
                if i != line {
                    return format!("{l}\n");
                }
                let mut cols: Vec<&str> = l.split(',').collect();
                cols[col] = value;
                format!("{}\n", cols.join(","))
            })
            .collect()
    }

    #[test]
    fn broken_folders_name_the_file_and_field() {
        type Breaker = fn(&Path);
        let cases: [(Breaker, &str); 13] = [
            (|r| std::fs::remove_file(r.join("calibration.json")).unwrap(), "calibration.json (required)"),
            (|r| std::fs::remove_file(r.join("frames.csv")).unwrap(), "frames.csv (required)"),
            (
                |r| edit(&r.join("frames.csv"), |t| t.replacen("index,t_s,file", "idx,t,file", 1)),
                "frames.csv: header",
            ),
            (
                |r| edit(&r.join("frames.csv"), |t| t.replacen("5,0.02", "5,0.001", 1)),
                "frames.csv line 3: t_s 0.0016666666666666666 is not after 0.01",
            ),
            (
                |r| edit(&r.join("exact.csv"), |t| t.lines().take(3).map(|l| format!("{l}\n")).collect()),
                "exact.csv: frame 7 has no pose",
            ),
            (
                |r| edit(&r.join("poses.csv"), |t| t.replacen("\n3,", "\n4,", 1)),
                "poses.csv line 2: index 4 is not in frames.csv",
            ),
            (
                |r| {
                    edit(&r.join("calibration.json"), |t| {
                        t.replacen("\"width_px\": 24", "\"width_px\": 25", 1)
                    })
                },
                "meta.json: calibration differs",
            ),
            (
                |r| std::fs::write(r.join("frames/000005.png"), b"\x89PNG\r\n").unwrap(),
                "frame 5 (`frames/000005.png`)",
            ),
            (
                |r| edit(&r.join("mocap.csv"), |t| t.replacen("\n0.005,", "\n0,", 1)),
                "mocap.csv line 3: t_s 0 is non-monotonic",
            ),
            (
                |r| edit(&r.join("exact.csv"), |t| set_field(&t, 1, 2, "NaN")),
                "exact.csv line 2: column `x_m` = `NaN` is not finite",
            ),
            (
                |r| edit(&r.join("poses.csv"), |t| set_field(&t, 1, 4, "inf")),
                "poses.csv line 2: column `yaw_rad` = `inf` is not finite",
            ),
            (
                |r| edit(&r.join("mocap.csv"), |t| set_field(&t, 2, 1, "-inf")),
                "mocap.csv line 3: column `x_m` = `-inf` is not finite",
            ),
            (
                |r| {
                    edit(&r.join("calibration.json"), |t| {
                        let mut v: serde_json::Value = serde_json::from_str(&t).unwrap();
                        v["height_m"] = serde_json::json!(0.0);
                        v.to_string()
                    })
                },
                "calibration.json: invalid value for `calibration.height_m`: 0 must be finite and > 0",
            ),
        ];
        for (breaker, want) in cases {
            let dir = tempfile::tempdir().unwrap();
            let run = written(dir.path());
            breaker(&run);
            let reason = dataset_reason(read_everything(&run));
            assert!(reason.contains(want), "expected `{want}` in `{reason}`");
        }
    }

    #[test]
    fn image_size_must_match_the_calibration() {
        let dir = tempfile::tempdir().unwrap();
        let run = written(dir.path());
        let img = encode_rgb(&[9; 8 * 8 * 3], 8, 8, ImageFormat::Png).unwrap();
        std::fs::write(run.join("frames/000007.png"), &img.data).unwrap();
        let reason = dataset_reason(read_everything(&run));
        assert!(
            reason.contains("frame 7 (`frames/000007.png`): image is 8x8, calibration.json says 24x16"),
            "{reason}"
        );
    }
}
