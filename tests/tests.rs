//! End-to-end tests of the `koala` binary: one test binary, one module per area.

mod bench;
mod chart;
mod from_floor;
mod golden;
mod localize;
mod properties;
mod render;
mod ros2;
mod scenario;
mod sweep;
mod synth;
mod train;
mod util;
mod vote;
