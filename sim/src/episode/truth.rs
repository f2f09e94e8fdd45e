//! Ground-truth endpoints by the paper's rule (*Real-World Benchmark
//! Protocol*, *Ground truth*): object-only targets are a reachable
//! free-space endpoint near the referent; relation targets apply the
//! relation-offset table's standoff in the frame of the viewpoint the clause
//! is given from, and the result is projected to free space in the *true*
//! scene.
//!
//! The standoffs, the relation frame (`e_vis`, `e_l`, frozen heading), the
//! ring of `around` and the projection lattice are the edge's own
//! (`fly0_edge::goal`, `fly0_edge::projection`), so truth and system share
//! one definition of each relation. Where the edge offsets from its lifted
//! point (the visible surface), the annotator's rule here offsets from the
//! object's surface on the side the relation names:
//!
//! | relation | point the standoff starts from | standoff |
//! |---|---|---|
//! | none | visible side of the footprint | 0, then projection |
//! | front, near, around | visible side (towards the viewpoint) | `+front_m`/`+near_m` `e_vis`, ring of `around_radius_m` |
//! | behind | far side | `−behind_m e_vis` |
//! | left / right | left / right side in the frozen heading frame | `±side_m e_l` |
//! | above | top centre | `+above_m e_z` |
//! | below | underside of the crown (tree) or beam (gate) | `−below_m e_z` |
//! | inside | gate opening centre, or a lawn's centre at the band floor | 0 |
//! | between | midpoint of the two referents' centres | 0 |
//!
//! Side points use the footprint (a disc of half the smaller size for round
//! classes, the turned box otherwise) at the object's mid-height, clamped to
//! the altitude band. Moving objects are left out of every free-space check:
//! they are somewhere else a moment later.

use fly0_edge::geometry::FloatComponentwise;
use fly0_edge::goal::{raw_target, GoalConfig, RawTarget, RelationFrame};
use fly0_edge::projection::{FreeSpace, Projector};
use fly0_proto::Relation;
use nalgebra::{Rotation2, Vector2, Vector3};
use thiserror::Error;

use super::{ENDPOINT_MARGIN_M, VEHICLE_RADIUS_M};
use crate::collision::CollisionWorld;
use crate::scene::{Class, Scene, SceneObject};

/// Lowest endpoint and flight altitude (m): the generator's floor, above
/// the edge's 0.8 m band floor so that a hovering vehicle clears low
/// obstacles (benches, bins, fences).
pub const BAND_MIN_M: f64 = 1.0;

/// How far free-space projection may move a raw relation target (m) before
/// the relation is considered not satisfiable there (the endpoint would no
/// longer mean what the instruction says).
pub const MAX_PROJECTION_SHIFT_M: f64 = 1.5;

/// Why a clause has no ground-truth endpoint.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TruthError {
    /// The referent index is not in the scene.
    #[error("object {0} is not in the scene")]
    NoSuchObject(usize),
    /// The relation does not apply to this class (e.g. `below` a bench).
    #[error("relation {relation} does not apply to a {class}")]
    NotApplicable {
        /// The relation.
        relation: Relation,
        /// The referent's class name.
        class: &'static str,
    },
    /// The raw target leaves the altitude band.
    #[error("raw target at {z_m:.2} m is outside the altitude band")]
    OutOfBand {
        /// Its altitude.
        z_m: f64,
    },
    /// The edge's relation rule rejects the target.
    #[error("relation rule: {0}")]
    Rule(String),
    /// No free point near the raw target.
    #[error("no free endpoint within {MAX_PROJECTION_SHIFT_M} m of the raw target")]
    NoFreeEndpoint,
}

/// The altitude band of endpoints and flights: [`BAND_MIN_M`] to the edge's
/// accepted maximum.
pub fn band(goal: &GoalConfig) -> (f64, f64) {
    (BAND_MIN_M.max(goal.min_altitude_m), goal.max_altitude_m)
}

/// The scene without moving objects, for free-space checks.
pub fn static_scene(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.objects.retain(|o| !o.is_dynamic());
    s
}

/// Free space for endpoints: in the band, and the vehicle ball keeps
/// [`ENDPOINT_MARGIN_M`] from every static obstacle.
pub struct EndpointSpace<'a> {
    world: &'a CollisionWorld,
    band: (f64, f64),
}

impl FreeSpace for EndpointSpace<'_> {
    fn is_navigable(&self, p_world: Vector3<f64>) -> bool {
        endpoint_free(self.world, self.band, p_world)
    }

    /// The truth knows the whole scene.
    fn is_observed(&self, _: Vector3<f64>) -> bool {
        true
    }
}

/// Whether `p` may be an endpoint (see [`EndpointSpace`]).
pub fn endpoint_free(world: &CollisionWorld, band: (f64, f64), p: Vector3<f64>) -> bool {
    p.is_finite()
        && p.z >= band.0 - 1e-9
        && p.z <= band.1 + 1e-9
        && world.clearance(p, VEHICLE_RADIUS_M, 0.0).obstacle_m >= ENDPOINT_MARGIN_M
}

fn is_round(class: Class) -> bool {
    matches!(
        class,
        Class::Tree
            | Class::Bush
            | Class::Fountain
            | Class::Bin
            | Class::Pole
            | Class::LampPost
            | Class::Pedestrian
    )
}

/// Footprint centre of an object at its mid-height, clamped to the band.
pub fn reference_point(o: &SceneObject, band: (f64, f64)) -> Vector3<f64> {
    let z = o.position_m[2] + 0.5 * o.size_m[2];
    Vector3::new(o.position_m[0], o.position_m[1], z.clamp(band.0, band.1))
}

/// Distance from the footprint centre to its edge along the horizontal unit
/// direction `dir`.
pub fn side_extent(o: &SceneObject, dir: Vector2<f64>) -> f64 {
    let (hx, hy) = (0.5 * o.size_m[0], 0.5 * o.size_m[1]);
    if is_round(o.class) {
        return hx.min(hy);
    }
    let yaw = o.yaw_deg.to_radians();
    let local = Rotation2::new(-yaw) * dir;
    let tx = if local.x.abs() > 1e-12 {
        hx / local.x.abs()
    } else {
        f64::INFINITY
    };
    let ty = if local.y.abs() > 1e-12 {
        hy / local.y.abs()
    } else {
        f64::INFINITY
    };
    tx.min(ty)
}

/// Height of the top of an object (m).
pub fn top_z(o: &SceneObject) -> f64 {
    o.position_m[2] + o.size_m[2]
}

/// The underside a `below` goes under, for the classes that have one.
fn underside_z(o: &SceneObject) -> Option<f64> {
    let [sx, sy, sz] = o.size_m;
    let base = o.position_m[2];
    match o.class {
        // Mirrors the part layout in `scene::SceneObject::parts`.
        Class::Tree => {
            let crown_r = (sx.min(sy) * 0.5).min(sz * 0.45);
            Some(base + sz - 2.0 * crown_r)
        }
        Class::Gate => Some(base + sz - (sz * 0.12).max(0.2)),
        _ => None,
    }
}

/// Ground truth for one scene: its static collision world, the edge's
/// relation constants and projection lattice.
pub struct Truth {
    world: CollisionWorld,
    goal: GoalConfig,
    projector: Projector,
    band: (f64, f64),
}

impl std::fmt::Debug for Truth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Truth")
            .field("band", &self.band)
            .finish_non_exhaustive()
    }
}

impl Truth {
    /// Truth for `scene` with the paper's constants.
    pub fn new(scene: &Scene) -> Self {
        let goal = GoalConfig::default();
        Truth {
            world: CollisionWorld::new(&static_scene(scene)),
            projector: Projector::new(&goal),
            band: band(&goal),
            goal,
        }
    }

    /// The static collision world.
    pub fn world(&self) -> &CollisionWorld {
        &self.world
    }

    /// The altitude band.
    pub fn band(&self) -> (f64, f64) {
        self.band
    }

    /// The edge's relation constants in use.
    pub fn goal_config(&self) -> &GoalConfig {
        &self.goal
    }

    /// Whether `p` may be an endpoint.
    pub fn is_free(&self, p: Vector3<f64>) -> bool {
        endpoint_free(&self.world, self.band, p)
    }

    /// The endpoint of a clause with `relation` about `scene.objects[referent]`
    /// (and `second` for `between`), given from `viewpoint` with the frozen
    /// heading `frame_yaw_rad`.
    pub fn endpoint(
        &self,
        scene: &Scene,
        relation: Relation,
        referent: usize,
        second: Option<usize>,
        viewpoint: Vector3<f64>,
        frame_yaw_rad: f64,
    ) -> Result<Vector3<f64>, TruthError> {
        let o = scene
            .objects
            .get(referent)
            .ok_or(TruthError::NoSuchObject(referent))?;
        let centre = reference_point(o, self.band);
        let frame = RelationFrame::freeze(viewpoint, frame_yaw_rad, centre);
        let side = |dir: Vector3<f64>| {
            let d2 = Vector2::new(dir.x, dir.y);
            centre + dir * side_extent(o, d2)
        };
        let not_applicable = TruthError::NotApplicable {
            relation,
            class: o.class.name(),
        };
        // Ground regions are only ever flown *into*; of the solid classes
        // only a gate can be flown through.
        let region = o.class.is_ground_cover();
        let inside = relation == Relation::Inside;
        if (region && !inside) || (inside && !region && o.class != Class::Gate) {
            return Err(not_applicable);
        }
        let mut second_point = None;
        let anchor = match relation {
            Relation::None | Relation::Front | Relation::Near | Relation::Around => {
                side(frame.visible)
            }
            Relation::Behind => side(-frame.visible),
            Relation::Left => side(frame.left),
            Relation::Right => side(-frame.left),
            Relation::Above => {
                let top = top_z(o);
                if top + self.goal.above_m > self.band.1 {
                    return Err(TruthError::OutOfBand {
                        z_m: top + self.goal.above_m,
                    });
                }
                Vector3::new(centre.x, centre.y, top)
            }
            Relation::Below => {
                let under = underside_z(o).ok_or(not_applicable)?;
                if under - self.goal.below_m < self.band.0 {
                    return Err(TruthError::OutOfBand {
                        z_m: under - self.goal.below_m,
                    });
                }
                Vector3::new(centre.x, centre.y, under)
            }
            Relation::Inside => match (o.class, underside_z(o)) {
                (Class::Gate, Some(beam)) => Vector3::new(
                    centre.x,
                    centre.y,
                    (0.5 * beam).clamp(self.band.0, self.band.1),
                ),
                _ => Vector3::new(centre.x, centre.y, self.band.0),
            },
            Relation::Between => {
                let other_index =
                    second.ok_or(TruthError::Rule("between needs a second referent".into()))?;
                let other = scene
                    .objects
                    .get(other_index)
                    .ok_or(TruthError::NoSuchObject(other_index))?;
                second_point = Some(reference_point(other, self.band));
                centre
            }
        };
        let raw = raw_target(relation, anchor, second_point, &frame, &self.goal)
            .map_err(|e| TruthError::Rule(e.to_string()))?;
        let space = EndpointSpace {
            world: &self.world,
            band: self.band,
        };
        let goal = self
            .projector
            .resolve(&raw, None, &space)
            .map_err(|_| TruthError::NoFreeEndpoint)?
            .position();
        let wanted = match &raw {
            RawTarget::Point(p) => *p,
            // The ring's cost is the arc from the incoming side; the shift
            // that matters is from the candidate that won.
            RawTarget::Ring(candidates) => candidates
                .iter()
                .copied()
                .min_by(|a, b| (*a - goal).norm().total_cmp(&(*b - goal).norm()))
                .unwrap_or(goal),
        };
        if (goal - wanted).norm() > MAX_PROJECTION_SHIFT_M {
            return Err(TruthError::NoFreeEndpoint);
        }
        Ok(goal)
    }
}
