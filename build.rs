//! No build step. The script exists so that `[build-dependencies]` can name `syn` with the
//! features pyo3's macros turn on (`extra-traits`, `visit-mut`; python/). Host dependencies
//! (build scripts and proc-macros) are unified among themselves, so `cargo run`, `cargo test
//! --workspace` and the Python package's build (`cargo build -p koala-python`, by maturin)
//! resolve every derive macro with one feature set and share one build of every crate, instead
//! of the first two compiling the workspace twice.
fn main() {}
