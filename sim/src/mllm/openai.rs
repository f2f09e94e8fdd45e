//! The OpenAI chat-completions wire format as a vLLM server speaks it:
//! request validation with OpenAI-style error bodies, the completion body
//! and `usage` token counts.

use serde_json::{json, Map, Value};

use super::answer::Format;

/// The largest request body accepted (an 896×896 JPEG data URL is about
/// 130 KiB; vLLM's own limit is set by its proxy, commonly tens of MiB).
pub const MAX_BODY_BYTES: usize = 16 * 1024 * 1024;

/// The context window the simulated models report (tokens).
pub const MAX_MODEL_LEN: u64 = 32_768;

/// A refused request: HTTP status and the OpenAI-style error body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    /// HTTP status.
    pub status: u16,
    /// `error.message`.
    pub message: String,
    /// `error.type` (vLLM's exception names).
    pub kind: &'static str,
    /// `error.param`.
    pub param: Option<&'static str>,
}

impl ApiError {
    /// A 400 `BadRequestError`.
    pub fn bad_request(message: impl Into<String>, param: Option<&'static str>) -> Self {
        ApiError {
            status: 400,
            message: message.into(),
            kind: "BadRequestError",
            param,
        }
    }

    /// A 404 as vLLM answers for a model it does not serve.
    pub fn unknown_model(model: &str) -> Self {
        ApiError {
            status: 404,
            message: format!("The model `{model}` does not exist."),
            kind: "NotFoundError",
            param: Some("model"),
        }
    }

    /// A 413 for a body over [`MAX_BODY_BYTES`].
    pub fn too_large(len: usize) -> Self {
        ApiError {
            status: 413,
            message: format!(
                "Request body of {len} bytes exceeds the limit of {MAX_BODY_BYTES} bytes."
            ),
            kind: "RequestEntityTooLarge",
            param: None,
        }
    }

    /// The JSON body `{"error": {"message", "type", "param", "code"}}`.
    pub fn body(&self) -> Vec<u8> {
        let value = json!({
            "error": {
                "message": self.message,
                "type": self.kind,
                "param": self.param,
                "code": self.status,
            }
        });
        serde_json::to_vec(&value).unwrap_or_default()
    }
}

/// What the model needs from a valid request.
#[derive(Debug, Clone, PartialEq)]
pub struct ChatRequest {
    /// The text parts, joined in order.
    pub text: String,
    /// The one `image_url` URL, if any.
    pub image_url: Option<String>,
    /// Sampling temperature (0 when absent: the cloud always sends 0).
    pub temperature: f64,
    /// `max_tokens` or `max_completion_tokens`.
    pub max_tokens: Option<u64>,
    /// `response_format`.
    pub format: Format,
}

fn field_error(field: &'static str, what: &str) -> ApiError {
    ApiError::bad_request(format!("{field}: {what}"), Some(field))
}

/// Validates a request body for `model`, as vLLM's request model does.
pub fn parse_request(body: &[u8], model: &str) -> Result<ChatRequest, ApiError> {
    if body.len() > MAX_BODY_BYTES {
        return Err(ApiError::too_large(body.len()));
    }
    let value: Value = serde_json::from_slice(body).map_err(|e| {
        ApiError::bad_request(format!("Invalid JSON in the request body: {e}"), None)
    })?;
    let Value::Object(object) = value else {
        return Err(ApiError::bad_request(
            "The request body must be a JSON object.",
            None,
        ));
    };
    match object.get("model") {
        Some(Value::String(name)) if name == model => {}
        Some(Value::String(name)) => return Err(ApiError::unknown_model(name)),
        Some(_) => return Err(field_error("model", "Input should be a valid string")),
        None => return Err(field_error("model", "Field required")),
    }
    if object.get("stream").and_then(Value::as_bool) == Some(true) {
        return Err(field_error(
            "stream",
            "streaming is not supported by the simulated server; send stream=false",
        ));
    }
    match object.get("n") {
        None | Some(Value::Null) => {}
        Some(n) if n.as_u64() == Some(1) => {}
        Some(_) => return Err(field_error("n", "only n=1 is supported")),
    }
    let temperature = match object.get("temperature") {
        None | Some(Value::Null) => 0.0,
        Some(v) => match v.as_f64() {
            Some(t) if (0.0..=2.0).contains(&t) => t,
            Some(_) => {
                return Err(field_error(
                    "temperature",
                    "Input should be between 0 and 2",
                ))
            }
            None => return Err(field_error("temperature", "Input should be a valid number")),
        },
    };
    let max_tokens = max_tokens(&object)?;
    let format = response_format(&object)?;
    let (text, image_url) = content(&object)?;
    Ok(ChatRequest {
        text,
        image_url,
        temperature,
        max_tokens,
        format,
    })
}

fn max_tokens(object: &Map<String, Value>) -> Result<Option<u64>, ApiError> {
    for field in ["max_tokens", "max_completion_tokens"] {
        match object.get(field) {
            None | Some(Value::Null) => continue,
            Some(v) => {
                let n = v.as_u64().ok_or_else(|| {
                    field_error(
                        if field == "max_tokens" {
                            "max_tokens"
                        } else {
                            "max_completion_tokens"
                        },
                        "Input should be a positive integer",
                    )
                })?;
                if n == 0 {
                    return Err(ApiError::bad_request(
                        "max_tokens must be at least 1, got 0.",
                        Some("max_tokens"),
                    ));
                }
                if n > MAX_MODEL_LEN {
                    return Err(ApiError::bad_request(
                        format!(
                            "'max_tokens' is too large: {n}. This model's maximum context length is {MAX_MODEL_LEN} tokens."
                        ),
                        Some("max_tokens"),
                    ));
                }
                return Ok(Some(n));
            }
        }
    }
    Ok(None)
}

fn response_format(object: &Map<String, Value>) -> Result<Format, ApiError> {
    let Some(format) = object.get("response_format") else {
        return Ok(Format::Text);
    };
    if format.is_null() {
        return Ok(Format::Text);
    }
    let kind = format.get("type").and_then(Value::as_str);
    match kind {
        Some("text") => Ok(Format::Text),
        Some("json_object") => Ok(Format::JsonObject),
        Some("json_schema") => {
            let schema = format
                .get("json_schema")
                .and_then(|s| s.get("schema"))
                .filter(|s| s.is_object());
            if schema.is_none() {
                return Err(field_error(
                    "response_format",
                    "json_schema.schema must be a JSON Schema object",
                ));
            }
            Ok(Format::JsonSchema)
        }
        _ => Err(field_error(
            "response_format",
            "type should be 'text', 'json_object' or 'json_schema'",
        )),
    }
}

/// The user text and the image of the messages (system text included, as
/// a chat template would put it in the prompt).
fn content(object: &Map<String, Value>) -> Result<(String, Option<String>), ApiError> {
    let messages = match object.get("messages") {
        Some(Value::Array(m)) if !m.is_empty() => m,
        Some(Value::Array(_)) => {
            return Err(field_error("messages", "at least one message is required"))
        }
        Some(_) => return Err(field_error("messages", "Input should be a valid list")),
        None => return Err(field_error("messages", "Field required")),
    };
    let mut text = String::new();
    let mut images = Vec::new();
    for message in messages {
        let role = message.get("role").and_then(Value::as_str);
        if !matches!(role, Some("system" | "user" | "assistant" | "developer")) {
            return Err(field_error(
                "messages",
                "each message needs a role of system, user or assistant",
            ));
        }
        match message.get("content") {
            Some(Value::String(s)) => {
                text.push_str(s);
                text.push('\n');
            }
            Some(Value::Array(parts)) => {
                for part in parts {
                    match part.get("type").and_then(Value::as_str) {
                        Some("text") => {
                            let t = part.get("text").and_then(Value::as_str).ok_or_else(|| {
                                field_error("messages", "a text part needs a string \"text\"")
                            })?;
                            text.push_str(t);
                            text.push('\n');
                        }
                        Some("image_url") => {
                            let url = match part.get("image_url") {
                                Some(Value::String(u)) => Some(u.as_str()),
                                Some(o) => o.get("url").and_then(Value::as_str),
                                None => None,
                            };
                            let url = url.ok_or_else(|| {
                                field_error("messages", "an image_url part needs image_url.url")
                            })?;
                            images.push(url.to_owned());
                        }
                        Some(other) => {
                            return Err(field_error(
                                "messages",
                                &format!("unsupported content part type {other:?}"),
                            ))
                        }
                        None => return Err(field_error("messages", "a content part needs a type")),
                    }
                }
            }
            Some(Value::Null) | None if role == Some("assistant") => {}
            _ => {
                return Err(field_error(
                    "messages",
                    "content must be a string or a list of parts",
                ))
            }
        }
    }
    if images.len() > 1 {
        return Err(ApiError::bad_request(
            format!(
                "At most 1 image(s) may be provided in one request, got {}.",
                images.len()
            ),
            Some("messages"),
        ));
    }
    Ok((text, images.pop()))
}

/// A token count in the style of a BPE tokenizer that splits digits
/// (Qwen's does): each digit, each run of letters and each punctuation
/// mark is one token; white space joins the token after it.
pub fn count_tokens(text: &str) -> u64 {
    token_ends(text).len() as u64
}

/// The byte offsets where each token of [`count_tokens`] ends.
pub fn token_ends(text: &str) -> Vec<usize> {
    let mut ends = Vec::new();
    let mut chars = text.char_indices().peekable();
    while let Some((_, c)) = chars.next() {
        if c.is_whitespace() {
            continue;
        }
        if c.is_alphabetic() {
            while let Some((_, n)) = chars.peek() {
                if n.is_alphabetic() {
                    chars.next();
                } else {
                    break;
                }
            }
        }
        let end = chars.peek().map_or(text.len(), |(i, _)| *i);
        ends.push(end);
    }
    ends
}

/// The completion body vLLM sends.
#[allow(clippy::too_many_arguments)]
pub fn completion_body(
    id: u64,
    model: &str,
    text: &str,
    finish_reason: &str,
    prompt_tokens: u64,
    completion_tokens: u64,
) -> Vec<u8> {
    let value = json!({
        "id": format!("chatcmpl-{id:016x}"),
        "object": "chat.completion",
        // A fixed stamp: the answer is a pure function of the request.
        "created": 1_767_225_600u64,
        "model": model,
        "choices": [{
            "index": 0,
            "message": {"role": "assistant", "content": text, "refusal": null, "tool_calls": []},
            "logprobs": null,
            "finish_reason": finish_reason,
            "stop_reason": null
        }],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
            "prompt_tokens_details": null
        },
        "prompt_logprobs": null
    });
    serde_json::to_vec(&value).unwrap_or_default()
}

/// `GET /v1/models` as vLLM lists its served model.
pub fn models_body(model: &str) -> Vec<u8> {
    let value = json!({
        "object": "list",
        "data": [{
            "id": model,
            "object": "model",
            "created": 1_767_225_600u64,
            "owned_by": "vllm",
            "root": model,
            "parent": null,
            "max_model_len": MAX_MODEL_LEN,
            "permission": []
        }]
    });
    serde_json::to_vec(&value).unwrap_or_default()
}
