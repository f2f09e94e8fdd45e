//! Relation phrases: which words name which of the eleven relations.

use super::Relation;

/// Relation phrases matched as a whole, longest first.
const RELATION_PHRASES: &[(&[&str], Relation)] = &[
    (&["right", "next", "to"], Relation::Near),
    (&["up", "close", "to"], Relation::Near),
    (&["next", "to"], Relation::Near),
    (&["close", "to"], Relation::Near),
    (&["near", "to"], Relation::Near),
    (&["close", "by"], Relation::Near),
    (&["in", "between"], Relation::Between),
    (&["all", "around"], Relation::Around),
    (&["directly", "above"], Relation::Above),
    (&["directly", "over"], Relation::Above),
    (&["right", "above"], Relation::Above),
    (&["right", "over"], Relation::Above),
    (&["directly", "below"], Relation::Below),
    (&["directly", "under"], Relation::Below),
    (&["in", "back", "of"], Relation::Behind),
    (&["behind"], Relation::Behind),
    (&["beyond"], Relation::Behind),
    (&["above"], Relation::Above),
    (&["over"], Relation::Above),
    (&["atop"], Relation::Above),
    (&["below"], Relation::Below),
    (&["under"], Relation::Below),
    (&["underneath"], Relation::Below),
    (&["beneath"], Relation::Below),
    (&["near"], Relation::Near),
    (&["nearby"], Relation::Near),
    (&["beside"], Relation::Near),
    (&["besides"], Relation::Near),
    (&["by"], Relation::Near),
    (&["alongside"], Relation::Near),
    (&["around"], Relation::Around),
    (&["round"], Relation::Around),
    (&["inside"], Relation::Inside),
    (&["into"], Relation::Inside),
    (&["in"], Relation::Inside),
    (&["within"], Relation::Inside),
    (&["through"], Relation::Inside),
    (&["between"], Relation::Between),
    (&["before"], Relation::Front),
];

/// The relation named by a "side" noun in `the <core> of` ("front side",
/// "left-hand side", "top"), with the number of words it spans.
fn relation_core(words: &[&str]) -> Option<(Relation, usize)> {
    let first = *words.first()?;
    let second = words.get(1).copied();
    let third = words.get(2).copied();
    let with_side = |rel: Relation| {
        if second == Some("side") {
            Some((rel, 2))
        } else {
            Some((rel, 1))
        }
    };
    match first {
        "front" => with_side(Relation::Front),
        "back" | "rear" | "backside" => with_side(Relation::Behind),
        "far" | "other" if second == Some("side") => Some((Relation::Behind, 2)),
        "left" | "right" => {
            let rel = if first == "left" {
                Relation::Left
            } else {
                Relation::Right
            };
            if second == Some("hand") && third == Some("side") {
                Some((rel, 3))
            } else {
                with_side(rel)
            }
        }
        "left-hand" if second == Some("side") => Some((Relation::Left, 2)),
        "right-hand" if second == Some("side") => Some((Relation::Right, 2)),
        "top" => Some((Relation::Above, 1)),
        "bottom" | "underside" => Some((Relation::Below, 1)),
        "side" => Some((Relation::Near, 1)),
        "middle" | "center" | "centre" | "interior" => Some((Relation::Inside, 1)),
        _ => None,
    }
}

/// Matches a relation phrase at the start of `words`: first the family
/// `[to|at|on|in|toward] [the] <core> of`, then the fixed phrases.
pub(super) fn match_relation(words: &[&str]) -> Option<(Relation, usize)> {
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
pub(super) fn possessive_core(word: &str) -> Option<Relation> {
    match word {
        "front" => Some(Relation::Front),
        "back" | "rear" => Some(Relation::Behind),
        "left" => Some(Relation::Left),
        "right" => Some(Relation::Right),
        "top" | "roof" => Some(Relation::Above),
        "side" => Some(Relation::Near),
        _ => None,
    }
}
