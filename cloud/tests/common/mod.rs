//! Helpers of the integration tests: a scripted model server on loopback
//! (raw HTTP/1.1 over tokio, so it can also hang, drip and cut bodies), the
//! response bodies of vLLM, llama.cpp server, Ollama and OpenAI, and query
//! builders. Every wait is bounded.
#![allow(dead_code, missing_docs, clippy::unwrap_used)]

pub mod routed;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use fly0_cloud::{Config, Grounder, Metrics};
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::jpeg::header_only_jpeg_for_tests;
use fly0_proto::keys::KeyId;
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// Upper bound of any single wait in a test.
pub const T: Duration = Duration::from_secs(20);

/// Await a future for at most a bound, or fail the test naming it.
pub use fly0_tests::within;

/// The router binary: `FLY0_ZENOHD`, or where `./ci.sh` installs it.
pub fn zenohd() -> PathBuf {
    let path = std::env::var_os("FLY0_ZENOHD").map_or_else(
        || {
            let home = std::env::var_os("HOME").unwrap_or_default();
            PathBuf::from(home).join(".cache/fly0-tools/bin/zenohd")
        },
        PathBuf::from,
    );
    assert!(
        path.is_file(),
        "no zenohd at {} — run ./ci.sh, or `cargo install zenohd --version =1.10.2 --locked \
         --no-default-features --features zenoh/transport_tcp,zenoh/transport_tls --root ~/.cache/fly0-tools`",
        path.display()
    );
    path
}

/// `FLY0_PYTHON`, checked to import the PyPI `eclipse-zenoh` client.
pub fn python() -> String {
    let python = match std::env::var("FLY0_PYTHON") {
        Ok(python) if !python.is_empty() => python,
        _ => panic!(
            "FLY0_PYTHON is not set: run ./ci.sh or set FLY0_PYTHON to a python with \
             eclipse-zenoh (pip install -r tools/python-requirements.txt)"
        ),
    };
    let imports = std::process::Command::new(&python)
        .args(["-c", "import zenoh"])
        .output()
        .is_ok_and(|out| out.status.success());
    assert!(
        imports,
        "{python} cannot import zenoh: pip install -r tools/python-requirements.txt"
    );
    python
}

/// What the fixture does with one request.
#[derive(Clone, Debug)]
pub enum Script {
    /// Answer with a status, extra headers and a body.
    Reply {
        status: u16,
        headers: Vec<(String, String)>,
        body: String,
    },
    /// Read the request, then say nothing (until the client gives up).
    Hang,
    /// Send the headers, then the body one byte per `every`.
    Drip { body: String, every: Duration },
    /// Announce the whole body, send only `cut` bytes of it, close.
    Truncate { body: String, cut: usize },
    /// Close the connection without answering.
    Close,
}

impl Script {
    pub fn ok(body: String) -> Self {
        Script::Reply {
            status: 200,
            headers: Vec::new(),
            body,
        }
    }

    pub fn status(status: u16, body: &str) -> Self {
        Script::Reply {
            status,
            headers: Vec::new(),
            body: body.to_owned(),
        }
    }
}

/// A request as the fixture saw it.
#[derive(Clone, Debug)]
pub struct Seen {
    pub method: String,
    pub path: String,
    pub headers: Vec<(String, String)>,
    pub body: Value,
}

impl Seen {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// `response_format.type`, or "none".
    pub fn mode(&self) -> String {
        self.body["response_format"]["type"]
            .as_str()
            .unwrap_or("none")
            .to_owned()
    }

    /// The text part of the user message.
    pub fn prompt(&self) -> String {
        let content = self.body["messages"][0]["content"].as_array().unwrap();
        content
            .iter()
            .filter_map(|p| p["text"].as_str())
            .collect::<Vec<_>>()
            .join("")
    }

    /// Whether the request carried the image.
    pub fn has_image(&self) -> bool {
        let content = self.body["messages"][0]["content"].as_array().unwrap();
        content.iter().any(|p| p["type"] == "image_url")
    }
}

/// A scripted model server: the n-th request gets `script[n]` (the last
/// entry repeats).
pub struct Fixture {
    pub addr: SocketAddr,
    seen: Arc<Mutex<Vec<Seen>>>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Fixture {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Fixture {
    pub async fn start(script: Vec<Script>) -> Fixture {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = seen.clone();
        let script = Arc::new(script);
        let task = tokio::spawn(async move {
            while let Ok((stream, _)) = listener.accept().await {
                let (log, script) = (log.clone(), script.clone());
                tokio::spawn(serve_connection(stream, log, script));
            }
        });
        Fixture { addr, seen, task }
    }

    /// Base URL as configured (`…/v1`).
    pub fn url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    pub fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }
}

async fn serve_connection(
    mut stream: TcpStream,
    log: Arc<Mutex<Vec<Seen>>>,
    script: Arc<Vec<Script>>,
) {
    let mut buffer = Vec::new();
    loop {
        let Some(seen) = read_request(&mut stream, &mut buffer).await else {
            return;
        };
        let n = {
            let mut log = log.lock().unwrap();
            log.push(seen);
            log.len() - 1
        };
        let step = script[n.min(script.len() - 1)].clone();
        match step {
            Script::Reply {
                status,
                headers,
                body,
            } => {
                let mut head = format!(
                    "HTTP/1.1 {status} X\r\ncontent-type: application/json\r\ncontent-length: {}\r\n",
                    body.len()
                );
                for (k, v) in headers {
                    head.push_str(&format!("{k}: {v}\r\n"));
                }
                head.push_str("\r\n");
                if stream.write_all(head.as_bytes()).await.is_err()
                    || stream.write_all(body.as_bytes()).await.is_err()
                {
                    return;
                }
            }
            Script::Hang => {
                tokio::time::sleep(Duration::from_secs(60)).await;
                return;
            }
            Script::Drip { body, every } => {
                let head = format!(
                    "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
                    body.len()
                );
                if stream.write_all(head.as_bytes()).await.is_err() {
                    return;
                }
                for byte in body.as_bytes() {
                    tokio::time::sleep(every).await;
                    if stream.write_all(&[*byte]).await.is_err() {
                        return;
                    }
                }
            }
            Script::Truncate { body, cut } => {
                let head = format!(
                    "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
                    body.len()
                );
                let _ = stream.write_all(head.as_bytes()).await;
                let _ = stream.write_all(&body.as_bytes()[..cut]).await;
                let _ = stream.shutdown().await;
                return;
            }
            Script::Close => return,
        }
    }
}

/// Reads one request (head and a content-length body) from `stream`.
async fn read_request(stream: &mut TcpStream, buffer: &mut Vec<u8>) -> Option<Seen> {
    let head_end = loop {
        if let Some(i) = buffer.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        let mut chunk = [0u8; 64 * 1024];
        let n = stream.read(&mut chunk).await.ok()?;
        if n == 0 {
            return None;
        }
        buffer.extend_from_slice(&chunk[..n]);
    };
    let head = String::from_utf8_lossy(&buffer[..head_end]).into_owned();
    let mut lines = head.split("\r\n");
    let mut request_line = lines.next()?.split(' ');
    let method = request_line.next()?.to_owned();
    let path = request_line.next()?.to_owned();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
        .collect();
    let length: usize = headers
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case("content-length"))
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or(0);
    while buffer.len() < head_end + length {
        let mut chunk = [0u8; 64 * 1024];
        let n = stream.read(&mut chunk).await.ok()?;
        if n == 0 {
            return None;
        }
        buffer.extend_from_slice(&chunk[..n]);
    }
    let body = serde_json::from_slice(&buffer[head_end..head_end + length]).unwrap_or(Value::Null);
    buffer.drain(..head_end + length);
    Some(Seen {
        method,
        path,
        headers,
        body,
    })
}

/// The valid grounding of the tests, as a model writes it.
pub const VALID: &str =
    r#"{"point":[448,512],"box":[400,470,500,560],"relation":"front","confidence":0.82}"#;

/// A vLLM chat completion carrying `content`.
pub fn vllm_ok(content: &str) -> String {
    json!({
        "id": "chatcmpl-8f1c", "object": "chat.completion", "created": 1_734_000_000,
        "model": "Qwen/Qwen2.5-VL-7B-Instruct",
        "choices": [{"index": 0, "message": {"role": "assistant", "reasoning_content": null,
            "content": content, "tool_calls": []}, "logprobs": null,
            "finish_reason": "stop", "stop_reason": null}],
        "usage": {"prompt_tokens": 1290, "total_tokens": 1330, "completion_tokens": 40,
            "prompt_tokens_details": null},
        "prompt_logprobs": null, "kv_transfer_params": null
    })
    .to_string()
}

/// A llama.cpp server chat completion.
pub fn llamacpp_ok(content: &str) -> String {
    json!({
        "choices": [{"finish_reason": "stop", "index": 0,
            "message": {"role": "assistant", "content": content}}],
        "created": 1_734_000_000, "model": "gpt-3.5-turbo", "system_fingerprint": "b4761-cad53fc9",
        "object": "chat.completion",
        "usage": {"completion_tokens": 40, "prompt_tokens": 800, "total_tokens": 840},
        "id": "chatcmpl-Xq2", "timings": {"prompt_n": 800, "prompt_ms": 310.2,
            "predicted_n": 40, "predicted_ms": 512.9}
    })
    .to_string()
}

/// An Ollama (OpenAI-compatible endpoint) chat completion.
pub fn ollama_ok(content: &str) -> String {
    json!({
        "id": "chatcmpl-372", "object": "chat.completion", "created": 1_734_000_000,
        "model": "qwen2.5vl:7b", "system_fingerprint": "fp_ollama",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
            "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 700, "completion_tokens": 40, "total_tokens": 740}
    })
    .to_string()
}

/// An OpenAI chat completion.
pub fn openai_ok(content: &str) -> String {
    json!({
        "id": "chatcmpl-B9", "object": "chat.completion", "created": 1_734_000_000,
        "model": "gpt-4o-2024-08-06",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content,
            "refusal": null, "annotations": []}, "logprobs": null, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 900, "completion_tokens": 40, "total_tokens": 940,
            "prompt_tokens_details": {"cached_tokens": 0, "audio_tokens": 0},
            "completion_tokens_details": {"reasoning_tokens": 0, "audio_tokens": 0,
                "accepted_prediction_tokens": 0, "rejected_prediction_tokens": 0}},
        "service_tier": "default", "system_fingerprint": "fp_50cad350e4"
    })
    .to_string()
}

/// vLLM before `json_schema` support (pydantic literal error, 400).
pub const VLLM_NO_JSON_SCHEMA: &str = r#"{"object":"error","message":"1 validation error for ChatCompletionRequest\nresponse_format.type\n  Input should be 'text' or 'json_object' [type=literal_error, input_value='json_schema', input_type=str]","type":"BadRequestError","param":null,"code":400}"#;
/// llama.cpp server before `json_schema` support (500!).
pub const LLAMACPP_NO_JSON_SCHEMA: &str = r#"{"error":{"code":500,"message":"response_format type must be one of \"text\" or \"json_object\", but got: json_schema","type":"server_error"}}"#;
/// Ollama refusing a format (400).
pub const OLLAMA_BAD_FORMAT: &str = r#"{"error":{"message":"invalid format: expected \"json\" or a JSON schema","type":"invalid_request_error","param":null,"code":null}}"#;
/// OpenAI, a model without structured outputs (400).
pub const OPENAI_NO_JSON_SCHEMA: &str = r#"{"error":{"message":"Invalid parameter: 'response_format' of type 'json_schema' is not supported with this model. Learn more about supported models at the Structured Outputs guide: https://platform.openai.com/docs/guides/structured-outputs","type":"invalid_request_error","param":null,"code":null}}"#;
/// OpenAI, a model without JSON mode (400).
pub const OPENAI_NO_JSON_OBJECT: &str = r#"{"error":{"message":"Invalid parameter: 'response_format' of type 'json_object' is not supported with this model.","type":"invalid_request_error","param":"response_format","code":null}}"#;
/// OpenAI rate limit (429).
pub const OPENAI_RATE_LIMIT: &str = r#"{"error":{"message":"Rate limit reached for gpt-4o in organization org-x on requests per min (RPM): Limit 500, Used 500, Requested 1. Please try again in 120ms.","type":"requests","param":null,"code":"rate_limit_exceeded"}}"#;
/// vLLM internal error (500).
pub const VLLM_INTERNAL: &str =
    r#"{"error":{"message":"","type":"InternalServerError","param":null,"code":500}}"#;
/// vLLM, prompt too long (400): a permanent error.
pub const VLLM_TOO_LONG: &str = r#"{"error":{"message":"This model's maximum context length is 4096 tokens. However, your request has 5210 input tokens.","type":"BadRequestError","param":null,"code":400}}"#;

/// A config pointing at `url` with `model`, fast retries.
pub fn config(url: &str, model: &str) -> Config {
    let mut c = Config::default();
    c.mllm.url = url.to_owned();
    c.mllm.model = model.to_owned();
    c.retry.initial_backoff_ms = 10;
    c.retry.max_backoff_ms = 50;
    c.service.min_model_budget_ms = 5;
    c
}

pub fn grounder(config: &Config) -> Grounder {
    Grounder::new(config, None, Arc::new(Metrics::default())).unwrap()
}

pub fn request(uav: &str, request_id: u64, clause: &str, budget_ms: u32) -> QueryRequest {
    QueryRequest {
        uav: KeyId::new(uav).unwrap(),
        request_id,
        clause: clause.to_owned(),
        between: None,
        capture_stamp_nanos: 123,
        budget_ms,
    }
}

/// An 896×896 query with a header-only JPEG.
pub fn query(request_id: u64, budget_ms: u32) -> GroundingQuery {
    GroundingQuery::new(
        request(
            "uav-1",
            request_id,
            "fly to the front of the red car",
            budget_ms,
        ),
        header_only_jpeg_for_tests(896, 896),
    )
    .unwrap()
}

/// An 896×896 JPEG of about `len` bytes: a valid header, then filler.
pub fn jpeg_of_len(len: usize) -> Vec<u8> {
    let mut jpeg = header_only_jpeg_for_tests(896, 896);
    let eoi = jpeg.split_off(jpeg.len() - 2);
    let mut x: u32 = 1;
    while jpeg.len() + 2 < len {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        jpeg.push((x >> 16) as u8);
    }
    jpeg.extend_from_slice(&eoi);
    jpeg
}
