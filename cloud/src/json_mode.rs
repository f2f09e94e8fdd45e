//! JSON-mode negotiation and the classification of model-server errors.
//! Sans-I/O.
//!
//! The service first asks for `response_format: json_schema` (strict), falls
//! back to `json_object`, then to no `response_format` at all, each time the
//! server answers that the mode is unsupported, and remembers per endpoint
//! what worked. The bodies it recognises (status, then message):
//!
//! | server | body |
//! |---|---|
//! | vLLM before `json_schema` support | 400 `{"object":"error","message":"… response_format.type\n  Input should be 'text' or 'json_object' [type=literal_error, …]","type":"BadRequestError","param":null,"code":400}` |
//! | vLLM (current error shape) | 400 `{"error":{"message":"…","type":"BadRequestError","param":null,"code":400}}` |
//! | llama.cpp server before `json_schema` | **500** `{"error":{"code":500,"message":"response_format type must be one of \"text\" or \"json_object\", but got: json_schema","type":"server_error"}}` |
//! | Ollama | 400 `{"error":{"message":"invalid format: expected \"json\" or a JSON schema","type":"invalid_request_error","param":null,"code":null}}`; older versions ignore `json_schema` silently (the parser and the repair retry cover that) |
//! | OpenAI | 400 `{"error":{"message":"Invalid parameter: 'response_format' of type 'json_schema' is not supported with this model. …","type":"invalid_request_error","param":null,"code":null}}` (and the same for `json_object`) |
//! | other OpenAI-compatible gateways | e.g. `invalid value: \`json_schema\`, supported values are: \`json_object\` and \`text\`` |
//!
//! Such a body is recognised whatever its status (llama.cpp answers 500), as
//! long as it names the response format and says it is unsupported; a 429 is
//! never a mode problem.

use serde_json::{json, Value};

/// How the model is asked to produce JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JsonMode {
    /// `response_format: {"type": "json_schema", "json_schema": {…, "strict": true}}`.
    JsonSchema,
    /// `response_format: {"type": "json_object"}`.
    JsonObject,
    /// No `response_format`: the prompt alone asks for the object.
    None,
}

impl JsonMode {
    /// Every mode, strongest first.
    pub const ALL: [JsonMode; 3] = [JsonMode::JsonSchema, JsonMode::JsonObject, JsonMode::None];

    /// The mode's name (the `response_format` type, or `none`); a metrics label.
    pub fn as_str(self) -> &'static str {
        match self {
            JsonMode::JsonSchema => "json_schema",
            JsonMode::JsonObject => "json_object",
            JsonMode::None => "none",
        }
    }

    /// The `response_format` value to send, if any.
    pub fn response_format(self) -> Option<Value> {
        match self {
            JsonMode::JsonSchema => Some(fly0_proto::schema::json_schema_response_format()),
            JsonMode::JsonObject => Some(json!({"type": "json_object"})),
            JsonMode::None => None,
        }
    }

    /// The next weaker mode.
    pub fn fallback(self) -> Option<JsonMode> {
        match self {
            JsonMode::JsonSchema => Some(JsonMode::JsonObject),
            JsonMode::JsonObject => Some(JsonMode::None),
            JsonMode::None => None,
        }
    }
}

/// The JSON-mode setting of the config file and the CLI.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum JsonModeSetting {
    /// Start with `json_schema` and fall back as the server requires.
    #[default]
    Auto,
    /// Always this mode, never fall back (for a server known to need it).
    Fixed(JsonMode),
}

/// A JSON-mode name that is not known.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown JSON mode {0:?} (expected auto, json_schema, json_object or none)")]
pub struct UnknownJsonMode(pub String);

impl std::str::FromStr for JsonModeSetting {
    type Err = UnknownJsonMode;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "auto" {
            return Ok(JsonModeSetting::Auto);
        }
        JsonMode::ALL
            .into_iter()
            .find(|mode| mode.as_str() == s)
            .map(JsonModeSetting::Fixed)
            .ok_or_else(|| UnknownJsonMode(s.to_owned()))
    }
}

impl<'de> serde::Deserialize<'de> for JsonModeSetting {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = <String as serde::Deserialize>::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// What one endpoint has shown about JSON modes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Negotiation {
    current: JsonMode,
    confirmed: bool,
    may_fall_back: bool,
}

impl Negotiation {
    /// A fresh negotiation for a setting.
    pub fn new(setting: JsonModeSetting) -> Self {
        match setting {
            JsonModeSetting::Auto => Negotiation {
                current: JsonMode::JsonSchema,
                confirmed: false,
                may_fall_back: true,
            },
            JsonModeSetting::Fixed(mode) => Negotiation {
                current: mode,
                confirmed: false,
                may_fall_back: false,
            },
        }
    }

    /// The mode to use for the next call.
    pub fn mode(&self) -> JsonMode {
        self.current
    }

    /// Whether the server has answered a call in the current mode.
    pub fn is_confirmed(&self) -> bool {
        self.confirmed
    }

    /// The server answered a call made in `mode`.
    pub fn on_answer(&mut self, mode: JsonMode) {
        if mode == self.current {
            self.confirmed = true;
        }
    }

    /// The server said `mode` is unsupported. Returns the mode to retry with,
    /// or `None` when there is nothing weaker to try (or falling back is
    /// off). A concurrent call that already stepped down is not stepped down
    /// twice: a call that failed in a mode stronger than the current one just
    /// retries in the current one.
    pub fn on_unsupported(&mut self, mode: JsonMode) -> Option<JsonMode> {
        if !self.may_fall_back {
            return None;
        }
        if mode != self.current {
            return (rank(self.current) > rank(mode)).then_some(self.current);
        }
        let next = self.current.fallback()?;
        self.current = next;
        self.confirmed = false;
        Some(next)
    }
}

fn rank(mode: JsonMode) -> usize {
    JsonMode::ALL
        .iter()
        .position(|m| *m == mode)
        .unwrap_or(JsonMode::ALL.len())
}

/// What to do about a non-2xx answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// The server does not support the JSON mode of the call: fall back.
    ModeUnsupported,
    /// Transient (429, 408, 5xx): retry with backoff within the deadline.
    Retryable,
    /// Permanent (401, 403, 404, other 4xx): give up.
    Fatal,
}

/// Classifies an error answer to a call made in `mode`.
pub fn classify(status: u16, body: &[u8], mode: JsonMode) -> Failure {
    if status != 429 && mode != JsonMode::None && says_mode_unsupported(&error_message(body), mode)
    {
        return Failure::ModeUnsupported;
    }
    match status {
        408 | 425 | 429 => Failure::Retryable,
        500..=599 => Failure::Retryable,
        _ => Failure::Fatal,
    }
}

/// Phrases servers use to refuse a value.
const REFUSALS: [&str; 11] = [
    "not supported",
    "unsupported",
    "must be one of",
    "input should be",
    "invalid value",
    "invalid format",
    "not valid",
    "not allowed",
    "does not support",
    "unknown variant",
    "not implemented",
];

fn says_mode_unsupported(message: &str, mode: JsonMode) -> bool {
    let message = message.to_ascii_lowercase();
    let names_format = message.contains("response_format")
        || message.contains("response format")
        || message.contains(mode.as_str())
        || message.contains("invalid format: expected \"json\"");
    names_format && REFUSALS.iter().any(|phrase| message.contains(phrase))
}

/// Longest server message kept in a rejection detail.
pub const MAX_MESSAGE_BYTES: usize = 300;

/// The server's own message from an error body: `error.message` (OpenAI,
/// vLLM, llama.cpp, Ollama), top-level `message` (older vLLM), `error` as a
/// string (Ollama's native API), `detail` (FastAPI), else the body text; cut
/// to [`MAX_MESSAGE_BYTES`].
pub fn error_message(body: &[u8]) -> String {
    let from_json = serde_json::from_slice::<Value>(body).ok().and_then(|v| {
        let pick = |v: &Value| v.as_str().map(str::to_owned);
        v.get("error")
            .and_then(|e| e.get("message").and_then(pick).or_else(|| pick(e)))
            .or_else(|| v.get("message").and_then(pick))
            .or_else(|| {
                v.get("detail")
                    .map(|d| d.as_str().map_or_else(|| d.to_string(), str::to_owned))
            })
    });
    let text = from_json.unwrap_or_else(|| String::from_utf8_lossy(body).into_owned());
    cut(text.trim(), MAX_MESSAGE_BYTES)
}

/// `text` cut to at most `max` bytes on a character boundary.
pub fn cut(text: &str, max: usize) -> String {
    let mut end = text.len().min(max);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    text[..end].to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bodies as the servers send them.
    const VLLM_OLD_LITERAL: &str = r#"{"object":"error","message":"1 validation error for ChatCompletionRequest\nresponse_format.type\n  Input should be 'text' or 'json_object' [type=literal_error, input_value='json_schema', input_type=str]","type":"BadRequestError","param":null,"code":400}"#;
    const VLLM_PROMPT_TOO_LONG: &str = r#"{"error":{"message":"This model's maximum context length is 4096 tokens. However, you requested 5000 tokens.","type":"BadRequestError","param":null,"code":400}}"#;
    const LLAMACPP_500: &str = r#"{"error":{"code":500,"message":"response_format type must be one of \"text\" or \"json_object\", but got: json_schema","type":"server_error"}}"#;
    const LLAMACPP_BUSY: &str =
        r#"{"error":{"code":503,"message":"Loading model","type":"unavailable_error"}}"#;
    const OLLAMA_FORMAT: &str = r#"{"error":{"message":"invalid format: expected \"json\" or a JSON schema","type":"invalid_request_error","param":null,"code":null}}"#;
    const OPENAI_SCHEMA: &str = r#"{"error":{"message":"Invalid parameter: 'response_format' of type 'json_schema' is not supported with this model. Learn more about supported models at the Structured Outputs guide: https://platform.openai.com/docs/guides/structured-outputs","type":"invalid_request_error","param":null,"code":null}}"#;
    const OPENAI_OBJECT: &str = r#"{"error":{"message":"Invalid parameter: 'response_format' of type 'json_object' is not supported with this model.","type":"invalid_request_error","param":"response_format","code":null}}"#;
    const OPENAI_RATE: &str = r#"{"error":{"message":"Rate limit reached for gpt-4o in organization org-x on tokens per min (TPM): Limit 30000, Used 30000, Requested 800. Please try again in 1.6s.","type":"tokens","param":null,"code":"rate_limit_exceeded"}}"#;
    const OPENAI_AUTH: &str = r#"{"error":{"message":"Incorrect API key provided: sk-***. You can find your API key at https://platform.openai.com/account/api-keys.","type":"invalid_request_error","param":null,"code":"invalid_api_key"}}"#;
    const GATEWAY: &str = r#"{"error":{"code":"InvalidParameter","message":"The parameter `response_format.type` specified in the request are not valid: invalid value: `json_schema`, supported values are: `json_object` and `text`.","param":"response_format.type","type":"BadRequest"}}"#;

    #[test]
    fn mode_refusals_of_every_server_are_recognised() {
        use JsonMode::*;
        for (status, body, mode) in [
            (400, VLLM_OLD_LITERAL, JsonSchema),
            (500, LLAMACPP_500, JsonSchema),
            (400, OLLAMA_FORMAT, JsonSchema),
            (400, OPENAI_SCHEMA, JsonSchema),
            (400, OPENAI_OBJECT, JsonObject),
            (400, GATEWAY, JsonSchema),
        ] {
            assert_eq!(
                classify(status, body.as_bytes(), mode),
                Failure::ModeUnsupported,
                "{body}"
            );
        }
    }

    #[test]
    fn other_errors_are_retryable_or_fatal() {
        use JsonMode::*;
        assert_eq!(
            classify(400, VLLM_PROMPT_TOO_LONG.as_bytes(), JsonSchema),
            Failure::Fatal
        );
        assert_eq!(
            classify(503, LLAMACPP_BUSY.as_bytes(), JsonSchema),
            Failure::Retryable
        );
        assert_eq!(
            classify(429, OPENAI_RATE.as_bytes(), JsonSchema),
            Failure::Retryable
        );
        assert_eq!(
            classify(401, OPENAI_AUTH.as_bytes(), JsonSchema),
            Failure::Fatal
        );
        assert_eq!(
            classify(404, b"404 page not found", JsonSchema),
            Failure::Fatal
        );
        assert_eq!(
            classify(502, b"<html>Bad Gateway</html>", JsonObject),
            Failure::Retryable
        );
        // A mode refusal without a mode to refuse is just an error.
        assert_eq!(
            classify(500, LLAMACPP_500.as_bytes(), None),
            Failure::Retryable
        );
        assert_eq!(
            classify(400, OPENAI_OBJECT.as_bytes(), None),
            Failure::Fatal
        );
    }

    #[test]
    fn messages_are_read_from_every_shape() {
        assert!(error_message(VLLM_OLD_LITERAL.as_bytes()).starts_with("1 validation error"));
        assert!(error_message(LLAMACPP_500.as_bytes()).starts_with("response_format type must"));
        assert_eq!(
            error_message(br#"{"error":"model 'x' not found"}"#),
            "model 'x' not found"
        );
        assert_eq!(error_message(br#"{"detail":"Not Found"}"#), "Not Found");
        assert_eq!(error_message(b"  upstream timeout \n"), "upstream timeout");
        let long = "é".repeat(1000);
        let m = error_message(long.as_bytes());
        assert!(m.len() <= MAX_MESSAGE_BYTES && m.starts_with('é'));
    }

    #[test]
    fn negotiation_falls_back_and_remembers() {
        let mut n = Negotiation::new(JsonModeSetting::Auto);
        assert_eq!(n.mode(), JsonMode::JsonSchema);
        assert!(!n.is_confirmed());
        assert_eq!(
            n.on_unsupported(JsonMode::JsonSchema),
            Some(JsonMode::JsonObject)
        );
        n.on_answer(JsonMode::JsonObject);
        assert!(n.is_confirmed());
        assert_eq!(n.mode(), JsonMode::JsonObject);
        // A call still in flight in json_schema fails later: retry in json_object,
        // do not step down again.
        assert_eq!(
            n.on_unsupported(JsonMode::JsonSchema),
            Some(JsonMode::JsonObject)
        );
        assert_eq!(n.mode(), JsonMode::JsonObject);
        assert_eq!(n.on_unsupported(JsonMode::JsonObject), Some(JsonMode::None));
        assert_eq!(n.on_unsupported(JsonMode::None), Option::None);
        assert_eq!(n.mode(), JsonMode::None);
        // An answer in a stale mode does not confirm the current one.
        n.on_answer(JsonMode::JsonObject);
        assert!(!n.is_confirmed());
    }

    #[test]
    fn a_fixed_mode_never_falls_back() {
        let mut n = Negotiation::new(JsonModeSetting::Fixed(JsonMode::JsonObject));
        assert_eq!(n.mode(), JsonMode::JsonObject);
        assert_eq!(n.on_unsupported(JsonMode::JsonObject), Option::None);
        assert_eq!(n.mode(), JsonMode::JsonObject);
    }

    #[test]
    fn response_formats_and_settings() {
        let schema = JsonMode::JsonSchema.response_format().unwrap();
        assert_eq!(schema["json_schema"]["strict"], true);
        assert_eq!(
            JsonMode::JsonObject.response_format().unwrap()["type"],
            "json_object"
        );
        assert!(JsonMode::None.response_format().is_none());
        assert_eq!("auto".parse(), Ok(JsonModeSetting::Auto));
        assert_eq!("none".parse(), Ok(JsonModeSetting::Fixed(JsonMode::None)));
        assert!("json".parse::<JsonModeSetting>().is_err());
    }
}
