//! Simulated motion capture.
//!
//! CONTRACT placeholder: the trajectory owner replaces this file.
