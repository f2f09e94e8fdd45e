//! Word lists of the clause parser. Everything here is lower case ASCII; the
//! tokenizer lower-cases its input before any lookup.

/// Imperative verbs that can start a clause ("fly to …", "hover above …").
/// A comma or an "and" splits only when the words on both sides start with one
/// of these (or a phrasal form of one).
pub(super) const VERBS: &[&str] = &[
    "fly", "go", "move", "hover", "land", "head", "approach", "circle", "orbit", "return", "turn",
    "ascend", "descend", "climb", "rise", "drop", "stop", "navigate", "proceed", "continue",
    "pass", "cross", "follow", "reach", "travel", "inspect", "survey", "search", "find", "locate",
    "look", "visit", "enter", "exit", "leave", "take", "come", "arrive", "wait", "stay", "hold",
    "pause", "loiter", "remain", "rotate", "yaw", "advance", "lower", "raise", "touch", "set",
    "get", "make", "keep", "track", "steer", "glide", "cruise", "check", "scan", "patrol", "see",
    "spot",
];

/// Irregular verb forms that the suffix rules of [`verb_form`] do not produce.
/// "left" (of "leave") is deliberately absent: it is a relation word.
const IRREGULAR: &[(&str, &str)] = &[
    ("flew", "fly"),
    ("flown", "fly"),
    ("went", "go"),
    ("gone", "go"),
    ("came", "come"),
    ("took", "take"),
    ("rose", "rise"),
    ("held", "hold"),
    ("kept", "keep"),
    ("got", "get"),
    ("found", "find"),
    ("made", "make"),
];

/// How a verb token is inflected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum VerbForm {
    /// The bare imperative ("land").
    Base,
    /// Third person singular ("lands", "flies").
    Third,
    /// The -ing form ("landing", "stopping").
    Gerund,
    /// Past tense or participle ("passed", "flew").
    Past,
}

/// Recognises `word` as a form of one of [`VERBS`] and returns the base form.
pub(super) fn verb_form(word: &str) -> Option<(&'static str, VerbForm)> {
    if let Some(&base) = VERBS.iter().find(|&&v| v == word) {
        return Some((base, VerbForm::Base));
    }
    if let Some(&(_, base)) = IRREGULAR.iter().find(|(form, _)| *form == word) {
        return Some((base, VerbForm::Past));
    }
    for &base in VERBS {
        if let Some(form) = inflection(word, base) {
            return Some((base, form));
        }
    }
    None
}

fn inflection(word: &str, base: &str) -> Option<VerbForm> {
    let rest = word.strip_prefix(base);
    if let Some(suffix) = rest {
        match suffix {
            "s" | "es" => return Some(VerbForm::Third),
            "ing" => return Some(VerbForm::Gerund),
            "ed" | "d" => return Some(VerbForm::Past),
            _ => {}
        }
        // Doubled final consonant: "stopping", "stopped".
        let last = base.chars().last()?;
        let mut doubled = String::new();
        doubled.push(last);
        if let Some(tail) = suffix.strip_prefix(doubled.as_str()) {
            match tail {
                "ing" => return Some(VerbForm::Gerund),
                "ed" => return Some(VerbForm::Past),
                _ => {}
            }
        }
    }
    // Final e dropped ("circling", "moved"), final y to ies/ied ("flies").
    if let Some(stem) = base.strip_suffix('e') {
        if word.strip_prefix(stem) == Some("ing") {
            return Some(VerbForm::Gerund);
        }
    }
    if let Some(stem) = base.strip_suffix('y') {
        if let Some(suffix) = word.strip_prefix(stem) {
            match suffix {
                "ies" => return Some(VerbForm::Third),
                "ied" => return Some(VerbForm::Past),
                _ => {}
            }
        }
    }
    None
}

/// Words dropped at the start of a clause: politeness, ordinals of the plan,
/// leftover connectives.
pub(super) const LEAD_FILLERS: &[&str] = &[
    "please",
    "kindly",
    "now",
    "first",
    "firstly",
    "finally",
    "lastly",
    "then",
    "and",
    "also",
    "so",
    "ok",
    "okay",
    "just",
    "drone",
    "uav",
    "afterwards",
    "afterward",
    "subsequently",
];

/// Subject pronouns dropped in front of a verb ("after you reach the tree").
pub(super) const SUBJECTS: &[&str] = &["you", "we", "i", "it", "they"];

/// Auxiliaries dropped between a subject pronoun and the verb.
pub(super) const AUXILIARIES: &[&str] = &[
    "have", "has", "had", "are", "is", "will", "should", "must", "can", "need", "to", "'ve", "'ll",
];

/// Subordinators that introduce a clause happening *before* the main clause
/// when they lead the sentence ("after A, B" and "once A, B" mean A then B).
pub(super) const AFTER_WORDS: &[&str] = &["after", "once", "when", "upon"];

/// Determiners skipped in front of a noun phrase.
pub(super) const DETERMINERS: &[&str] = &[
    "the", "a", "an", "that", "this", "these", "those", "some", "any", "my", "our", "your", "its",
];

/// Pronouns that refer back to the previous clause's target.
pub(super) const PRONOUNS: &[&str] = &["it", "them", "that", "this", "there", "one"];

/// Adverbs skipped between the verb and its target, and dropped from the end
/// of a noun phrase ("fly straight to the tree", "land there").
pub(super) const ADVERBS: &[&str] = &[
    "forward",
    "forwards",
    "straight",
    "directly",
    "slowly",
    "carefully",
    "quickly",
    "gently",
    "safely",
    "softly",
    "immediately",
    "now",
    "up",
    "down",
    "back",
    "again",
    "please",
    "here",
    "there",
    "still",
    "first",
    "until",
    "till",
    "you",
    "we",
    "reach",
    "reaching",
    "arrive",
    "arriving",
    "get",
    "getting",
    "then",
];

/// Plain prepositions that introduce a target without naming a relation.
pub(super) const PLAIN_PREPOSITIONS: &[&str] = &[
    "to", "at", "toward", "towards", "on", "onto", "for", "along", "across", "past", "from", "of",
    "up", "over", "among", "amid",
];

/// Words that end a noun phrase once it has at least one word: prepositions,
/// relation words, conjunctions and relative pronouns.
pub(super) const NP_STOPS: &[&str] = &[
    "of",
    "to",
    "at",
    "on",
    "onto",
    "in",
    "into",
    "inside",
    "within",
    "through",
    "across",
    "along",
    "past",
    "toward",
    "towards",
    "from",
    "for",
    "by",
    "near",
    "nearby",
    "next",
    "beside",
    "besides",
    "close",
    "alongside",
    "around",
    "round",
    "between",
    "above",
    "over",
    "atop",
    "below",
    "under",
    "underneath",
    "beneath",
    "behind",
    "beyond",
    "left",
    "right",
    "front",
    "and",
    "or",
    "but",
    "then",
    "until",
    "till",
    "while",
    "so",
    "that",
    "which",
    "who",
    "where",
    "when",
    "with",
    "whose",
    "before",
    "after",
    "once",
    "as",
    "there",
    "here",
    "now",
    "again",
    "please",
    "slowly",
    "carefully",
    "quickly",
    "safely",
    "gently",
    "first",
    "facing",
    "wearing",
    "holding",
    "carrying",
    "standing",
    "sitting",
    "lying",
    "parked",
    "located",
    "situated",
    "painted",
    "covered",
    "called",
    "named",
    "marked",
    "labeled",
    "labelled",
];

/// Units that make a number a metric command rather than part of a noun
/// phrase ("ascend to 5 meters", "rotate 90 degrees").
pub(super) const UNITS: &[&str] = &[
    "m", "meter", "meters", "metre", "metres", "ft", "foot", "feet", "km", "yard", "yards",
    "degree", "degrees", "deg", "cm",
];

/// Number words accepted as quantities.
pub(super) const NUMBER_WORDS: &[(&str, f64)] = &[
    ("one", 1.0),
    ("two", 2.0),
    ("three", 3.0),
    ("four", 4.0),
    ("five", 5.0),
    ("six", 6.0),
    ("seven", 7.0),
    ("eight", 8.0),
    ("nine", 9.0),
    ("ten", 10.0),
    ("fifteen", 15.0),
    ("twenty", 20.0),
    ("thirty", 30.0),
];

/// Parses a quantity token: decimal digits or a number word.
pub(super) fn number(word: &str) -> Option<f64> {
    if let Some(&(_, value)) = NUMBER_WORDS.iter().find(|(w, _)| *w == word) {
        return Some(value);
    }
    if word.is_empty() || !word.chars().all(|c| c.is_ascii_digit() || c == '.') {
        return None;
    }
    word.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// A number glued to a unit ("5m", "90deg", "10s") or a bare number.
pub(super) fn is_measure(word: &str) -> bool {
    if number(word).is_some() {
        return true;
    }
    let digits: String = word
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    if digits.is_empty() || number(&digits).is_none() {
        return false;
    }
    let unit = &word[digits.len()..];
    UNITS.contains(&unit) || duration_unit(unit).is_some()
}

/// Seconds per unit for duration words ("for 5 seconds", "for 2 min").
pub(super) fn duration_unit(word: &str) -> Option<f64> {
    match word {
        "s" | "sec" | "secs" | "second" | "seconds" => Some(1.0),
        "min" | "mins" | "minute" | "minutes" => Some(60.0),
        _ => None,
    }
}

/// Words naming the take-off point for "return to …" / "go back to …".
pub(super) const HOME_WORDS: &[&str] = &[
    "home",
    "base",
    "start",
    "starting",
    "launch",
    "launching",
    "takeoff",
    "take-off",
    "origin",
    "beginning",
    "departure",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verb_forms() {
        assert_eq!(verb_form("land"), Some(("land", VerbForm::Base)));
        assert_eq!(verb_form("landing"), Some(("land", VerbForm::Gerund)));
        assert_eq!(verb_form("lands"), Some(("land", VerbForm::Third)));
        assert_eq!(verb_form("circling"), Some(("circle", VerbForm::Gerund)));
        assert_eq!(verb_form("stopping"), Some(("stop", VerbForm::Gerund)));
        assert_eq!(verb_form("passed"), Some(("pass", VerbForm::Past)));
        assert_eq!(verb_form("flies"), Some(("fly", VerbForm::Third)));
        assert_eq!(verb_form("flew"), Some(("fly", VerbForm::Past)));
        assert_eq!(verb_form("left"), None);
        assert_eq!(verb_form("tree"), None);
        assert_eq!(verb_form(""), None);
    }

    #[test]
    fn measures() {
        assert!(is_measure("5"));
        assert!(is_measure("2.5"));
        assert!(is_measure("5m"));
        assert!(is_measure("90deg"));
        assert!(is_measure("five"));
        assert!(!is_measure("5th"));
        assert!(!is_measure("tree"));
        assert!(!is_measure("."));
    }
}
