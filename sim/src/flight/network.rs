//! The edge ⇄ cloud path of a lock-step flight under a network scenario.
//!
//! The same fault model and timeline the `fly0-chaos` proxy plays on the
//! real link (`fly0_chaos::link`, `fly0_chaos::timeline`), driven in
//! virtual time: one TCP connection (the edge's zenoh session to the
//! router) with one [`Link`] per direction, reconfigured to the scenario's
//! step at every instant the flight asks. A message is offered to its link
//! in the proxy's read chunks ([`READ_CHUNK`] bytes) and arrives when its
//! last piece does, plus the flight's base one-way delay; so a scenario
//! with no toxic at any instant flies exactly as a flight without one.
//!
//! What each outcome means for a message:
//! * delivered: at the time the link gives its last byte (latency, jitter,
//!   bandwidth, slicing, TCP retransmission under loss, head-of-line
//!   blocking behind earlier messages);
//! * held (blackhole, or a triggered `reset_peer`): kept, in order, and
//!   offered again at the first instant the direction is no longer held,
//!   as TCP delivers a radio fade's backlog when the link returns;
//! * lost: bytes dropped (`timeout`, `limit_data`) or the connection closed
//!   (`reset`, `reset_peer`, `timeout` expiry). A closed connection also
//!   loses whatever either direction was holding; the next message opens a
//!   new connection, whose toxicity rolls are drawn again.
//!
//! Nothing here decides what the edge does about a lost or late reply: the
//! edge's own deadline does, as on the real link.
//!
//! Not modelled (the real-time suite's job): zenoh's session lease and
//! reconnect time, and the cloud's admission limit.

use std::sync::Arc;

use fly0_chaos::link::{Link, Piece, Published};
use fly0_chaos::rng::Rng;
use fly0_chaos::timeline::{Position, Timeline};
use fly0_chaos::{Protocol, Stream};
use fly0_edge::time::Nanos;
use serde::{Deserialize, Serialize};

/// The chaos proxy's TCP read size: a message is offered to the link in
/// chunks of at most this many bytes, as the proxy forwards it.
use fly0_chaos::TCP_READ_CHUNK as READ_CHUNK;

/// What happened on the path, counted over a flight.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkCounters {
    /// Queries the edge put on the path.
    pub queries_sent: u32,
    /// Of those, queries that waited behind a held direction.
    pub queries_held: u32,
    /// Queries that never reached the cloud.
    pub queries_lost: u32,
    /// Replies the cloud put on the path.
    pub replies_sent: u32,
    /// Of those, replies that waited behind a held direction.
    pub replies_held: u32,
    /// Replies that never reached the edge.
    pub replies_lost: u32,
    /// Connections closed by the scenario (each loses what was held).
    pub connections_closed: u32,
}

/// A message offered to one direction.
struct Waiting<T> {
    message: T,
    bytes: usize,
}

/// What one direction did with its messages.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    sent: u32,
    held: u32,
    lost: u32,
}

/// One direction of the connection: its fault state, its backlog and its
/// counts.
struct Direction<T> {
    link: Link,
    held: Vec<Waiting<T>>,
    counts: Counts,
}

impl<T> Direction<T> {
    fn new(stream: Stream, rng: Rng) -> Self {
        Direction {
            link: Link::new(Protocol::Tcp, stream, rng),
            held: Vec::new(),
            counts: Counts::default(),
        }
    }
}

/// Where one message went.
enum Fate {
    /// Arrives at this instant.
    At(Nanos),
    /// Waits for the direction to be released.
    Held,
    /// Will never arrive.
    Lost,
}

/// The path between the lock-step edge and cloud under one scenario.
pub struct NetworkPath<Q, R> {
    timeline: Arc<Timeline>,
    seed: u64,
    /// Base one-way delay added to every delivery.
    base_delay: Nanos,
    /// Connections opened so far (the current one is `connection - 1`).
    connection: u64,
    up: Direction<Q>,
    down: Direction<R>,
    /// The timeline step the links are configured for (`None`: past the
    /// end, no toxic).
    step: Option<(u64, usize)>,
    /// A `reset` toxic applies: the connection was reset and every new one
    /// is refused, so nothing gets through.
    refused: bool,
    pieces: Vec<Piece>,
    connections_closed: u32,
}

impl<Q, R> std::fmt::Debug for NetworkPath<Q, R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetworkPath")
            .field("scenario", &self.timeline.scenario.name)
            .field("step", &self.step)
            .field("counters", &self.counters())
            .finish_non_exhaustive()
    }
}

/// Messages a held direction released at one instant, with their arrival
/// times.
pub struct Released<Q, R> {
    /// Queries, in the order they were sent, with their arrival at the cloud.
    pub queries: Vec<(Nanos, Q)>,
    /// Replies, in the order they were sent, with their arrival at the edge.
    pub replies: Vec<(Nanos, R)>,
}

impl<Q, R> NetworkPath<Q, R> {
    /// The path of one flight: `timeline` starts at virtual time 0; `seed`
    /// (the flight's) mixed with the scenario's seed draws every roll, so a
    /// flight is reproducible and different flights see different draws.
    pub fn new(timeline: Arc<Timeline>, seed: u64, base_delay: Nanos) -> Self {
        let seed = seed ^ timeline.scenario.seed.unwrap_or(0).rotate_left(32);
        let mut path = NetworkPath {
            timeline,
            seed,
            base_delay,
            connection: 0,
            up: Direction::new(Stream::Upstream, Rng::new(0)),
            down: Direction::new(Stream::Downstream, Rng::new(0)),
            step: None,
            refused: false,
            pieces: Vec::new(),
            connections_closed: 0,
        };
        path.open(0);
        path
    }

    /// The counters so far.
    pub fn counters(&self) -> NetworkCounters {
        let (up, down) = (self.up.counts, self.down.counts);
        NetworkCounters {
            queries_sent: up.sent,
            queries_held: up.held,
            queries_lost: up.lost,
            replies_sent: down.sent,
            replies_held: down.held,
            replies_lost: down.lost,
            connections_closed: self.connections_closed,
        }
    }

    /// The scenario's name.
    pub fn scenario(&self) -> &str {
        &self.timeline.scenario.name
    }

    /// Brings the links to the scenario's step at `now`, closes the
    /// connection if a toxic's deadline says so, and returns what the
    /// directions no longer held deliver. Call it once per instant, before
    /// [`NetworkPath::send_query`] and [`NetworkPath::send_reply`], with
    /// non-decreasing `now`.
    pub fn advance(&mut self, now: Nanos) -> Released<Q, R> {
        self.configure(now);
        // A `timeout` expiring or a triggered `reset_peer` closes the
        // connection (both directions are evaluated before closing).
        let up_closed = self.up.link.on_deadline(now).is_some();
        let down_closed = self.down.link.on_deadline(now).is_some();
        if up_closed || down_closed {
            self.close(now);
        }
        // A `reset` resets the connection once when it applies; while it
        // stays, new connections are refused (counted once).
        let refused = self.up.link.reset_requested() || self.down.link.reset_requested();
        if refused && !self.refused {
            self.close(now);
        }
        self.refused = refused;
        Released {
            queries: self.release(now, |p| &mut p.up),
            replies: self.release(now, |p| &mut p.down),
        }
    }

    /// The edge sends a query of `bytes` at `now`: its arrival at the cloud,
    /// or `None` if it is held (a later [`NetworkPath::advance`] releases
    /// it) or lost.
    pub fn send_query(&mut self, now: Nanos, query: Q, bytes: usize) -> Option<(Nanos, Q)> {
        self.send(now, query, bytes, |p| &mut p.up)
    }

    /// The cloud sends a reply of `bytes` at `now`: its arrival at the edge,
    /// or `None` if it is held or lost.
    pub fn send_reply(&mut self, now: Nanos, reply: R, bytes: usize) -> Option<(Nanos, R)> {
        self.send(now, reply, bytes, |p| &mut p.down)
    }

    /// A new message on the direction `dir` selects.
    fn send<T>(
        &mut self,
        now: Nanos,
        message: T,
        bytes: usize,
        dir: fn(&mut Self) -> &mut Direction<T>,
    ) -> Option<(Nanos, T)> {
        dir(self).counts.sent += 1;
        let stream = dir(self).link.stream();
        let fate = self.offer(stream, now, bytes);
        let direction = dir(self);
        match fate {
            Fate::At(t) => Some((t, message)),
            Fate::Held => {
                direction.counts.held += 1;
                direction.held.push(Waiting { message, bytes });
                None
            }
            Fate::Lost => {
                direction.counts.lost += 1;
                None
            }
        }
    }

    /// Offers the backlog of the direction `dir` selects again, in order,
    /// once the direction is no longer held: what it delivers.
    fn release<T>(
        &mut self,
        now: Nanos,
        dir: fn(&mut Self) -> &mut Direction<T>,
    ) -> Vec<(Nanos, T)> {
        let mut delivered = Vec::new();
        let direction = dir(self);
        if direction.held.is_empty() || direction.link.is_held() {
            return delivered;
        }
        let stream = direction.link.stream();
        for w in std::mem::take(&mut direction.held) {
            match self.offer(stream, now, w.bytes) {
                Fate::At(t) => delivered.push((t, w.message)),
                Fate::Held => dir(self).held.push(w),
                Fate::Lost => dir(self).counts.lost += 1,
            }
        }
        delivered
    }

    /// Opens connection `id` with the toxics of the current step.
    fn open(&mut self, now: Nanos) {
        let id = self.connection;
        self.connection += 1;
        // Two decorrelated streams per connection, as the proxy seeds them.
        self.up.link = Link::new(
            Protocol::Tcp,
            Stream::Upstream,
            Rng::derive(self.seed, id * 2),
        );
        self.down.link = Link::new(
            Protocol::Tcp,
            Stream::Downstream,
            Rng::derive(self.seed, id * 2 + 1),
        );
        let toxics = self.published();
        self.up.link.configure(&toxics, now);
        self.down.link.configure(&toxics, now);
    }

    /// Closes the connection: what either direction held is lost.
    fn close(&mut self, now: Nanos) {
        self.connections_closed += 1;
        self.up.counts.lost += self.up.held.len() as u32;
        self.down.counts.lost += self.down.held.len() as u32;
        self.up.held.clear();
        self.down.held.clear();
        self.open(now);
    }

    /// The toxics of the step the links are configured for. A step's
    /// revision is unique per pass, so a repeated step rolls its toxicity
    /// again, as the proxy re-adds a timeline's toxics at each step.
    fn published(&self) -> Vec<Published> {
        let Some((pass, index)) = self.step else {
            return Vec::new();
        };
        let steps = self.timeline.steps.len() as u64;
        self.timeline.steps[index]
            .1
            .iter()
            .map(|toxic| Published {
                revision: pass * steps + index as u64 + 1,
                toxic: Arc::new(toxic.clone()),
            })
            .collect()
    }

    fn configure(&mut self, now: Nanos) {
        let step = match self.timeline.position(now) {
            Position::Step { index, pass, .. } => Some((pass, index)),
            Position::Finished => None,
        };
        if step != self.step {
            self.step = step;
            let toxics = self.published();
            self.up.link.configure(&toxics, now);
            self.down.link.configure(&toxics, now);
        }
    }

    /// Offers `bytes` to one direction at `now`.
    fn offer(&mut self, stream: Stream, now: Nanos, bytes: usize) -> Fate {
        if self.refused {
            return Fate::Lost;
        }
        let link = match stream {
            Stream::Upstream => &mut self.up.link,
            Stream::Downstream => &mut self.down.link,
        };
        if link.is_held() {
            return Fate::Held;
        }
        let mut arrival = now;
        let mut remaining = bytes.max(1);
        while remaining > 0 {
            let chunk = remaining.min(READ_CHUNK);
            remaining -= chunk;
            let outcome = link.on_data(now, chunk, &mut self.pieces);
            if let Some(last) = self.pieces.iter().map(|p| p.at).max() {
                arrival = arrival.max(last);
            }
            if outcome.close.is_some() {
                self.close(now);
                return Fate::Lost;
            }
            if outcome.dropped_bytes > 0 {
                return Fate::Lost;
            }
            // A `reset_peer` triggered by this chunk dropped it and holds
            // the rest until its RST: the message is cut, hence lost.
            if link.is_held() {
                return Fate::Lost;
            }
        }
        Fate::At(arrival + self.base_delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fly0_chaos::Scenario;

    const MS: Nanos = 1_000_000;
    const BASE: Nanos = 25 * MS;

    /// A path under `steps` (TOML `[[steps]]` tables), messages as unit ids.
    fn path(steps: &str) -> NetworkPath<u32, u32> {
        let scenario = Scenario::parse(&format!("name = \"t\"\nseed = 3\n{steps}")).unwrap();
        let timeline = Timeline::new(scenario, Protocol::Tcp).unwrap();
        NetworkPath::new(Arc::new(timeline), 11, BASE)
    }

    const CLEAN: &str = "[[steps]]\nduration_ms = 1000\n";

    #[test]
    fn a_clean_step_delivers_after_the_base_delay_whatever_the_size() {
        let mut p = path(CLEAN);
        p.advance(0);
        assert_eq!(p.send_query(0, 1, 88_000), Some((BASE, 1)));
        p.advance(5 * MS);
        assert_eq!(p.send_reply(5 * MS, 2, 300), Some((5 * MS + BASE, 2)));
        // Past the scenario's end the link is clean too.
        p.advance(2_000 * MS);
        assert_eq!(
            p.send_query(2_000 * MS, 3, 10),
            Some((2_000 * MS + BASE, 3))
        );
        let c = p.counters();
        assert_eq!((c.queries_sent, c.replies_sent, c.queries_lost), (2, 1, 0));
    }

    #[test]
    fn latency_applies_to_its_direction_only() {
        let mut p = path(
            "[[steps]]\nduration_ms = 1000\n[[steps.toxics]]\ntype = \"latency\"\n\
             stream = \"upstream\"\nattributes = { latency = 100 }\n",
        );
        p.advance(0);
        assert_eq!(p.send_query(0, 1, 1000), Some((100 * MS + BASE, 1)));
        assert_eq!(p.send_reply(0, 1, 1000), Some((BASE, 1)));
    }

    #[test]
    fn a_thin_uplink_takes_a_frame_s_transmission_time() {
        // 64 KB/s: 88 000 bytes need 1.375 s on the wire.
        let mut p = path(
            "[[steps]]\nduration_ms = 10000\n[[steps.toxics]]\ntype = \"bandwidth\"\n\
             stream = \"upstream\"\nattributes = { rate = 64 }\n",
        );
        p.advance(0);
        let (at, _) = p.send_query(0, 1, 88_000).unwrap();
        let wire = at - BASE;
        assert!((1_370 * MS..=1_380 * MS).contains(&wire), "{wire} ns");
        // A second frame queues behind the first.
        let (at2, _) = p.send_query(0, 2, 88_000).unwrap();
        assert!(at2 - BASE >= 2 * wire - 10 * MS, "{at2} ns");
    }

    #[test]
    fn a_blackhole_holds_both_ways_and_delivers_in_order_when_it_lifts() {
        let mut p = path(&format!(
            "{CLEAN}[[steps]]\nduration_ms = 2000\n\
             [[steps.toxics]]\nname = \"u\"\ntype = \"blackhole\"\nstream = \"upstream\"\n\
             [[steps.toxics]]\nname = \"d\"\ntype = \"blackhole\"\nstream = \"downstream\"\n{CLEAN}"
        ));
        p.advance(1_500 * MS);
        assert_eq!(p.send_query(1_500 * MS, 1, 500), None);
        assert_eq!(p.send_query(1_600 * MS, 2, 500), None);
        assert_eq!(p.send_reply(1_700 * MS, 7, 500), None);
        let during = p.advance(2_999 * MS);
        assert!(during.queries.is_empty() && during.replies.is_empty());
        let after = p.advance(3_000 * MS);
        let arrival = 3_000 * MS + BASE;
        assert_eq!(after.queries, vec![(arrival, 1), (arrival, 2)]);
        assert_eq!(after.replies, vec![(arrival, 7)]);
        let c = p.counters();
        assert_eq!((c.queries_held, c.replies_held, c.queries_lost), (2, 1, 0));
    }

    #[test]
    fn a_dead_downlink_loses_replies_while_queries_arrive() {
        let mut p = path(
            "[[steps]]\nduration_ms = 1000\n[[steps.toxics]]\ntype = \"timeout\"\n\
             stream = \"downstream\"\nattributes = { timeout = 0 }\n",
        );
        p.advance(0);
        assert_eq!(p.send_query(0, 1, 500), Some((BASE, 1)));
        assert_eq!(p.send_reply(10 * MS, 1, 500), None);
        let c = p.counters();
        assert_eq!(
            (c.replies_lost, c.queries_lost, c.connections_closed),
            (1, 0, 0)
        );
    }

    #[test]
    fn a_reset_closes_the_connection_once_loses_what_was_held_and_refuses_until_it_ends() {
        let mut p = path(&format!(
            "[[steps]]\nduration_ms = 1000\n[[steps.toxics]]\ntype = \"blackhole\"\n\
             stream = \"upstream\"\n[[steps]]\nduration_ms = 1000\n\
             [[steps.toxics]]\ntype = \"reset\"\nstream = \"upstream\"\n{CLEAN}"
        ));
        p.advance(0);
        assert_eq!(p.send_query(0, 1, 500), None); // held by the blackhole
        for t in [1_000, 1_004, 1_500] {
            p.advance(t * MS);
        }
        assert_eq!(p.send_query(1_500 * MS, 2, 500), None);
        let back = p.advance(2_000 * MS);
        assert!(
            back.queries.is_empty(),
            "the held query died with its connection"
        );
        assert_eq!(
            p.send_query(2_000 * MS, 3, 500),
            Some((2_000 * MS + BASE, 3))
        );
        let c = p.counters();
        assert_eq!((c.connections_closed, c.queries_lost), (1, 2));
    }

    #[test]
    fn jitter_and_loss_are_drawn_from_the_seed() {
        let steps = "[[steps]]\nduration_ms = 100000\n\
             [[steps.toxics]]\nname = \"j\"\ntype = \"latency\"\nstream = \"upstream\"\n\
             attributes = { latency = 50, jitter = 40 }\n\
             [[steps.toxics]]\nname = \"l\"\ntype = \"loss\"\nstream = \"upstream\"\n\
             attributes = { probability = 0.05 }\n";
        let arrivals = |p: &mut NetworkPath<u32, u32>| -> Vec<Nanos> {
            (0..50)
                .map(|i| {
                    let now = i * 1_000 * MS;
                    p.advance(now);
                    p.send_query(now, 0, 88_000).unwrap().0 - now
                })
                .collect()
        };
        let a = arrivals(&mut path(steps));
        assert_eq!(a, arrivals(&mut path(steps)));
        // Jitter spreads them; retransmissions push some past 10..90 ms.
        let (lo, hi) = (a.iter().min().unwrap(), a.iter().max().unwrap());
        assert!(*lo >= 10 * MS + BASE, "{a:?}");
        assert!(hi - lo > 40 * MS, "{a:?}");
        assert!(
            a.iter().any(|&d| d > 90 * MS + BASE),
            "an 88 KB frame at 5 % loss: {a:?}"
        );
    }
}
