//! Interface-core benchmarks (filled in with the semantic update pipeline).
fn main() {}
