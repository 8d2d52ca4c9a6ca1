//! `cargo bench`: the latency benchmarks (see crates/dcm-bench).
fn main() {}
