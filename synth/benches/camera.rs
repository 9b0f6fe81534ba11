//! Camera throughput bench (filled in by the camera owner).
fn main() {}
