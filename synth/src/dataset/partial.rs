//! Temporary names of the datasets being written: each writer has its own
//! `.NAME.<pid>.<random>.partial` beside the final name, created exclusively, and renamed into
//! place when the run is complete.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{Result, SynthError};

/// The legacy temporary sibling of a dataset, `DIR/.NAME.partial` (koala before per-writer
/// temporaries, and a hand-made leftover): removed when a new writer of `path` starts.
pub fn partial_path(path: &Path) -> Result<PathBuf> {
    let (_, name) = split_dataset_path(path)?;
    let mut partial = std::ffi::OsString::from(".");
    partial.push(name);
    partial.push(".partial");
    Ok(path.with_file_name(partial))
}

/// Writes `data` to a new file at `path` and flushes it to the disk before returning, so that
/// a rename of its folder or of the file itself can never expose it empty after a crash.
pub fn write_synced(path: &Path, data: &[u8]) -> Result<()> {
    use std::io::Write;
    let mut file = File::create(path).map_err(|e| SynthError::io(path, e))?;
    file.write_all(data).map_err(|e| SynthError::io(path, e))?;
    file.sync_all().map_err(|e| SynthError::io(path, e))
}

/// Flushes the directory entry of `path` (after a rename into its folder) to the disk: the
/// rename itself then survives a crash. Best effort: a platform or filesystem that cannot
/// sync a directory is not an error.
pub fn sync_parent_dir(path: &Path) {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if let Ok(dir) = File::open(parent) {
        let _ = dir.sync_all();
    }
}

/// The folder and file name of a dataset path.
fn split_dataset_path(path: &Path) -> Result<(PathBuf, &std::ffi::OsStr)> {
    let name = path.file_name().ok_or_else(|| {
        SynthError::invalid("dataset.path", format!("`{}` has no file name", path.display()))
    })?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((parent, name))
}

/// A temporary file beside `path` for this writer alone, created exclusively:
/// `DIR/.NAME.<pid>.<random>.partial`. Two writers of the same output (two `koala synth` on
/// one `--out`) therefore never write into one file; the last rename wins, and both give the
/// same bytes. Before it is created, the temporaries of processes that no longer run and the
/// legacy `.NAME.partial` are removed.
pub(crate) fn create_partial_file(path: &Path) -> Result<(PathBuf, File)> {
    let (parent, name) = split_dataset_path(path)?;
    remove_stale_partials(path, &parent, name)?;
    let prefix = partial_prefix(name);
    let mut builder = partial_builder(&prefix);
    if let Some(mode) = output_file_permissions() {
        builder.permissions(mode);
    }
    let file = builder.tempfile_in(&parent).map_err(|e| SynthError::io(&parent, e))?;
    let (file, partial) = file.keep().map_err(|e| SynthError::io(&parent, e.error))?;
    Ok((partial, file))
}

/// [`create_partial_file`] for a folder dataset: a temporary directory.
pub(crate) fn create_partial_dir(path: &Path) -> Result<PathBuf> {
    Ok(create_partial_tempdir(path)?.keep())
}

/// [`create_partial_dir`] as a [`tempfile::TempDir`], removed when dropped (an error on the
/// way leaves nothing behind) unless renamed into place and kept; for any folder output, such
/// as a training export. The temporaries of writers that no longer run are removed first, as
/// for datasets, so a killed writer's folder does not stay forever.
pub fn create_partial_tempdir(path: &Path) -> Result<tempfile::TempDir> {
    let (parent, name) = split_dataset_path(path)?;
    remove_stale_partials(path, &parent, name)?;
    let prefix = partial_prefix(name);
    partial_builder(&prefix).tempdir_in(&parent).map_err(|e| SynthError::io(&parent, e))
}

/// The mode of a new output file made through `tempfile`: read-write for everyone less the
/// umask, as `File::create` gives. `tempfile`'s own default, 0600, would hide a finished
/// dataset or report from the owner's group and from other users.
pub fn output_file_permissions() -> Option<std::fs::Permissions> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        Some(std::fs::Permissions::from_mode(0o666))
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// `.NAME.<pid>.`
fn partial_prefix(name: &std::ffi::OsStr) -> std::ffi::OsString {
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(name);
    prefix.push(format!(".{}.", std::process::id()));
    prefix
}

fn partial_builder(prefix: &std::ffi::OsStr) -> tempfile::Builder<'_, 'static> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(prefix).suffix(PARTIAL_SUFFIX).rand_bytes(PARTIAL_RANDOM_CHARS);
    builder
}

/// Suffix of every temporary dataset name.
const PARTIAL_SUFFIX: &str = ".partial";
/// Random characters in a temporary dataset name.
const PARTIAL_RANDOM_CHARS: usize = 6;

/// Removes the legacy `.NAME.partial` and every `.NAME.<pid>.<random>.partial` whose process
/// no longer runs (Linux: no `/proc/<pid>`; elsewhere only the legacy name is removed).
fn remove_stale_partials(path: &Path, parent: &Path, name: &std::ffi::OsStr) -> Result<()> {
    remove_any(&partial_path(path)?)?;
    let Some(name) = name.to_str() else { return Ok(()) };
    if !Path::new("/proc/self").exists() {
        return Ok(());
    }
    let Ok(entries) = std::fs::read_dir(parent) else { return Ok(()) };
    let prefix = format!(".{name}.");
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(rest) = file_name.to_str().and_then(|f| f.strip_prefix(&prefix)) else { continue };
        let Some(rest) = rest.strip_suffix(PARTIAL_SUFFIX) else { continue };
        let Some((pid, random)) = rest.split_once('.') else { continue };
        if random.len() != PARTIAL_RANDOM_CHARS || pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit())
        {
            continue;
        }
        if !Path::new("/proc").join(pid).exists() {
            remove_any(&entry.path())?;
        }
    }
    Ok(())
}

/// Removes a file or a directory tree; a missing one is fine.
fn remove_any(path: &Path) -> Result<()> {
    let result = match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => std::fs::remove_dir_all(path),
        Ok(_) => std::fs::remove_file(path),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => Err(e),
    };
    match result {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(SynthError::io(path, e)),
        _ => Ok(()),
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::tests::{frames, meta, mocap};
    use super::super::{DatasetFormat, DatasetReader, DatasetWriter, ImageFormat};
    use super::*;

    #[cfg(unix)]
    #[test]
    fn a_finished_dataset_has_the_mode_file_create_gives() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        File::create(&plain).unwrap();
        let path = dir.path().join("run.mcap");
        let mut w =
            DatasetWriter::create(&path, DatasetFormat::Mcap, &meta(ImageFormat::Png), &mocap(4)).unwrap();
        w.write_frames(&frames(ImageFormat::Png, 1, false)).unwrap();
        w.finish().unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&path), mode(&plain), "umask-respecting, not tempfile's 0600");
    }

    /// The temporaries of `path` in its folder (`.NAME.….partial`).
    pub(in crate::dataset) fn partials(path: &Path) -> Vec<PathBuf> {
        let name = path.file_name().unwrap().to_str().unwrap();
        let mut found: Vec<PathBuf> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let f = p.file_name().unwrap().to_str().unwrap();
                f.starts_with(&format!(".{name}.")) && f.ends_with(".partial")
            })
            .collect();
        found.sort();
        found
    }

    #[test]
    fn two_writers_of_one_output_never_share_a_temporary() {
        // Two `koala synth` on one --out used to write one `.NAME.partial` and leave a corrupt
        // file; each writer now has its own, and the finished file is whole.
        let dir = tempfile::tempdir().unwrap();
        let fr = frames(ImageFormat::Png, 4, true);
        let path = dir.path().join("run.mcap");
        let mut a =
            DatasetWriter::create(&path, DatasetFormat::Mcap, &meta(ImageFormat::Png), &mocap(10)).unwrap();
        let mut b =
            DatasetWriter::create(&path, DatasetFormat::Mcap, &meta(ImageFormat::Png), &mocap(10)).unwrap();
        assert_eq!(partials(&path).len(), 2);
        a.write_frames(&fr[..2]).unwrap();
        b.write_frames(&fr).unwrap();
        a.write_frames(&fr[2..]).unwrap();
        a.finish().unwrap();
        let first = std::fs::read(&path).unwrap();
        b.finish().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), first, "both writers wrote the same run");
        let r = DatasetReader::open(&path).unwrap();
        assert_eq!(r.frames().count(), 4);
        assert!(partials(&path).is_empty());
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let legacy = dir.path().join(".run.mcap.partial");
        // No process has this pid (above Linux's pid_max of 2²²).
        let dead = dir.path().join(".run.mcap.4999999999.abcdef.partial");
        let alive = dir.path().join(format!(".run.mcap.{}.ghijkl.partial", std::process::id()));
        let other = dir.path().join(".other.mcap.4999999999.abcdef.partial");
        for p in [&legacy, &dead, &alive, &other] {
            std::fs::write(p, b"half a file").unwrap();
        }
        let w =
            DatasetWriter::create(&path, DatasetFormat::Mcap, &meta(ImageFormat::Png), &mocap(2)).unwrap();
        assert!(!legacy.exists());
        assert_eq!(dead.exists(), !Path::new("/proc/self").exists());
        assert!(alive.exists(), "a running writer's temporary is kept");
        assert!(other.exists(), "another run's temporary is kept");
        drop(w);
    }
}
