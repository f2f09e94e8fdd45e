//! The OpenAI chat-completions wire format, as far as the service needs it:
//! the request body and the answer text of a response. Sans-I/O.
//!
//! ```text
//! POST {base_url}/chat/completions
//! {"model": M,
//!  "messages": [{"role": "user", "content": [
//!      {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,…"}},
//!      {"type": "text", "text": PROMPT}]}],
//!  "temperature": 0, "max_tokens": 128, "stream": false,
//!  "response_format": …}                      per the negotiated JSON mode
//! ```
//!
//! The schema-repair call has only the text part: it carries the invalid
//! answer, the parser's error and the schema, not the image.

use serde_json::{json, Value};

use crate::json_mode::{cut, JsonMode};

/// One chat-completions call.
#[derive(Debug, Clone, Copy)]
pub struct ChatRequest<'a> {
    /// The model name, as the server knows it.
    pub model: &'a str,
    /// The user prompt.
    pub prompt: &'a str,
    /// The image as a data URL (none for the repair call).
    pub image_data_url: Option<&'a str>,
    /// How to ask for JSON.
    pub mode: JsonMode,
    /// Token budget of the answer.
    pub max_tokens: u32,
}

impl ChatRequest<'_> {
    /// The JSON body.
    pub fn body(&self) -> Vec<u8> {
        let mut content = Vec::with_capacity(2);
        if let Some(url) = self.image_data_url {
            content.push(json!({"type": "image_url", "image_url": {"url": url}}));
        }
        content.push(json!({"type": "text", "text": self.prompt}));
        let mut body = json!({
            "model": self.model,
            "messages": [{"role": "user", "content": content}],
            "temperature": 0,
            "max_tokens": self.max_tokens,
            "stream": false,
        });
        if let (Some(format), Some(object)) = (self.mode.response_format(), body.as_object_mut()) {
            object.insert("response_format".to_owned(), format);
        }
        serde_json::to_vec(&body).unwrap_or_default()
    }
}

/// A JPEG as a `data:` URL.
pub fn jpeg_data_url(jpeg: &[u8]) -> String {
    let mut url = String::with_capacity(23 + jpeg.len().div_ceil(3) * 4);
    url.push_str("data:image/jpeg;base64,");
    base64_into(jpeg, &mut url);
    url
}

const BASE64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with padding (RFC 4648 §4), appended to `out`.
pub fn base64_into(bytes: &[u8], out: &mut String) {
    let mut chunks = bytes.chunks_exact(3);
    for c in &mut chunks {
        let n = (u32::from(c[0]) << 16) | (u32::from(c[1]) << 8) | u32::from(c[2]);
        for shift in [18, 12, 6, 0] {
            out.push(char::from(BASE64[((n >> shift) & 63) as usize]));
        }
    }
    match *chunks.remainder() {
        [a] => {
            let n = u32::from(a) << 16;
            out.push(char::from(BASE64[((n >> 18) & 63) as usize]));
            out.push(char::from(BASE64[((n >> 12) & 63) as usize]));
            out.push_str("==");
        }
        [a, b] => {
            let n = (u32::from(a) << 16) | (u32::from(b) << 8);
            out.push(char::from(BASE64[((n >> 18) & 63) as usize]));
            out.push(char::from(BASE64[((n >> 12) & 63) as usize]));
            out.push(char::from(BASE64[((n >> 6) & 63) as usize]));
            out.push('=');
        }
        _ => {}
    }
}

/// The model's answer in a 200 response.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The message content (empty when the server sent `null`, e.g. a refusal).
    pub text: String,
    /// `finish_reason` of the choice (`length` means the token budget ran out).
    pub finish_reason: Option<String>,
}

/// A 200 response that is not a chat completion.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BodyError {
    /// Not JSON (a truncated body, an HTML page from a proxy).
    #[error("response body is not JSON: {0}")]
    NotJson(String),
    /// JSON without `choices[0].message`.
    #[error("response has no choices[0].message")]
    NoMessage,
}

/// Reads `choices[0].message.content` (a string, or an array of text parts
/// as some servers send).
pub fn parse_answer(body: &[u8]) -> Result<Answer, BodyError> {
    let value: Value =
        serde_json::from_slice(body).map_err(|e| BodyError::NotJson(cut(&e.to_string(), 200)))?;
    let choice = value
        .get("choices")
        .and_then(|c| c.get(0))
        .ok_or(BodyError::NoMessage)?;
    let message = choice.get("message").ok_or(BodyError::NoMessage)?;
    let text = match message.get("content") {
        Some(Value::String(text)) => text.clone(),
        Some(Value::Array(parts)) => parts
            .iter()
            .filter_map(|part| part.get("text").and_then(Value::as_str))
            .collect(),
        _ => String::new(),
    };
    Ok(Answer {
        text,
        finish_reason: choice
            .get("finish_reason")
            .and_then(Value::as_str)
            .map(str::to_owned),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b64(bytes: &[u8]) -> String {
        let mut s = String::new();
        base64_into(bytes, &mut s);
        s
    }

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (plain, encoded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(b64(plain.as_bytes()), encoded);
        }
        assert_eq!(b64(&[0xFF, 0xD8, 0xFF]), "/9j/");
        assert_eq!(b64(&[0xFB, 0xFF]), "+/8=");
    }

    #[test]
    fn a_jpeg_becomes_a_data_url() {
        assert_eq!(
            jpeg_data_url(&[0xFF, 0xD8, 0xFF, 0xE0]),
            "data:image/jpeg;base64,/9j/4A=="
        );
    }

    #[test]
    fn request_body_per_mode() {
        let request = ChatRequest {
            model: "Qwen/Qwen2.5-VL-7B-Instruct",
            prompt: "where is the car",
            image_data_url: Some("data:image/jpeg;base64,/9j/"),
            mode: JsonMode::JsonSchema,
            max_tokens: 128,
        };
        let body: Value = serde_json::from_slice(&request.body()).unwrap();
        assert_eq!(body["model"], "Qwen/Qwen2.5-VL-7B-Instruct");
        assert_eq!(body["temperature"], 0);
        assert_eq!(body["max_tokens"], 128);
        assert_eq!(body["stream"], false);
        let content = &body["messages"][0]["content"];
        assert_eq!(
            content[0]["image_url"]["url"],
            "data:image/jpeg;base64,/9j/"
        );
        assert_eq!(content[1]["text"], "where is the car");
        assert_eq!(body["response_format"]["type"], "json_schema");
        assert_eq!(body["response_format"]["json_schema"]["strict"], true);

        let object = ChatRequest {
            mode: JsonMode::JsonObject,
            ..request
        };
        let body: Value = serde_json::from_slice(&object.body()).unwrap();
        assert_eq!(body["response_format"], json!({"type": "json_object"}));

        let repair = ChatRequest {
            mode: JsonMode::None,
            image_data_url: None,
            ..request
        };
        let body: Value = serde_json::from_slice(&repair.body()).unwrap();
        assert!(body.get("response_format").is_none());
        assert_eq!(body["messages"][0]["content"].as_array().unwrap().len(), 1);
    }

    #[test]
    fn answers_of_every_server_shape() {
        let openai = br#"{"id":"chatcmpl-1","object":"chat.completion","created":1,"model":"gpt-4o","choices":[{"index":0,"message":{"role":"assistant","content":"{\"a\":1}","refusal":null,"annotations":[]},"logprobs":null,"finish_reason":"stop"}],"usage":{"prompt_tokens":1,"completion_tokens":1,"total_tokens":2},"service_tier":"default"}"#;
        let answer = parse_answer(openai).unwrap();
        assert_eq!(answer.text, "{\"a\":1}");
        assert_eq!(answer.finish_reason.as_deref(), Some("stop"));
        let parts = br#"{"choices":[{"message":{"role":"assistant","content":[{"type":"text","text":"{\"a\":"},{"type":"text","text":"1}"}]},"finish_reason":"stop"}]}"#;
        assert_eq!(parse_answer(parts).unwrap().text, "{\"a\":1}");
        let refusal = br#"{"choices":[{"message":{"role":"assistant","content":null,"refusal":"no"},"finish_reason":"stop"}]}"#;
        assert_eq!(parse_answer(refusal).unwrap().text, "");
        assert_eq!(
            parse_answer(br#"{"choices":[]}"#),
            Err(BodyError::NoMessage)
        );
        assert_eq!(
            parse_answer(br#"{"object":"list"}"#),
            Err(BodyError::NoMessage)
        );
        assert!(matches!(
            parse_answer(br#"{"choices":[{"mess"#),
            Err(BodyError::NotJson(_))
        ));
        assert!(matches!(
            parse_answer(b"<html>"),
            Err(BodyError::NotJson(_))
        ));
    }
}
