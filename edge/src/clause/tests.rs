#![allow(clippy::unwrap_used)]

use proptest::prelude::*;

use super::*;
use fly0_proto::config_error::Rule;
use fly0_proto::ConfigError;

/// A compact, comparable view of one clause.
#[derive(Debug, Clone, PartialEq)]
enum C {
    /// Goto: head noun, relation.
    Go(&'static str, Relation),
    /// Goto between two referents.
    Between(&'static str, &'static str),
    Hover(Option<f64>),
    Land,
    Home,
    Maneuver,
}

fn view(clause: &Clause) -> String {
    match &clause.kind {
        ClauseKind::Goto(t) => match &t.between {
            Some([a, b]) => format!("Between({a},{b})"),
            None => format!("Go({},{})", t.head, t.relation),
        },
        ClauseKind::Hover { duration_s } => format!("Hover({duration_s:?})"),
        ClauseKind::Land => "Land".to_owned(),
        ClauseKind::ReturnHome => "Home".to_owned(),
        ClauseKind::Maneuver => "Maneuver".to_owned(),
    }
}

fn expect(c: &C) -> String {
    match c {
        C::Go(head, rel) => format!("Go({head},{rel})"),
        C::Between(a, b) => format!("Between({a},{b})"),
        C::Hover(d) => format!("Hover({d:?})"),
        C::Land => "Land".to_owned(),
        C::Home => "Home".to_owned(),
        C::Maneuver => "Maneuver".to_owned(),
    }
}

fn parse(text: &str) -> Vec<String> {
    Instruction::parse(text)
        .unwrap()
        .clauses()
        .iter()
        .map(view)
        .collect()
}

fn texts(text: &str) -> Vec<String> {
    Instruction::parse(text)
        .unwrap()
        .clauses()
        .iter()
        .map(|c| c.text.clone())
        .collect()
}

fn check(text: &str, want: &[C]) {
    let want: Vec<String> = want.iter().map(expect).collect();
    assert_eq!(parse(text), want, "instruction: {text:?}");
}

use Relation as R;

#[test]
fn paper_example() {
    let text = "fly to the front of the red car, then hover above the bushes";
    check(
        text,
        &[C::Go("red car", R::Front), C::Go("bushes", R::Above)],
    );
    assert_eq!(
        texts(text),
        ["fly to the front of the red car", "hover above the bushes"]
    );
    let i = Instruction::parse(text).unwrap();
    assert_eq!(i.len(), 2);
    assert!(!i.is_empty());
    assert_eq!(i.clauses()[0].verb.as_deref(), Some("fly"));
    assert_eq!(i.clauses()[1].head(), Some("bushes"));
    assert_eq!(i.clauses()[1].relation(), R::Above);
}

#[test]
fn before_and_after_order_the_clauses() {
    // "before B, A" → A then B.
    check(
        "before landing, fly to the tree",
        &[C::Go("tree", R::None), C::Land],
    );
    // "A before B" → A then B.
    check(
        "fly to the tree before landing",
        &[C::Go("tree", R::None), C::Land],
    );
    check(
        "circle the fountain before you return home",
        &[C::Go("fountain", R::Around), C::Home],
    );
    // "after A, B" → A then B.
    check(
        "after passing the bridge, fly to the tree",
        &[C::Go("bridge", R::None), C::Go("tree", R::None)],
    );
    check(
        "after you reach the car, land",
        &[C::Go("car", R::None), C::Land],
    );
    check(
        "once you reach the fountain, hover",
        &[C::Go("fountain", R::None), C::Hover(None)],
    );
    check(
        "upon reaching the bridge, hover",
        &[C::Go("bridge", R::None), C::Hover(None)],
    );
    check(
        "as soon as you see the car, land",
        &[C::Go("car", R::None), C::Land],
    );
    // "A after B" → B then A.
    check(
        "fly to the tree after passing the bench",
        &[C::Go("bench", R::None), C::Go("tree", R::None)],
    );
    check(
        "land after you fly to the tree",
        &[C::Go("tree", R::None), C::Land],
    );
    // Without a comma the subordinate clause ends at the next bare verb.
    check(
        "before landing fly to the tree",
        &[C::Go("tree", R::None), C::Land],
    );
    // Across sentences.
    check(
        "Land. Before that, fly to the tree.",
        &[C::Go("tree", R::None), C::Land],
    );
}

#[test]
fn spatial_before_and_after_do_not_reorder() {
    check("stop before the bridge", &[C::Go("bridge", R::Front)]);
    check("before the bridge, stop", &[C::Go("bridge", R::Front)]);
    // A leading "after NP" is read as "reach NP first".
    check(
        "after the bridge, turn left",
        &[C::Go("bridge", R::None), C::Maneuver],
    );
}

#[test]
fn then_in_every_spelling_splits() {
    for text in [
        "fly to the tree then land",
        "fly to the tree and then land",
        "fly to the tree, then land",
        "fly to the tree, and then land",
        "Fly to the tree. Then land.",
        "first fly to the tree, then land",
        "fly to the tree; land",
        "fly to the tree, after that land",
        "fly to the tree and afterwards land",
        "fly to the tree followed by landing",
        "fly to the tree, and finally land",
    ] {
        check(text, &[C::Go("tree", R::None), C::Land]);
    }
}

#[test]
fn commas_and_and_split_only_between_imperatives() {
    check(
        "fly to the tree, fly to the bench, fly to the car",
        &[
            C::Go("tree", R::None),
            C::Go("bench", R::None),
            C::Go("car", R::None),
        ],
    );
    check(
        "fly to the red car and hover above it",
        &[C::Go("red car", R::None), C::Go("red car", R::Above)],
    );
    check(
        "fly to the tree, and land",
        &[C::Go("tree", R::None), C::Land],
    );
    // Lists and appositions stay whole.
    check(
        "fly to the red car, near the fountain",
        &[C::Go("red car", R::None)],
    );
    check(
        "fly between the tree, the bench",
        &[C::Between("tree", "bench")],
    );
    check("fly to the tree and the bench", &[C::Go("tree", R::None)]);
}

#[test]
fn between_keeps_its_and() {
    check(
        "fly between the tree and the bench",
        &[C::Between("tree", "bench")],
    );
    check(
        "fly between the tree and the bench, then land",
        &[C::Between("tree", "bench"), C::Land],
    );
    check(
        "go between the car and the stop sign and land",
        &[C::Between("car", "stop sign"), C::Land],
    );
    check(
        "hover in between the white van and the blue truck",
        &[C::Between("white van", "blue truck")],
    );
    // A single plural referent: relation known, referents not.
    let i = Instruction::parse("fly between the two trees").unwrap();
    let t = i.clauses()[0].target().unwrap();
    assert_eq!(
        (t.head.as_str(), t.relation, &t.between),
        ("trees", R::Between, &None)
    );
    let i = Instruction::parse("fly between the tree and the bench").unwrap();
    assert_eq!(
        i.clauses()[0].head(),
        Some("tree"),
        "head is the first referent"
    );
}

#[test]
fn head_noun_heuristic() {
    let cases: &[(&str, &str, Relation)] = &[
        ("fly to the front of the red car", "red car", R::Front),
        ("hover above the bushes", "bushes", R::Above),
        ("go to the tree left of the fountain", "tree", R::None),
        ("fly to the left side of the building", "building", R::Left),
        ("move to the right of the lamp post", "lamp post", R::Right),
        ("fly behind the white house", "white house", R::Behind),
        ("go to the back of the garage", "garage", R::Behind),
        ("fly to the far side of the pond", "pond", R::Behind),
        ("hover over the parking lot", "parking lot", R::Above),
        ("Please fly up to the top of the tower.", "tower", R::Above),
        ("fly on top of the shed", "shed", R::Above),
        ("fly under the bridge", "bridge", R::Below),
        ("fly next to the bench", "bench", R::Near),
        ("approach the white van slowly", "white van", R::Near),
        ("fly close to the lamp", "lamp", R::Near),
        ("circle the fountain", "fountain", R::Around),
        ("make a circle around the statue", "statue", R::Around),
        ("fly into the courtyard", "courtyard", R::Inside),
        ("fly through the gate", "gate", R::Inside),
        ("enter the plaza", "plaza", R::Inside),
        ("go to the middle of the road", "road", R::Inside),
        ("fly in front of the shop", "shop", R::Front),
        ("fly to the car's front", "car", R::Front),
        ("fly to the landing pad", "landing pad", R::None),
        (
            "fly to the tallest tree near the road",
            "tallest tree",
            R::None,
        ),
        ("fly to the second tree on the left", "second tree", R::None),
        ("fly to the person wearing a red shirt", "person", R::None),
        ("keep flying toward the water tower", "water tower", R::None),
        ("follow the road to the bridge", "bridge", R::None),
        (
            "fly along the river until you reach the bridge",
            "bridge",
            R::None,
        ),
        ("proceed past the gate to the fountain", "fountain", R::None),
        ("hover 2 meters above the bushes", "bushes", R::Above),
        ("search for the red car", "red car", R::None),
        ("the red car", "red car", R::None),
        ("fly straight to the Red Car", "red car", R::None),
    ];
    for (text, head, relation) in cases {
        let i = Instruction::parse(text).unwrap();
        assert_eq!(i.len(), 1, "{text:?} gave {:?}", i.clauses());
        let t = i.clauses()[0].target().unwrap();
        assert_eq!(
            (t.head.as_str(), t.relation),
            (*head, *relation),
            "instruction: {text:?}"
        );
    }
}

#[test]
fn terminal_actions_without_an_object() {
    check("land", &[C::Land]);
    check("touch down", &[C::Land]);
    check("land there", &[C::Land]);
    check("land safely", &[C::Land]);
    check("hover", &[C::Hover(None)]);
    check("stop", &[C::Hover(None)]);
    check("hold position", &[C::Hover(None)]);
    check("stay in place", &[C::Hover(None)]);
    check("wait for 3 seconds", &[C::Hover(Some(3.0))]);
    check("hover for 2 min", &[C::Hover(Some(120.0))]);
    check("hover for a moment", &[C::Hover(None)]);
    for text in [
        "return home",
        "return",
        "go home",
        "fly back home",
        "come back",
        "go back to the start",
        "return to the starting point",
        "return to base",
        "head back to the launch point",
        "return to where you took off",
        "RTH",
    ] {
        check(text, &[C::Home]);
    }
    // "return to <object>" is a goto.
    check("return to the blue car", &[C::Go("blue car", R::None)]);
}

#[test]
fn landing_or_timed_hover_at_an_object_becomes_two_clauses() {
    check("land on the helipad", &[C::Go("helipad", R::None), C::Land]);
    check(
        "land in front of the garage",
        &[C::Go("garage", R::Front), C::Land],
    );
    check(
        "touch down on the grass",
        &[C::Go("grass", R::None), C::Land],
    );
    check("land at home", &[C::Home, C::Land]);
    check(
        "hover above the bench for 5 seconds, then return to the start",
        &[C::Go("bench", R::Above), C::Hover(Some(5.0)), C::Home],
    );
    assert_eq!(texts("touch down on the grass")[1], "touch down");
}

#[test]
fn manoeuvres_have_nothing_to_ground() {
    for text in [
        "turn left",
        "ascend to 5 meters",
        "take off",
        "fly forward 10 meters",
        "fly to the left",
        "rotate 90 degrees",
        "turn around",
        "descend",
    ] {
        check(text, &[C::Maneuver]);
    }
    check(
        "take off and fly to the tall tree",
        &[C::Maneuver, C::Go("tall tree", R::None)],
    );
    check(
        "once you reach the fountain turn left and land",
        &[C::Go("fountain", R::None), C::Maneuver, C::Land],
    );
}

#[test]
fn pronouns_take_the_previous_target_in_head_and_text() {
    let text = "fly toward the building, circle it, then come back";
    check(
        text,
        &[
            C::Go("building", R::None),
            C::Go("building", R::Around),
            C::Home,
        ],
    );
    assert_eq!(texts(text)[1], "circle the building");
    check(
        "fly to the bench and land on it",
        &[C::Go("bench", R::None), C::Go("bench", R::None), C::Land],
    );
    // Nothing to refer to: the pronoun stays.
    check("hover above it", &[C::Go("it", R::Above)]);
}

#[test]
fn longer_real_phrasings() {
    check(
        "First, fly over the parking lot. Then, land next to the blue truck.",
        &[
            C::Go("parking lot", R::Above),
            C::Go("blue truck", R::Near),
            C::Land,
        ],
    );
    check(
        "cross the street and hover in front of the shop",
        &[C::Go("street", R::None), C::Go("shop", R::Front)],
    );
    check(
        "go to the tree behind the house, then land",
        &[C::Go("tree", R::None), C::Land],
    );
    check(
        "fly to the bench near the fountain then hover",
        &[C::Go("bench", R::None), C::Hover(None)],
    );
    check(
        "head towards the tallest building and circle around it",
        &[
            C::Go("tallest building", R::None),
            C::Go("tallest building", R::Around),
        ],
    );
    check(
        "fly through the gate, then go back home",
        &[C::Go("gate", R::Inside), C::Home],
    );
    check(
        "go to the car then to the tree",
        &[C::Go("car", R::None), C::Go("tree", R::None)],
    );
    check(
        "approach the red car, hover above it for 10 s, then land on the grass behind the bench",
        &[
            C::Go("red car", R::Near),
            C::Go("red car", R::Above),
            C::Hover(Some(10.0)),
            C::Go("grass", R::None),
            C::Land,
        ],
    );
    check(
        "Fly to the front of the tree beside the footpath, then hover near the low bush.",
        &[C::Go("tree", R::Front), C::Go("low bush", R::Near)],
    );
}

#[test]
fn clause_text_keeps_relation_phrases_and_casing() {
    assert_eq!(
        texts("Then fly to the tree LEFT of the fountain, and then land."),
        ["fly to the tree LEFT of the fountain", "land"]
    );
    assert_eq!(
        texts("fly to the red car, near the fountain"),
        ["fly to the red car, near the fountain"]
    );
}

#[test]
fn empty_and_oversized_instructions_are_typed_errors() {
    for text in ["", "   ", "...", ", ; !", "then, then", "and then."] {
        assert_eq!(
            Instruction::parse(text),
            Err(ClauseError::Empty),
            "{text:?}"
        );
    }
    let long = "fly to the tree ".repeat(200);
    assert_eq!(
        Instruction::parse(&long),
        Err(ClauseError::TooLong {
            chars: long.chars().count(),
            max: MAX_INSTRUCTION_CHARS
        })
    );
}

#[test]
fn relation_hints_map_to_contract_tokens() {
    let tokens: Vec<&str> = Relation::ALL.iter().map(|r| r.as_str()).collect();
    assert_eq!(
        tokens,
        [
            "front", "behind", "left", "right", "above", "below", "near", "around", "inside",
            "between", "none"
        ]
    );
    assert_eq!(Relation::Front.to_string(), "front");
}

// ---------------------------------------------------------------- tracker

fn tracker(text: &str) -> ClauseTracker {
    ClauseTracker::new(
        Instruction::parse(text).unwrap(),
        ClauseTrackerConfig::default(),
    )
    .unwrap()
}

#[test]
fn tracker_defaults_and_validation() {
    let c = ClauseTrackerConfig::default();
    assert_eq!(c.completion_radius_m, 1.5);
    assert_eq!(c.not_visible_updates, 3);
    let bad_radius = ClauseTrackerConfig {
        completion_radius_m: f64::NAN,
        ..c.clone()
    };
    let err = bad_radius.validate().unwrap_err();
    assert_eq!(err.field(), Some("completion_radius_m"));
    assert_eq!(err.rule(), Some(&Rule::PositiveFinite));
    let bad_count = ClauseTrackerConfig {
        not_visible_updates: 0,
        ..c
    };
    assert_eq!(
        bad_count.validate(),
        Err(ConfigError::invalid(
            "not_visible_updates",
            0,
            Rule::AtLeast("1".into())
        ))
    );
}

#[test]
fn tracker_advances_inside_the_completion_radius() {
    let mut t = tracker("fly to the tree, then land");
    assert_eq!(t.on_distance(1.51), None);
    assert_eq!(t.on_distance(f64::NAN), None);
    assert_eq!(t.index(), 0);
    assert_eq!(
        t.on_distance(1.5),
        Some(ClauseAdvance::Reached {
            index: 0,
            distance_m: 1.5
        })
    );
    assert_eq!(t.index(), 1);
    assert_eq!(t.active().map(|c| &c.kind), Some(&ClauseKind::Land));
    assert_eq!(t.advance(), Some(ClauseAdvance::Forced { index: 1 }));
    assert!(t.is_finished());
    assert_eq!(t.active(), None);
    assert_eq!(t.on_distance(0.0), None);
    assert_eq!(t.advance(), None);
}

#[test]
fn tracker_advances_after_three_consecutive_not_visible_updates() {
    let mut t = tracker("fly to the tree, then fly to the bench");
    assert_eq!(t.on_semantic_update(false), None);
    assert_eq!(t.on_semantic_update(false), None);
    assert_eq!(t.on_semantic_update(true), None, "visible resets");
    assert_eq!(t.not_visible_count(), 0);
    assert_eq!(t.on_semantic_update(false), None);
    assert_eq!(t.on_semantic_update(false), None);
    assert_eq!(
        t.on_semantic_update(false),
        Some(ClauseAdvance::NotVisible {
            index: 0,
            updates: 3
        })
    );
    assert_eq!(t.index(), 1);
    assert_eq!(t.not_visible_count(), 0, "count restarts per clause");
    assert_eq!(t.clauses().len(), 2);
}

// ---------------------------------------------------------------- proptest

const VOCAB: &[&str] = &[
    "fly", "to", "the", "front", "of", "red", "car", ",", "then", "hover", "above", "bushes",
    "before", "after", "landing", "land", "and", "between", "tree", "bench", "left", "right",
    "side", "near", "it", "you", "reach", "once", "when", "return", "home", "back", "for", "5",
    "seconds", "circle", "around", ".", ";", "stop", "sign", "take", "off", "'s", "as", "soon",
    "prior", "go", "follow", "until", "that", "make", "a", "in", "top", "m", "passing", "then,",
];

proptest! {
    /// Arbitrary text never panics, and parsing is deterministic.
    #[test]
    fn arbitrary_text_never_panics_and_is_deterministic(text in any::<String>()) {
        let a = Instruction::parse(&text);
        let b = Instruction::parse(&text);
        prop_assert_eq!(a, b);
    }

    /// Sentences built from the parser's own vocabulary exercise every
    /// branch; they never panic, are deterministic, and every clause has
    /// text and a non-empty head when it has a target.
    #[test]
    fn vocabulary_soup_never_panics(words in proptest::collection::vec(proptest::sample::select(VOCAB), 0..40)) {
        let text = words.join(" ");
        let a = Instruction::parse(&text);
        prop_assert_eq!(&a, &Instruction::parse(&text));
        if let Ok(instruction) = a {
            prop_assert!(!instruction.is_empty());
            for clause in instruction.clauses() {
                prop_assert!(!clause.text.is_empty());
                if let Some(t) = clause.target() {
                    prop_assert!(!t.head.is_empty());
                }
            }
        }
    }
}
