//! Words and templates that turn a chosen referent and relation into an
//! operator-like instruction, with paraphrases: several verbs and templates
//! per relation, noun synonyms, colour words for cars, viewer-relative
//! directions and landmark phrases for repeated objects.
//!
//! Every template stays inside what the edge's clause parser
//! (`fly0_edge::clause`) reads: the tests parse every generated instruction
//! and compare its clauses with the ground truth. The vocabulary is public so
//! that the simulated MLLM understands exactly the words the episodes use.

use fly0_proto::Relation;

use crate::rng::Rng;
use crate::scene::{Class, SceneObject};

/// The nouns an instruction may use for a class, the plain one first.
pub fn nouns(class: Class) -> &'static [&'static str] {
    match class {
        Class::Tree => &["tree"],
        Class::Bush => &["bush", "shrub"],
        Class::LampPost => &["lamp post", "street lamp", "lamppost"],
        Class::Pole => &["pole"],
        Class::Sign => &["sign", "road sign", "signpost"],
        Class::Bench => &["bench", "park bench"],
        Class::Car => &["car", "vehicle"],
        Class::Building => &["building"],
        Class::Gate => &["gate", "gateway"],
        Class::Road => &["road", "path"],
        Class::Grass => &["lawn", "grass"],
        Class::Fountain => &["fountain"],
        Class::Statue => &["statue", "sculpture", "monument"],
        Class::Bin => &["bin", "trash can", "litter bin"],
        Class::Fence => &["fence"],
        Class::Bicycle => &["bicycle", "bike"],
        Class::Pedestrian => &["person", "pedestrian"],
    }
}

/// Footprint area (m²) under which a building is also called a kiosk.
const KIOSK_MAX_AREA_M2: f64 = 40.0;

/// The class a noun names, for readers of instructions (the simulated MLLM):
/// the inverse of [`nouns`], plus "kiosk".
pub fn class_of_noun(noun: &str) -> Option<Class> {
    if noun == "kiosk" {
        return Some(Class::Building);
    }
    Class::ALL.into_iter().find(|c| nouns(*c).contains(&noun))
}

/// Named colours with their sRGB reference and the words used for them.
pub const COLOURS: [([u8; 3], &[&str]); 7] = [
    ([200, 30, 30], &["red"]),
    ([30, 60, 200], &["blue"]),
    ([235, 235, 235], &["white"]),
    ([25, 25, 25], &["black"]),
    ([160, 165, 170], &["grey", "gray", "silver"]),
    ([230, 200, 20], &["yellow"]),
    ([30, 140, 60], &["green"]),
];

/// Largest RGB distance at which a colour still gets a name.
const COLOUR_MATCH_MAX: f64 = 60.0;

/// The index into [`COLOURS`] of the named colour nearest `rgb`, if close.
pub fn colour_index(rgb: [u8; 3]) -> Option<usize> {
    let dist = |a: [u8; 3], b: [u8; 3]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (f64::from(*x) - f64::from(y)).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    COLOURS
        .iter()
        .enumerate()
        .map(|(i, (c, _))| (i, dist(*c, rgb)))
        .filter(|(_, d)| *d <= COLOUR_MATCH_MAX)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

fn pick<'a>(rng: &mut Rng, items: &[&'a str]) -> &'a str {
    rng.pick(items).copied().unwrap_or("")
}

/// "the red car", "the shrub", "the kiosk": a noun phrase with its article.
pub fn noun_phrase(rng: &mut Rng, object: &SceneObject, with_colour: bool) -> String {
    let mut noun = pick(rng, nouns(object.class));
    if object.class == Class::Building
        && object.size_m[0] * object.size_m[1] < KIOSK_MAX_AREA_M2
        && rng.chance(0.5)
    {
        noun = "kiosk";
    }
    let colour = with_colour
        .then(|| colour_index(object.color))
        .flatten()
        .and_then(|i| COLOURS.get(i))
        .map(|(_, words)| pick(rng, words));
    match colour {
        Some(c) => format!("the {c} {noun}"),
        None => format!("the {noun}"),
    }
}

/// Where the referent is relative to the vehicle's heading at the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewDirection {
    /// Left of the heading.
    Left,
    /// Right of the heading.
    Right,
    /// Straight ahead.
    Ahead,
}

/// Where the referent is relative to a landmark, as seen from the viewpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandmarkSide {
    /// Left of the landmark.
    Left,
    /// Right of the landmark.
    Right,
    /// Farther away than the landmark.
    Behind,
    /// Nearer than the landmark.
    InFront,
    /// Just beside it (no clear side).
    Next,
}

/// What one clause says.
#[derive(Debug, Clone, PartialEq)]
pub struct ClauseWords {
    /// The relation to word.
    pub relation: Relation,
    /// The referent's noun phrase ("the red car"), or "it" for the previous
    /// clause's referent.
    pub np: String,
    /// `between`: the second referent's noun phrase.
    pub second_np: Option<String>,
    /// A viewer-relative direction after the noun phrase.
    pub direction: Option<ViewDirection>,
    /// A landmark phrase after the noun phrase ("left of the fountain").
    pub landmark: Option<(LandmarkSide, String)>,
    /// `inside` a ground region (lawn): "the middle of"; otherwise (a gate)
    /// "through".
    pub region: bool,
}

fn direction_phrase(rng: &mut Rng, d: ViewDirection) -> &'static str {
    match d {
        ViewDirection::Left => pick(rng, &["on your left", "to your left", "on the left"]),
        ViewDirection::Right => pick(rng, &["on your right", "to your right", "on the right"]),
        ViewDirection::Ahead => pick(rng, &["in front of you", "right in front of you"]),
    }
}

fn landmark_phrase(rng: &mut Rng, side: LandmarkSide) -> &'static str {
    match side {
        // Not "just left of" (the parser keeps "just" in the noun phrase)
        // nor "to the left of" (after "through"/"over" the parser reads a
        // "to" phrase as the destination).
        LandmarkSide::Left => pick(rng, &["left of", "on the left of"]),
        LandmarkSide::Right => pick(rng, &["right of", "on the right of"]),
        LandmarkSide::Behind => pick(rng, &["behind", "beyond"]),
        LandmarkSide::InFront => pick(rng, &["in front of"]),
        LandmarkSide::Next => pick(rng, &["next to", "near", "beside", "by"]),
    }
}

/// Templates per relation; `{}` is the full noun phrase. Possessive forms
/// (`{}'s front`) are used only for plain noun phrases.
fn templates(relation: Relation) -> &'static [&'static str] {
    match relation {
        Relation::None => &[
            "fly to {}",
            "go to {}",
            "head to {}",
            "navigate to {}",
            "fly straight to {}",
            "move to {}",
            "head towards {}",
            "find {}",
            "reach {}",
        ],
        Relation::Front => &[
            "fly to the front of {}",
            "hover in front of {}",
            "go to the front side of {}",
            "move in front of {}",
        ],
        Relation::Behind => &[
            "fly behind {}",
            "go to the back of {}",
            "move to the far side of {}",
            "hover behind {}",
            "fly to the rear of {}",
        ],
        Relation::Left => &[
            "fly to the left of {}",
            "go to the left side of {}",
            "move to the left-hand side of {}",
            "hover on the left of {}",
        ],
        Relation::Right => &[
            "fly to the right of {}",
            "go to the right side of {}",
            "move to the right-hand side of {}",
            "hover on the right of {}",
        ],
        Relation::Above => &[
            "hover above {}",
            "fly over {}",
            "go to the top of {}",
            "fly directly above {}",
            "hover over {}",
        ],
        Relation::Below => &[
            "fly under {}",
            "hover below {}",
            "go underneath {}",
            "fly beneath {}",
        ],
        Relation::Near => &[
            "fly next to {}",
            "hover near {}",
            "go close to {}",
            "approach {}",
            "fly beside {}",
        ],
        Relation::Around => &[
            "circle {}",
            "fly around {}",
            "orbit {}",
            "make a circle around {}",
        ],
        Relation::Inside => &["fly through {}", "go through {}", "pass through {}"],
        Relation::Between => &["fly between {} and {}", "hover in between {} and {}"],
    }
}

/// Possessive paraphrases, for noun phrases without a landmark.
fn possessive_templates(relation: Relation) -> &'static [&'static str] {
    match relation {
        Relation::Front => &["fly to {}'s front"],
        Relation::Behind => &["go to {}'s rear"],
        Relation::Left => &["fly to {}'s left side"],
        Relation::Right => &["fly to {}'s right side"],
        _ => &[],
    }
}

fn fill(template: &str, args: &[&str]) -> String {
    let mut out = String::with_capacity(template.len() + 32);
    let mut parts = template.split("{}");
    let mut args = args.iter();
    if let Some(first) = parts.next() {
        out.push_str(first);
    }
    for part in parts {
        out.push_str(args.next().copied().unwrap_or(""));
        out.push_str(part);
    }
    out
}

/// Words one clause, lower case, no final punctuation.
pub fn clause(rng: &mut Rng, words: &ClauseWords) -> String {
    let mut np = words.np.clone();
    if let Some(d) = words.direction {
        np = format!("{np} {}", direction_phrase(rng, d));
    }
    let plain = words.landmark.is_none() && words.direction.is_none() && words.np != "it";
    if let Some((side, landmark_np)) = &words.landmark {
        np = format!("{np} {} {landmark_np}", landmark_phrase(rng, *side));
    }
    if words.relation == Relation::Inside && words.region {
        let region = [
            "fly into the middle of {}",
            "go to the centre of {}",
            "hover over the middle of {}",
            "fly to the center of {}",
        ];
        return fill(pick(rng, &region), &[&np]);
    }
    if words.relation == Relation::Between {
        let second = words.second_np.clone().unwrap_or_default();
        return fill(pick(rng, templates(Relation::Between)), &[&np, &second]);
    }
    let possessive = possessive_templates(words.relation);
    if plain && !possessive.is_empty() && rng.chance(0.2) {
        return fill(pick(rng, possessive), &[&np]);
    }
    fill(pick(rng, templates(words.relation)), &[&np])
}

/// Joins clauses into one instruction with sequence markers the parser
/// splits on, and an operator's capitalisation and punctuation.
pub fn instruction(rng: &mut Rng, clauses: &[String]) -> String {
    let mut text = String::new();
    let lead = if clauses.len() > 1 && rng.chance(0.25) {
        "first, "
    } else if rng.chance(0.15) {
        "please "
    } else {
        ""
    };
    text.push_str(lead);
    for (i, c) in clauses.iter().enumerate() {
        if i > 0 {
            let last = i + 1 == clauses.len() && clauses.len() > 2;
            let joint = if last {
                pick(rng, &[", and finally ", ", finally ", ", then "])
            } else {
                pick(
                    rng,
                    &[
                        ", then ",
                        " and then ",
                        ". Then ",
                        ", after that ",
                        ". After that, ",
                        " then ",
                    ],
                )
            };
            text.push_str(joint);
        }
        text.push_str(c);
    }
    if rng.chance(0.5) {
        text.push('.');
    }
    capitalise(&text)
}

fn capitalise(text: &str) -> String {
    let mut chars = text.chars();
    match chars.next() {
        Some(first) => first.to_uppercase().chain(chars).collect(),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mllm::clause::understand;

    /// Every phrasing the generator writes is read back, by the simulated
    /// model's clause parser, with the relation it was written for: a model
    /// that misreads "the fountain's rear" flies the episode to the wrong
    /// place.
    #[test]
    fn the_simulated_model_reads_every_template_with_its_relation() {
        let mut misread = Vec::new();
        for relation in Relation::ALL {
            for template in templates(relation)
                .iter()
                .chain(possessive_templates(relation))
            {
                let text = fill(template, &["the fountain", "the bench"]);
                let got = understand(&text, None).map(|q| q.relation);
                if got != Some(relation) {
                    misread.push(format!("{text:?}: {got:?}, want {relation:?}"));
                }
            }
        }
        assert!(misread.is_empty(), "{misread:#?}");
    }
}
