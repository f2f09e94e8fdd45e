//! The two prompts of the contract: grounding an active clause, and the single
//! schema-repair retry.

use crate::grounding::ImageSize;
use crate::GroundingError;

/// The schema as the model reads it in the prompt.
const SCHEMA_TEXT: &str = r#"{
  "point": [x, y],
  "box": [x1, y1, x2, y2],
  "relation": "front|behind|left|right|above|below|near|around|inside|between|none",
  "confidence": c
}"#;

/// How much of an invalid answer the repair prompt quotes back. Longer
/// answers are cut: quoting a runaway generation would cost more tokens than
/// the repair is worth, and the parser error already says what is wrong.
pub const REPAIR_QUOTE_MAX_BYTES: usize = 2048;

/// The grounding prompt for one active clause.
///
/// `referent` is set when a `between` clause is grounded one noun phrase at a
/// time: the clause gives the context, the referent says which object to box.
pub fn grounding_prompt(clause: &str, referent: Option<&str>, image: ImageSize) -> String {
    let target = match referent {
        Some(phrase) => format!(
            "Active clause: \"{clause}\"\nLocate only this referent of the clause: \"{phrase}\". Use relation \"between\".\n"
        ),
        None => format!("Active clause: \"{clause}\"\n"),
    };
    format!(
        "You see the current camera image of a UAV ({width}x{height} pixels, origin at the top-left corner, x to the right, y downwards) and one navigation clause.\n\
{target}\n\
Answer with exactly one JSON object in this schema and nothing else:\n\
{SCHEMA_TEXT}\n\n\
Rules:\n\
1. \"point\" is one pixel that best represents the target the clause refers to.\n\
2. \"box\" is the tightest box around that object or region in this image, in pixels, with x1 < x2 and y1 < y2.\n\
3. \"relation\" is the main spatial relation the clause asks for, one of the listed tokens.\n\
4. \"confidence\" is a number between 0 and 1.\n\
5. If the target is only partly visible, give your best estimate and a lower confidence.\n\
6. If the clause names a region (a road, a grass area, a plaza), box the region and use \"none\" unless the clause states a relation.\n\
7. Output the JSON object only: no prose, no explanation.\n",
        width = image.width,
        height = image.height,
    )
}

/// The single schema-repair prompt: only the invalid text, the parser's error
/// and the schema. It carries no hint about where the target is.
pub fn repair_prompt(invalid_response: &str, error: &GroundingError) -> String {
    let quoted = quote_prefix(invalid_response, REPAIR_QUOTE_MAX_BYTES);
    format!(
        "Your previous answer does not follow the required schema.\n\
Previous answer:\n{quoted}\n\
Error: {error}\n\
Schema:\n{SCHEMA_TEXT}\n\
Answer again with exactly one JSON object in this schema and nothing else.\n"
    )
}

/// The longest prefix of `text` of at most `max` bytes that ends on a
/// character boundary, marked when cut.
fn quote_prefix(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_owned();
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… [cut, {} bytes in all]", &text[..end], text.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::relation::Relation;

    #[test]
    fn grounding_prompt_names_the_clause_the_schema_and_every_relation() {
        let prompt = grounding_prompt(
            "fly to the front of the red car",
            None,
            ImageSize::GROUNDING,
        );
        assert!(prompt.contains("\"fly to the front of the red car\""));
        assert!(prompt.contains("896x896"));
        for relation in Relation::ALL {
            assert!(prompt.contains(relation.as_str()), "{relation}");
        }
        for field in ["\"point\"", "\"box\"", "\"relation\"", "\"confidence\""] {
            assert!(prompt.contains(field));
        }
        assert!(!prompt.contains("Locate only this referent"));
    }

    #[test]
    fn between_prompt_names_one_referent() {
        let prompt = grounding_prompt(
            "fly between the tree and the bench",
            Some("the bench"),
            ImageSize::GROUNDING,
        );
        assert!(prompt.contains("Locate only this referent of the clause: \"the bench\""));
    }

    #[test]
    fn repair_prompt_has_only_text_error_and_schema() {
        let error = GroundingError::MissingField("box");
        let prompt = repair_prompt("{\"point\":[1,2]}", &error);
        assert!(prompt.contains("{\"point\":[1,2]}"));
        assert!(prompt.contains("Error: missing required field \"box\""));
        assert!(prompt.contains(SCHEMA_TEXT));
        assert!(!prompt.contains("Active clause"), "no clause, no hint");
    }

    #[test]
    fn repair_prompt_cuts_runaway_text_on_a_char_boundary() {
        let runaway = "é".repeat(REPAIR_QUOTE_MAX_BYTES);
        let prompt = repair_prompt(&runaway, &GroundingError::Empty);
        assert!(prompt.len() < REPAIR_QUOTE_MAX_BYTES + 600);
        assert!(prompt.contains("[cut, 4096 bytes in all]"));
    }
}
