//! The fault model, sans-I/O: one [`Link`] per direction of a connection (TCP) or of
//! a client session (UDP). Given a chunk or datagram and `now`, it decides when each
//! byte range is delivered, what is dropped and whether the connection must close.
//! The socket pumps in [`crate::proxy`] only read, ask the link, wait and write.
//!
//! Time is an input: `now` is nanoseconds on the proxy's monotonic clock.
//!
//! # Models
//!
//! Toxics apply in the order they were added (Toxiproxy's chain); each transforms
//! the list of pieces (`deliver at`, byte range) of the chunk:
//!
//! * `latency`: every piece gets `latency + jitter sample`; uniform jitter is
//!   `U(-jitter, +jitter)` (Toxiproxy), normal jitter is `N(0, jitter²)`; the delay is
//!   clamped at 0. The delay counts from the chunk's arrival, so back-to-back
//!   chunks are pipelined, not delayed cumulatively.
//! * `bandwidth`: a virtual transmitter serves pieces at `rate` bytes/ms; a piece is
//!   delivered when its last byte is "on the wire". TCP pieces are split into
//!   100 ms slices (as Toxiproxy) so delivery is smooth. On UDP a datagram that would
//!   wait longer than `queue` ms is dropped instead (tail drop).
//! * `loss`: UDP: the datagram is dropped with probability `p`. TCP: bytes cannot
//!   vanish from a stream, so a lossy path is modelled as retransmission: the chunk is
//!   split into `mss`-byte segments and each transmission of a segment is lost with
//!   probability `p`; a segment lost `k` times (at most `max_retries`) is delivered
//!   `rto · (2^k − 1)` later (exponential RTO backoff, each backoff at most 60 s).
//!   Because a TCP stream is delivered in order, every later byte waits behind it:
//!   head-of-line blocking.
//! * `slicer`: pieces of `average_size ± size_variation` bytes (uniform), piece `i`
//!   `i · delay` µs after the first.
//! * `blackhole`: TCP: nothing is forwarded and nothing more is read (the bytes stay
//!   in socket buffers, the sender is back-pressured, the connection stays open) —
//!   a radio fade under TCP retransmission; when the toxic goes, everything held is
//!   delivered. UDP: datagrams are dropped.
//! * `timeout`: data is dropped (as Toxiproxy); the connection closes `timeout` ms
//!   after the toxic applied (never if 0).
//! * `limit_data`: bytes beyond the budget are dropped, then the connection closes.
//! * `reset_peer`: the first chunk after the toxic applied is dropped, the direction
//!   is held, and `timeout` ms later the connection is reset (RST).
//! * `reset`: the connection is reset (RST) at once; new connections are accepted
//!   and reset immediately, before the upstream is dialled. UDP: the datagram is
//!   dropped and the client's session (its upstream socket) is discarded.
//! * `slow_close`: when the source closes, the close is forwarded `delay` ms later.
//!
//! TCP delivery times are made non-decreasing (a stream never reorders); UDP
//! datagrams keep their own times and may reorder under jitter, as on a real path.
//!
//! # Toxicity
//!
//! TCP: each toxic is rolled once per connection and direction, when the connection
//! opens or when the toxic is added or updated (as Toxiproxy). UDP: rolled for every
//! datagram. Rolls, jitter and loss all come from the link's seeded [`Rng`].

use std::sync::Arc;

use crate::rng::Rng;
use crate::toxic::{JitterDistribution, Protocol, Stream, Toxic, ToxicKind};

/// Nanoseconds on the proxy's monotonic clock.
pub type Nanos = i64;

const NANOS_PER_MS: i64 = 1_000_000;
/// Upper bound of one RTO backoff step, ns (60 s).
const MAX_BACKOFF: Nanos = 60_000 * NANOS_PER_MS;

/// A byte range of the current chunk and when to deliver it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Piece {
    /// Delivery time.
    pub at: Nanos,
    /// Start offset in the chunk.
    pub start: usize,
    /// End offset (exclusive).
    pub end: usize,
}

impl Piece {
    /// Length in bytes.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// Whether the piece holds no byte.
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// How a connection ends when a toxic closes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Close {
    /// Orderly close (FIN).
    Fin,
    /// Reset (RST; SO_LINGER 0).
    Rst,
}

/// What happened to one chunk besides its pieces.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Bytes dropped (not in any piece).
    pub dropped_bytes: usize,
    /// Whether any piece is delivered later than the chunk arrived.
    pub delayed: bool,
    /// Modelled TCP segment losses (retransmissions).
    pub lost_segments: u32,
    /// Close the connection (TCP) or the session (UDP) after delivering the pieces.
    pub close: Option<Close>,
}

/// A toxic as one link sees it, with its per-link state.
#[derive(Clone, Debug)]
struct Active {
    toxic: Arc<Toxic>,
    revision: u64,
    /// TCP: the per-connection toxicity roll. UDP: always true (rolled per datagram).
    applies: bool,
    /// When this link picked the toxic up.
    since: Nanos,
    /// bandwidth: when the virtual transmitter is next free.
    next_free: Nanos,
    /// limit_data: bytes passed so far.
    passed: u64,
    /// reset_peer: when the RST is due, once triggered.
    reset_at: Option<Nanos>,
}

/// One direction's fault state machine.
#[derive(Clone, Debug)]
pub struct Link {
    protocol: Protocol,
    stream: Stream,
    rng: Rng,
    active: Vec<Active>,
    /// TCP: last delivery time handed out (keeps the stream in order).
    last_at: Nanos,
    scratch: Vec<Piece>,
    /// `type:name` of the toxic that last decided to close the connection.
    closed_by: Option<String>,
}

/// A toxic as published to links: its revision changes whenever it is re-created or
/// updated, which makes links roll its toxicity again.
#[derive(Clone, Debug)]
pub struct Published {
    /// Revision, unique per (re)definition.
    pub revision: u64,
    /// The toxic.
    pub toxic: Arc<Toxic>,
}

impl Link {
    /// A link with no toxic.
    pub fn new(protocol: Protocol, stream: Stream, rng: Rng) -> Self {
        Self {
            protocol,
            stream,
            rng,
            active: Vec::new(),
            last_at: Nanos::MIN,
            scratch: Vec::new(),
            closed_by: None,
        }
    }

    /// `type:name` of the toxic behind the last close decision (for logs and events).
    pub fn closed_by(&self) -> Option<&str> {
        self.closed_by.as_deref()
    }

    fn blame(&mut self, t: &Toxic) {
        self.closed_by = Some(format!("{}:{}", t.kind.type_name(), t.name));
    }

    /// The direction this link serves.
    pub fn stream(&self) -> Stream {
        self.stream
    }

    /// Take the proxy's current toxic list (all streams; this link keeps its own).
    /// Toxics whose revision is unchanged keep their state and roll; new or updated
    /// ones are rolled now and start at `now`.
    pub fn configure(&mut self, toxics: &[Published], now: Nanos) {
        let mut next = Vec::with_capacity(toxics.len());
        for p in toxics.iter().filter(|p| p.toxic.stream == self.stream) {
            if let Some(old) = self
                .active
                .iter()
                .find(|a| a.toxic.name == p.toxic.name && a.revision == p.revision)
            {
                next.push(old.clone());
                continue;
            }
            let applies = match self.protocol {
                Protocol::Tcp => self.rng.chance(p.toxic.toxicity),
                Protocol::Udp => true,
            };
            next.push(Active {
                toxic: Arc::clone(&p.toxic),
                revision: p.revision,
                applies,
                since: now,
                next_free: now,
                passed: 0,
                reset_at: None,
            });
        }
        self.active = next;
    }

    fn applying(&self) -> impl Iterator<Item = &Active> {
        self.active.iter().filter(|a| a.applies)
    }

    /// No toxic applies: chunks pass unchanged and at once (the pumps' fast path).
    pub fn is_passthrough(&self) -> bool {
        match self.protocol {
            Protocol::Tcp => self
                .applying()
                .all(|a| matches!(a.toxic.kind, ToxicKind::SlowClose(_))),
            Protocol::Udp => self.active.is_empty(),
        }
    }

    /// TCP: the direction must neither read nor write (blackhole, or a triggered
    /// reset_peer waiting for its RST). Always false on UDP.
    pub fn is_held(&self) -> bool {
        self.protocol == Protocol::Tcp
            && self
                .applying()
                .any(|a| matches!(a.toxic.kind, ToxicKind::Blackhole) || a.reset_at.is_some())
    }

    /// TCP: a `reset` toxic applies; the connection must be reset now (or, for a new
    /// connection, refused).
    pub fn reset_requested(&mut self) -> bool {
        if self.protocol != Protocol::Tcp {
            return false;
        }
        let found = self
            .applying()
            .find(|a| matches!(a.toxic.kind, ToxicKind::Reset))
            .map(|a| Arc::clone(&a.toxic));
        match found {
            Some(t) => {
                self.blame(&t);
                true
            }
            None => false,
        }
    }

    /// The next time [`Link::on_deadline`] has something to do.
    pub fn deadline(&self) -> Option<Nanos> {
        self.applying()
            .filter_map(|a| match &a.toxic.kind {
                ToxicKind::Timeout(t) if t.timeout > 0 => {
                    Some(a.since.saturating_add(ms(t.timeout)))
                }
                ToxicKind::ResetPeer(_) => a.reset_at,
                _ => None,
            })
            .min()
    }

    /// Deadlines due at `now`: `timeout` closes (FIN), a triggered `reset_peer`
    /// resets (RST).
    pub fn on_deadline(&mut self, now: Nanos) -> Option<Close> {
        let mut close: Option<(Close, Arc<Toxic>)> = None;
        for a in self.applying() {
            match &a.toxic.kind {
                ToxicKind::ResetPeer(_) if a.reset_at.is_some_and(|t| t <= now) => {
                    close = Some((Close::Rst, Arc::clone(&a.toxic)));
                    break;
                }
                ToxicKind::Timeout(t)
                    if close.is_none()
                        && t.timeout > 0
                        && a.since.saturating_add(ms(t.timeout)) <= now =>
                {
                    close = Some((Close::Fin, Arc::clone(&a.toxic)));
                }
                _ => {}
            }
        }
        let (c, t) = close?;
        self.blame(&t);
        Some(c)
    }

    /// How long to wait before forwarding the source's close (`slow_close`), ns.
    pub fn close_delay(&self) -> Nanos {
        self.applying()
            .filter_map(|a| match &a.toxic.kind {
                ToxicKind::SlowClose(s) => Some(ms(s.delay)),
                _ => None,
            })
            .max()
            .unwrap_or(0)
    }

    /// Decide the fate of a chunk (TCP) or datagram (UDP) of `len` bytes arriving at
    /// `now`. `pieces` is cleared and receives the byte ranges to deliver, in order.
    pub fn on_data(&mut self, now: Nanos, len: usize, pieces: &mut Vec<Piece>) -> Outcome {
        pieces.clear();
        if len == 0 {
            return Outcome::default();
        }
        pieces.push(Piece {
            at: now,
            start: 0,
            end: len,
        });
        let mut out = Outcome::default();
        let mut scratch = std::mem::take(&mut self.scratch);
        let protocol = self.protocol;
        for i in 0..self.active.len() {
            if pieces.is_empty() {
                break;
            }
            let applies = match protocol {
                Protocol::Tcp => self.active[i].applies,
                Protocol::Udp => {
                    let toxicity = self.active[i].toxic.toxicity;
                    self.rng.chance(toxicity)
                }
            };
            if !applies {
                continue;
            }
            let toxic = Arc::clone(&self.active[i].toxic);
            match &toxic.kind {
                ToxicKind::Latency(l) => {
                    for p in pieces.iter_mut() {
                        p.at = p.at.saturating_add(self.sample_latency(l));
                    }
                }
                ToxicKind::Bandwidth(b) if b.rate > 0 => {
                    // rate KB/s == rate bytes/ms.
                    let rate = b.rate;
                    let a = &mut self.active[i];
                    match protocol {
                        Protocol::Tcp => {
                            let slice = (rate.saturating_mul(100)).max(1) as usize;
                            scratch.clear();
                            for p in pieces.iter() {
                                let mut start = p.start;
                                while start < p.end {
                                    let end = (start + slice).min(p.end);
                                    let begin = a.next_free.max(p.at);
                                    a.next_free =
                                        begin.saturating_add(transmit_nanos(end - start, rate));
                                    scratch.push(Piece {
                                        at: a.next_free,
                                        start,
                                        end,
                                    });
                                    start = end;
                                }
                            }
                            std::mem::swap(pieces, &mut scratch);
                        }
                        Protocol::Udp => {
                            let p = &mut pieces[0];
                            let begin = a.next_free.max(p.at);
                            if begin - p.at > ms(b.queue) {
                                out.dropped_bytes += p.len();
                                pieces.clear();
                            } else {
                                a.next_free = begin.saturating_add(transmit_nanos(p.len(), rate));
                                p.at = a.next_free;
                            }
                        }
                    }
                }
                ToxicKind::Bandwidth(_) => {}
                ToxicKind::Loss(l) => match protocol {
                    Protocol::Udp => {
                        if self.rng.chance(l.probability) {
                            out.dropped_bytes += pieces.iter().map(Piece::len).sum::<usize>();
                            pieces.clear();
                        }
                    }
                    Protocol::Tcp => {
                        let mss = l.mss.max(1) as usize;
                        scratch.clear();
                        for p in pieces.iter() {
                            let mut start = p.start;
                            while start < p.end {
                                let end = (start + mss).min(p.end);
                                let mut k = 0u32;
                                while u64::from(k) < l.max_retries && self.rng.chance(l.probability)
                                {
                                    k += 1;
                                }
                                out.lost_segments += k;
                                scratch.push(Piece {
                                    at: p.at.saturating_add(backoff_nanos(ms(l.rto), k)),
                                    start,
                                    end,
                                });
                                start = end;
                            }
                        }
                        // Merge neighbours with equal times back into one piece, so a
                        // lossless chunk stays one write.
                        pieces.clear();
                        for s in scratch.drain(..) {
                            match pieces.last_mut() {
                                Some(last) if last.at == s.at && last.end == s.start => {
                                    last.end = s.end;
                                }
                                _ => pieces.push(s),
                            }
                        }
                    }
                },
                ToxicKind::Slicer(s) => {
                    scratch.clear();
                    let delay = (s.delay as i64).saturating_mul(1000);
                    for p in pieces.iter() {
                        let mut start = p.start;
                        let mut n: i64 = 0;
                        while start < p.end {
                            let lo = s.average_size - s.size_variation;
                            let hi = s.average_size + s.size_variation;
                            let size = self.rng.range_inclusive(lo, hi).max(1) as usize;
                            let end = (start + size).min(p.end);
                            scratch.push(Piece {
                                at: p.at.saturating_add(n.saturating_mul(delay)),
                                start,
                                end,
                            });
                            n += 1;
                            start = end;
                        }
                    }
                    std::mem::swap(pieces, &mut scratch);
                }
                ToxicKind::Blackhole | ToxicKind::Timeout(_) => {
                    // TCP blackhole: the pump does not read while held; data that was
                    // already read when the toxic arrived is queued and held too.
                    if protocol == Protocol::Udp || matches!(toxic.kind, ToxicKind::Timeout(_)) {
                        out.dropped_bytes += pieces.iter().map(Piece::len).sum::<usize>();
                        pieces.clear();
                    }
                }
                ToxicKind::LimitData(l) => {
                    let a = &mut self.active[i];
                    let mut budget = l.bytes.saturating_sub(a.passed) as usize;
                    let mut kept = Vec::with_capacity(pieces.len());
                    for p in pieces.iter() {
                        if budget == 0 {
                            out.dropped_bytes += p.len();
                            continue;
                        }
                        let take = p.len().min(budget);
                        budget -= take;
                        out.dropped_bytes += p.len() - take;
                        kept.push(Piece {
                            at: p.at,
                            start: p.start,
                            end: p.start + take,
                        });
                    }
                    let passed: usize = kept.iter().map(Piece::len).sum();
                    a.passed = a.passed.saturating_add(passed as u64);
                    *pieces = kept;
                    if a.passed >= l.bytes {
                        out.close = Some(Close::Fin);
                        self.blame(&toxic);
                    }
                }
                ToxicKind::ResetPeer(r) => {
                    let a = &mut self.active[i];
                    if a.reset_at.is_none() {
                        a.reset_at = Some(now.saturating_add(ms(r.timeout)));
                    }
                    out.dropped_bytes += pieces.iter().map(Piece::len).sum::<usize>();
                    pieces.clear();
                }
                ToxicKind::Reset => {
                    out.dropped_bytes += pieces.iter().map(Piece::len).sum::<usize>();
                    pieces.clear();
                    out.close = Some(Close::Rst);
                    self.blame(&toxic);
                }
                ToxicKind::SlowClose(_) => {}
            }
        }
        self.scratch = scratch;
        if protocol == Protocol::Tcp {
            for p in pieces.iter_mut() {
                p.at = p.at.max(self.last_at);
                self.last_at = p.at;
            }
        }
        out.delayed = pieces.iter().any(|p| p.at > now);
        out
    }

    fn sample_latency(&mut self, l: &crate::toxic::Latency) -> Nanos {
        let base = ms(l.latency) as f64;
        let jitter = ms(l.jitter) as f64;
        let d = if l.jitter == 0 {
            base
        } else {
            match l.distribution {
                JitterDistribution::Uniform => base + jitter * self.rng.symmetric(),
                JitterDistribution::Normal => base + jitter * self.rng.normal(),
            }
        };
        d.max(0.0) as Nanos
    }
}

fn ms(v: u64) -> Nanos {
    (v as i64).saturating_mul(NANOS_PER_MS)
}

/// Time to put `len` bytes on a wire of `rate` bytes/ms, in ns.
fn transmit_nanos(len: usize, rate: u64) -> Nanos {
    ((len as u128 * 1_000_000) / u128::from(rate.max(1))).min(i64::MAX as u128) as Nanos
}

/// Extra delay of a segment lost `k` times: rto + 2 rto + 4 rto + … (k terms), each
/// term capped at [`MAX_BACKOFF`].
fn backoff_nanos(rto: Nanos, k: u32) -> Nanos {
    (0..k).fold(0i64, |acc, i| {
        let step = rto.saturating_mul(1i64 << i.min(40)).min(MAX_BACKOFF);
        acc.saturating_add(step)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toxic::ToxicSpec;

    fn toxic(json: &str) -> Arc<Toxic> {
        let spec: ToxicSpec = serde_json::from_str(json).unwrap();
        Arc::new(Toxic::from_spec(&spec).unwrap())
    }

    fn link(protocol: Protocol, toxics: &[Arc<Toxic>]) -> Link {
        let mut l = Link::new(protocol, Stream::Downstream, Rng::new(1));
        let published: Vec<_> = toxics
            .iter()
            .enumerate()
            .map(|(i, t)| Published {
                revision: i as u64,
                toxic: Arc::clone(t),
            })
            .collect();
        l.configure(&published, 0);
        l
    }

    const MS: i64 = 1_000_000;

    #[test]
    fn passthrough_without_toxics() {
        let mut l = link(Protocol::Tcp, &[]);
        assert!(l.is_passthrough());
        let mut p = Vec::new();
        let o = l.on_data(5, 100, &mut p);
        assert_eq!(
            p,
            vec![Piece {
                at: 5,
                start: 0,
                end: 100
            }]
        );
        assert!(!o.delayed);
    }

    #[test]
    fn other_stream_is_ignored() {
        let l = link(
            Protocol::Tcp,
            &[toxic(r#"{"type":"blackhole","stream":"upstream"}"#)],
        );
        assert!(l.is_passthrough());
        assert!(!l.is_held());
    }

    #[test]
    fn latency_uniform_jitter_statistics() {
        let mut l = link(
            Protocol::Udp,
            &[toxic(
                r#"{"type":"latency","attributes":{"latency":100,"jitter":20}}"#,
            )],
        );
        let mut p = Vec::new();
        let n = 20_000;
        let (mut sum, mut min, mut max) = (0.0, i64::MAX, i64::MIN);
        for _ in 0..n {
            l.on_data(0, 10, &mut p);
            let d = p[0].at;
            sum += d as f64;
            min = min.min(d);
            max = max.max(d);
        }
        let mean = sum / f64::from(n) / MS as f64;
        assert!((mean - 100.0).abs() < 0.5, "mean {mean}");
        assert!(min >= 80 * MS && max <= 120 * MS);
        assert!(min < 81 * MS && max > 119 * MS);
    }

    #[test]
    fn latency_normal_jitter_statistics() {
        let mut l = link(
            Protocol::Udp,
            &[toxic(
                r#"{"type":"latency","attributes":{"latency":100,"jitter":10,"distribution":"normal"}}"#,
            )],
        );
        let mut p = Vec::new();
        let n = 20_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            l.on_data(0, 10, &mut p);
            let d = p[0].at as f64 / MS as f64;
            s1 += d;
            s2 += d * d;
        }
        let mean = s1 / f64::from(n);
        let sd = (s2 / f64::from(n) - mean * mean).sqrt();
        assert!((mean - 100.0).abs() < 0.5, "mean {mean}");
        assert!((sd - 10.0).abs() < 0.5, "sd {sd}");
    }

    #[test]
    fn tcp_never_reorders() {
        let mut l = link(
            Protocol::Tcp,
            &[toxic(
                r#"{"type":"latency","attributes":{"latency":50,"jitter":40}}"#,
            )],
        );
        let mut p = Vec::new();
        let mut last = i64::MIN;
        for i in 0..1000 {
            l.on_data(i * MS / 10, 10, &mut p);
            assert!(p[0].at >= last);
            assert!(p[0].at >= i * MS / 10 + 10 * MS);
            last = p[0].at;
        }
    }

    #[test]
    fn bandwidth_spreads_bytes_at_rate() {
        // 100 KB/s: 1 MB takes 10 s.
        let mut l = link(
            Protocol::Tcp,
            &[toxic(r#"{"type":"bandwidth","attributes":{"rate":100}}"#)],
        );
        let mut p = Vec::new();
        let mut last = 0;
        let mut total = 0;
        for _ in 0..100 {
            l.on_data(0, 10_000, &mut p);
            for piece in &p {
                assert!(piece.len() <= 10_000);
                total += piece.len();
                last = piece.at;
            }
        }
        assert_eq!(total, 1_000_000);
        assert_eq!(last, 10_000 * MS);
    }

    #[test]
    fn udp_bandwidth_tail_drops() {
        let mut l = link(
            Protocol::Udp,
            &[toxic(
                r#"{"type":"bandwidth","attributes":{"rate":1,"queue":100}}"#,
            )],
        );
        // 1 KB/s, 100 ms queue: 1000-byte datagrams, each takes 1 s; the 2nd waits 1 s.
        let mut p = Vec::new();
        l.on_data(0, 1000, &mut p);
        assert_eq!(p[0].at, 1000 * MS);
        let o = l.on_data(0, 1000, &mut p);
        assert!(p.is_empty());
        assert_eq!(o.dropped_bytes, 1000);
    }

    #[test]
    fn udp_loss_rate() {
        let mut l = link(
            Protocol::Udp,
            &[toxic(
                r#"{"type":"loss","attributes":{"probability":0.05}}"#,
            )],
        );
        let mut p = Vec::new();
        let n = 100_000;
        let dropped = (0..n)
            .filter(|_| l.on_data(0, 100, &mut p).dropped_bytes > 0)
            .count();
        let rate = dropped as f64 / f64::from(n);
        assert!((rate - 0.05).abs() < 0.004, "rate {rate}");
    }

    #[test]
    fn udp_toxicity_is_per_datagram() {
        let mut l = link(
            Protocol::Udp,
            &[toxic(r#"{"type":"blackhole","toxicity":0.25}"#)],
        );
        let mut p = Vec::new();
        let n = 40_000;
        let dropped = (0..n)
            .filter(|_| l.on_data(0, 100, &mut p).dropped_bytes > 0)
            .count();
        let rate = dropped as f64 / f64::from(n);
        assert!((rate - 0.25).abs() < 0.01, "rate {rate}");
    }

    #[test]
    fn tcp_toxicity_is_per_connection() {
        let t = toxic(r#"{"type":"latency","toxicity":0.3,"attributes":{"latency":10}}"#);
        let n = 10_000;
        let mut hit = 0;
        for seed in 0..n {
            let mut l = Link::new(Protocol::Tcp, Stream::Downstream, Rng::new(seed));
            l.configure(
                &[Published {
                    revision: 0,
                    toxic: Arc::clone(&t),
                }],
                0,
            );
            let mut p = Vec::new();
            let first = l.on_data(0, 1, &mut p).delayed;
            // Same decision for every later chunk of this connection.
            for _ in 0..5 {
                assert_eq!(l.on_data(0, 1, &mut p).delayed, first);
            }
            hit += usize::from(first);
        }
        let rate = hit as f64 / n as f64;
        assert!((rate - 0.3).abs() < 0.02, "rate {rate}");
    }

    #[test]
    fn tcp_loss_is_retransmission_delay_with_hol_blocking() {
        let mut l = link(
            Protocol::Tcp,
            &[toxic(
                r#"{"type":"loss","attributes":{"probability":1.0,"rto":200,"max_retries":2}}"#,
            )],
        );
        let mut p = Vec::new();
        let o = l.on_data(0, 100, &mut p);
        // Lost twice: 200 + 400 ms.
        assert_eq!(p[0].at, 600 * MS);
        assert_eq!(o.lost_segments, 2);
        assert_eq!(o.dropped_bytes, 0);
        // Later bytes cannot overtake.
        let mut l = link(
            Protocol::Tcp,
            &[toxic(
                r#"{"type":"loss","attributes":{"probability":0.05}}"#,
            )],
        );
        let mut delays = Vec::new();
        let mut last = 0;
        for i in 0..2000 {
            let now = i * MS;
            l.on_data(now, 1000, &mut p);
            assert!(p.iter().all(|x| x.at >= last));
            last = p.last().unwrap().at;
            delays.push(last - now);
        }
        let lost = delays.iter().filter(|d| **d > 0).count();
        // At least the directly lost 5 %, plus chunks blocked behind them.
        assert!(lost > 100, "{lost}");
    }

    #[test]
    fn slicer_cuts_and_spaces() {
        let mut l = link(
            Protocol::Tcp,
            &[toxic(
                r#"{"type":"slicer","attributes":{"average_size":10,"size_variation":5,"delay":1000}}"#,
            )],
        );
        let mut p = Vec::new();
        l.on_data(0, 1000, &mut p);
        assert!(p.len() >= 1000 / 15);
        assert_eq!(p.iter().map(Piece::len).sum::<usize>(), 1000);
        for (i, piece) in p.iter().enumerate() {
            assert!((5..=15).contains(&piece.len()) || i == p.len() - 1);
            assert_eq!(piece.at, i as i64 * MS);
        }
    }

    #[test]
    fn limit_data_truncates_then_closes() {
        let mut l = link(
            Protocol::Tcp,
            &[toxic(r#"{"type":"limit_data","attributes":{"bytes":150}}"#)],
        );
        let mut p = Vec::new();
        assert_eq!(l.on_data(0, 100, &mut p).close, None);
        let o = l.on_data(0, 100, &mut p);
        assert_eq!(p.iter().map(Piece::len).sum::<usize>(), 50);
        assert_eq!(o.dropped_bytes, 50);
        assert_eq!(o.close, Some(Close::Fin));
    }

    #[test]
    fn blackhole_holds_tcp_and_drops_udp() {
        let t = toxic(r#"{"type":"blackhole"}"#);
        let l = link(Protocol::Tcp, &[Arc::clone(&t)]);
        assert!(l.is_held());
        assert!(!l.is_passthrough());
        let mut u = link(Protocol::Udp, &[t]);
        assert!(!u.is_held());
        let mut p = Vec::new();
        assert_eq!(u.on_data(0, 10, &mut p).dropped_bytes, 10);
        assert!(p.is_empty());
    }

    #[test]
    fn timeout_and_reset_peer_deadlines() {
        let mut l = link(
            Protocol::Tcp,
            &[toxic(r#"{"type":"timeout","attributes":{"timeout":100}}"#)],
        );
        assert_eq!(l.deadline(), Some(100 * MS));
        let mut p = Vec::new();
        assert_eq!(l.on_data(0, 10, &mut p).dropped_bytes, 10);
        assert_eq!(l.on_deadline(50 * MS), None);
        assert_eq!(l.on_deadline(100 * MS), Some(Close::Fin));

        let mut l = link(
            Protocol::Tcp,
            &[toxic(
                r#"{"type":"reset_peer","attributes":{"timeout":30}}"#,
            )],
        );
        assert_eq!(l.deadline(), None);
        assert!(!l.is_held());
        l.on_data(10 * MS, 10, &mut p);
        assert!(p.is_empty());
        assert!(l.is_held());
        assert_eq!(l.deadline(), Some(40 * MS));
        assert_eq!(l.on_deadline(40 * MS), Some(Close::Rst));
    }

    #[test]
    fn reset_requested_and_reconfigure_keeps_state() {
        let reset = toxic(r#"{"type":"reset"}"#);
        let lat = toxic(r#"{"type":"latency","toxicity":0.5,"attributes":{"latency":10}}"#);
        let mut l = Link::new(Protocol::Tcp, Stream::Downstream, Rng::new(9));
        let lat_pub = Published {
            revision: 7,
            toxic: Arc::clone(&lat),
        };
        l.configure(std::slice::from_ref(&lat_pub), 0);
        let rolled = l.active[0].applies;
        for _ in 0..20 {
            l.configure(std::slice::from_ref(&lat_pub), 0);
            assert_eq!(l.active[0].applies, rolled);
        }
        l.configure(
            &[
                lat_pub,
                Published {
                    revision: 8,
                    toxic: reset,
                },
            ],
            0,
        );
        assert!(l.reset_requested());
        assert_eq!(l.active[0].applies, rolled);
    }

    #[test]
    fn slow_close_delay() {
        let l = link(
            Protocol::Tcp,
            &[toxic(r#"{"type":"slow_close","attributes":{"delay":250}}"#)],
        );
        assert!(l.is_passthrough());
        assert_eq!(l.close_delay(), 250 * MS);
    }

    #[test]
    fn seeded_links_are_reproducible() {
        let t = toxic(r#"{"type":"latency","attributes":{"latency":100,"jitter":50}}"#);
        let run = || {
            let mut l = Link::new(Protocol::Udp, Stream::Downstream, Rng::derive(42, 3));
            l.configure(
                &[Published {
                    revision: 1,
                    toxic: Arc::clone(&t),
                }],
                0,
            );
            let mut p = Vec::new();
            (0..100)
                .map(|i| {
                    l.on_data(i, 1, &mut p);
                    p[0].at
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }

    #[test]
    fn backoff_is_exponential_and_capped() {
        assert_eq!(backoff_nanos(200 * MS, 0), 0);
        assert_eq!(backoff_nanos(200 * MS, 1), 200 * MS);
        assert_eq!(backoff_nanos(200 * MS, 3), 1400 * MS);
        assert_eq!(backoff_nanos(50_000 * MS, 2), 110_000 * MS);
    }
}
