//! Latency benchmarks of the dcm stack (being written).
