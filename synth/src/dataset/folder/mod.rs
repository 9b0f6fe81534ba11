//! The folder layout (documented in FORMAT.md): the writer here, the streaming reader and its
//! CSV parsers in `reader.rs`.

mod reader;
#[cfg(test)]
mod tests;

pub(crate) use reader::FolderRunReader;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::proto::yaw_quaternion;
use super::{EncodedLabels, FrameRecord, MocapRecord, RunMeta};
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

/// Every file of a folder dataset is on the disk before the folder is renamed into place.
fn write_file(path: &Path, data: &[u8]) -> Result<()> {
    super::partial::write_synced(path, data)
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
        super::partial::sync_parent_dir(&self.final_path);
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
