//! Understanding the clause text the cloud puts in the prompt: the target's
//! class noun (with synonyms), its colour word, the navigational relation,
//! a second referent that tells repeated objects apart ("the tree *left of
//! the fountain*"), and cheap ordinal hints ("the biggest building").
//!
//! The grammar is the one such instructions have in practice: an optional
//! verb phrase, a relation phrase *before* the head noun (the relation the
//! UAV is asked to fly to: "the front of the tree"), then the head noun
//! with its adjectives, then optionally a relation phrase and a second noun
//! (which only picks the instance: "the bench near the statue").

use fly0_proto::Relation;

use crate::scene::Class;

/// Where a target lies relative to the second referent in the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spatial {
    /// Smaller x.
    LeftOf,
    /// Larger x.
    RightOf,
    /// Smallest image distance.
    Near,
    /// Farther from the camera: smaller and higher in the image.
    Behind,
    /// Nearer the camera: lower in the image.
    InFrontOf,
    /// Higher in the image.
    Above,
    /// Lower in the image.
    Below,
}

/// An ordinal or size hint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hint {
    /// Leftmost.
    Leftmost,
    /// Rightmost.
    Rightmost,
    /// Largest in the image.
    Biggest,
    /// Smallest in the image.
    Smallest,
    /// Nearest the camera (lowest bottom edge).
    Nearest,
    /// Farthest from the camera.
    Farthest,
}

/// A noun phrase: class and optional colour word.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Phrase {
    /// The class.
    pub class: Class,
    /// A colour word ("red"), normalised ("gray" → "grey").
    pub color: Option<&'static str>,
}

/// What the clause asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Query {
    /// The referent to box.
    pub target: Phrase,
    /// The relation the clause asks for.
    pub relation: Relation,
    /// A second referent that picks the instance.
    pub anchor: Option<(Spatial, Phrase)>,
    /// An ordinal or size hint.
    pub hint: Option<Hint>,
}

/// Class nouns, longest phrases first so that "lamp post" wins over "post".
const NOUNS: &[(&str, Class)] = &[
    ("traffic sign", Class::Sign),
    ("road sign", Class::Sign),
    ("street sign", Class::Sign),
    ("lamp post", Class::LampPost),
    ("street lamp", Class::LampPost),
    ("street light", Class::LampPost),
    ("light pole", Class::LampPost),
    ("trash can", Class::Bin),
    ("garbage can", Class::Bin),
    ("litter bin", Class::Bin),
    ("rubbish bin", Class::Bin),
    ("waste bin", Class::Bin),
    ("flag pole", Class::Pole),
    ("grass area", Class::Grass),
    ("lamppost", Class::LampPost),
    ("streetlight", Class::LampPost),
    ("streetlamp", Class::LampPost),
    ("lamp", Class::LampPost),
    ("trashcan", Class::Bin),
    ("dustbin", Class::Bin),
    ("bin", Class::Bin),
    ("signpost", Class::Sign),
    ("sign", Class::Sign),
    ("bollard", Class::Pole),
    ("pole", Class::Pole),
    ("post", Class::Pole),
    ("tree", Class::Tree),
    ("bush", Class::Bush),
    ("shrub", Class::Bush),
    ("hedge", Class::Bush),
    ("bench", Class::Bench),
    ("seat", Class::Bench),
    ("car", Class::Car),
    ("vehicle", Class::Car),
    ("automobile", Class::Car),
    ("sedan", Class::Car),
    ("suv", Class::Car),
    ("building", Class::Building),
    ("house", Class::Building),
    ("kiosk", Class::Building),
    ("gate", Class::Gate),
    ("gateway", Class::Gate),
    ("archway", Class::Gate),
    ("road", Class::Road),
    ("street", Class::Road),
    ("path", Class::Road),
    ("footpath", Class::Road),
    ("lawn", Class::Grass),
    ("grass", Class::Grass),
    ("meadow", Class::Grass),
    ("fountain", Class::Fountain),
    ("statue", Class::Statue),
    ("sculpture", Class::Statue),
    ("monument", Class::Statue),
    ("fence", Class::Fence),
    ("railing", Class::Fence),
    ("bicycle", Class::Bicycle),
    ("bike", Class::Bicycle),
    ("pedestrian", Class::Pedestrian),
    ("person", Class::Pedestrian),
    ("man", Class::Pedestrian),
    ("woman", Class::Pedestrian),
    ("people", Class::Pedestrian),
];

const COLORS: &[(&str, &str)] = &[
    ("red", "red"),
    ("blue", "blue"),
    ("white", "white"),
    ("black", "black"),
    ("grey", "grey"),
    ("gray", "grey"),
    ("silver", "grey"),
    ("yellow", "yellow"),
    ("green", "green"),
    ("brown", "brown"),
    ("pink", "pink"),
];

/// Navigational relation phrases (before the head noun).
const RELATIONS: &[(&str, Relation)] = &[
    ("in front of", Relation::Front),
    ("front of", Relation::Front),
    ("front side of", Relation::Front),
    ("the front", Relation::Front),
    ("back of", Relation::Behind),
    ("rear of", Relation::Behind),
    ("far side of", Relation::Behind),
    ("behind", Relation::Behind),
    ("on the left of", Relation::Left),
    ("left hand side of", Relation::Left),
    ("left of", Relation::Left),
    ("left side of", Relation::Left),
    ("on the right of", Relation::Right),
    ("right hand side of", Relation::Right),
    ("right of", Relation::Right),
    ("right side of", Relation::Right),
    ("on top of", Relation::Above),
    ("top of", Relation::Above),
    ("above", Relation::Above),
    ("over", Relation::Above),
    ("underneath", Relation::Below),
    ("beneath", Relation::Below),
    ("below", Relation::Below),
    ("under", Relation::Below),
    ("next to", Relation::Near),
    ("approach", Relation::Near),
    ("close to", Relation::Near),
    ("near", Relation::Near),
    ("beside", Relation::Near),
    ("by", Relation::Near),
    ("around", Relation::Around),
    ("circle", Relation::Around),
    ("orbit", Relation::Around),
    ("inside", Relation::Inside),
    ("into", Relation::Inside),
    ("through", Relation::Inside),
    ("within", Relation::Inside),
    ("between", Relation::Between),
];

/// Possessive relation phrases right after the head noun ("the fountain's
/// rear": the apostrophe splits off an `s`).
const POSSESSIVES: &[(&str, Relation)] = &[
    ("s front", Relation::Front),
    ("s rear", Relation::Behind),
    ("s back", Relation::Behind),
    ("s left side", Relation::Left),
    ("s left", Relation::Left),
    ("s right side", Relation::Right),
    ("s right", Relation::Right),
];

/// Disambiguating phrases (after the head noun, before a second noun).
const SPATIALS: &[(&str, Spatial)] = &[
    ("to the left of", Spatial::LeftOf),
    ("left of", Spatial::LeftOf),
    ("to the right of", Spatial::RightOf),
    ("right of", Spatial::RightOf),
    ("in front of", Spatial::InFrontOf),
    ("behind", Spatial::Behind),
    ("next to", Spatial::Near),
    ("close to", Spatial::Near),
    ("near", Spatial::Near),
    ("beside", Spatial::Near),
    ("by", Spatial::Near),
    ("above", Spatial::Above),
    ("below", Spatial::Below),
    ("under", Spatial::Below),
];

const HINTS: &[(&str, Hint)] = &[
    ("leftmost", Hint::Leftmost),
    ("left most", Hint::Leftmost),
    ("on the left", Hint::Leftmost),
    ("rightmost", Hint::Rightmost),
    ("right most", Hint::Rightmost),
    ("on the right", Hint::Rightmost),
    ("biggest", Hint::Biggest),
    ("largest", Hint::Biggest),
    ("tallest", Hint::Biggest),
    ("big", Hint::Biggest),
    ("large", Hint::Biggest),
    ("smallest", Hint::Smallest),
    ("small", Hint::Smallest),
    ("nearest", Hint::Nearest),
    ("closest", Hint::Nearest),
    ("farthest", Hint::Farthest),
    ("furthest", Hint::Farthest),
];

/// Lower-case words, punctuation dropped, plurals reduced.
fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .split(|c: char| !c.is_alphanumeric() && c != '-')
        .filter(|w| !w.is_empty())
        .flat_map(|w| w.split('-').map(str::to_owned).collect::<Vec<_>>())
        .filter(|w| !w.is_empty())
        .map(|w| singular(&w))
        .collect()
}

fn singular(word: &str) -> String {
    for (plural, single) in [
        ("bushes", "bush"),
        ("benches", "bench"),
        ("people", "people"),
    ] {
        if word == plural {
            return single.to_owned();
        }
    }
    match word.strip_suffix('s') {
        Some(stem) if stem.len() > 2 && !word.ends_with("ss") && word != "bus" => stem.to_owned(),
        _ => word.to_owned(),
    }
}

/// Whether `phrase` (space-separated words) starts at `words[i]`.
fn starts_with(words: &[String], i: usize, phrase: &str) -> usize {
    let parts: Vec<&str> = phrase.split(' ').collect();
    let fits = parts.len() <= words.len().saturating_sub(i)
        && parts.iter().enumerate().all(|(k, p)| words[i + k] == *p);
    if fits {
        parts.len()
    } else {
        0
    }
}

fn find<T: Copy>(words: &[String], i: usize, table: &[(&str, T)]) -> Option<(T, usize)> {
    table.iter().find_map(|(phrase, value)| {
        let n = starts_with(words, i, phrase);
        (n > 0).then_some((*value, n))
    })
}

/// The nouns the parser reads as `class` (for clause generators).
pub fn nouns_for(class: Class) -> Vec<&'static str> {
    NOUNS
        .iter()
        .filter(|(_, c)| *c == class)
        .map(|(n, _)| *n)
        .collect()
}

/// A noun at `i`: its class and its length in words.
fn noun_at(words: &[String], i: usize) -> Option<(Class, usize)> {
    find(words, i, NOUNS)
}

/// The prompt's clause and, for `between`, the one referent to box.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PromptText {
    /// The active clause.
    pub clause: String,
    /// "Locate only this referent of the clause: …".
    pub referent: Option<String>,
}

/// Reads the clause (and referent) out of the cloud's grounding prompt:
/// the quoted text after `Active clause:`; a prompt without that line is
/// read whole as the clause, as a model would.
pub fn prompt_text(prompt: &str) -> PromptText {
    let quoted_after = |marker: &str| {
        let start = prompt.find(marker)? + marker.len();
        let rest = prompt.get(start..)?.trim_start();
        let rest = rest.strip_prefix('"')?;
        // The quote closes where a line or a sentence ends after it; quotes
        // inside the clause are followed by other text.
        let line = rest.split('\n').next().unwrap_or(rest);
        let end = line
            .find("\". ")
            .or_else(|| line.strip_suffix('"').map(str::len))
            .or_else(|| line.rfind('"'))?;
        line.get(..end).map(str::to_owned)
    };
    match quoted_after("Active clause:") {
        Some(clause) => PromptText {
            clause,
            referent: quoted_after("Locate only this referent of the clause:"),
        },
        None => PromptText {
            clause: prompt.to_owned(),
            referent: None,
        },
    }
}

/// Understands a clause; `None` when it names no known object.
pub fn understand(clause: &str, referent: Option<&str>) -> Option<Query> {
    let w = words(clause);
    // The first noun is the head, unless the prompt names the referent.
    let mut relation = None;
    let mut hint = None;
    let mut color = None;
    let mut head: Option<(Class, usize, usize)> = None;
    let mut i = 0;
    while i < w.len() {
        if let Some((class, n)) = noun_at(&w, i) {
            head = Some((class, i, n));
            break;
        }
        if relation.is_none() {
            if let Some((r, n)) = find(&w, i, RELATIONS) {
                relation = Some(r);
                i += n;
                continue;
            }
        }
        if let Some((h, n)) = find(&w, i, HINTS) {
            hint = Some(h);
            i += n;
            continue;
        }
        if let Some((c, _)) = find(&w, i, COLORS) {
            color = Some(c);
        }
        i += 1;
    }
    let (class, at, len) = head?;
    let mut target = Phrase { class, color };
    // After the head: a hint ("on the left") or a relation and second noun.
    let mut anchor = None;
    let mut j = at + len;
    if relation.is_none() {
        if let Some((r, n)) = find(&w, j, POSSESSIVES) {
            relation = Some(r);
            j += n;
        }
    }
    let mut pending: Option<Spatial> = None;
    let mut anchor_color = None;
    let mut is_between = relation == Some(Relation::Between);
    while j < w.len() {
        if let Some((class, n)) = noun_at(&w, j) {
            if let Some(s) = pending.take() {
                anchor = Some((
                    s,
                    Phrase {
                        class,
                        color: anchor_color,
                    },
                ));
                break;
            }
            j += n;
            continue;
        }
        if w[j] == "between" {
            is_between = true;
        }
        if let Some((h, n)) = find(&w, j, HINTS) {
            // "on the left" only when no noun follows ("left of the X" is a relation).
            if pending.is_none() && noun_after(&w, j + n).is_none() {
                hint = Some(h);
                j += n;
                continue;
            }
        }
        if let Some((s, n)) = find(&w, j, SPATIALS) {
            pending = Some(s);
            j += n;
            continue;
        }
        if let Some((c, _)) = find(&w, j, COLORS) {
            anchor_color = Some(c);
        }
        j += 1;
    }
    if is_between {
        relation = Some(Relation::Between);
        anchor = None;
        if let Some(phrase) = referent.and_then(|r| understand(r, None)) {
            target = phrase.target;
        }
    }
    Some(Query {
        target,
        relation: relation.unwrap_or(Relation::None),
        anchor,
        hint,
    })
}

/// The first noun at or after `i` within the next three words.
fn noun_after(words: &[String], i: usize) -> Option<Class> {
    (i..(i + 3).min(words.len())).find_map(|k| noun_at(words, k).map(|(c, _)| c))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(clause: &str) -> Query {
        understand(clause, None).expect(clause)
    }

    #[test]
    #[allow(clippy::type_complexity)]
    fn clause_understanding_table() {
        use Class::*;
        use Relation as R;
        let table: &[(
            &str,
            Class,
            Option<&str>,
            Relation,
            Option<(Spatial, Class)>,
            Option<Hint>,
        )] = &[
            (
                "fly to the front of the red car",
                Car,
                Some("red"),
                R::Front,
                None,
                None,
            ),
            ("hover above the bushes", Bush, None, R::Above, None, None),
            (
                "go to the tree left of the fountain",
                Tree,
                None,
                R::None,
                Some((Spatial::LeftOf, Fountain)),
                None,
            ),
            (
                "fly to the front of the tree left of the fountain",
                Tree,
                None,
                R::Front,
                Some((Spatial::LeftOf, Fountain)),
                None,
            ),
            (
                "approach the bench near the statue",
                Bench,
                None,
                R::Near,
                Some((Spatial::Near, Statue)),
                None,
            ),
            ("fly near the bench", Bench, None, R::Near, None, None),
            (
                "go behind the white vehicle",
                Car,
                Some("white"),
                R::Behind,
                None,
                None,
            ),
            (
                "circle around the streetlight",
                LampPost,
                None,
                R::Around,
                None,
                None,
            ),
            (
                "fly to the left side of the lamp post",
                LampPost,
                None,
                R::Left,
                None,
                None,
            ),
            ("land next to the trash can", Bin, None, R::Near, None, None),
            (
                "fly to the biggest building",
                Building,
                None,
                R::None,
                None,
                Some(Hint::Biggest),
            ),
            (
                "go to the bench on the left",
                Bench,
                None,
                R::None,
                None,
                Some(Hint::Leftmost),
            ),
            ("fly through the gate", Gate, None, R::Inside, None, None),
            ("fly over the grass area", Grass, None, R::Above, None, None),
            (
                "go to the right of the gray car behind the bike",
                Car,
                Some("grey"),
                R::Right,
                Some((Spatial::Behind, Bicycle)),
                None,
            ),
            ("stop below the sign", Sign, None, R::Below, None, None),
            ("Fly to the FOUNTAIN.", Fountain, None, R::None, None, None),
            ("approach the person", Pedestrian, None, R::Near, None, None),
            (
                "go to the fountain's rear",
                Fountain,
                None,
                R::Behind,
                None,
                None,
            ),
            (
                "fly to the red car's left side",
                Car,
                Some("red"),
                R::Left,
                None,
                None,
            ),
            (
                "hover on the right of the bench",
                Bench,
                None,
                R::Right,
                None,
                None,
            ),
            (
                "move to the left-hand side of the gate",
                Gate,
                None,
                R::Left,
                None,
                None,
            ),
        ];
        for (clause, class, color, relation, anchor, hint) in table {
            let got = q(clause);
            assert_eq!(got.target.class, *class, "{clause}");
            assert_eq!(got.target.color, *color, "{clause}");
            assert_eq!(got.relation, *relation, "{clause}");
            assert_eq!(got.anchor.map(|(s, p)| (s, p.class)), *anchor, "{clause}");
            assert_eq!(got.hint, *hint, "{clause}");
        }
        assert_eq!(understand("fly up three metres", None), None);
    }

    #[test]
    fn between_takes_the_prompt_referent() {
        let got = understand("fly between the tree and the bench", Some("the bench")).expect("q");
        assert_eq!(got.relation, Relation::Between);
        assert_eq!(got.target.class, Class::Bench);
        let got = understand("fly between the tree and the bench", None).expect("q");
        assert_eq!(got.target.class, Class::Tree);
    }

    #[test]
    fn the_prompt_clause_is_read_from_the_cloud_prompt() {
        let prompt = fly0_proto::prompt::grounding_prompt(
            "fly between the tree and the bench",
            Some("the bench"),
            fly0_proto::ImageSize::GROUNDING,
        );
        let text = prompt_text(&prompt);
        assert_eq!(text.clause, "fly between the tree and the bench");
        assert_eq!(text.referent.as_deref(), Some("the bench"));
        let prompt = fly0_proto::prompt::grounding_prompt(
            "hover above the \"blue\" car",
            None,
            fly0_proto::ImageSize::GROUNDING,
        );
        assert_eq!(prompt_text(&prompt).clause, "hover above the \"blue\" car");
        assert_eq!(prompt_text("where is the car").clause, "where is the car");
    }
}
