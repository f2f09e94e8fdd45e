//! The schema-repair retry as a model answers it: it sees only its previous
//! text, the parser's error and the schema (no image), and rewrites the
//! numbers it finds into a well-formed object. What it cannot know (values
//! cut off by a truncation) it makes up around what is left, as models do.

use fly0_proto::Relation;

use super::answer::{json_text, Raw};
use super::profile::Convention;
use crate::rng::Rng;

/// The previous answer and the error of a repair prompt, if `text` is one
/// (the wording of `fly0_proto::prompt::repair_prompt`).
pub fn repair_parts(text: &str) -> Option<(String, String)> {
    let start = text.find("Previous answer:\n")? + "Previous answer:\n".len();
    let rest = text.get(start..)?;
    let err_at = rest.rfind("\nError: ")?;
    let previous = rest.get(..err_at)?.to_owned();
    let after = rest.get(err_at + "\nError: ".len()..)?;
    let error = after.split("\nSchema:").next().unwrap_or(after).to_owned();
    Some((previous, error))
}

/// Every number in `text`, strings included ("[412, 300]" → 412, 300).
fn numbers(text: &str) -> Vec<f64> {
    let mut out = Vec::new();
    let mut current = String::new();
    let flush = |current: &mut String, out: &mut Vec<f64>| {
        if let Ok(v) = current.parse::<f64>() {
            if v.is_finite() {
                out.push(v);
            }
        }
        current.clear();
    };
    for c in text.chars() {
        if c.is_ascii_digit() || c == '.' || (c == '-' && current.is_empty()) {
            current.push(c);
        } else {
            flush(&mut current, &mut out);
        }
    }
    flush(&mut current, &mut out);
    out
}

fn relation_in(text: &str) -> Relation {
    let lower = text.to_lowercase();
    let Some(at) = lower.find("\"relation\"") else {
        return Relation::None;
    };
    let value = lower[at + 10..]
        .split('"')
        .nth(1)
        .unwrap_or_default()
        .to_owned();
    if let Ok(r) = value.parse::<Relation>() {
        return r;
    }
    let mapped = [
        ("front", Relation::Front),
        ("back", Relation::Behind),
        ("behind", Relation::Behind),
        ("left", Relation::Left),
        ("right", Relation::Right),
        ("top", Relation::Above),
        ("above", Relation::Above),
        ("under", Relation::Below),
        ("below", Relation::Below),
        ("next", Relation::Near),
        ("near", Relation::Near),
        ("surround", Relation::Around),
        ("around", Relation::Around),
        ("in", Relation::Inside),
        ("middle", Relation::Between),
    ];
    mapped
        .iter()
        .find(|(word, _)| value.contains(word))
        .map_or(Relation::None, |(_, r)| *r)
}

/// The upper limit the error names ("… outside the image range [0, 896] …").
fn limit_in(error: &str) -> Option<f64> {
    let at = error.find("range [0, ")? + "range [0, ".len();
    let rest = error.get(at..)?;
    rest.split(']').next()?.trim().parse().ok()
}

/// The repaired answer text, in the family's convention (the numbers of
/// the previous answer already are).
pub fn repaired(previous: &str, error: &str, convention: Convention, rng: &mut Rng) -> String {
    let mut n = numbers(previous);
    // Numbers outside the four fields (none in our invalid answers) would
    // shift the rest; take them in field order as a model reading it would.
    let extent = match convention {
        Convention::Norm1000 | Convention::Norm1000Yx => 1000.0,
        // The error speaks in grounding-image pixels.
        _ => limit_in(error).unwrap_or(896.0),
    };
    while n.len() < 6 {
        // Made up around the point (or the centre) when cut off.
        let base = match n.len() {
            0 | 1 => extent * 0.5,
            k => n[k - 2],
        };
        n.push((base + rng.range(-40.0, 40.0)).round().clamp(0.0, extent));
    }
    let clamp = |v: f64| v.clamp(0.0, extent);
    let point = [clamp(n[0]), clamp(n[1])];
    let mut b = [clamp(n[2]), clamp(n[3]), clamp(n[4]), clamp(n[5])];
    if b[0] > b[2] {
        b.swap(0, 2);
    }
    if b[1] > b[3] {
        b.swap(1, 3);
    }
    // The error says the box is too small: the model widens it.
    let min_side = extent / 896.0 * 10.0;
    for (lo, hi) in [(0, 2), (1, 3)] {
        if b[hi] - b[lo] < min_side {
            let c = 0.5 * (b[lo] + b[hi]);
            b[lo] = clamp((c - min_side).round());
            b[hi] = clamp((c + min_side).round());
        }
    }
    let mut confidence = n.get(6).copied().unwrap_or(0.5);
    if confidence > 1.0 {
        confidence /= 100.0;
    }
    let confidence = (confidence.clamp(0.0, 1.0) * 100.0).round() / 100.0;
    let raw = Raw {
        point,
        bbox: b,
        relation: relation_in(previous),
        confidence,
    };
    // The numbers are already the family's: write them as pixels of a
    // 1:1 image so no conversion happens.
    json_text(&raw, Convention::Pixels, (extent, extent))
}
