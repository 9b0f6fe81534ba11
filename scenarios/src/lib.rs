//! koala-scenarios: scenario files, the built-in registry, and the runner that joins the
//! simulator and the localizer.
//!
//! A [`Scenario`] is one TOML file: floor recipe, camera, motion capture, runs and seeds.
//! [`load`] reads a built-in by name or a file by path, resolves derived values and validates
//! every field, naming the file and the field on error. [`synth::synthesize`] writes the
//! scenario's datasets.
//!
//! ```
//! let scenario = koala_scenarios::load("ci-small").unwrap();
//! let runs = scenario.runs().unwrap();
//! assert!(runs.iter().any(|r| r.name == "map"));
//! // The resolved TOML loads back to the same scenario.
//! let again = koala_scenarios::Scenario::from_toml_str(&scenario.to_toml().unwrap(), "x.toml".as_ref()).unwrap();
//! assert_eq!(scenario, again);
//! ```
#![deny(missing_docs)]

pub mod bench;
pub mod chart;
mod error;
pub mod from_floor;
pub mod knn_bench;
pub mod localization;
pub mod map_compare;
pub mod models;
pub mod npy;
pub mod outputs;
pub mod plot;
mod predictions;
mod registry;
mod render_pool;
mod scenario;
pub mod still;
pub mod sweep;
pub mod synth;
pub mod training;

pub use error::{Result, ScenarioError};
pub use registry::{BUILTINS, Builtin, builtin, load};
pub use scenario::{
    DatasetOptions, EvaluationRun, ImageKind, MAX_SEED, MappingGroup, RunPath, RunPlan, Scenario,
};
