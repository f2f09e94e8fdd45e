//! The strict parser from MLLM response text to [`Grounding`].
//!
//! Rules (paper appendix *Prompt Design for MLLM*, plus the choices below):
//!
//! * The response is a single JSON object with the four required fields
//!   `point`, `box`, `relation`, `confidence`, each of its exact JSON type: a
//!   number given as a string (`"0.8"`) is an error, not a conversion.
//! * Duplicate keys are rejected (JSON readers disagree on which one wins, so
//!   the answer is ambiguous).
//! * **Code fences are accepted**: a response that is exactly one markdown
//!   fence (` ```json ` or a bare ` ``` `) around the object is unwrapped.
//!   Servers that ignore JSON mode wrap objects this way routinely; the fence
//!   delimits the object unambiguously, so refusing it would only cost a repair
//!   round trip. Any prose before or after the object (fenced or not) is
//!   rejected: then the object's boundary is a guess.
//! * **Extra unknown keys are ignored**: a model that adds `"label"` beside
//!   the four fields has still answered every required field, each of which is
//!   fully validated, so the extra key cannot change what the edge does.
//!   Duplicates are still detected among all keys, and the response size is
//!   bounded, so extras cannot make the parser do unbounded work.
//! * Coordinates, box shape and confidence are then checked by
//!   [`Grounding::new`] (clipping by at most 2 px, `x1 < x2`, `y1 < y2`, sides
//!   of at least 8 px, confidence in `[0, 1]`).
//! * Input is bounded by [`MAX_RESPONSE_BYTES`] before any parsing, and JSON
//!   nesting by the reader's recursion limit, so hostile text can neither make
//!   the parser allocate without bound nor overflow the stack.

use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};
use serde_json::Value;

use crate::grounding::{Grounding, ImageSize};
use crate::relation::Relation;
use crate::GroundingError;

/// The longest response the parser reads. A valid grounding is under 200
/// bytes; 16 KiB leaves room for fences, whitespace and extra keys while
/// refusing runaway generations before any work is done on them.
pub const MAX_RESPONSE_BYTES: usize = 16 * 1024;

/// The four required fields, in the order errors about them are reported.
const FIELDS: [&str; 4] = ["point", "box", "relation", "confidence"];

/// Parses and validates a model response for an image of size `image`.
pub fn parse_grounding(text: &str, image: ImageSize) -> Result<Grounding, GroundingError> {
    if text.len() > MAX_RESPONSE_BYTES {
        return Err(GroundingError::TooLong {
            len: text.len(),
            max: MAX_RESPONSE_BYTES,
        });
    }
    let body = strip_fence(text.trim())?;
    if body.is_empty() {
        return Err(GroundingError::Empty);
    }
    let [point, bbox, relation, confidence] = required_fields(read_object(body)?)?;
    Grounding::new(
        numbers::<2>(point, "point", "an array of 2 numbers [x, y]")?,
        numbers::<4>(bbox, "box", "an array of 4 numbers [x1, y1, x2, y2]")?,
        relation_token(relation)?,
        number(confidence, "confidence", "a number in [0, 1]")?,
        image,
    )
}

/// Unwraps one markdown code fence that spans the whole (trimmed) response.
fn strip_fence(text: &str) -> Result<&str, GroundingError> {
    let Some(rest) = text.strip_prefix("```") else {
        return Ok(text);
    };
    let (tag, inner) = rest.split_once('\n').ok_or(GroundingError::Fence {
        detail: "the opening ``` must be followed by a line break",
    })?;
    let tag = tag.trim();
    if !(tag.is_empty() || tag.eq_ignore_ascii_case("json")) {
        return Err(GroundingError::Fence {
            detail: "the code fence language must be json or empty",
        });
    }
    let inner = inner
        .trim_end()
        .strip_suffix("```")
        .ok_or(GroundingError::Fence {
            detail: "the response must end with the closing ``` of its code fence",
        })?;
    Ok(inner.trim())
}

/// The object's entries in document order, duplicates included.
struct Entries(Vec<(String, Value)>);

impl<'de> Deserialize<'de> for Entries {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct EntriesVisitor;

        impl<'de> Visitor<'de> for EntriesVisitor {
            type Value = Entries;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a single JSON object")
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Entries, A::Error> {
                let mut entries = Vec::with_capacity(FIELDS.len());
                while let Some(entry) = map.next_entry::<String, Value>()? {
                    entries.push(entry);
                }
                Ok(Entries(entries))
            }
        }

        deserializer.deserialize_map(EntriesVisitor)
    }
}

fn read_object(body: &str) -> Result<Entries, GroundingError> {
    let mut reader = serde_json::Deserializer::from_str(body);
    let entries = Entries::deserialize(&mut reader).map_err(|error| {
        let detail = error.to_string();
        match error.classify() {
            serde_json::error::Category::Data => GroundingError::NotAnObject { detail },
            _ => GroundingError::Json { detail },
        }
    })?;
    reader
        .end()
        .map_err(|error| GroundingError::TrailingContent {
            detail: error.to_string(),
        })?;
    Ok(entries)
}

/// Picks the four required fields, refusing duplicates of any key and
/// ignoring unknown ones.
fn required_fields(entries: Entries) -> Result<[Value; 4], GroundingError> {
    let mut found: [Option<Value>; 4] = Default::default();
    let mut seen: Vec<&str> = Vec::with_capacity(entries.0.len());
    for (key, _) in &entries.0 {
        if seen.contains(&key.as_str()) {
            return Err(GroundingError::DuplicateField(key.clone()));
        }
        seen.push(key);
    }
    for (key, value) in entries.0 {
        if let Some(slot) = FIELDS.iter().position(|field| *field == key) {
            found[slot] = Some(value);
        }
    }
    let [point, bbox, relation, confidence] = found;
    Ok([
        point.ok_or(GroundingError::MissingField(FIELDS[0]))?,
        bbox.ok_or(GroundingError::MissingField(FIELDS[1]))?,
        relation.ok_or(GroundingError::MissingField(FIELDS[2]))?,
        confidence.ok_or(GroundingError::MissingField(FIELDS[3]))?,
    ])
}

fn number(
    value: Value,
    field: &'static str,
    expected: &'static str,
) -> Result<f64, GroundingError> {
    match value {
        Value::Number(number) => number
            .as_f64()
            .ok_or(GroundingError::WrongType { field, expected }),
        _ => Err(GroundingError::WrongType { field, expected }),
    }
}

fn numbers<const N: usize>(
    value: Value,
    field: &'static str,
    expected: &'static str,
) -> Result<[f64; N], GroundingError> {
    let wrong = GroundingError::WrongType { field, expected };
    let Value::Array(items) = value else {
        return Err(wrong);
    };
    if items.len() != N {
        return Err(wrong);
    }
    let mut out = [0.0; N];
    for (slot, item) in out.iter_mut().zip(items) {
        *slot = number(item, field, expected)?;
    }
    Ok(out)
}

fn relation_token(value: Value) -> Result<Relation, GroundingError> {
    let Value::String(token) = value else {
        return Err(GroundingError::WrongType {
            field: "relation",
            expected: "a string, one of the relation tokens",
        });
    };
    token
        .parse()
        .map_err(|_| GroundingError::UnknownRelation(token))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grounding::PixelBox;

    const IMAGE: ImageSize = ImageSize::GROUNDING;
    const VALID: &str =
        r#"{"point":[448,512],"box":[400,470,500,560],"relation":"front","confidence":0.82}"#;

    fn parse(text: &str) -> Result<Grounding, GroundingError> {
        parse_grounding(text, IMAGE)
    }

    fn kind(text: &str) -> &'static str {
        match parse(text) {
            Ok(_) => "ok",
            Err(error) => error.kind(),
        }
    }

    #[test]
    fn a_typical_response_parses() {
        let g = parse(VALID).unwrap();
        assert_eq!(g.point().x, 448.0);
        assert_eq!(
            g.bbox(),
            PixelBox {
                x1: 400.0,
                y1: 470.0,
                x2: 500.0,
                y2: 560.0
            }
        );
        assert_eq!(g.relation(), Relation::Front);
        assert_eq!(g.confidence(), 0.82);
    }

    #[test]
    fn every_required_field_is_required() {
        for field in FIELDS {
            let mut object: serde_json::Map<String, Value> = serde_json::from_str(VALID).unwrap();
            object.remove(field);
            let text = serde_json::to_string(&object).unwrap();
            assert_eq!(
                parse(&text),
                Err(GroundingError::MissingField(field)),
                "{field}"
            );
        }
    }

    #[test]
    fn numbers_given_as_strings_are_errors() {
        let text = VALID.replace("0.82", "\"0.82\"");
        assert!(matches!(
            parse(&text),
            Err(GroundingError::WrongType {
                field: "confidence",
                ..
            })
        ));
        let text = VALID.replace("[448,512]", "[\"448\",512]");
        assert!(matches!(
            parse(&text),
            Err(GroundingError::WrongType { field: "point", .. })
        ));
        let text = VALID.replace("\"front\"", "3");
        assert!(matches!(
            parse(&text),
            Err(GroundingError::WrongType {
                field: "relation",
                ..
            })
        ));
    }

    #[test]
    fn arrays_of_the_wrong_length_are_errors() {
        let text = VALID.replace("[448,512]", "[448,512,3]");
        assert!(matches!(
            parse(&text),
            Err(GroundingError::WrongType { field: "point", .. })
        ));
        let text = VALID.replace("[400,470,500,560]", "[400,470,500]");
        assert!(matches!(
            parse(&text),
            Err(GroundingError::WrongType { field: "box", .. })
        ));
    }

    #[test]
    fn duplicate_keys_are_rejected_even_unknown_ones() {
        let text = VALID.replace(
            "\"confidence\":0.82",
            "\"confidence\":0.82,\"confidence\":0.9",
        );
        assert_eq!(
            parse(&text),
            Err(GroundingError::DuplicateField("confidence".into()))
        );
        let text = VALID.replace("{", "{\"label\":\"car\",\"label\":\"bus\",");
        assert_eq!(
            parse(&text),
            Err(GroundingError::DuplicateField("label".into()))
        );
    }

    #[test]
    fn unknown_keys_are_ignored() {
        let text = VALID.replace("{", "{\"label\":\"red car\",\"reason\":{\"a\":1},");
        assert_eq!(parse(&text), parse(VALID));
    }

    #[test]
    fn unknown_relations_are_rejected() {
        let text = VALID.replace("front", "on_top_of");
        assert_eq!(
            parse(&text),
            Err(GroundingError::UnknownRelation("on_top_of".into()))
        );
        let text = VALID.replace("front", "Front");
        assert_eq!(kind(&text), "unknown_relation");
    }

    #[test]
    fn one_code_fence_is_unwrapped() {
        for fenced in [
            format!("```json\n{VALID}\n```"),
            format!("```JSON\n{VALID}\n```\n"),
            format!("  ```\n{VALID}```"),
        ] {
            assert_eq!(parse(&fenced), parse(VALID), "{fenced:?}");
        }
        assert_eq!(kind(&format!("```python\n{VALID}\n```")), "fence");
        assert_eq!(kind(&format!("```json\n{VALID}")), "fence");
        assert_eq!(
            kind(&format!("```json\n{VALID}\n```\nHope this helps!")),
            "fence"
        );
        assert_eq!(kind(&format!("```json {VALID} ```")), "fence");
    }

    #[test]
    fn the_hostile_table() {
        let huge = format!("{{\"point\":\"{}\"}}", "x".repeat(10 * 1024 * 1024));
        let nested = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        let deep_object = format!(
            "{{\"a\":{}1{}}}",
            "{\"a\":".repeat(10_000),
            "}".repeat(10_000)
        );
        let cases: Vec<(&str, String, &str)> = vec![
            ("empty", String::new(), "empty"),
            ("whitespace", " \n\t ".into(), "empty"),
            ("truncated", VALID[..40].into(), "json"),
            ("truncated after value", VALID[..VALID.len() - 1].into(), "json"),
            ("NaN literal", VALID.replace("0.82", "NaN"), "json"),
            ("Infinity literal", VALID.replace("0.82", "Infinity"), "json"),
            ("-Infinity literal", VALID.replace("448", "-Infinity"), "json"),
            ("1e309 overflows f64", VALID.replace("0.82", "1e309"), "json"),
            ("huge coordinate", VALID.replace("448", "1e300"), "out_of_image"),
            ("nested object as field", VALID.replace("[448,512]", "{\"x\":448,\"y\":512}"), "wrong_type"),
            ("array of objects", format!("[{VALID},{VALID}]"), "not_an_object"),
            ("two objects", format!("{VALID}{VALID}"), "trailing_content"),
            ("bare string", "\"front\"".into(), "not_an_object"),
            ("null", "null".into(), "not_an_object"),
            ("prose before", format!("Sure! Here is the JSON: {VALID}"), "json"),
            ("prose after", format!("{VALID} I hope this helps."), "trailing_content"),
            ("10 MB string", huge, "too_long"),
            ("deep array nesting", nested, "too_long"),
            ("deep object nesting", deep_object, "too_long"),
            ("negative zero-size box", VALID.replace("[400,470,500,560]", "[-0.0,-0.0,-0.0,-0.0]"), "box_too_small"),
            ("swapped corners", VALID.replace("[400,470,500,560]", "[500,560,400,470]"), "inverted_box"),
            ("box far outside", VALID.replace("[400,470,500,560]", "[400,470,1400,560]"), "out_of_image"),
            ("negative coordinate", VALID.replace("[448,512]", "[-3,512]"), "out_of_image"),
            ("confidence above one", VALID.replace("0.82", "1.5"), "confidence_out_of_range"),
            ("confidence percent", VALID.replace("0.82", "82"), "confidence_out_of_range"),
            ("negative confidence", VALID.replace("0.82", "-0.1"), "confidence_out_of_range"),
            ("relation null", VALID.replace("\"front\"", "null"), "wrong_type"),
            ("point null", VALID.replace("[448,512]", "null"), "wrong_type"),
            ("qwen bbox_2d shape", r#"[{"bbox_2d":[400,470,500,560],"label":"car"}]"#.into(), "not_an_object"),
            ("wrong key names", r#"{"bbox":[400,470,500,560],"point":[448,512],"relation":"front","confidence":0.8}"#.into(), "missing_field"),
            ("single quotes", VALID.replace('"', "'"), "json"),
            ("trailing comma", VALID.replace("0.82}", "0.82,}"), "json"),
            ("comment", VALID.replace("{", "{ // note\n"), "json"),
        ];
        for (name, text, expected) in &cases {
            assert_eq!(kind(text), *expected, "case {name}");
        }
    }

    #[test]
    fn deep_nesting_within_the_size_limit_is_a_typed_error() {
        let nested = format!("{{\"point\":{}{}}}", "[".repeat(5000), "]".repeat(5000));
        assert!(nested.len() <= MAX_RESPONSE_BYTES);
        assert_eq!(kind(&nested), "json");
    }

    #[test]
    fn display_is_plain_words_for_the_repair_prompt() {
        let text = VALID.replace("0.82", "\"0.82\"");
        let message = parse(&text).unwrap_err().to_string();
        assert_eq!(message, "field \"confidence\" must be a number in [0, 1]");
    }
}
