//! The seeded episode generator behind `fly0-sim episodes`.
//!
//! Episodes come in groups of [`GenerateOptions::episodes_per_scene`] per
//! generated scene, the kinds taking turns. Instruction types follow the
//! paper's shares exactly (largest-deficit schedule: after `n` episodes each
//! type has `round(share · n)` within one). Each episode draws from its own
//! stream of the seed (`Rng::stream(seed, index)`): a start pose, referents,
//! relations and words; a draw whose endpoint is not free, not reachable, too
//! close to the start or whose instruction the edge's parser would read
//! differently is dropped and the next draw from the same stream is tried,
//! so the output depends on the seed alone.
//!
//! Referents are identifiable by construction: the only object of its class
//! in the scene, the only car of its colour, or (ambiguous-repeated type) the
//! instance of a repeated class nearest to a landmark that is itself unique.

use fly0_edge::geometry::Componentwise;
use std::collections::BTreeMap;

use fly0_edge::clause::Instruction;
use fly0_edge::mission::MissionConfig;
use fly0_proto::Relation;
use nalgebra::{Vector2, Vector3};
use serde::Serialize;
use thiserror::Error;

use super::phrasing::{self, ClauseWords, LandmarkSide, ViewDirection};
use super::reach::{path_length, sphere_trace, Reach};
use super::truth::{reference_point, top_z, Truth};
use super::view::{bearing, in_view, visible_rays, wrap};
use super::{
    ClauseTruth, Episode, InstructionType, SceneRef, StartPose, Visibility, FORMAT,
    SUCCESS_RADIUS_M,
};
use crate::rng::{hash3, Rng};
use crate::scene::{Class, Scene, SceneKind, SceneObject};
use crate::trace::{Snapshot, Tracer};

/// Episodes drawn in one scene before the next scene is generated.
pub const DEFAULT_EPISODES_PER_SCENE: usize = 10;

/// Draws tried for one episode in one scene before falling back to another.
const ATTEMPTS_PER_SCENE: usize = 300;

/// Other scenes tried for one episode before giving up.
const FALLBACK_SCENES: u64 = 4;

/// Closest a final endpoint may be to the start, horizontally (m): twice the
/// success radius, so that no episode succeeds by staying put.
pub const MIN_GOAL_DISTANCE_M: f64 = 2.0 * SUCCESS_RADIUS_M;

/// Farthest a referent may be from the viewpoint, horizontally (m): inside the
/// depth range with a margin.
pub const MAX_REFERENT_DISTANCE_M: f64 = 30.0;

/// Closest a later clause's endpoint may be to the previous one (m).
pub const MIN_CLAUSE_HOP_M: f64 = 3.0;

/// Largest footprint radius (m) of a referent for `behind`, `around` and
/// `between`: beyond it, the far side or the ring is a detour, not a standoff.
const MAX_COMPACT_RADIUS_M: f64 = 3.5;

/// Clearance a start column keeps from obstacles up to the take-off altitude
/// (m).
const START_CLEARANCE_M: f64 = 1.0;

/// Consecutive 1 m samples of the reference path with the target hidden for
/// [`Visibility::OccludedEnRoute`].
const MIN_HIDDEN_SAMPLES: usize = 3;

/// Path near the endpoint ignored by the occlusion test (m).
const OCCLUSION_END_IGNORED_M: f64 = 4.0;

/// The time budget's fixed part (s): take-off, first grounding, MLLM latency.
pub const BUDGET_BASE_S: f64 = 30.0;

/// The time budget's speed (m/s) along the reference path: a quarter of the
/// planner's v_max.
pub const BUDGET_SPEED_M_S: f64 = 1.0;

/// The time budget per clause after the first (s): re-grounding.
pub const BUDGET_PER_CLAUSE_S: f64 = 10.0;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateOptions {
    /// Number of episodes.
    pub count: usize,
    /// Master seed.
    pub seed: u64,
    /// Scene kinds, used in turn.
    pub kinds: Vec<SceneKind>,
    /// Episodes per generated scene.
    pub episodes_per_scene: usize,
}

impl GenerateOptions {
    /// `count` episodes from `seed` over campus, park and street scenes.
    pub fn new(count: usize, seed: u64) -> Self {
        GenerateOptions {
            count,
            seed,
            kinds: vec![SceneKind::Park, SceneKind::Campus, SceneKind::Street],
            episodes_per_scene: DEFAULT_EPISODES_PER_SCENE,
        }
    }
}

/// Why generation stopped.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GenerateError {
    /// No scene kinds to draw from, or only `custom`.
    #[error("no generated scene kinds given")]
    NoKinds,
    /// `episodes_per_scene` is 0.
    #[error("episodes_per_scene must be at least 1")]
    NoEpisodesPerScene,
    /// No valid episode of this type was found in any scene tried.
    #[error("episode {index}: no valid {instruction_type} episode in {scenes} scenes")]
    Exhausted {
        /// The episode index.
        index: usize,
        /// The type asked for.
        instruction_type: &'static str,
        /// Scenes tried.
        scenes: u64,
    },
}

/// What the generator did, for reports and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct GenerateStats {
    /// Draws tried.
    pub attempts: u64,
    /// Scenes generated.
    pub scenes: u64,
    /// Dropped draws by reason.
    pub rejected: BTreeMap<&'static str, u64>,
}

/// Why a draw was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reject {
    NoStart,
    NoReferent,
    NotInView,
    NoEndpoint,
    TooClose,
    Unreachable,
    NotOccluded,
    Parser,
}

impl Reject {
    fn name(self) -> &'static str {
        match self {
            Reject::NoStart => "no_free_start",
            Reject::NoReferent => "no_referent",
            Reject::NotInView => "not_in_view",
            Reject::NoEndpoint => "no_free_endpoint",
            Reject::TooClose => "too_close",
            Reject::Unreachable => "unreachable",
            Reject::NotOccluded => "not_occluded",
            Reject::Parser => "parser_disagrees",
        }
    }
}

type Draw<T> = std::result::Result<T, Reject>;

/// An object that can be named so that only it fits.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Nameable {
    index: usize,
    /// A colour word is needed (a car among cars).
    colour: bool,
}

/// One scene and everything derived from it.
struct SceneCtx {
    kind: SceneKind,
    seed: u64,
    scene: Scene,
    truth: Truth,
    tracer: Tracer,
    nameable: Vec<Nameable>,
    counts: BTreeMap<Class, usize>,
    takeoff_m: f64,
}

fn referent_class(class: Class) -> bool {
    !matches!(class, Class::Fence | Class::Road)
}

impl SceneCtx {
    fn new(kind: SceneKind, seed: u64) -> Option<Self> {
        let scene = crate::scene::generate::generate(kind, seed).ok()?;
        let mut counts: BTreeMap<Class, usize> = BTreeMap::new();
        for o in &scene.objects {
            *counts.entry(o.class).or_default() += 1;
        }
        let car_colours: Vec<Option<usize>> = scene
            .objects
            .iter()
            .filter(|o| o.class == Class::Car)
            .map(|o| phrasing::colour_index(o.color))
            .collect();
        let mut nameable = Vec::new();
        for (index, o) in scene.objects.iter().enumerate() {
            if o.is_dynamic() || !referent_class(o.class) {
                continue;
            }
            if counts.get(&o.class) == Some(&1) {
                nameable.push(Nameable {
                    index,
                    colour: false,
                });
            } else if o.class == Class::Car {
                let c = phrasing::colour_index(o.color);
                if c.is_some() && car_colours.iter().filter(|x| **x == c).count() == 1 {
                    nameable.push(Nameable {
                        index,
                        colour: true,
                    });
                }
            }
        }
        Some(SceneCtx {
            kind,
            seed,
            truth: Truth::new(&scene),
            tracer: Tracer::new(&scene),
            scene,
            nameable,
            counts,
            takeoff_m: MissionConfig::default().takeoff_altitude_m,
        })
    }

    fn object(&self, index: usize) -> Option<&SceneObject> {
        self.scene.objects.get(index)
    }

    fn centre(&self, index: usize) -> Vector3<f64> {
        self.object(index)
            .map_or(Vector3::zeros(), |o| reference_point(o, self.truth.band()))
    }

    fn snapshot(&self) -> Snapshot<'_> {
        self.tracer.at(0.0)
    }
}

fn horizontal(a: Vector3<f64>, b: Vector3<f64>) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

fn footprint_radius(o: &SceneObject) -> f64 {
    o.footprint_radius()
}

/// Whether `relation` is worth asking about `o` (see [`super::truth`] for
/// what each means).
fn applicable(ctx: &SceneCtx, relation: Relation, o: &SceneObject) -> bool {
    let region = o.class.is_ground_cover();
    let compact = footprint_radius(o) <= MAX_COMPACT_RADIUS_M;
    match relation {
        Relation::Inside => o.class == Class::Gate || o.class == Class::Grass,
        _ if region => false,
        Relation::None | Relation::Front | Relation::Near | Relation::Left | Relation::Right => {
            true
        }
        Relation::Behind | Relation::Around | Relation::Between => compact,
        Relation::Above => top_z(o) + ctx.truth.goal_config().above_m <= ctx.truth.band().1,
        Relation::Below => matches!(o.class, Class::Tree | Class::Gate),
    }
}

/// Draws one of `items` (or `None` when empty).
fn draw<T: Copy>(rng: &mut Rng, items: &[T]) -> Option<T> {
    rng.pick(items).copied()
}

fn random_relation(rng: &mut Rng, choices: &[Relation]) -> Relation {
    draw(rng, choices).unwrap_or(Relation::None)
}

/// One clause before it is worded.
#[derive(Debug, Clone)]
struct ClauseDraft {
    truth: ClauseTruth,
    words: ClauseWords,
    /// The head noun phrase the parser must find (`between`: both).
    heads: Vec<String>,
}

/// An episode before its path, words and checks.
#[derive(Debug, Clone)]
struct Draft {
    yaw_rad: f64,
    visibility: Visibility,
    clauses: Vec<ClauseDraft>,
}

fn head_of(np: &str) -> String {
    np.strip_prefix("the ").unwrap_or(np).to_owned()
}

fn to_array(p: Vector3<f64>) -> [f64; 3] {
    p.to_array()
}

/// `v` rounded to `1/per_unit` (per_unit = 100: centimetres). Dividing the
/// rounded integer (rather than multiplying by the step) gives the double
/// nearest the decimal, so files show "17.49", not "17.490000000000002".
fn round_to(v: f64, per_unit: f64) -> f64 {
    (v * per_unit).round() / per_unit
}

fn round_point(p: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        round_to(p.x, 100.0),
        round_to(p.y, 100.0),
        round_to(p.z, 100.0),
    )
}

struct Generator<'c> {
    ctx: &'c SceneCtx,
    snapshot: Snapshot<'c>,
}

impl<'c> Generator<'c> {
    fn new(ctx: &'c SceneCtx) -> Self {
        Generator {
            ctx,
            snapshot: ctx.snapshot(),
        }
    }

    fn sample_start(&self, rng: &mut Rng) -> Draw<Vector3<f64>> {
        let [ex, ey] = self.ctx.scene.extent_m;
        let inset = 8.0;
        for _ in 0..50 {
            let x = round_to(rng.range(-0.5 * ex + inset, 0.5 * ex - inset), 100.0);
            let y = round_to(rng.range(-0.5 * ey + inset, 0.5 * ey - inset), 100.0);
            let ground = Vector3::new(x, y, 0.0);
            let top = ground + Vector3::z() * self.ctx.takeoff_m;
            // The climb starts a little above the ground: the ball would
            // otherwise touch ground cover on the way up.
            if sphere_trace(
                self.ctx.truth.world(),
                ground + Vector3::z() * 0.3,
                top,
                START_CLEARANCE_M,
            ) {
                return Ok(ground);
            }
        }
        Err(Reject::NoStart)
    }

    /// Objects of `pool` seen from `from` (at least two rays) within range.
    fn visible_from(&self, from: Vector3<f64>, pool: &[usize], min_distance_m: f64) -> Vec<usize> {
        pool.iter()
            .copied()
            .filter(|&i| {
                let Some(o) = self.ctx.object(i) else {
                    return false;
                };
                let d = horizontal(from, self.ctx.centre(i));
                d >= min_distance_m
                    && d <= MAX_REFERENT_DISTANCE_M
                    && visible_rays(&self.snapshot, from, i, o) >= 2
            })
            .collect()
    }

    fn nameable_for(&self, relation: Relation) -> Vec<usize> {
        self.ctx
            .nameable
            .iter()
            .filter(|n| {
                self.ctx
                    .object(n.index)
                    .is_some_and(|o| applicable(self.ctx, relation, o))
            })
            .map(|n| n.index)
            .collect()
    }

    fn needs_colour(&self, index: usize) -> bool {
        self.ctx
            .nameable
            .iter()
            .any(|n| n.index == index && n.colour)
    }

    fn np(&self, rng: &mut Rng, index: usize) -> String {
        let Some(o) = self.ctx.object(index) else {
            return String::new();
        };
        let colour = self.needs_colour(index)
            || (o.class == Class::Car
                && phrasing::colour_index(o.color).is_some()
                && rng.chance(0.5));
        phrasing::noun_phrase(rng, o, colour)
    }

    /// A clause about `referent` (and `second`) given from `viewpoint` with
    /// the frame heading `frame_yaw`.
    #[allow(clippy::too_many_arguments)]
    fn clause(
        &self,
        rng: &mut Rng,
        relation: Relation,
        referent: usize,
        second: Option<usize>,
        viewpoint: Vector3<f64>,
        frame_yaw: f64,
        np: String,
        head: String,
    ) -> Draw<ClauseDraft> {
        // The file stores the heading to 0.1°; truth uses exactly that value
        // so that anyone can recompute it from the file.
        let frame_yaw = round_to(wrap(frame_yaw).to_degrees(), 10.0).to_radians();
        let endpoint = self
            .ctx
            .truth
            .endpoint(
                &self.ctx.scene,
                relation,
                referent,
                second,
                viewpoint,
                frame_yaw,
            )
            .map_err(|_| Reject::NoEndpoint)?;
        let endpoint = round_point(endpoint);
        if !self.ctx.truth.is_free(endpoint) {
            return Err(Reject::NoEndpoint);
        }
        let second_np = second.map(|s| self.np(rng, s));
        let mut heads = vec![head];
        if let Some(s) = &second_np {
            heads.push(head_of(s));
        }
        let region = self
            .ctx
            .object(referent)
            .is_some_and(|o| o.class.is_ground_cover());
        Ok(ClauseDraft {
            truth: ClauseTruth {
                text: String::new(),
                relation,
                referent,
                second_referent: second,
                landmark: None,
                endpoint_m: to_array(endpoint),
                viewpoint_m: Some(to_array(round_point(viewpoint))),
                frame_yaw_deg: Some(round_to(frame_yaw.to_degrees(), 10.0)),
            },
            words: ClauseWords {
                relation,
                np,
                second_np,
                direction: None,
                landmark: None,
                region,
            },
            heads,
        })
    }

    /// A heading that puts `target` in view, off-axis by up to `jitter_deg`.
    fn facing(
        &self,
        rng: &mut Rng,
        v0: Vector3<f64>,
        target: Vector3<f64>,
        jitter_deg: f64,
    ) -> Draw<f64> {
        let yaw = round_to(
            (bearing(v0, target) + rng.range(-jitter_deg, jitter_deg).to_radians()).to_degrees(),
            10.0,
        )
        .to_radians();
        if in_view(v0, yaw, target) {
            Ok(yaw)
        } else {
            Err(Reject::NotInView)
        }
    }

    fn single(
        &self,
        rng: &mut Rng,
        v0: Vector3<f64>,
        relations: &[Relation],
        visibility: Visibility,
    ) -> Draw<Draft> {
        let relation = random_relation(rng, relations);
        let pool = self.visible_from(v0, &self.nameable_for(relation), 0.0);
        let referent = draw(rng, &pool).ok_or(Reject::NoReferent)?;
        let centre = self.ctx.centre(referent);
        let yaw = match visibility {
            Visibility::OutsideViewAtStart => {
                let off = std::f64::consts::PI + rng.range(-60.0, 60.0).to_radians();
                round_to(wrap(bearing(v0, centre) + off).to_degrees(), 10.0).to_radians()
            }
            _ => self.facing(rng, v0, centre, 12.0)?,
        };
        let np = self.np(rng, referent);
        let head = head_of(&np);
        let clause = self.clause(rng, relation, referent, None, v0, yaw, np, head)?;
        Ok(Draft {
            yaw_rad: yaw,
            visibility,
            clauses: vec![clause],
        })
    }

    fn object_direction(&self, rng: &mut Rng, v0: Vector3<f64>) -> Draw<Draft> {
        let pool = self.visible_from(v0, &self.nameable_for(Relation::None), 0.0);
        let referent = draw(rng, &pool).ok_or(Reject::NoReferent)?;
        let direction = draw(
            rng,
            &[
                ViewDirection::Left,
                ViewDirection::Right,
                ViewDirection::Ahead,
            ],
        )
        .unwrap_or(ViewDirection::Ahead);
        // ENU yaw is counter-clockwise: a target on the left has a bearing
        // larger than the heading.
        let off_deg = match direction {
            ViewDirection::Left => rng.range(14.0, 24.0),
            ViewDirection::Right => -rng.range(14.0, 24.0),
            ViewDirection::Ahead => rng.range(-3.0, 3.0),
        };
        let centre = self.ctx.centre(referent);
        let yaw = round_to(
            (bearing(v0, centre) - off_deg.to_radians()).to_degrees(),
            10.0,
        )
        .to_radians();
        if !in_view(v0, yaw, centre) {
            return Err(Reject::NotInView);
        }
        let np = self.np(rng, referent);
        let head = head_of(&np);
        let mut clause = self.clause(rng, Relation::None, referent, None, v0, yaw, np, head)?;
        clause.words.direction = Some(direction);
        Ok(Draft {
            yaw_rad: yaw,
            visibility: Visibility::Visible,
            clauses: vec![clause],
        })
    }

    fn between(&self, rng: &mut Rng, v0: Vector3<f64>) -> Draw<Draft> {
        let pool = self.visible_from(v0, &self.nameable_for(Relation::Between), 0.0);
        let first = draw(rng, &pool).ok_or(Reject::NoReferent)?;
        let c1 = self.ctx.centre(first);
        let partners: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&j| {
                let d = horizontal(c1, self.ctx.centre(j));
                j != first && (5.0..=25.0).contains(&d)
            })
            .collect();
        let second = draw(rng, &partners).ok_or(Reject::NoReferent)?;
        let c2 = self.ctx.centre(second);
        let (b1, b2) = (bearing(v0, c1), bearing(v0, c2));
        let mid = b1 + 0.5 * wrap(b2 - b1);
        let yaw = round_to(mid.to_degrees(), 10.0).to_radians();
        if !(in_view(v0, yaw, c1) && in_view(v0, yaw, c2)) {
            return Err(Reject::NotInView);
        }
        let np = self.np(rng, first);
        let head = head_of(&np);
        let clause = self.clause(
            rng,
            Relation::Between,
            first,
            Some(second),
            v0,
            yaw,
            np,
            head,
        )?;
        Ok(Draft {
            yaw_rad: yaw,
            visibility: Visibility::Visible,
            clauses: vec![clause],
        })
    }

    fn object_relation(&self, rng: &mut Rng, v0: Vector3<f64>, relation: Relation) -> Draw<Draft> {
        if relation == Relation::Between {
            self.between(rng, v0)
        } else {
            self.single(rng, v0, &[relation], Visibility::Visible)
        }
    }

    fn multi_step(&self, rng: &mut Rng, v0: Vector3<f64>) -> Draw<Draft> {
        const STEP_RELATIONS: [Relation; 10] = [
            Relation::None,
            Relation::None,
            Relation::Front,
            Relation::Behind,
            Relation::Left,
            Relation::Right,
            Relation::Above,
            Relation::Near,
            Relation::Around,
            Relation::Inside,
        ];
        let n = if rng.chance(0.3) { 3 } else { 2 };
        let mut draft = self.single(rng, v0, &STEP_RELATIONS, Visibility::Visible)?;
        while draft.clauses.len() < n {
            let Some(previous) = draft.clauses.last() else {
                return Err(Reject::NoReferent);
            };
            let viewpoint = Vector3::from(previous.truth.endpoint_m);
            let same = rng.chance(0.25);
            let (referent, relation, np, head) = if same {
                let referent = previous.truth.referent;
                let o = self.ctx.object(referent).ok_or(Reject::NoReferent)?;
                let choices: Vec<Relation> = STEP_RELATIONS
                    .iter()
                    .copied()
                    .filter(|r| {
                        *r != Relation::None
                            && *r != previous.truth.relation
                            && applicable(self.ctx, *r, o)
                    })
                    .collect();
                let relation = draw(rng, &choices).ok_or(Reject::NoReferent)?;
                let head = previous.heads.first().cloned().unwrap_or_default();
                (referent, relation, "it".to_owned(), head)
            } else {
                let relation = random_relation(rng, &STEP_RELATIONS);
                let used: Vec<usize> = draft.clauses.iter().map(|c| c.truth.referent).collect();
                let pool: Vec<usize> = self
                    .nameable_for(relation)
                    .into_iter()
                    .filter(|i| !used.contains(i))
                    .collect();
                let pool = self.visible_from(viewpoint, &pool, 6.0);
                let referent = draw(rng, &pool).ok_or(Reject::NoReferent)?;
                let np = self.np(rng, referent);
                let head = head_of(&np);
                (referent, relation, np, head)
            };
            // Later clauses are grounded after turning to the referent.
            let frame_yaw = bearing(viewpoint, self.ctx.centre(referent));
            let clause = self.clause(
                rng, relation, referent, None, viewpoint, frame_yaw, np, head,
            )?;
            if horizontal(Vector3::from(clause.truth.endpoint_m), viewpoint) < MIN_CLAUSE_HOP_M {
                return Err(Reject::TooClose);
            }
            draft.clauses.push(clause);
        }
        Ok(draft)
    }

    fn ambiguous(&self, rng: &mut Rng, v0: Vector3<f64>) -> Draw<Draft> {
        let snapshot = &self.snapshot;
        // Repeated static classes that are worth naming.
        let repeated: Vec<usize> = self
            .ctx
            .scene
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| {
                !o.is_dynamic()
                    && referent_class(o.class)
                    && !o.class.is_ground_cover()
                    && !matches!(o.class, Class::Pedestrian | Class::Bicycle)
                    && self.ctx.counts.get(&o.class).copied().unwrap_or(0) >= 2
            })
            .map(|(i, _)| i)
            .collect();
        let pool = self.visible_from(v0, &repeated, 0.0);
        let target = draw(rng, &pool).ok_or(Reject::NoReferent)?;
        let o = self.ctx.object(target).ok_or(Reject::NoReferent)?;
        let centre = self.ctx.centre(target);
        // Another instance of the class must be visible: that is the
        // ambiguity.
        let twins: Vec<usize> = self
            .ctx
            .scene
            .objects
            .iter()
            .enumerate()
            .filter(|(i, p)| *i != target && p.class == o.class)
            .map(|(i, _)| i)
            .collect();
        let yaw_guess = bearing(v0, centre);
        let twin_in_view = twins.iter().any(|&i| {
            self.ctx.object(i).is_some_and(|p| {
                in_view(v0, yaw_guess, self.ctx.centre(i)) && visible_rays(snapshot, v0, i, p) >= 1
            })
        });
        if !twin_in_view {
            return Err(Reject::NoReferent);
        }
        let use_colour = self.needs_colour(target) && rng.chance(0.5);
        let mut landmark = None;
        if !use_colour {
            landmark = Some(self.landmark_for(rng, v0, target, &twins)?);
        }
        let yaw = match landmark {
            Some((l, _)) => {
                let (b1, b2) = (bearing(v0, centre), bearing(v0, self.ctx.centre(l)));
                let yaw = round_to((b1 + 0.5 * wrap(b2 - b1)).to_degrees(), 10.0).to_radians();
                if !(in_view(v0, yaw, centre) && in_view(v0, yaw, self.ctx.centre(l))) {
                    return Err(Reject::NotInView);
                }
                yaw
            }
            None => self.facing(rng, v0, centre, 10.0)?,
        };
        let relation = if rng.chance(0.5) {
            Relation::None
        } else {
            let choices: Vec<Relation> = [
                Relation::Front,
                Relation::Near,
                Relation::Left,
                Relation::Right,
                Relation::Above,
                Relation::Behind,
                Relation::Around,
            ]
            .into_iter()
            .filter(|r| applicable(self.ctx, *r, o))
            .collect();
            random_relation(rng, &choices)
        };
        let np = if use_colour {
            phrasing::noun_phrase(rng, o, true)
        } else {
            phrasing::noun_phrase(rng, o, false)
        };
        let head = head_of(&np);
        let mut clause = self.clause(rng, relation, target, None, v0, yaw, np, head)?;
        if let Some((l, side)) = landmark {
            let lnp = self.np(rng, l);
            clause.words.landmark = Some((side, lnp));
            clause.truth.landmark = Some(l);
        }
        Ok(Draft {
            yaw_rad: yaw,
            visibility: Visibility::Visible,
            clauses: vec![clause],
        })
    }

    /// A unique landmark near `target` that makes it the nearest of its
    /// class, and the side of the landmark it is on as seen from `v0`.
    fn landmark_for(
        &self,
        rng: &mut Rng,
        v0: Vector3<f64>,
        target: usize,
        twins: &[usize],
    ) -> Draw<(usize, LandmarkSide)> {
        let t = self.ctx.centre(target);
        let class = self.ctx.object(target).map(|o| o.class);
        let candidates: Vec<usize> = self
            .ctx
            .nameable
            .iter()
            .map(|n| n.index)
            .filter(|&l| {
                let Some(lo) = self.ctx.object(l) else {
                    return false;
                };
                if Some(lo.class) == class || lo.class.is_ground_cover() {
                    return false;
                }
                let lc = self.ctx.centre(l);
                let d = horizontal(lc, t);
                // The target must be the landmark's nearest instance by a
                // clear margin, or "the tree by the fountain" is ambiguous.
                let nearest_twin = twins
                    .iter()
                    .map(|&i| horizontal(lc, self.ctx.centre(i)))
                    .fold(f64::INFINITY, f64::min);
                d <= 12.0 && nearest_twin >= d + 2.0 && visible_rays(&self.snapshot, v0, l, lo) >= 2
            })
            .collect();
        let l = draw(rng, &candidates).ok_or(Reject::NoReferent)?;
        let lc = self.ctx.centre(l);
        let forward = Vector2::new(lc.x - v0.x, lc.y - v0.y)
            .try_normalize(0.0)
            .unwrap_or_default();
        let left = Vector2::new(-forward.y, forward.x);
        let rel = Vector2::new(t.x - lc.x, t.y - lc.y);
        let (lat, dep) = (rel.dot(&left), rel.dot(&forward));
        let side = if lat.abs() >= 1.5 * dep.abs() {
            if lat > 0.0 {
                LandmarkSide::Left
            } else {
                LandmarkSide::Right
            }
        } else if dep.abs() >= 1.5 * lat.abs() {
            if dep > 0.0 {
                LandmarkSide::Behind
            } else {
                LandmarkSide::InFront
            }
        } else {
            LandmarkSide::Next
        };
        Ok((l, side))
    }

    fn invisible(&self, rng: &mut Rng, v0: Vector3<f64>, visibility: Visibility) -> Draw<Draft> {
        if visibility == Visibility::OutsideViewAtStart {
            self.single(
                rng,
                v0,
                &[
                    Relation::None,
                    Relation::Front,
                    Relation::Near,
                    Relation::Behind,
                    Relation::Above,
                    Relation::Around,
                ],
                Visibility::OutsideViewAtStart,
            )
        } else {
            self.single(
                rng,
                v0,
                &[
                    Relation::None,
                    Relation::None,
                    Relation::Front,
                    Relation::Near,
                    Relation::Behind,
                    Relation::Above,
                    Relation::Around,
                    Relation::Left,
                    Relation::Right,
                ],
                Visibility::OccludedEnRoute,
            )
        }
    }

    /// Whether the target is hidden along `path` for at least
    /// [`MIN_HIDDEN_SAMPLES`] consecutive metres, the last metres excepted.
    fn hidden_en_route(&self, path: &[Vector3<f64>], referent: usize) -> bool {
        let Some(o) = self.ctx.object(referent) else {
            return false;
        };
        let total = path_length(path);
        let mut run = 0;
        let mut s = 0.0;
        while s <= total - OCCLUSION_END_IGNORED_M {
            let p = point_along(path, s);
            if visible_rays(&self.snapshot, p, referent, o) == 0 {
                run += 1;
                if run >= MIN_HIDDEN_SAMPLES {
                    return true;
                }
            } else {
                run = 0;
            }
            s += 1.0;
        }
        false
    }
}

/// The point at arc length `s` of a polyline.
fn point_along(path: &[Vector3<f64>], s: f64) -> Vector3<f64> {
    let mut left = s.max(0.0);
    for w in path.windows(2) {
        let len = (w[1] - w[0]).norm();
        if left <= len && len > 0.0 {
            return w[0] + (w[1] - w[0]) * (left / len);
        }
        left -= len;
    }
    path.last().copied().unwrap_or(Vector3::zeros())
}

/// Checks the parser reads what the ground truth says: as many clauses, each
/// a goto with the same relation and head phrase(s). Returns the clause
/// texts.
fn parsed_texts(instruction: &str, clauses: &[ClauseDraft]) -> Option<Vec<String>> {
    let parsed = Instruction::parse(instruction).ok()?;
    if parsed.len() != clauses.len() {
        return None;
    }
    let mut texts = Vec::new();
    for (c, want) in parsed.clauses().iter().zip(clauses) {
        let target = c.target()?;
        if target.relation != want.truth.relation {
            return None;
        }
        let heads_agree = match &target.between {
            Some([a, b]) => want.heads.len() == 2 && *a == want.heads[0] && *b == want.heads[1],
            None => want.heads.len() == 1 && target.head == want.heads[0],
        };
        if !heads_agree {
            return None;
        }
        texts.push(c.text.clone());
    }
    Some(texts)
}

/// Rounds a budget up to whole 10 s.
fn budget_s(reference_m: f64, clauses: usize) -> f64 {
    let raw = BUDGET_BASE_S
        + reference_m / BUDGET_SPEED_M_S
        + BUDGET_PER_CLAUSE_S * clauses.saturating_sub(1) as f64;
    (raw / 10.0).ceil() * 10.0
}

/// The relations of object + relation episodes, in turn, so that every
/// relation is covered however rare its referents are.
pub const RELATION_CYCLE: [Relation; 10] = [
    Relation::Front,
    Relation::Left,
    Relation::Above,
    Relation::Near,
    Relation::Behind,
    Relation::Right,
    Relation::Between,
    Relation::Around,
    Relation::Inside,
    Relation::Below,
];

/// What one episode must be.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Spec {
    ty: InstructionType,
    /// For object + relation: the relation.
    relation: Relation,
    /// For temporarily invisible: the variant.
    visibility: Visibility,
}

fn attempt(
    ctx: &SceneCtx,
    reach: &mut Reach<'_>,
    spec: Spec,
    rng: &mut Rng,
    id: &str,
) -> Draw<Episode> {
    let ty = spec.ty;
    let g = Generator::new(ctx);
    let start = g.sample_start(rng)?;
    let v0 = start + Vector3::z() * ctx.takeoff_m;
    let mut draft = match ty {
        InstructionType::ObjectOnly => g.single(rng, v0, &[Relation::None], Visibility::Visible)?,
        InstructionType::ObjectDirection => g.object_direction(rng, v0)?,
        InstructionType::ObjectRelation => g.object_relation(rng, v0, spec.relation)?,
        InstructionType::MultiStep => g.multi_step(rng, v0)?,
        InstructionType::AmbiguousRepeated => g.ambiguous(rng, v0)?,
        InstructionType::TemporarilyInvisible => g.invisible(rng, v0, spec.visibility)?,
    };
    let goal = draft
        .clauses
        .last()
        .map(|c| Vector3::from(c.truth.endpoint_m))
        .ok_or(Reject::NoReferent)?;
    if horizontal(goal, start) < MIN_GOAL_DISTANCE_M {
        return Err(Reject::TooClose);
    }
    // Reference path: the climb, then each leg.
    let mut reference_m = ctx.takeoff_m;
    let mut from = v0;
    let mut first_leg = Vec::new();
    for (i, c) in draft.clauses.iter().enumerate() {
        let to = Vector3::from(c.truth.endpoint_m);
        let path = reach.shortest_path(from, to).ok_or(Reject::Unreachable)?;
        reference_m += path_length(&path);
        if i == 0 {
            first_leg = path;
        }
        from = to;
    }
    if draft.visibility == Visibility::OccludedEnRoute {
        let referent = draft.clauses.first().map_or(0, |c| c.truth.referent);
        if !g.hidden_en_route(&first_leg, referent) {
            return Err(Reject::NotOccluded);
        }
    }
    let words: Vec<String> = draft
        .clauses
        .iter()
        .map(|c| phrasing::clause(rng, &c.words))
        .collect();
    let instruction = phrasing::instruction(rng, &words);
    let texts = parsed_texts(&instruction, &draft.clauses).ok_or(Reject::Parser)?;
    for (c, text) in draft.clauses.iter_mut().zip(texts) {
        c.truth.text = text;
    }
    let clauses: Vec<ClauseTruth> = draft.clauses.into_iter().map(|c| c.truth).collect();
    let reference_m = round_to(reference_m, 100.0);
    Ok(Episode {
        format: FORMAT,
        id: id.to_owned(),
        scene: SceneRef::generated(ctx.kind, ctx.seed),
        start: StartPose {
            position_m: to_array(start),
            yaw_deg: round_to(wrap(draft.yaw_rad).to_degrees(), 10.0),
        },
        instruction,
        instruction_type: ty,
        visibility: draft.visibility,
        relations: clauses.iter().map(|c| c.relation).collect(),
        time_budget_s: budget_s(reference_m, clauses.len()),
        clauses,
        success_radius_m: SUCCESS_RADIUS_M,
        reference_path_m: reference_m,
    })
}

/// The type of each of `count` episodes: the paper's shares, spread evenly.
pub fn type_schedule(count: usize) -> Vec<InstructionType> {
    let mut counts = [0usize; 6];
    let mut out = Vec::with_capacity(count);
    for n in 1..=count {
        let (best, _) = InstructionType::ALL
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let want = f64::from(t.paper_share_percent()) / 100.0 * n as f64;
                (i, want - counts[i] as f64)
            })
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, x| if x.1 > acc.1 { x } else { acc },
            );
        counts[best] += 1;
        out.push(InstructionType::ALL[best]);
    }
    out
}

/// Up to [`ATTEMPTS_PER_SCENE`] draws of one episode in one scene.
fn draw_in(
    ctx: &SceneCtx,
    reach: &mut Reach<'_>,
    spec: Spec,
    rng: &mut Rng,
    id: &str,
    stats: &mut GenerateStats,
) -> Option<Episode> {
    for _ in 0..ATTEMPTS_PER_SCENE {
        stats.attempts += 1;
        match attempt(ctx, reach, spec, rng, id) {
            Ok(e) => return Some(e),
            Err(r) => *stats.rejected.entry(r.name()).or_default() += 1,
        }
    }
    None
}

/// Generates `options.count` episodes.
pub fn generate(options: &GenerateOptions) -> Result<(Vec<Episode>, GenerateStats), GenerateError> {
    let kinds: Vec<SceneKind> = options
        .kinds
        .iter()
        .copied()
        .filter(|k| *k != SceneKind::Custom)
        .collect();
    if kinds.is_empty() {
        return Err(GenerateError::NoKinds);
    }
    if options.episodes_per_scene == 0 {
        return Err(GenerateError::NoEpisodesPerScene);
    }
    // Variants are assigned in turn, not drawn per attempt: a draw that
    // fails is retried with the same variant, so hard ones keep their share.
    let mut relation_turn = 0;
    let mut hidden_turn = 0;
    let specs: Vec<Spec> = type_schedule(options.count)
        .into_iter()
        .map(|ty| {
            let mut relation = Relation::None;
            let mut visibility = Visibility::Visible;
            if ty == InstructionType::ObjectRelation {
                relation = RELATION_CYCLE[relation_turn % RELATION_CYCLE.len()];
                relation_turn += 1;
            }
            if ty == InstructionType::TemporarilyInvisible {
                // Two of three hidden en route, one facing away.
                visibility = if hidden_turn % 3 == 2 {
                    Visibility::OutsideViewAtStart
                } else {
                    Visibility::OccludedEnRoute
                };
                hidden_turn += 1;
            }
            Spec {
                ty,
                relation,
                visibility,
            }
        })
        .collect();
    let mut stats = GenerateStats::default();
    let mut episodes = Vec::with_capacity(options.count);
    for (group, chunk) in specs.chunks(options.episodes_per_scene).enumerate() {
        let kind = kinds[group % kinds.len()];
        let scene_seed = hash3(options.seed, group as u64, 0x5CE, 0) % 100_000;
        let ctx = SceneCtx::new(kind, scene_seed).ok_or(GenerateError::NoKinds)?;
        stats.scenes += 1;
        let mut reach = Reach::new(ctx.truth.world(), ctx.scene.extent_m, ctx.truth.band());
        for (k, spec) in chunk.iter().enumerate() {
            let index = group * options.episodes_per_scene + k;
            let id = format!("ep-{}-{index:04}", options.seed);
            let mut rng = Rng::stream(options.seed, index as u64);
            let mut found = draw_in(&ctx, &mut reach, *spec, &mut rng, &id, &mut stats);
            // A scene without, say, a visible gate cannot give `inside`:
            // other scenes are tried, still from this episode's stream.
            let mut fallback = 0;
            while found.is_none() && fallback < FALLBACK_SCENES {
                fallback += 1;
                let kind = kinds[(group + fallback as usize) % kinds.len()];
                let seed =
                    hash3(options.seed, group as u64, 0xFA11 + fallback, index as u64) % 100_000;
                let Some(other) = SceneCtx::new(kind, seed) else {
                    continue;
                };
                stats.scenes += 1;
                let mut other_reach = Reach::new(
                    other.truth.world(),
                    other.scene.extent_m,
                    other.truth.band(),
                );
                found = draw_in(&other, &mut other_reach, *spec, &mut rng, &id, &mut stats);
            }
            episodes.push(found.ok_or(GenerateError::Exhausted {
                index,
                instruction_type: spec.ty.name(),
                scenes: 1 + FALLBACK_SCENES,
            })?);
        }
    }
    Ok((episodes, stats))
}
