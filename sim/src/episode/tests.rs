#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::generate::{generate, GenerateOptions};
use super::*;

#[test]
fn smoke() {
    let t = std::time::Instant::now();
    let (eps, stats) = generate(&GenerateOptions::new(30, 1)).expect("gen");
    eprintln!("{:?} {:?}", t.elapsed(), stats);
    for e in &eps {
        eprintln!("{:?} {} | {:?} | {}", e.instruction_type, e.instruction, e.relations, e.reference_path_m);
    }
}
