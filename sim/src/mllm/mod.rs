//! The simulated MLLM: an OpenAI-compatible grounding model that sees only
//! what a real one sees — the JPEG in the `image_url` data URL and the
//! prompt text — and makes the kinds of mistakes real models make, at rates
//! calibrated to the paper.
//!
//! One request runs through:
//!
//! 1. [`openai::parse_request`]: vLLM-like validation and error bodies;
//! 2. [`image`]: the data URL decoded to RGB;
//! 3. [`segment`]: candidate objects from the class colours of the
//!    renderer, by chromaticity, connected components and shape rules;
//! 4. [`clause`]: the active clause read from the cloud's prompt and
//!    understood (class, colour, relation, second referent, hints);
//! 5. [`answer`]: the referent picked, the profile's errors added, the JSON
//!    written in the family's coordinate convention ([`profile`]);
//! 6. the completion body with `usage`, cut at `max_tokens`.
//!
//! **Determinism**: the answer is a pure function of (profile, seed, body
//! bytes). The random stream is seeded from a hash of the three, so call
//! order and parallelism do not matter, and a schema-repair retry (another
//! body) gets its own draw. The latency ([`SimResponse::latency_nanos`],
//! log-normal with the profile's mean and P95) is drawn the same way; the
//! HTTP server ([`http`]) sleeps it, a lock-step runner adds it in virtual
//! time.

pub mod answer;
pub mod calibrate;
pub mod clause;
pub mod faults;
pub mod http;
pub mod image;
pub mod openai;
pub mod profile;
pub mod repair;
pub mod segment;

#[cfg(test)]
mod tests;

pub use profile::{Profile, NAMES};

use answer::{Format, Raw};
use openai::{ApiError, ChatRequest};

use crate::rng::{mix64, Rng};

/// One answer of the simulated server.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimResponse {
    /// HTTP status.
    pub status: u16,
    /// JSON body (a completion, or an OpenAI-style error).
    pub body: Vec<u8>,
    /// How long the model took (ns); 0 for refused requests, which a
    /// server answers before any inference.
    pub latency_nanos: i64,
}

/// The simulated model.
#[derive(Debug, Clone)]
pub struct SimMllm {
    profile: Profile,
    seed: u64,
}

/// A 64-bit hash of bytes (SplitMix64 finaliser over 8-byte words, length
/// folded in), enough to give every distinct body its own random stream.
pub fn hash_bytes(seed: u64, bytes: &[u8]) -> u64 {
    let mut h = mix64(seed ^ 0x6D6C_6C6D_5349_4D31 ^ bytes.len() as u64);
    for chunk in bytes.chunks(8) {
        let mut word = [0u8; 8];
        word[..chunk.len()].copy_from_slice(chunk);
        h = mix64(h ^ u64::from_le_bytes(word)).wrapping_add(0x9E37_79B9_7F4A_7C15);
    }
    mix64(h)
}

impl SimMllm {
    /// A model of `profile` whose draws depend on `seed`.
    pub fn new(profile: Profile, seed: u64) -> Self {
        SimMllm { profile, seed }
    }

    /// The model name it serves and reports.
    pub fn model(&self) -> &str {
        self.profile.model
    }

    /// Its profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// Answers one `POST /v1/chat/completions` body as the HTTP server would.
    pub fn respond(&self, body: &[u8]) -> SimResponse {
        let refuse = |e: ApiError| SimResponse {
            status: e.status,
            body: e.body(),
            latency_nanos: 0,
        };
        let request = match openai::parse_request(body, self.profile.model) {
            Ok(r) => r,
            Err(e) => return refuse(e),
        };
        let name_hash = hash_bytes(0, self.profile.name.as_bytes());
        let key = hash_bytes(self.seed ^ name_hash, body);
        let mut rng = Rng::new(key);
        let (text, image_tokens) = match self.answer(&request, &mut rng) {
            Ok(a) => a,
            Err(e) => return refuse(e),
        };
        // The budget cuts the answer like a real server: the first
        // max_tokens tokens, finish_reason "length".
        let ends = openai::token_ends(&text);
        let (text, finish) = match request.max_tokens {
            Some(max) if ends.len() as u64 > max => {
                let end = usize::try_from(max)
                    .ok()
                    .and_then(|m| m.checked_sub(1))
                    .and_then(|m| ends.get(m))
                    .copied()
                    .unwrap_or(0);
                (text.get(..end).unwrap_or_default().to_owned(), "length")
            }
            _ => (text, "stop"),
        };
        let completion_tokens = openai::count_tokens(&text);
        // The chat template adds about ten tokens of role markers.
        let prompt_tokens = openai::count_tokens(&request.text) + image_tokens + 10;
        let (mu, sigma) = self.profile.latency_log_normal();
        let latency_ms = (mu + sigma * rng.gaussian()).exp();
        SimResponse {
            status: 200,
            body: openai::completion_body(
                key,
                self.profile.model,
                &text,
                finish,
                prompt_tokens,
                completion_tokens,
            ),
            latency_nanos: (latency_ms * 1e6).round() as i64,
        }
    }

    /// The answer text and the image's token count.
    fn answer(&self, request: &ChatRequest, rng: &mut Rng) -> Result<(String, u64), ApiError> {
        let p = &self.profile;
        let Some(url) = &request.image_url else {
            // The repair retry carries no image, by the contract.
            if let Some((previous, error)) = repair::repair_parts(&request.text) {
                let fixed = repair::repaired(&previous, &error, p.convention, rng);
                return Ok((fixed, 0));
            }
            return Err(ApiError::bad_request(
                "This grounding model needs an image: the request has no image_url content part.",
                Some("messages"),
            ));
        };
        let jpeg = image::data_url_bytes(url)
            .map_err(|e| ApiError::bad_request(e.to_string(), Some("messages")))?;
        let img = image::decode_jpeg(&jpeg)
            .map_err(|e| ApiError::bad_request(e.to_string(), Some("messages")))?;
        let size = (img.width as f64, img.height as f64);
        let image_tokens = image_tokens(p.image_tokens, img.width, img.height);
        let candidates = segment::segment(&img);
        let prompt = clause::prompt_text(&request.text);
        let query = clause::understand(&prompt.clause, prompt.referent.as_deref());
        let relation = query
            .as_ref()
            .map_or(fly0_proto::Relation::None, |q| q.relation);
        let picked = query
            .as_ref()
            .and_then(|q| answer::pick(&candidates, q, p, rng));
        let Some(pick) = picked else {
            // Nothing of the class is visible: without a JSON mode some
            // answers are refusals, otherwise a low-confidence guess.
            if request.format == Format::Text && rng.chance(0.5) {
                let noun = query.as_ref().map_or("the target".to_owned(), |q| {
                    format!("the {}", q.target.class.name().replace('_', " "))
                });
                return Ok((answer::refusal(&noun), image_tokens));
            }
            let raw = answer::guess(&candidates, relation, size, rng);
            return Ok((self.write(&raw, request, size, rng), image_tokens));
        };
        let conf = answer::confidence(&pick, p, rng);
        let raw = answer::noisy(&pick, relation, conf, p, request.temperature, size, rng);
        Ok((self.write(&raw, request, size, rng), image_tokens))
    }

    /// The text of an answer: valid, fenced, or one of the invalid kinds.
    fn write(&self, raw: &Raw, request: &ChatRequest, size: (f64, f64), rng: &mut Rng) -> String {
        let p = &self.profile;
        if let Some(kind) = answer::draw_invalid(p, request.format, request.temperature, rng) {
            return answer::invalid_text(kind, raw, p.convention, size, rng);
        }
        let text = answer::json_text(raw, p.convention, size);
        if request.format == Format::Text && rng.chance(p.fence_rate) {
            format!("```json\n{text}\n```")
        } else {
            text
        }
    }
}

/// Image tokens for `usage`, by the family's published rule.
fn image_tokens(rule: profile::ImageTokens, width: usize, height: usize) -> u64 {
    let (w, h) = (width as u64, height as u64);
    match rule {
        profile::ImageTokens::Patch28 => w.div_ceil(28) * h.div_ceil(28),
        profile::ImageTokens::Tiles512 => 85 + 170 * w.div_ceil(512) * h.div_ceil(512),
        profile::ImageTokens::PerArea750 => (w * h).div_ceil(750),
        profile::ImageTokens::Fixed258 => 258,
    }
}
