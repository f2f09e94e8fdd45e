//! Parse + validate of typical model responses (target: ≤ 10 µs median).

use criterion::{criterion_group, criterion_main, Criterion};
use fly0_proto::{parse_grounding, ImageSize};
use std::hint::black_box;

const PLAIN: &str = r#"{"point": [448, 512], "box": [400, 470, 500, 560], "relation": "front", "confidence": 0.82}"#;
const FENCED: &str = "```json\n{\n  \"point\": [448.5, 512.25],\n  \"box\": [400, 470, 500, 560],\n  \"relation\": \"above\",\n  \"confidence\": 0.67,\n  \"label\": \"bushes\"\n}\n```";
const INVALID: &str = r#"{"point": [448, 512], "box": [400, 470, 403, 560], "relation": "front", "confidence": 0.82}"#;

fn parse(c: &mut Criterion) {
    let mut group = c.benchmark_group("parse_grounding");
    for (name, text) in [
        ("plain", PLAIN),
        ("fenced_extra_key", FENCED),
        ("invalid_box", INVALID),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| parse_grounding(black_box(text), ImageSize::GROUNDING))
        });
    }
    group.finish();
}

criterion_group!(benches, parse);
criterion_main!(benches);
