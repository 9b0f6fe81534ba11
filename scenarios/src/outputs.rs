//! Outputs that must not destroy inputs: `koala map --out`, `localize --out` and `eval --out`
//! are refused when they would overwrite one of the command's inputs or write inside it; and
//! inputs given twice, which would count their frames twice; [`write_atomic`], which every
//! report, predictions file and plot goes through; and [`OutputLock`], which keeps a second
//! `koala synth` or `koala run` out of a folder one is writing.

use std::path::{Path, PathBuf};

use koala_synth::SynthError;

use crate::error::{Result, ScenarioError};

/// Writes bytes to a temporary sibling of its own (`.NAME.<random>.partial`, so two writers
/// never share one), flushes it to the disk, then renames it into place (and flushes the
/// rename); a failed write leaves no temporary behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => {
            std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
            dir.to_path_buf()
        }
        None => PathBuf::from("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".partial");
    if let Some(mode) = koala_synth::dataset::output_file_permissions() {
        builder.permissions(mode);
    }
    let mut tmp = builder.tempfile_in(&dir).map_err(|e| SynthError::io(&dir, e))?;
    tmp.write_all(bytes).map_err(|e| SynthError::io(tmp.path(), e))?;
    tmp.as_file().sync_all().map_err(|e| SynthError::io(tmp.path(), e))?;
    tmp.persist(path).map_err(|e| SynthError::io(path, e.error))?;
    koala_synth::dataset::sync_parent_dir(path);
    Ok(())
}

/// Name of the lock file inside a locked output folder.
pub const LOCK_FILE: &str = ".koala.lock";

/// An advisory lock on an output folder, held for the life of a command (`koala synth --out`,
/// `koala run --out`): a second writer is refused with a message naming the holder (its process
/// id and command line). The lock is the operating system's (`flock` on Unix), so it goes with
/// its process however that ends, `kill -9` included: there is never a stale lock to remove.
/// The file stays (removing it would race with a writer that has it open); it is emptied when
/// the lock is released, so finished folders hold the same bytes whoever wrote them.
#[derive(Debug)]
pub struct OutputLock {
    file: std::fs::File,
    path: PathBuf,
}

impl OutputLock {
    /// Creates `dir` if needed and locks it, or refuses naming the holder.
    pub fn acquire(dir: &Path) -> Result<Self> {
        use std::io::{Read, Seek, Write};
        std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
        let path = dir.join(LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| SynthError::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                let holder =
                    if holder.is_empty() { "another koala process".to_string() } else { holder.to_string() };
                return Err(ScenarioError::Output {
                    path: dir.to_path_buf(),
                    reason: format!(
                        "the folder is being written by {holder} (lock `{}`); wait for it to finish, or choose another --out",
                        path.display()
                    ),
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(SynthError::io(&path, e).into()),
        }
        let command: Vec<String> = std::env::args().collect();
        let holder = format!("process {} (`{}`)\n", std::process::id(), command.join(" "));
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(holder.as_bytes()))
            .and_then(|()| file.flush())
            .map_err(|e| SynthError::io(&path, e))?;
        Ok(Self { file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Empty it while still holding it; closing the file releases the lock.
        let _ = self.file.set_len(0);
    }
}

/// The absolute, symlink-free form of `path` as far as it exists: an existing path is
/// canonicalised; for a new one its nearest existing ancestor is, and the rest appended.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let mut rest = Vec::new();
    let mut cur = path;
    loop {
        match (cur.file_name(), cur.parent()) {
            (Some(name), Some(parent)) => {
                rest.push(name.to_owned());
                let parent = if parent.as_os_str().is_empty() { Path::new(".") } else { parent };
                if let Ok(base) = parent.canonicalize() {
                    return rest.iter().rev().fold(base, |acc, n| acc.join(n));
                }
                cur = parent;
            }
            _ => return path.to_path_buf(),
        }
    }
}

/// Refuses `output` when it is one of `inputs`, or lies inside one (a folder dataset), naming
/// the input and the flag. Paths are compared after resolving `.`, `..` and symlinks.
pub fn check_output(output: &Path, flag: &str, inputs: &[&Path]) -> Result<()> {
    let out = resolved(output);
    for input in inputs {
        let inp = resolved(input);
        let reason = if out == inp {
            format!(
                "{flag} is the input `{}`: writing it would destroy it; choose another {flag}",
                input.display()
            )
        } else if out.starts_with(&inp) {
            format!("{flag} lies inside the input `{}`; choose a path outside it", input.display())
        } else {
            continue;
        };
        return Err(ScenarioError::Output { path: output.to_path_buf(), reason });
    }
    Ok(())
}

/// Refuses a list of inputs (`--dataset`) that names one file or folder twice, however spelled.
pub fn check_distinct(flag: &str, inputs: &[&Path]) -> Result<()> {
    let resolved: Vec<PathBuf> = inputs.iter().map(|p| resolved(p)).collect();
    for (i, a) in resolved.iter().enumerate() {
        if let Some(j) = resolved[..i].iter().position(|b| b == a) {
            return Err(ScenarioError::Output {
                path: inputs[i].to_path_buf(),
                reason: format!(
                    "{flag} names it twice (also as `{}`): its frames would count twice",
                    inputs[j].display()
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn an_atomic_write_has_the_mode_file_create_gives() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let report = dir.path().join("report.json");
        write_atomic(&report, b"{}").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&report), mode(&plain));
    }

    #[test]
    fn a_locked_output_folder_refuses_a_second_writer_naming_the_holder() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let lock = OutputLock::acquire(&out).unwrap();
        let holder = std::fs::read_to_string(lock.path()).unwrap();
        assert!(holder.contains(&format!("process {}", std::process::id())), "{holder}");
        // A second open file description conflicts even within one process.
        let err = OutputLock::acquire(&out).unwrap_err().to_string();
        assert!(err.contains(&format!("process {}", std::process::id())), "{err}");
        assert!(err.contains(LOCK_FILE) && err.contains("--out"), "{err}");
        drop(lock);
        // Released and emptied: the next writer gets it, and a finished folder holds no trace.
        assert_eq!(std::fs::read(out.join(LOCK_FILE)).unwrap(), b"");
        let again = OutputLock::acquire(&out).unwrap();
        drop(again);
        assert_eq!(std::fs::read(out.join(LOCK_FILE)).unwrap(), b"");
    }

    #[test]
    fn outputs_equal_to_or_inside_an_input_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mcap = dir.path().join("e.mcap");
        std::fs::write(&mcap, b"dataset").unwrap();
        let folder = dir.path().join("run");
        std::fs::create_dir(&folder).unwrap();
        let err = check_output(&mcap, "--out", &[&mcap]).unwrap_err().to_string();
        assert!(err.contains("--out is the input") && err.contains("e.mcap"), "{err}");
        // Spelled another way: through `..` and `.`.
        let other = dir.path().join("run/../e.mcap");
        assert!(check_output(&other, "--out", &[&mcap]).is_err());
        let dotted = dir.path().join(".").join("e.mcap");
        assert!(check_output(&dotted, "--out", &[&mcap]).is_err());
        // Inside a folder dataset, even where nothing exists yet.
        let inside = folder.join("new/predictions.csv");
        assert!(check_output(&inside, "--out", &[&folder]).unwrap_err().to_string().contains("inside"));
        // Beside the inputs is fine, and so is a new file.
        check_output(&dir.path().join("p.csv"), "--out", &[&mcap, &folder]).unwrap();
        check_output(&dir.path().join("e.mcap.csv"), "--out", &[&mcap]).unwrap();
        assert_eq!(std::fs::read(&mcap).unwrap(), b"dataset");
    }

    #[test]
    fn an_input_named_twice_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
        std::fs::write(&a, b"a").unwrap();
        std::fs::write(&b, b"b").unwrap();
        check_distinct("--dataset", &[&a, &b]).unwrap();
        let again = dir.path().join(".").join("a.mcap");
        let err = check_distinct("--dataset", &[&a, &b, &again]).unwrap_err().to_string();
        assert!(err.contains("twice") && err.contains("a.mcap"), "{err}");
    }
}
