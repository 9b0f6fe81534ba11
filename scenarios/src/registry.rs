//! The built-in scenarios, and loading a scenario by name or path.

use std::path::{Path, PathBuf};

use crate::error::{Result, ScenarioError};
use crate::scenario::Scenario;

/// A built-in scenario: its name, one line on it, and its TOML.
#[derive(Clone, Copy, Debug)]
pub struct Builtin {
    /// Name, as given to `--scenario`.
    pub name: &'static str,
    /// The TOML source.
    pub toml: &'static str,
}

/// Every built-in scenario, smallest first.
pub const BUILTINS: &[Builtin] = &[
    Builtin { name: "ci-small", toml: include_str!("../builtin/ci-small.toml") },
    Builtin { name: "paper-4m2", toml: include_str!("../builtin/paper-4m2.toml") },
    Builtin { name: "paper-36m2", toml: include_str!("../builtin/paper-36m2.toml") },
    Builtin { name: "paper-144m2", toml: include_str!("../builtin/paper-144m2.toml") },
    Builtin { name: "hall-10000m2", toml: include_str!("../builtin/hall-10000m2.toml") },
    Builtin { name: "train-small", toml: include_str!("../builtin/train-small.toml") },
];

/// The built-in scenario with this name.
pub fn builtin(name: &str) -> Option<&'static Builtin> {
    BUILTINS.iter().find(|b| b.name == name)
}

/// Loads a built-in scenario by name, or else a scenario file by path.
pub fn load(name_or_path: &str) -> Result<Scenario> {
    if let Some(b) = builtin(name_or_path) {
        return Scenario::from_toml_str(b.toml, &PathBuf::from(format!("builtin:{}", b.name)));
    }
    let path = Path::new(name_or_path);
    if !path.exists() {
        return Err(ScenarioError::Unknown {
            name: name_or_path.to_owned(),
            known: BUILTINS.iter().map(|b| b.name).collect::<Vec<_>>().join(", "),
        });
    }
    let bytes =
        std::fs::read(path).map_err(|source| ScenarioError::Read { path: path.to_path_buf(), source })?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        ScenarioError::Parse {
            path: path.to_path_buf(),
            message: format!(
                "not a scenario: the file is not UTF-8 text (first invalid byte at offset {at}, line {line}); \
                 a scenario is a TOML file (see `koala scenario show ci-small`)"
            ),
        }
    })?;
    Scenario::from_toml_str(&text, path)
}
