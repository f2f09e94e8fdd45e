//! Property tests: the parser is total on hostile input and exact on valid input.

use fly0_proto::{parse_grounding, GroundingError, ImageSize, Relation, MAX_RESPONSE_BYTES};
use proptest::prelude::*;

const IMAGE: ImageSize = ImageSize::GROUNDING;
const VALID: &str =
    r#"{"point":[448,512],"box":[400,470,500,560],"relation":"front","confidence":0.82}"#;

fn any_relation() -> impl Strategy<Value = Relation> {
    prop::sample::select(Relation::ALL.to_vec())
}

/// Fragments that hostile or broken model output is made of.
fn json_fragment() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("{".to_owned()),
        Just("}".to_owned()),
        Just("[".to_owned()),
        Just("]".to_owned()),
        Just(",".to_owned()),
        Just(":".to_owned()),
        Just("\"point\"".to_owned()),
        Just("\"box\"".to_owned()),
        Just("\"relation\"".to_owned()),
        Just("\"confidence\"".to_owned()),
        Just("```json\n".to_owned()),
        Just("```".to_owned()),
        Just("NaN".to_owned()),
        Just("1e309".to_owned()),
        Just("-0".to_owned()),
        Just("null".to_owned()),
        "-?[0-9]{1,6}(\\.[0-9]{1,3})?".prop_map(|s| s),
        "\"[a-z ]{0,8}\"".prop_map(|s| s),
        "[ \\n\\t]{1,3}".prop_map(|s| s),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_text_never_panics(text in any::<String>()) {
        let _ = parse_grounding(&text, IMAGE);
    }

    #[test]
    fn json_like_soup_never_panics(parts in prop::collection::vec(json_fragment(), 0..40)) {
        let _ = parse_grounding(&parts.concat(), IMAGE);
    }

    #[test]
    fn mutated_valid_responses_never_panic(
        at in 0usize..VALID.len(),
        len in 0usize..8,
        insert in "[ -~]{0,6}",
    ) {
        let end = (at + len).min(VALID.len());
        let mutated = format!("{}{}{}", &VALID[..at], insert, &VALID[end..]);
        match parse_grounding(&mutated, IMAGE) {
            Ok(g) => {
                // Whatever got through obeys the contract.
                prop_assert!((0.0..=1.0).contains(&g.confidence()));
                prop_assert!(g.bbox().width() >= 8.0 && g.bbox().height() >= 8.0);
                prop_assert!(g.bbox().x2 <= 896.0 && g.bbox().y2 <= 896.0);
                prop_assert!(g.bbox().x1 >= 0.0 && g.bbox().y1 >= 0.0);
            }
            Err(error) => prop_assert!(!error.to_string().is_empty()),
        }
    }

    #[test]
    fn valid_responses_parse_exactly(
        x1 in 0.0f64..880.0, y1 in 0.0f64..880.0,
        w in 8.0f64..400.0, h in 8.0f64..400.0,
        confidence in 0.0f64..=1.0,
        relation in any_relation(),
    ) {
        let (x2, y2) = ((x1 + w).min(896.0), (y1 + h).min(896.0));
        prop_assume!(x2 - x1 >= 8.0 && y2 - y1 >= 8.0);
        let (px, py) = ((x1 + x2) / 2.0, (y1 + y2) / 2.0);
        let text = serde_json::json!({
            "point": [px, py], "box": [x1, y1, x2, y2],
            "relation": relation.as_str(), "confidence": confidence,
        }).to_string();
        let g = parse_grounding(&text, IMAGE).unwrap();
        prop_assert_eq!(g.relation(), relation);
        prop_assert_eq!(g.confidence(), confidence);
        prop_assert_eq!(g.bbox().x1, x1);
        prop_assert_eq!(g.bbox().y2, y2);
        prop_assert_eq!(g.point().x, px);
        // The validated form re-parses to itself.
        let again = parse_grounding(&g.to_json().to_string(), IMAGE).unwrap();
        prop_assert_eq!(again, g);
    }

    #[test]
    fn confidence_outside_unit_interval_is_always_rejected(c in prop_oneof![-1e6f64..-1e-9, 1.0f64 + 1e-9..1e6]) {
        let text = VALID.replace("0.82", &format!("{c:?}"));
        let is_range_error = matches!(
            parse_grounding(&text, IMAGE),
            Err(GroundingError::ConfidenceOutOfRange { .. })
        );
        prop_assert!(is_range_error);
    }

    #[test]
    fn oversized_input_is_refused_before_parsing(extra in 1usize..4096) {
        let text = format!("{VALID}{}", " ".repeat(MAX_RESPONSE_BYTES - VALID.len() + extra));
        let is_too_long = matches!(parse_grounding(&text, IMAGE), Err(GroundingError::TooLong { .. }));
        prop_assert!(is_too_long);
    }
}
