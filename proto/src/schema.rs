//! The JSON Schema of the grounding contract, for servers that accept
//! `response_format: {"type": "json_schema", ...}`.
//!
//! It is strict-mode compatible (OpenAI structured outputs, vLLM guided
//! decoding, llama.cpp grammars): the root is an object, every property is
//! required and `additionalProperties` is `false`. The parser stays the
//! authority — a schema-constrained server can still emit a 3 px box.

use serde_json::{json, Value};

use crate::relation::Relation;

/// The schema's name in a `json_schema` response format.
pub const SCHEMA_NAME: &str = "fly0_grounding";

/// The contract as a JSON Schema value.
pub fn grounding_schema() -> Value {
    let relations: Vec<&str> = Relation::ALL.iter().map(|r| r.as_str()).collect();
    json!({
        "type": "object",
        "properties": {
            "point": {
                "type": "array",
                "description": "[x, y]: the representative pixel of the target",
                "items": { "type": "number" },
                "minItems": 2,
                "maxItems": 2
            },
            "box": {
                "type": "array",
                "description": "[x1, y1, x2, y2]: the box tightly enclosing the target, x1 < x2, y1 < y2",
                "items": { "type": "number" },
                "minItems": 4,
                "maxItems": 4
            },
            "relation": {
                "type": "string",
                "description": "the dominant navigational relation of the clause",
                "enum": relations
            },
            "confidence": {
                "type": "number",
                "description": "confidence in [0, 1]",
                "minimum": 0,
                "maximum": 1
            }
        },
        "required": ["point", "box", "relation", "confidence"],
        "additionalProperties": false
    })
}

/// The whole `response_format` value for `json_schema` mode.
pub fn json_schema_response_format() -> Value {
    json!({
        "type": "json_schema",
        "json_schema": {
            "name": SCHEMA_NAME,
            "strict": true,
            "schema": grounding_schema()
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_mode_shape() {
        let schema = grounding_schema();
        assert_eq!(schema["type"], "object");
        assert_eq!(schema["additionalProperties"], false);
        let properties = schema["properties"].as_object().unwrap();
        let mut required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut names: Vec<&str> = properties.keys().map(String::as_str).collect();
        required.sort_unstable();
        names.sort_unstable();
        assert_eq!(required, names, "strict mode needs every property required");
        assert_eq!(
            schema["properties"]["relation"]["enum"]
                .as_array()
                .unwrap()
                .len(),
            11
        );
    }

    #[test]
    fn response_format_wraps_the_schema() {
        let format = json_schema_response_format();
        assert_eq!(format["type"], "json_schema");
        assert_eq!(format["json_schema"]["strict"], true);
        assert_eq!(format["json_schema"]["name"], SCHEMA_NAME);
        assert_eq!(format["json_schema"]["schema"], grounding_schema());
    }
}
