//! Turns one clause's tokens into a [`Clause`]: the verb, the kind of action
//! and, for motion towards an object, the head noun phrase and relation hint.
//!
//! The head-noun heuristic implemented here is documented on the parent
//! module ([`super`]).

use super::lexicon::{
    duration_unit, is_measure, number, verb_form, VerbForm, ADVERBS, AUXILIARIES, DETERMINERS,
    HOME_WORDS, LEAD_FILLERS, NP_STOPS, PLAIN_PREPOSITIONS, PRONOUNS, SUBJECTS, UNITS,
};
use super::relation::{match_relation, possessive_core};
use super::split::{starts_clause, subordinator, Token};
use super::{Clause, ClauseKind, Relation, Target};

/// Verbs whose clause without an object means "hold position".
const HOVER_VERBS: &[&str] = &[
    "hover", "wait", "stay", "hold", "pause", "loiter", "remain", "stop",
];

/// Verbs that, followed by "home"/"back", mean return to the take-off point.
const RETURN_VERBS: &[&str] = &[
    "return", "go", "fly", "head", "come", "navigate", "move", "travel", "get", "proceed", "turn",
];

/// Verbs that follow a path to a destination named after "to"/"until".
const PATH_VERBS: &[&str] = &[
    "follow", "cross", "pass", "continue", "proceed", "keep", "travel",
];

/// Prepositions that describe a path rather than the destination.
const PATH_PREPOSITIONS: &[&str] = &["along", "across", "past", "through", "over"];

/// Words that name a direction, not an object: a phrase made only of these is
/// a manoeuvre ("fly to the left", "move forward").
const DIRECTION_WORDS: &[&str] = &[
    "left",
    "right",
    "front",
    "back",
    "forward",
    "forwards",
    "ahead",
    "up",
    "down",
    "side",
    "straight",
    "north",
    "south",
    "east",
    "west",
    "backward",
    "backwards",
    "sideways",
];

/// Relation words that may open a noun phrase as adjectives ("the left tree").
const ADJECTIVE_DIRECTIONS: &[&str] = &["left", "right", "front"];

/// Words removed from a hover clause before looking for a target.
const HOLD_WORDS: &[&str] = &[
    "position", "altitude", "steady", "still", "place", "station",
];

/// A noun phrase read from `words` starting at `start`.
struct NounPhrase<'a> {
    words: Vec<&'a str>,
    end: usize,
    possessive: Option<Relation>,
}

fn collect_np<'a>(words: &[&'a str], start: usize) -> NounPhrase<'a> {
    let mut np: Vec<&'a str> = Vec::new();
    let mut j = start;
    let mut possessive = None;
    while let Some(&w) = words.get(j) {
        if w == "," {
            break;
        }
        let stop = NP_STOPS.contains(&w) || DETERMINERS.contains(&w);
        if stop && (!np.is_empty() || !ADJECTIVE_DIRECTIONS.contains(&w)) {
            break;
        }
        if let Some(stem) = w.strip_suffix("'s") {
            if let Some(rel) = words.get(j + 1).and_then(|n| possessive_core(n)) {
                if !stem.is_empty() {
                    np.push(stem);
                }
                possessive = Some(rel);
                j += 2;
                if words.get(j) == Some(&"side") {
                    j += 1;
                }
                break;
            }
        }
        np.push(w);
        j += 1;
    }
    while np.last().is_some_and(|w| ADVERBS.contains(w)) {
        np.pop();
    }
    NounPhrase {
        words: np,
        end: j,
        possessive,
    }
}

fn is_object(np: &[&str]) -> bool {
    !np.is_empty() && !np.iter().all(|w| DIRECTION_WORDS.contains(w))
}

/// Reads the target of a motion clause from the words after the verb.
pub(super) fn extract_target(words: &[&str], verb: Option<&str>, depth: usize) -> Option<Target> {
    let mut i = 0;
    let mut relation = Relation::None;
    let mut on_path = verb.is_some_and(|v| PATH_VERBS.contains(&v));
    let mut past_verb_group = false;
    while let Some(&w) = words.get(i) {
        if w == "," {
            i += 1;
            continue;
        }
        if words[i..].starts_with(&["all", "the", "way"]) {
            i += 3;
            continue;
        }
        if PATH_PREPOSITIONS.contains(&w) {
            on_path = true;
        }
        if let Some((rel, n)) = match_relation(&words[i..]) {
            relation = rel;
            past_verb_group = true;
            i += n;
            continue;
        }
        if PLAIN_PREPOSITIONS.contains(&w) || DETERMINERS.contains(&w) {
            past_verb_group = true;
            i += 1;
            continue;
        }
        if ADVERBS.contains(&w) {
            i += 1;
            continue;
        }
        if is_measure(w) {
            i += 1;
            if words
                .get(i)
                .is_some_and(|u| UNITS.contains(u) || duration_unit(u).is_some())
            {
                i += 1;
            }
            continue;
        }
        // "keep flying toward …": a gerund right after the verb, never inside
        // a phrase ("the landing pad").
        if !past_verb_group && verb_form(w).is_some_and(|(_, f)| f == VerbForm::Gerund) {
            i += 1;
            continue;
        }
        break;
    }
    let np = collect_np(words, i);
    if !is_object(&np.words) {
        return None;
    }
    if let Some(rel) = np.possessive {
        relation = rel;
    }
    if on_path && depth == 0 {
        let next = words.get(np.end).copied();
        if matches!(next, Some("to" | "toward" | "towards" | "until" | "till")) {
            if let Some(destination) = extract_target(&words[np.end..], None, depth + 1) {
                return Some(destination);
            }
        }
    }
    if relation == Relation::None {
        relation = match verb {
            Some("circle" | "orbit") => Relation::Around,
            Some("approach") => Relation::Near,
            Some("enter") => Relation::Inside,
            _ => Relation::None,
        };
    }
    let head = np.words.join(" ");
    let mut between = None;
    if relation == Relation::Between {
        let mut j = np.end;
        while words
            .get(j)
            .is_some_and(|w| *w == "," || *w == "and" || DETERMINERS.contains(w))
        {
            j += 1;
        }
        let second = collect_np(words, j);
        if is_object(&second.words) {
            between = Some([head.clone(), second.words.join(" ")]);
        }
    }
    Some(Target {
        head,
        relation,
        between,
    })
}

/// Removes a duration ("for 5 seconds", "for a moment", "10 s") from a hover
/// clause; returns the duration in seconds when it was a number.
fn take_duration<'a>(words: &[&'a str]) -> (Option<f64>, Vec<&'a str>) {
    let mut kept = Vec::with_capacity(words.len());
    let mut duration = None;
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let (start, has_for) = if w == "for" {
            (i + 1, true)
        } else {
            (i, false)
        };
        let quantity = words.get(start).copied();
        let unit = words.get(start + 1).copied();
        // "for 5 seconds", "5 seconds"
        if let (Some(q), Some(u)) = (quantity.and_then(number), unit.and_then(duration_unit)) {
            duration = Some(q * u);
            i = start + 2;
            continue;
        }
        // "for 10s"
        if let Some(q) = quantity {
            let digits: String = q.chars().take_while(|c| c.is_ascii_digit()).collect();
            if !digits.is_empty() {
                if let (Some(n), Some(u)) = (number(&digits), duration_unit(&q[digits.len()..])) {
                    duration = Some(n * u);
                    i = start + 1;
                    continue;
                }
            }
        }
        // "for a moment", "for a few seconds", "for a while"
        if has_for {
            let vague = ["a", "an", "few", "several", "some"];
            let mut k = start;
            while words.get(k).is_some_and(|x| vague.contains(x)) {
                k += 1;
            }
            let ends_vague = words.get(k).is_some_and(|x| {
                duration_unit(x).is_some()
                    || (k > start && matches!(*x, "moment" | "while" | "bit" | "time"))
            });
            if ends_vague {
                i = k + 1;
                continue;
            }
        }
        kept.push(w);
        i += 1;
    }
    (duration.filter(|d: &f64| d.is_finite() && *d >= 0.0), kept)
}

/// Drops fillers, subordinators and subject pronouns (with their
/// auxiliaries) from the front of a clause and dangling connectives from its
/// end.
fn strip_clause(tokens: &[Token]) -> &[Token] {
    let mut i = 0;
    let mut after_subject = false;
    while let Some(t) = tokens.get(i) {
        if t.comma || t.is_in(LEAD_FILLERS) {
            i += 1;
        } else if let Some((len, before)) = subordinator(&tokens[i..]) {
            // A leading "before" that does not introduce a clause is the
            // spatial one ("before the bridge, stop"): keep it as a relation.
            if before && !starts_clause(&tokens[i + len..]) {
                break;
            }
            i += len;
        } else if t.is_in(SUBJECTS)
            && tokens
                .get(i + 1)
                .is_some_and(|n| !n.comma && (n.is_in(AUXILIARIES) || verb_form(&n.low).is_some()))
        {
            after_subject = true;
            i += 1;
        } else if after_subject && t.is_in(AUXILIARIES) {
            i += 1;
        } else {
            break;
        }
    }
    let mut end = tokens.len();
    while end > i {
        let t = &tokens[end - 1];
        if t.comma || t.is("and") || t.is("then") || t.is("please") {
            end -= 1;
        } else {
            break;
        }
    }
    &tokens[i..end]
}

fn join(tokens: &[Token]) -> String {
    let mut text = String::new();
    for t in tokens {
        if t.comma {
            text.push(',');
        } else {
            if !text.is_empty() {
                text.push(' ');
            }
            text.push_str(&t.orig);
        }
    }
    text
}

fn clause(text: String, verb: Option<&str>, kind: ClauseKind) -> Clause {
    Clause {
        text,
        verb: verb.map(str::to_owned),
        kind,
    }
}

/// Builds the clause(s) of one clause token list. Usually one; a landing or
/// timed hover at an object gives two ("land on the pad" → go to the pad,
/// then land). `previous` is the last target named before, for pronouns.
pub(super) fn build_clauses(tokens: &[Token], previous: Option<&Target>) -> Vec<Clause> {
    let ct = strip_clause(tokens);
    let Some(first) = ct.first() else {
        return Vec::new();
    };
    if first.is("rth") || first.is("rtl") {
        return vec![clause(join(ct), None, ClauseKind::ReturnHome)];
    }
    let lows: Vec<&str> = ct.iter().map(|t| t.low.as_str()).collect();
    let (mut verb, mut rest_at) = match verb_form(&first.low) {
        Some((base, _)) => (Some(base), 1),
        None => (None, 0),
    };
    let second = lows.get(1).copied();
    match (verb, second) {
        (Some("take"), Some("off")) => {
            return vec![clause(join(ct), Some("take off"), ClauseKind::Maneuver)];
        }
        (Some("touch" | "set"), Some("down")) => {
            verb = Some("land");
            rest_at = 2;
        }
        (Some("make"), _) => {
            let mut k = 1;
            while lows
                .get(k)
                .is_some_and(|w| matches!(*w, "a" | "an" | "one" | "full"))
            {
                k += 1;
            }
            if lows
                .get(k)
                .is_some_and(|w| matches!(*w, "circle" | "loop" | "lap" | "orbit"))
            {
                verb = Some("circle");
                rest_at = k + 1;
            }
        }
        _ => {}
    }
    let rest = &lows[rest_at.min(lows.len())..];
    let text = join(ct);

    if let Some(v) = verb {
        if RETURN_VERBS.contains(&v) && means_home(v, rest) {
            return vec![clause(text, verb, ClauseKind::ReturnHome)];
        }
    }

    let resolve = |mut target: Target, text: &mut String| -> Target {
        if PRONOUNS.contains(&target.head.as_str()) {
            if let Some(prev) = previous {
                let pronoun = target.head.clone();
                let mut rewritten = ct.to_vec();
                if let Some(tok) = rewritten.iter_mut().skip(rest_at).find(|t| t.is(&pronoun)) {
                    tok.orig = format!("the {}", prev.head);
                }
                *text = join(&rewritten);
                target.head = prev.head.clone();
                target.between = prev.between.clone();
            }
        }
        target
    };

    let verb_text = join(&ct[..rest_at.min(ct.len())]);
    let verb_text = verb_text.as_str();
    match verb {
        Some("land") => {
            let mut text = text;
            match extract_target(rest, verb, 0) {
                Some(t) if HOME_WORDS.contains(&t.head.as_str()) => vec![
                    clause(text, Some("return"), ClauseKind::ReturnHome),
                    clause(verb_text.to_owned(), verb, ClauseKind::Land),
                ],
                Some(t) => {
                    let t = resolve(t, &mut text);
                    vec![
                        clause(text, verb, ClauseKind::Goto(t)),
                        clause(verb_text.to_owned(), verb, ClauseKind::Land),
                    ]
                }
                None => vec![clause(text, verb, ClauseKind::Land)],
            }
        }
        Some(v) if HOVER_VERBS.contains(&v) => {
            let (duration_s, kept) = take_duration(rest);
            let kept: Vec<&str> = kept
                .into_iter()
                .filter(|w| !HOLD_WORDS.contains(w))
                .collect();
            let mut text = text;
            match extract_target(&kept, verb, 0) {
                Some(t) => {
                    let t = resolve(t, &mut text);
                    let mut out = vec![clause(text, verb, ClauseKind::Goto(t))];
                    if let Some(d) = duration_s {
                        out.push(clause(
                            format!("{verb_text} for {d} s"),
                            verb,
                            ClauseKind::Hover {
                                duration_s: Some(d),
                            },
                        ));
                    }
                    out
                }
                None => vec![clause(text, verb, ClauseKind::Hover { duration_s })],
            }
        }
        _ => {
            let mut text = text;
            match extract_target(rest, verb, 0) {
                Some(t) => {
                    let t = resolve(t, &mut text);
                    vec![clause(text, verb, ClauseKind::Goto(t))]
                }
                None => vec![clause(text, verb, ClauseKind::Maneuver)],
            }
        }
    }
}

/// "return", "come back", "go home", "fly back to the start", "return to
/// where you took off".
fn means_home(verb: &str, rest: &[&str]) -> bool {
    let mut j = 0;
    let mut back = false;
    while let Some(&w) = rest.get(j) {
        if w == "back" {
            back = true;
        }
        if matches!(
            w,
            "back"
                | "to"
                | "toward"
                | "towards"
                | "the"
                | "your"
                | "our"
                | "my"
                | "its"
                | "straight"
                | "directly"
                | "now"
                | "please"
                | "safely"
        ) {
            j += 1;
        } else {
            break;
        }
    }
    match rest.get(j) {
        Some(w) => HOME_WORDS.contains(w) || *w == "where",
        None => back || matches!(verb, "return" | "come"),
    }
}
