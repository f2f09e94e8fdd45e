//! Relation phrases: which words name which of the eleven relations.

use super::RelationHint;

/// Relation phrases matched as a whole, longest first.
const RELATION_PHRASES: &[(&[&str], RelationHint)] = &[
    (&["right", "next", "to"], RelationHint::Near),
    (&["up", "close", "to"], RelationHint::Near),
    (&["next", "to"], RelationHint::Near),
    (&["close", "to"], RelationHint::Near),
    (&["near", "to"], RelationHint::Near),
    (&["close", "by"], RelationHint::Near),
    (&["in", "between"], RelationHint::Between),
    (&["all", "around"], RelationHint::Around),
    (&["directly", "above"], RelationHint::Above),
    (&["directly", "over"], RelationHint::Above),
    (&["right", "above"], RelationHint::Above),
    (&["right", "over"], RelationHint::Above),
    (&["directly", "below"], RelationHint::Below),
    (&["directly", "under"], RelationHint::Below),
    (&["in", "back", "of"], RelationHint::Behind),
    (&["behind"], RelationHint::Behind),
    (&["beyond"], RelationHint::Behind),
    (&["above"], RelationHint::Above),
    (&["over"], RelationHint::Above),
    (&["atop"], RelationHint::Above),
    (&["below"], RelationHint::Below),
    (&["under"], RelationHint::Below),
    (&["underneath"], RelationHint::Below),
    (&["beneath"], RelationHint::Below),
    (&["near"], RelationHint::Near),
    (&["nearby"], RelationHint::Near),
    (&["beside"], RelationHint::Near),
    (&["besides"], RelationHint::Near),
    (&["by"], RelationHint::Near),
    (&["alongside"], RelationHint::Near),
    (&["around"], RelationHint::Around),
    (&["round"], RelationHint::Around),
    (&["inside"], RelationHint::Inside),
    (&["into"], RelationHint::Inside),
    (&["in"], RelationHint::Inside),
    (&["within"], RelationHint::Inside),
    (&["through"], RelationHint::Inside),
    (&["between"], RelationHint::Between),
    (&["before"], RelationHint::Front),
];

/// The relation named by a "side" noun in `the <core> of` ("front side",
/// "left-hand side", "top"), with the number of words it spans.
fn relation_core(words: &[&str]) -> Option<(RelationHint, usize)> {
    let first = *words.first()?;
    let second = words.get(1).copied();
    let third = words.get(2).copied();
    let with_side = |rel: RelationHint| {
        if second == Some("side") {
            Some((rel, 2))
        } else {
            Some((rel, 1))
        }
    };
    match first {
        "front" => with_side(RelationHint::Front),
        "back" | "rear" | "backside" => with_side(RelationHint::Behind),
        "far" | "other" if second == Some("side") => Some((RelationHint::Behind, 2)),
        "left" | "right" => {
            let rel = if first == "left" {
                RelationHint::Left
            } else {
                RelationHint::Right
            };
            if second == Some("hand") && third == Some("side") {
                Some((rel, 3))
            } else {
                with_side(rel)
            }
        }
        "left-hand" if second == Some("side") => Some((RelationHint::Left, 2)),
        "right-hand" if second == Some("side") => Some((RelationHint::Right, 2)),
        "top" => Some((RelationHint::Above, 1)),
        "bottom" | "underside" => Some((RelationHint::Below, 1)),
        "side" => Some((RelationHint::Near, 1)),
        "middle" | "center" | "centre" | "interior" => Some((RelationHint::Inside, 1)),
        _ => None,
    }
}

/// Matches a relation phrase at the start of `words`: first the family
/// `[to|at|on|in|toward] [the] <core> of`, then the fixed phrases.
pub(super) fn match_relation(words: &[&str]) -> Option<(RelationHint, usize)> {
    let mut k = 0;
    if words.first().is_some_and(|w| {
        matches!(
            *w,
            "to" | "at" | "on" | "in" | "toward" | "towards" | "onto" | "into"
        )
    }) {
        k += 1;
    }
    if words.get(k) == Some(&"the") {
        k += 1;
    }
    if let Some((rel, n)) = words.get(k..).and_then(relation_core) {
        if words.get(k + n) == Some(&"of") {
            return Some((rel, k + n + 1));
        }
    }
    RELATION_PHRASES
        .iter()
        .find(|(phrase, _)| words.starts_with(phrase))
        .map(|(phrase, rel)| (*rel, phrase.len()))
}

/// The relation named by the noun after a possessive ("car's front").
pub(super) fn possessive_core(word: &str) -> Option<RelationHint> {
    match word {
        "front" => Some(RelationHint::Front),
        "back" | "rear" => Some(RelationHint::Behind),
        "left" => Some(RelationHint::Left),
        "right" => Some(RelationHint::Right),
        "top" | "roof" => Some(RelationHint::Above),
        "side" => Some(RelationHint::Near),
        _ => None,
    }
}
