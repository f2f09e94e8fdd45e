//! Toxics: the fault types, their attributes, validation, and Toxiproxy's JSON shape
//! `{"name","type","stream","toxicity","attributes":{...}}`.
//!
//! Toxiproxy's types keep Toxiproxy's attribute names and units (milliseconds,
//! KB/s with 1 KB = 1000 bytes, microseconds for the slicer delay). Our additions are
//! `loss`, `blackhole` and `reset`. Attributes are checked strictly: an unknown
//! attribute, a negative number, a non-integer where an integer is expected or an
//! absurd value (a delay over one hour, a probability outside `[0, 1]`) is rejected.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::error::{Error, Result};

/// Longest delay any toxic accepts, in milliseconds (one hour).
pub const MAX_DELAY_MS: u64 = 3_600_000;
/// Highest bandwidth accepted, in KB/s (100 GB/s).
pub const MAX_RATE_KBPS: u64 = 100_000_000;
/// Longest name accepted for a proxy or a toxic.
pub const MAX_NAME_LEN: usize = 200;

/// Direction of a byte stream through a proxy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stream {
    /// Client → server: edge → cloud.
    Upstream,
    /// Server → client: cloud → edge.
    Downstream,
}

impl Stream {
    /// `"upstream"` or `"downstream"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Stream::Upstream => "upstream",
            Stream::Downstream => "downstream",
        }
    }
}

/// Transport a proxy forwards.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// A byte stream; faults act on chunks (one socket read, at most 16 KiB).
    #[default]
    Tcp,
    /// Datagrams; faults act on each datagram.
    Udp,
}

impl Protocol {
    /// `"tcp"` or `"udp"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Protocol::Tcp => "tcp",
            Protocol::Udp => "udp",
        }
    }
}

/// Shape of the latency toxic's jitter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JitterDistribution {
    /// `latency + U(-jitter, +jitter)`, as Toxiproxy.
    #[default]
    Uniform,
    /// `latency + N(0, jitter²)` (jitter is the standard deviation), clamped at 0.
    Normal,
}

/// `latency`: delay every chunk/datagram.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Latency {
    /// Mean added delay, ms.
    pub latency: u64,
    /// Jitter, ms: half-width (uniform) or standard deviation (normal).
    pub jitter: u64,
    /// Jitter distribution (our extension; Toxiproxy's is uniform).
    pub distribution: JitterDistribution,
}

/// `bandwidth`: cap the rate of one direction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bandwidth {
    /// Rate in KB/s (1 KB = 1000 bytes). 0 means unlimited, as in Toxiproxy.
    pub rate: u64,
    /// UDP only (our extension): a datagram that would wait longer than this many ms
    /// in the shaping queue is dropped (tail drop). TCP never drops: it back-pressures.
    pub queue: u64,
}

impl Default for Bandwidth {
    fn default() -> Self {
        Self {
            rate: 0,
            queue: 1000,
        }
    }
}

/// `slow_close`: delay the close of the connection after the peer closed it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlowClose {
    /// Delay, ms.
    pub delay: u64,
}

/// `timeout`: forward nothing (data is dropped), close after `timeout` ms (0: never).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timeout {
    /// ms before the connection is closed; 0 keeps it open.
    pub timeout: u64,
}

/// `slicer`: cut chunks into small pieces with a delay between them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Slicer {
    /// Mean piece size, bytes (≥ 1).
    pub average_size: u64,
    /// Piece sizes are uniform in `average_size ± size_variation` (< average_size).
    pub size_variation: u64,
    /// Delay between pieces, µs.
    pub delay: u64,
}

/// `limit_data`: close the connection once this many bytes went through.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitData {
    /// Byte budget of this direction.
    pub bytes: u64,
}

/// `reset_peer`: on the first data after the toxic applies, wait `timeout` ms then
/// reset the connection (TCP RST).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResetPeer {
    /// ms between the first data and the RST.
    pub timeout: u64,
}

/// `loss` (our extension): UDP datagrams are dropped; on TCP each segment is "lost"
/// and retransmitted after an RTO, delaying it and every later byte (head-of-line).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Loss {
    /// Probability that one datagram/segment transmission is lost, in `[0, 1]`.
    pub probability: f64,
    /// TCP: retransmission timeout of the first retransmission, ms (Linux's minimum
    /// RTO is 200 ms). It doubles after every further loss of the same segment.
    #[serde(default = "default_rto")]
    pub rto: u64,
    /// TCP: segment size in bytes that each loss roll covers.
    #[serde(default = "default_mss")]
    pub mss: u64,
    /// TCP: at most this many consecutive losses of one segment are modelled.
    #[serde(default = "default_max_retries")]
    pub max_retries: u64,
}

fn default_rto() -> u64 {
    200
}
fn default_mss() -> u64 {
    1460
}
fn default_max_retries() -> u64 {
    8
}

/// An attribute-less toxic (`blackhole`, `reset`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoAttributes {}

/// The fault a toxic injects, with its attributes.
#[derive(Clone, Debug, PartialEq)]
pub enum ToxicKind {
    /// Added delay with jitter.
    Latency(Latency),
    /// Rate limit.
    Bandwidth(Bandwidth),
    /// Delayed close.
    SlowClose(SlowClose),
    /// Drop everything, close later.
    Timeout(Timeout),
    /// Cut into small delayed pieces.
    Slicer(Slicer),
    /// Close after a byte budget.
    LimitData(LimitData),
    /// RST after first data + timeout.
    ResetPeer(ResetPeer),
    /// Datagram drop (UDP) / retransmission delay (TCP).
    Loss(Loss),
    /// Forward nothing, keep the connection open (TCP: hold the bytes, back-pressure;
    /// UDP: drop).
    Blackhole,
    /// Reset existing connections and refuse new ones while active.
    Reset,
}

/// Every toxic type this proxy knows, as spelled on the API.
pub const TOXIC_TYPES: &[&str] = &[
    "latency",
    "bandwidth",
    "slow_close",
    "timeout",
    "slicer",
    "limit_data",
    "reset_peer",
    "loss",
    "blackhole",
    "reset",
];

impl ToxicKind {
    /// The API name of the type.
    pub fn type_name(&self) -> &'static str {
        match self {
            ToxicKind::Latency(_) => "latency",
            ToxicKind::Bandwidth(_) => "bandwidth",
            ToxicKind::SlowClose(_) => "slow_close",
            ToxicKind::Timeout(_) => "timeout",
            ToxicKind::Slicer(_) => "slicer",
            ToxicKind::LimitData(_) => "limit_data",
            ToxicKind::ResetPeer(_) => "reset_peer",
            ToxicKind::Loss(_) => "loss",
            ToxicKind::Blackhole => "blackhole",
            ToxicKind::Reset => "reset",
        }
    }

    /// Parse `attributes` for type `type_name`, strictly, and validate ranges.
    pub fn parse(type_name: &str, attributes: &Map<String, Value>) -> Result<Self> {
        let kind = match type_name {
            "latency" => ToxicKind::Latency(attrs(type_name, attributes)?),
            "bandwidth" => ToxicKind::Bandwidth(attrs(type_name, attributes)?),
            "slow_close" => ToxicKind::SlowClose(attrs(type_name, attributes)?),
            "timeout" => ToxicKind::Timeout(attrs(type_name, attributes)?),
            "slicer" => ToxicKind::Slicer(attrs(type_name, attributes)?),
            "limit_data" => ToxicKind::LimitData(attrs(type_name, attributes)?),
            "reset_peer" => ToxicKind::ResetPeer(attrs(type_name, attributes)?),
            "loss" => ToxicKind::Loss(attrs(type_name, attributes)?),
            "blackhole" => {
                let _: NoAttributes = attrs(type_name, attributes)?;
                ToxicKind::Blackhole
            }
            "reset" => {
                let _: NoAttributes = attrs(type_name, attributes)?;
                ToxicKind::Reset
            }
            other => {
                return Err(Error::InvalidToxic(format!(
                    "unknown toxic type `{other}`; known types: {}",
                    TOXIC_TYPES.join(", ")
                )))
            }
        };
        kind.validate()?;
        Ok(kind)
    }

    fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::InvalidToxic(format!("{}: {msg}", self.type_name())));
        let ms = |field: &str, v: u64| -> Result<()> {
            if v > MAX_DELAY_MS {
                bad(format!(
                    "{field} = {v} ms is over the maximum of {MAX_DELAY_MS} ms"
                ))
            } else {
                Ok(())
            }
        };
        match self {
            ToxicKind::Latency(l) => {
                ms("latency", l.latency)?;
                ms("jitter", l.jitter)?;
            }
            ToxicKind::Bandwidth(b) => {
                if b.rate > MAX_RATE_KBPS {
                    return bad(format!("rate = {} KB/s is over {MAX_RATE_KBPS}", b.rate));
                }
                ms("queue", b.queue)?;
            }
            ToxicKind::SlowClose(s) => ms("delay", s.delay)?,
            ToxicKind::Timeout(t) => ms("timeout", t.timeout)?,
            ToxicKind::ResetPeer(r) => ms("timeout", r.timeout)?,
            ToxicKind::Slicer(s) => {
                if s.average_size == 0 {
                    return bad("average_size must be at least 1 byte".into());
                }
                if s.average_size > 1 << 20 {
                    return bad("average_size is over 1 MiB".into());
                }
                if s.size_variation >= s.average_size {
                    return bad("size_variation must be smaller than average_size".into());
                }
                if s.delay > MAX_DELAY_MS * 1000 {
                    return bad(format!("delay = {} µs is over one hour", s.delay));
                }
            }
            ToxicKind::LimitData(_) => {}
            ToxicKind::Loss(l) => {
                if !(l.probability.is_finite() && (0.0..=1.0).contains(&l.probability)) {
                    return bad(format!("probability = {} is not in [0, 1]", l.probability));
                }
                if l.rto == 0 || l.rto > 60_000 {
                    return bad(format!("rto = {} ms is not in [1, 60000]", l.rto));
                }
                if l.mss == 0 || l.mss > 65_535 {
                    return bad(format!("mss = {} is not in [1, 65535]", l.mss));
                }
                if l.max_retries > 16 {
                    return bad(format!("max_retries = {} is over 16", l.max_retries));
                }
            }
            ToxicKind::Blackhole | ToxicKind::Reset => {}
        }
        Ok(())
    }

    /// The attributes as a JSON object (Toxiproxy's `attributes`).
    pub fn attributes(&self) -> Value {
        let v = match self {
            ToxicKind::Latency(a) => serde_json::to_value(a),
            ToxicKind::Bandwidth(a) => serde_json::to_value(a),
            ToxicKind::SlowClose(a) => serde_json::to_value(a),
            ToxicKind::Timeout(a) => serde_json::to_value(a),
            ToxicKind::Slicer(a) => serde_json::to_value(a),
            ToxicKind::LimitData(a) => serde_json::to_value(a),
            ToxicKind::ResetPeer(a) => serde_json::to_value(a),
            ToxicKind::Loss(a) => serde_json::to_value(a),
            ToxicKind::Blackhole | ToxicKind::Reset => Ok(Value::Object(Map::new())),
        };
        // Serialising plain structs of numbers into a Value cannot fail.
        v.unwrap_or_else(|_| Value::Object(Map::new()))
    }

    /// Whether this type means anything on `protocol`. `slicer`, `limit_data`,
    /// `slow_close` and `reset_peer` are stream concepts and are refused on UDP.
    pub fn supports(&self, protocol: Protocol) -> bool {
        match protocol {
            Protocol::Tcp => true,
            Protocol::Udp => !matches!(
                self,
                ToxicKind::Slicer(_)
                    | ToxicKind::LimitData(_)
                    | ToxicKind::SlowClose(_)
                    | ToxicKind::ResetPeer(_)
            ),
        }
    }
}

fn attrs<T: DeserializeOwned>(type_name: &str, attributes: &Map<String, Value>) -> Result<T> {
    serde_json::from_value(Value::Object(attributes.clone()))
        .map_err(|e| Error::InvalidToxic(format!("{type_name} attributes: {e}")))
}

/// Check a proxy or toxic name: non-empty, at most [`MAX_NAME_LEN`] bytes, no `/`,
/// no whitespace or control characters (names appear in URL paths).
pub fn validate_name(what: &str, name: &str) -> Result<()> {
    if name.is_empty() {
        return Err(Error::BadRequest(format!("{what} name is empty")));
    }
    if name.len() > MAX_NAME_LEN {
        return Err(Error::BadRequest(format!(
            "{what} name is longer than {MAX_NAME_LEN} bytes"
        )));
    }
    if name
        .chars()
        .any(|c| c == '/' || c == '?' || c == '#' || c.is_whitespace() || c.is_control())
    {
        return Err(Error::BadRequest(format!(
            "{what} name `{name}` contains `/`, `?`, `#`, whitespace or a control character"
        )));
    }
    Ok(())
}

/// A toxic: a named fault on one direction of a proxy.
#[derive(Clone, Debug, PartialEq)]
pub struct Toxic {
    /// Unique within its proxy.
    pub name: String,
    /// Direction it acts on.
    pub stream: Stream,
    /// Probability that it applies: per connection on TCP (rolled when the connection
    /// opens or the toxic is added/updated), per datagram on UDP.
    pub toxicity: f64,
    /// The fault and its attributes.
    pub kind: ToxicKind,
}

/// A toxic as a client sends it (`POST /proxies/{name}/toxics`). Missing fields take
/// Toxiproxy's defaults: stream `downstream`, toxicity 1, name `<type>_<stream>`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToxicSpec {
    /// Name; default `<type>_<stream>`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Toxic type, one of [`TOXIC_TYPES`].
    #[serde(rename = "type")]
    pub kind: String,
    /// Direction; default downstream.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream: Option<Stream>,
    /// Probability it applies; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toxicity: Option<f64>,
    /// Type-specific attributes.
    #[serde(default)]
    pub attributes: Map<String, Value>,
}

/// A partial update of a toxic (`POST /proxies/{name}/toxics/{toxic}`): given fields
/// replace the old ones, given attributes are merged into the old attributes.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToxicPatch {
    /// Must equal the current name if given.
    #[serde(default)]
    pub name: Option<String>,
    /// Must equal the current type if given.
    #[serde(default, rename = "type")]
    pub kind: Option<String>,
    /// Must equal the current stream if given.
    #[serde(default)]
    pub stream: Option<Stream>,
    /// New toxicity.
    #[serde(default)]
    pub toxicity: Option<f64>,
    /// Attributes to merge.
    #[serde(default)]
    pub attributes: Option<Map<String, Value>>,
}

fn check_toxicity(t: f64) -> Result<f64> {
    if t.is_finite() && (0.0..=1.0).contains(&t) {
        Ok(t)
    } else {
        Err(Error::InvalidToxic(format!(
            "toxicity = {t} is not in [0, 1]"
        )))
    }
}

impl Toxic {
    /// Build and validate a toxic from a client's spec.
    pub fn from_spec(spec: &ToxicSpec) -> Result<Self> {
        let kind = ToxicKind::parse(&spec.kind, &spec.attributes)?;
        let stream = spec.stream.unwrap_or(Stream::Downstream);
        let name = spec
            .name
            .clone()
            .unwrap_or_else(|| format!("{}_{}", kind.type_name(), stream.as_str()));
        validate_name("toxic", &name)?;
        let toxicity = check_toxicity(spec.toxicity.unwrap_or(1.0))?;
        Ok(Self {
            name,
            stream,
            toxicity,
            kind,
        })
    }

    /// Parse a spec from JSON text, mapping every failure to a 400-class error.
    pub fn from_json(body: &[u8]) -> Result<Self> {
        let spec: ToxicSpec = serde_json::from_slice(body)
            .map_err(|e| Error::InvalidToxic(format!("malformed toxic JSON: {e}")))?;
        Self::from_spec(&spec)
    }

    /// Apply a partial update and return the new toxic.
    pub fn patched(&self, patch: &ToxicPatch) -> Result<Self> {
        if patch.name.as_deref().is_some_and(|n| n != self.name) {
            return Err(Error::InvalidToxic("a toxic cannot be renamed".into()));
        }
        if patch
            .kind
            .as_deref()
            .is_some_and(|k| k != self.kind.type_name())
        {
            return Err(Error::InvalidToxic(
                "a toxic's type cannot change; remove it and add a new one".into(),
            ));
        }
        if patch.stream.is_some_and(|s| s != self.stream) {
            return Err(Error::InvalidToxic(
                "a toxic's stream cannot change; remove it and add a new one".into(),
            ));
        }
        let mut attributes = match self.kind.attributes() {
            Value::Object(m) => m,
            _ => Map::new(),
        };
        if let Some(extra) = &patch.attributes {
            for (k, v) in extra {
                attributes.insert(k.clone(), v.clone());
            }
        }
        Ok(Self {
            name: self.name.clone(),
            stream: self.stream,
            toxicity: check_toxicity(patch.toxicity.unwrap_or(self.toxicity))?,
            kind: ToxicKind::parse(self.kind.type_name(), &attributes)?,
        })
    }

    /// Toxiproxy's JSON shape.
    pub fn to_json(&self) -> Value {
        serde_json::json!({
            "name": self.name,
            "type": self.kind.type_name(),
            "stream": self.stream.as_str(),
            "toxicity": self.toxicity,
            "attributes": self.kind.attributes(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<Toxic> {
        Toxic::from_json(json.as_bytes())
    }

    #[test]
    fn toxiproxy_defaults() {
        let t = parse(r#"{"type":"latency","attributes":{"latency":100,"jitter":10}}"#).unwrap();
        assert_eq!(t.name, "latency_downstream");
        assert_eq!(t.stream, Stream::Downstream);
        assert!((t.toxicity - 1.0).abs() < f64::EPSILON);
        assert_eq!(
            t.kind,
            ToxicKind::Latency(Latency {
                latency: 100,
                jitter: 10,
                distribution: JitterDistribution::Uniform
            })
        );
        let j = t.to_json();
        assert_eq!(j["type"], "latency");
        assert_eq!(j["attributes"]["latency"], 100);
        assert_eq!(j["stream"], "downstream");
    }

    #[test]
    fn rejects_bad_input() {
        for bad in [
            r#"{"type":"nope"}"#,
            r#"{"type":"latency","attributes":{"latency":-5}}"#,
            r#"{"type":"latency","attributes":{"latency":1.5}}"#,
            r#"{"type":"latency","attributes":{"latency":"100"}}"#,
            r#"{"type":"latency","attributes":{"lat":100}}"#,
            r#"{"type":"latency","attributes":{"latency":99999999999}}"#,
            r#"{"type":"latency","stream":"sideways"}"#,
            r#"{"type":"latency","toxicity":1.5}"#,
            r#"{"type":"latency","toxicity":-0.1}"#,
            r#"{"type":"loss"}"#,
            r#"{"type":"loss","attributes":{"probability":1.2}}"#,
            r#"{"type":"loss","attributes":{"probability":0.1,"rto":0}}"#,
            r#"{"type":"slicer","attributes":{"average_size":0}}"#,
            r#"{"type":"slicer","attributes":{"average_size":10,"size_variation":10}}"#,
            r#"{"type":"blackhole","attributes":{"x":1}}"#,
            r#"{"type":"latency","name":"a/b"}"#,
            r#"{"type":"latency","name":""}"#,
            r#"{"type":"latency","extra":1}"#,
            r#"{"name":"x"}"#,
            r#"not json"#,
        ] {
            let e = parse(bad).unwrap_err();
            assert_eq!(e.status(), 400, "{bad}: {e}");
        }
    }

    #[test]
    fn patch_merges_attributes() {
        let t = parse(r#"{"type":"latency","attributes":{"latency":100,"jitter":10}}"#).unwrap();
        let p: ToxicPatch =
            serde_json::from_str(r#"{"attributes":{"latency":300},"toxicity":0.5}"#).unwrap();
        let u = t.patched(&p).unwrap();
        assert_eq!(u.kind.attributes()["latency"], 300);
        assert_eq!(u.kind.attributes()["jitter"], 10);
        assert!((u.toxicity - 0.5).abs() < f64::EPSILON);
        let p: ToxicPatch = serde_json::from_str(r#"{"type":"bandwidth"}"#).unwrap();
        assert!(t.patched(&p).is_err());
        let p: ToxicPatch = serde_json::from_str(r#"{"attributes":{"latency":-1}}"#).unwrap();
        assert!(t.patched(&p).is_err());
    }

    #[test]
    fn udp_support() {
        let slicer = parse(r#"{"type":"slicer","attributes":{"average_size":10}}"#).unwrap();
        assert!(!slicer.kind.supports(Protocol::Udp));
        assert!(slicer.kind.supports(Protocol::Tcp));
        let loss = parse(r#"{"type":"loss","attributes":{"probability":0.05}}"#).unwrap();
        assert!(loss.kind.supports(Protocol::Udp));
    }
}
