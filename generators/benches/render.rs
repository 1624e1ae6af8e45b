//! Rendering benchmarks (filled in with the ground-plane renderer).
fn main() {}
