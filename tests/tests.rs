//! End-to-end tests of the `koala` binary.
