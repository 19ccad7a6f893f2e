//! Flow benchmarks (placeholder until the pairs are wired in).
fn main() {}
