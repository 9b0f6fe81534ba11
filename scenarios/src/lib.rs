//! koala-scenarios: scenario files, the built-in registry, and the runner.
#![deny(missing_docs)]
