//! LiDAR ring-buffer occupancy map: the local free-space set `F_t` of the
//! paper's goal projection and the obstacle buffer of the planner.
//!
//! # What it is
//!
//! A 30 m × 30 m × 8 m window of 0.2 m voxels (150 × 150 × 40, paper appendix
//! *Fixed constants*) that follows the UAV. Each LiDAR scan is ray cast from
//! the sensor origin: voxels a ray passes through collect a *miss*, the voxel
//! of its endpoint a *hit*. Occupied voxels are inflated by 0.45 m. Unknown
//! voxels are never free: goal projection asks [`OccupancyMap::is_navigable`]
//! (known free *and* not inflated) and the planner asks
//! [`OccupancyMap::distance_to_obstacle`].
//!
//! # Design choices
//!
//! * **Ring buffer, no copies.** A world voxel `w = floor(p / voxel)` is
//!   stored in slot `w mod dims` (per axis, Euclidean). Recentring only moves
//!   the window's bounds; the slabs that scroll out are reset to unknown (and
//!   their inflation withdrawn), the voxels that stay are not touched
//!   (`ring.rs`).
//! * **Window placement.** Horizontally the window is centred on the UAV
//!   (to the nearest voxel boundary). Vertically it is centred on the UAV too
//!   — the planner needs room above *and* below the vehicle whatever its
//!   altitude, and a fixed band would leave a UAV flying above it with an
//!   all-unknown map — but its bottom is clamped to
//!   [`OccupancyConfig::window_floor_z_m`] (default −0.4 m: two voxels of
//!   slack below the ground at z = 0 for range noise and pose drift). Nothing
//!   below ground is worth mapping, so for every altitude up to 3.6 m the
//!   window is the fixed band [−0.4 m, 7.6 m], which holds the ground and
//!   almost all of the accepted goal band [0.8 m, 8.0 m] and never scrolls
//!   vertically; above 3.6 m it keeps ±4 m around the UAV. Goal candidates
//!   above the window's top are unknown and therefore rejected, never
//!   accepted blindly.
//! * **Log-odds with clamping, one update per voxel per scan.** Values are
//!   OctoMap's defaults (hit 0.7, miss 0.4, clamp [0.12, 0.97], occupied
//!   above 0.5) so the side-by-side in `bench/octomap` runs the same sensor
//!   model. Compared with hit/miss counting, clamped log-odds bound how long
//!   the past can outvote the present: a voxel seen free for a long time
//!   becomes occupied after 3 consecutive hit scans (0.3 s at 10 Hz), one seen
//!   occupied for a long time is released after 9 consecutive miss scans —
//!   fast to add obstacles, slower to erase them, which is the safe
//!   asymmetry — and a single stray return cannot pin a voxel forever.
//!   Within one scan a voxel gets one update, and a hit wins over misses
//!   (as in OctoMap), so rays that graze a thin pole on their way past it in
//!   the same sweep do not erase it. Log-odds are stored as `i8` in units of
//!   1/32 ([`LOGODDS_UNITS_PER_NAT`]), with `i8::MIN` meaning unknown.
//! * **Ray casting** (`raycast.rs`). The voxels of the Amanatides–Woo 3D
//!   DDA, walked slab by slab along the ray's major axis with fixed-point
//!   minor coordinates, so the inner loop has no data-dependent branch. A
//!   scan's points are first classified and their clipped segments queued;
//!   the queue is then traced into a scratch byte per voxel (a plain store
//!   per voxel visited, nothing read from the map): per major axis, in order
//!   of slab count, eight rays at a time in lock-step lanes whose arithmetic
//!   the compiler vectorises. `isa.rs` compiles the tracer and the update
//!   pass for x86-64-v3 (AVX2) and x86-64-v4 (AVX-512) besides the baseline
//!   and runs the widest level the CPU has. The scratch is then applied in
//!   one vectorised pass that updates each touched voxel exactly once.
//!   [`OccupancyConfig::trace_threads`] splits the rays (each thread with
//!   its own scratch, merged as a union) and then the update pass over
//!   threads. The map's content is the same for any thread count and any
//!   instruction-set level: tests compare it voxel by voxel with a frozen
//!   copy of the earlier one-ray-at-a-time insertion (`reference.rs`).
//! * **Max range.** Default 30 m. Points further away are cast as free up to
//!   30 m and leave no endpoint (OctoMap's `maxrange` semantics). 30 m exceeds
//!   the window's half-diagonal (≈ 22.7 m), so the range limit never hides a
//!   voxel of the window from a sensor at its centre; endpoints that far are
//!   outside the window anyway. Points closer than `min_range_m` (default
//!   0.1 m, the Mid-360 blind zone, and the all-zero "no return" points of
//!   the driver) are dropped. Rays that leave the window are clipped to it.
//! * **Inflation** is a counter grid maintained incrementally: when a voxel
//!   turns occupied (or stops being occupied, or scrolls in or out) the
//!   counters of the voxels within the inflation radius change by ±1, so
//!   [`OccupancyMap::is_inflated_occupied`] is one load. The geometry is
//!   conservative for the query point: a point within 0.45 m of an occupied
//!   voxel's centre is always inflated (`inflation.rs` has the exact rule).
//! * **Distance** is a nearest-occupied-voxel-centre search over a
//!   precomputed distance-sorted offset table with early exit (`distance.rs`);
//!   unknown voxels do *not* count as obstacles for it (the planner must be
//!   able to plan through space it has not seen yet, as Ego-Planner does, and
//!   replans at 50 Hz as the map fills in); [`OccupancyMap::distance_to_non_free`]
//!   counts unknown too, for callers that must be conservative.
//!
//! # Frames and time
//!
//! All positions are world ENU metres (`Vector3<f64>`); scans come in the LiDAR frame
//! as `f32` points with `world_from_lidar` (the caller composes
//! `world_from_body ∘ body_from_lidar`). Time is an input: scans carry their
//! stamp and the map refuses a stamp older than the last one it accepted.
//!
//! # Typical cycle (10 Hz)
//!
//! ```
//! use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};
//! use fly0_edge::geometry::Pose;
//! use nalgebra::Vector3;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut map = OccupancyMap::new(OccupancyConfig::default())?;
//! let world_from_lidar = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 2.0), 0.0)?;
//! map.recenter(world_from_lidar.translation())?;
//! let report = map.insert_scan(&[Vector3::<f32>::new(5.0, 0.0, 0.0)], &world_from_lidar, 1_000)?;
//! assert_eq!(report.inserted, 1);
//! assert!(map.is_navigable(Vector3::new(2.0, 0.0, 2.0)));
//! assert!(!map.is_navigable(Vector3::new(5.0, 0.0, 2.0)));
//! # Ok(()) }
//! ```

mod distance;
mod inflation;
mod isa;
mod raycast;
#[cfg(test)]
mod reference;
mod ring;
pub mod synthetic;

use crate::geometry::{Componentwise, FloatComponentwise};
use nalgebra::{Matrix3, Vector2, Vector3};
use thiserror::Error;

use fly0_proto::config_error::{
    at_least, at_most, check, in_range, non_negative_finite, positive_finite, Interval, Rule,
};
use fly0_proto::ConfigError;

use crate::geometry::Pose;
use crate::time::Nanos;

use distance::OffsetTable;
use inflation::Kernel;
use raycast::{clip_segment, RayTracer, ScanMarks, HIT_MARK};
use ring::{RingAddress, VoxelBox};

/// Stored log-odds units per unit (natural-log) log-odds: values are kept as
/// `i8` multiples of 1/32 ≈ 0.031, far finer than any sensor model step.
pub const LOGODDS_UNITS_PER_NAT: f64 = 32.0;

/// Stored value of a voxel nothing has been observed about.
const UNKNOWN: i8 = i8::MIN;

/// Largest number of voxels a window may have (≈ 67 M, ~270 MB of state).
pub const MAX_WINDOW_VOXELS: u64 = 1 << 26;

/// Largest number of voxels along one window axis (keeps the fixed-point
/// ray traversal far from integer overflow).
pub const MAX_WINDOW_AXIS_VOXELS: i32 = 1024;

/// Largest `|coordinate| / voxel_size` accepted for a window centre or floor,
/// keeping all voxel arithmetic far from `i32` overflow.
const MAX_ABS_VOXEL_COORD: f64 = (1u64 << 29) as f64;

/// Largest accepted [`OccupancyConfig::trace_threads`].
pub const MAX_TRACE_THREADS: usize = 8;

/// Largest inflation radius and distance-search radius, in voxels.
const MAX_KERNEL_RADIUS_VOX: f64 = 16.0;
const MAX_DISTANCE_RADIUS_VOX: f64 = 32.0;

/// The instruction-set level the map's hot loops run at on this CPU
/// ("baseline", "x86-64-v3 (AVX2)" or "x86-64-v4 (AVX-512)"), for benchmark
/// reports. The map's content does not depend on it.
pub fn hot_loop_instruction_set() -> &'static str {
    isa::detected().name()
}

/// Map parameters. `Default` holds the paper's values (appendix *Fixed
/// constants*) plus the choices documented on each field.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OccupancyConfig {
    /// Edge length of a voxel, metres (paper: 0.2).
    pub voxel_size_m: f64,
    /// Window extent along world x, y, z, metres (paper: 30 × 30 × 8). Each is
    /// rounded up to a whole number of voxels.
    pub window_size_m: Vector3<f64>,
    /// Lowest world z the window's bottom may reach, metres; `None` keeps the
    /// window vertically centred on the UAV at every altitude. Rounded to the
    /// nearest voxel boundary. Default −0.4 (see the module docs).
    pub window_floor_z_m: Option<f64>,
    /// Obstacle inflation radius, metres (paper: 0.45).
    pub inflation_radius_m: f64,
    /// Points beyond this range are cast as free up to it, without an
    /// endpoint, metres. Default 30.
    pub max_range_m: f64,
    /// Points closer than this are dropped, metres. Default 0.1.
    pub min_range_m: f64,
    /// Probability of occupancy given a hit (OctoMap default 0.7).
    pub prob_hit: f64,
    /// Probability of occupancy given a miss (OctoMap default 0.4).
    pub prob_miss: f64,
    /// Lower clamp of the occupancy probability (OctoMap default 0.1192).
    pub clamp_min: f64,
    /// Upper clamp of the occupancy probability (OctoMap default 0.971).
    pub clamp_max: f64,
    /// A voxel is occupied above this probability, free at or below (0.5).
    pub occupancy_threshold: f64,
    /// Largest distance the distance queries resolve, metres; larger caps are
    /// reduced to it. Default 2.0 (the planner's clearance is 0.5 m).
    pub distance_search_radius_m: f64,
    /// Threads that insert a scan (1 ..= 8): the rays are split between
    /// them, each tracing into its own scratch, and the update pass splits
    /// the window's z planes between them. The result does not depend on it
    /// (the traced voxel sets are merged as a union, occupancy transitions
    /// are applied afterwards in a fixed order), only the latency. Scans of
    /// fewer than 2048 points per thread use fewer threads. Default 1: the
    /// map update then never competes with the planner for a second core.
    pub trace_threads: usize,
}

impl Default for OccupancyConfig {
    fn default() -> Self {
        OccupancyConfig {
            voxel_size_m: 0.2,
            window_size_m: Vector3::new(30.0, 30.0, 8.0),
            window_floor_z_m: Some(-0.4),
            inflation_radius_m: 0.45,
            max_range_m: 30.0,
            min_range_m: 0.1,
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupancy_threshold: 0.5,
            distance_search_radius_m: 2.0,
            trace_threads: 1,
        }
    }
}

/// Why a recentre was refused (the map is unchanged).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum RecenterError {
    /// The centre is NaN, infinite, or too far from the origin to index.
    #[error("window centre {:?} is not finite or too far from the origin", .center.as_slice())]
    CenterOutOfRange {
        /// The centre received.
        center: Vector3<f64>,
    },
}

/// Why a scan was refused (the map is unchanged).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ScanError {
    /// The scan is older than the last scan inserted.
    #[error("scan stamp {stamp_nanos} ns is older than the last inserted scan ({last_nanos} ns)")]
    StampWentBackwards {
        /// Stamp of the refused scan.
        stamp_nanos: Nanos,
        /// Stamp of the last inserted scan.
        last_nanos: Nanos,
    },
}

/// What the map knows about a voxel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum VoxelState {
    /// Never observed, or outside the window. Never free.
    Unknown,
    /// Observed, occupancy probability at or below the threshold.
    Free,
    /// Observed, occupancy probability above the threshold.
    Occupied,
}

/// What [`OccupancyMap::insert_scan`] did with a scan. Every point is counted
/// in exactly one of `inserted`, `skipped_non_finite`, `too_close`,
/// `beyond_max_range` and `out_of_window`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct ScanReport {
    /// Points in the scan.
    pub points: usize,
    /// Points whose endpoint voxel was inside the window and got a hit.
    pub inserted: usize,
    /// Points with a NaN or infinite coordinate, dropped.
    pub skipped_non_finite: usize,
    /// Points closer than `min_range_m`, dropped.
    pub too_close: usize,
    /// Points beyond `max_range_m`: cast free up to the max range, no endpoint.
    pub beyond_max_range: usize,
    /// Points within range whose endpoint is outside the window: the part of
    /// the ray inside the window was cast free, no endpoint.
    pub out_of_window: usize,
    /// Distinct voxels that received an update.
    pub voxels_updated: usize,
    /// Voxels that turned occupied (from unknown or free).
    pub became_occupied: usize,
    /// Voxels that turned from occupied to free.
    pub became_free: usize,
}

/// What [`OccupancyMap::recenter`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct RecenterReport {
    /// How far the window's minimum corner moved, voxels.
    pub shift_voxels: Vector3<i32>,
    /// Voxels reset to unknown because they scrolled out.
    pub voxels_cleared: usize,
}

/// One cell of a [`MapSlice`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct SliceCell {
    /// Occupancy state.
    pub state: VoxelState,
    /// Within the inflation radius of an occupied voxel.
    pub inflated: bool,
}

/// A horizontal layer of the window, for drawing and logging.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MapSlice {
    /// World voxel z index of the layer.
    pub z_voxel: i32,
    /// World x, y of the layer's minimum corner, metres.
    pub min_corner_m: Vector2<f64>,
    /// Voxel edge, metres.
    pub voxel_size_m: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// `nx * ny` cells, x fastest, in world order (not ring order).
    pub cells: Vec<SliceCell>,
}

impl MapSlice {
    /// Cell `(ix, iy)` counted from the minimum corner.
    pub fn cell(&self, ix: usize, iy: usize) -> Option<SliceCell> {
        if ix >= self.nx {
            return None;
        }
        self.cells.get(iy * self.nx + ix).copied()
    }

    /// World x, y of the centre of cell `(ix, iy)`, metres.
    pub fn cell_center_m(&self, ix: usize, iy: usize) -> Vector2<f64> {
        self.min_corner_m + Vector2::new(ix as f64, iy as f64).add_scalar(0.5) * self.voxel_size_m
    }
}

/// The sensor model in stored units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LogOddsModel {
    hit: i16,
    miss: i16,
    min: i16,
    max: i16,
    threshold: i16,
}

impl LogOddsModel {
    #[inline]
    fn is_occupied(&self, stored: i8) -> bool {
        // UNKNOWN (-128) is below `min` (>= -127) and so below `threshold`.
        i16::from(stored) > self.threshold
    }

    #[inline]
    fn is_free(&self, stored: i8) -> bool {
        stored != UNKNOWN && i16::from(stored) <= self.threshold
    }

    #[inline]
    fn state(&self, stored: i8) -> VoxelState {
        if stored == UNKNOWN {
            VoxelState::Unknown
        } else if self.is_occupied(stored) {
            VoxelState::Occupied
        } else {
            VoxelState::Free
        }
    }
}

/// Voxels per axis as `x × y × z`, for refusals (nalgebra's `Display` of a
/// vector is a multi-line column).
fn voxel_dims(dims: &Vector3<i32>) -> String {
    format!("{} × {} × {}", dims.x, dims.y, dims.z)
}

fn logit(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

fn quantize(log_odds: f64) -> f64 {
    (log_odds * LOGODDS_UNITS_PER_NAT).round()
}

impl OccupancyConfig {
    /// Checks every field; the map is built only from a valid config.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.derived().map(|_| ())
    }

    fn derived(&self) -> Result<Derived, ConfigError> {
        for (field, value) in [
            ("voxel_size_m", self.voxel_size_m),
            ("window_size_m.x", self.window_size_m.x),
            ("window_size_m.y", self.window_size_m.y),
            ("window_size_m.z", self.window_size_m.z),
            ("max_range_m", self.max_range_m),
            ("distance_search_radius_m", self.distance_search_radius_m),
        ] {
            positive_finite(field, value)?;
        }
        non_negative_finite("inflation_radius_m", self.inflation_radius_m)?;
        non_negative_finite("min_range_m", self.min_range_m)?;
        check(
            self.min_range_m < self.max_range_m,
            "min_range_m",
            self.min_range_m,
            || Rule::Below(format!("max_range_m ({})", self.max_range_m)),
        )?;
        let s = self.voxel_size_m;
        let per_axis = self.window_size_m / s;
        let window = format!("{:?}", self.window_size_m.to_array());
        let window_too_large = |dims: Vector3<i32>| {
            ConfigError::invalid(
                "window_size_m",
                &window,
                Rule::Other(
                    format!(
                        "spans {} voxels; at most {MAX_WINDOW_VOXELS} voxels and \
                         {MAX_WINDOW_AXIS_VOXELS} per axis are supported",
                        voxel_dims(&dims)
                    )
                    .into(),
                ),
            )
        };
        if per_axis.max() > MAX_WINDOW_VOXELS as f64 {
            return Err(window_too_large(per_axis.ceil().map(|c| c as i32)));
        }
        // Round up, tolerating float noise such as 30 / 0.2 = 150.000…03.
        let dims = per_axis
            .add_scalar(-1e-6)
            .ceil()
            .sup(&Vector3::repeat(1.0))
            .map(|c| c as i32);
        let voxels = dims.x as u64 * dims.y as u64 * dims.z as u64;
        check(dims.min() >= 2, "window_size_m", &window, || {
            Rule::Other(
                format!(
                    "spans {} voxels; every axis needs at least 2",
                    voxel_dims(&dims)
                )
                .into(),
            )
        })?;
        if voxels > MAX_WINDOW_VOXELS || dims.max() > MAX_WINDOW_AXIS_VOXELS {
            return Err(window_too_large(dims));
        }
        let floor_vox = match self.window_floor_z_m {
            None => None,
            Some(z) => {
                // Beyond this the floor's voxel index would overflow.
                let limit = MAX_ABS_VOXEL_COORD * s;
                check(
                    z.is_finite() && z.abs() < limit,
                    "window_floor_z_m",
                    z,
                    || {
                        Rule::Other(
                            format!("must be finite and within {limit} m of the origin").into(),
                        )
                    },
                )?;
                Some((z / s).round() as i32)
            }
        };
        // The kernels are precomputed per voxel of radius: a radius of many
        // voxels would cost memory and time on every update.
        let radius_in_voxels = |field: &str, value: f64, max_voxels: f64| {
            let voxels = value / s;
            check(voxels <= max_voxels, field, value, || {
                Rule::Other(
                    format!("must span at most {max_voxels} voxels of voxel_size_m ({s} m)").into(),
                )
            })
            .map(|()| voxels)
        };
        let inflation_vox = radius_in_voxels(
            "inflation_radius_m",
            self.inflation_radius_m,
            MAX_KERNEL_RADIUS_VOX,
        )?;
        let distance_vox = radius_in_voxels(
            "distance_search_radius_m",
            self.distance_search_radius_m,
            MAX_DISTANCE_RADIUS_VOX,
        )?;
        at_least("trace_threads", self.trace_threads, 1)?;
        at_most("trace_threads", self.trace_threads, MAX_TRACE_THREADS)?;
        let model = self.model()?;
        Ok(Derived {
            dims,
            floor_vox,
            model,
            inflation_vox,
            distance_vox,
        })
    }

    fn model(&self) -> Result<LogOddsModel, ConfigError> {
        for (field, value) in [
            ("prob_hit", self.prob_hit),
            ("prob_miss", self.prob_miss),
            ("clamp_min", self.clamp_min),
            ("clamp_max", self.clamp_max),
            ("occupancy_threshold", self.occupancy_threshold),
        ] {
            in_range(field, value, Interval::open(0.0, 1.0))?;
        }
        let rule = |words: &'static str| move || Rule::Other(words.into());
        // A hit must raise the log-odds and a miss lower them.
        check(self.prob_hit > 0.5, "prob_hit", self.prob_hit, || {
            Rule::Above("0.5".into())
        })?;
        check(self.prob_miss < 0.5, "prob_miss", self.prob_miss, || {
            Rule::Below("0.5".into())
        })?;
        check(
            self.clamp_min < self.occupancy_threshold && self.occupancy_threshold < self.clamp_max,
            "occupancy_threshold",
            self.occupancy_threshold,
            rule("must lie strictly between clamp_min and clamp_max"),
        )?;
        let hit = quantize(logit(self.prob_hit));
        let miss = quantize(logit(self.prob_miss));
        let min = quantize(logit(self.clamp_min));
        let max = quantize(logit(self.clamp_max));
        let threshold = quantize(logit(self.occupancy_threshold));
        let step = "is too close to 0.5 for the 1/32 log-odds step";
        check(hit >= 1.0, "prob_hit", self.prob_hit, rule(step))?;
        check(miss <= -1.0, "prob_miss", self.prob_miss, rule(step))?;
        let fits = "must stay within log-odds ±3.97 (p in [0.019, 0.981]) to fit i8";
        check(min >= -127.0, "clamp_min", self.clamp_min, rule(fits))?;
        check(max <= 127.0, "clamp_max", self.clamp_max, rule(fits))?;
        check(
            min < threshold && threshold < max,
            "occupancy_threshold",
            self.occupancy_threshold,
            rule("collapses onto a clamp after quantization"),
        )?;
        Ok(LogOddsModel {
            hit: hit as i16,
            miss: miss as i16,
            min: min as i16,
            max: max as i16,
            threshold: threshold as i16,
        })
    }
}

/// Quantities computed once from a validated config.
struct Derived {
    dims: Vector3<i32>,
    floor_vox: Option<i32>,
    model: LogOddsModel,
    inflation_vox: f64,
    distance_vox: f64,
}

/// The ring-buffer occupancy map. See the module docs.
#[derive(Debug, Clone)]
pub struct OccupancyMap {
    config: OccupancyConfig,
    voxel_m: f64,
    inv_voxel: f64,
    dims: Vector3<i32>,
    dims_f: Vector3<f64>,
    floor_vox: Option<i32>,
    /// Window in world voxel coordinates.
    window: VoxelBox,
    window_min_f: Vector3<f64>,
    center: Vector3<f64>,
    ring: RingAddress,
    model: LogOddsModel,
    kernel: Kernel,
    offsets: OffsetTable,
    /// Stored log-odds per slot, `UNKNOWN` when unobserved.
    log_odds: Vec<i8>,
    /// Number of occupied voxels whose inflation covers each slot.
    inflation: Vec<u16>,
    /// Per-scan scratch marks, all zero between scans.
    marks: ScanMarks,
    /// Scratch of the extra tracing threads (`trace_threads - 1`).
    extra_marks: Vec<ScanMarks>,
    /// Endpoint lists of the tracing threads (`trace_threads` of them), empty
    /// between scans.
    hit_lists: Vec<Vec<u32>>,
    occupied: usize,
    last_stamp: Option<Nanos>,
}

impl OccupancyMap {
    /// An empty (all unknown) map whose window is placed around the world
    /// origin (the take-off point); call [`OccupancyMap::recenter`] with the
    /// UAV position before inserting scans.
    pub fn new(config: OccupancyConfig) -> Result<Self, ConfigError> {
        let derived = config.derived()?;
        let dims = derived.dims;
        let n = (dims.x * dims.y * dims.z) as usize;
        let voxel_m = config.voxel_size_m;
        let mut map = OccupancyMap {
            voxel_m,
            inv_voxel: 1.0 / voxel_m,
            dims,
            dims_f: dims.map(f64::from),
            floor_vox: derived.floor_vox,
            window: VoxelBox::new(Vector3::<i32>::zeros(), dims),
            window_min_f: Vector3::zeros(),
            center: Vector3::zeros(),
            ring: RingAddress::new(dims, Vector3::<i32>::zeros()),
            model: derived.model,
            kernel: Kernel::new(derived.inflation_vox),
            offsets: OffsetTable::new(derived.distance_vox),
            log_odds: vec![UNKNOWN; n],
            inflation: vec![0; n + inflation::COUNTS_PADDING],
            marks: ScanMarks::new(dims.to_array()),
            extra_marks: (1..config.trace_threads)
                .map(|_| ScanMarks::new(dims.to_array()))
                .collect(),
            hit_lists: vec![Vec::new(); config.trace_threads],
            occupied: 0,
            last_stamp: None,
            config,
        };
        let min = map
            .window_min_for(Vector3::zeros())
            .unwrap_or(Vector3::<i32>::zeros());
        map.set_window(VoxelBox::new(min, min + dims));
        Ok(map)
    }

    /// The configuration the map was built with.
    pub fn config(&self) -> &OccupancyConfig {
        &self.config
    }

    /// Voxel edge length, metres.
    pub fn voxel_size_m(&self) -> f64 {
        self.voxel_m
    }

    /// Voxels per axis of the window.
    pub fn dims(&self) -> Vector3<i32> {
        self.dims
    }

    /// Window extent per axis, metres (`dims * voxel_size_m`).
    pub fn window_size_m(&self) -> Vector3<f64> {
        self.dims_f * self.voxel_m
    }

    /// The centre last requested by [`OccupancyMap::recenter`] (the origin
    /// before the first call). The window itself is placed around it as the
    /// module docs describe; see [`OccupancyMap::window_bounds_m`].
    pub fn center(&self) -> Vector3<f64> {
        self.center
    }

    /// World-frame corners of the window, `(min, max)`, metres; a point `p`
    /// is inside when `min <= p < max` on every axis.
    pub fn window_bounds_m(&self) -> (Vector3<f64>, Vector3<f64>) {
        (
            self.window.min.map(f64::from) * self.voxel_m,
            self.window.max.map(f64::from) * self.voxel_m,
        )
    }

    /// World voxel coordinates of the window, `(min inclusive, max exclusive)`.
    pub fn window_voxels(&self) -> (Vector3<i32>, Vector3<i32>) {
        (self.window.min, self.window.max)
    }

    /// Whether `p_world` lies inside the window (false for non-finite points).
    pub fn contains(&self, p_world: Vector3<f64>) -> bool {
        self.local_of_point(p_world).is_some()
    }

    /// World voxel coordinates of the voxel holding `p_world`, when inside the window.
    pub fn voxel_of(&self, p_world: Vector3<f64>) -> Option<Vector3<i32>> {
        self.local_of_point(p_world).map(|l| l + self.window.min)
    }

    /// World position of the centre of world voxel `voxel`, metres.
    pub fn voxel_center(&self, voxel: Vector3<i32>) -> Vector3<f64> {
        voxel.map(f64::from).add_scalar(0.5) * self.voxel_m
    }

    /// Stamp of the last inserted scan.
    pub fn last_stamp(&self) -> Option<Nanos> {
        self.last_stamp
    }

    /// Number of occupied voxels in the window.
    pub fn occupied_count(&self) -> usize {
        self.occupied
    }

    /// Number of voxels one occupied voxel inflates (117 at 0.2 m / 0.45 m).
    pub fn inflation_kernel_len(&self) -> usize {
        self.kernel.len()
    }

    /// State of the voxel holding `p_world`; `Unknown` outside the window.
    pub fn state(&self, p_world: Vector3<f64>) -> VoxelState {
        match self.slot_of_point(p_world) {
            Some(slot) => self.stored_state(slot),
            None => VoxelState::Unknown,
        }
    }

    /// State of world voxel `voxel`; `Unknown` outside the window.
    pub fn voxel_state(&self, voxel: Vector3<i32>) -> VoxelState {
        match self.slot_of_voxel(voxel) {
            Some(slot) => self.stored_state(slot),
            None => VoxelState::Unknown,
        }
    }

    /// Occupancy probability of the voxel holding `p_world`; `None` when
    /// unknown or outside the window.
    pub fn occupancy_probability(&self, p_world: Vector3<f64>) -> Option<f64> {
        let stored = *self.log_odds.get(self.slot_of_point(p_world)?)?;
        if stored == UNKNOWN {
            return None;
        }
        let l = f64::from(stored) / LOGODDS_UNITS_PER_NAT;
        Some(1.0 / (1.0 + (-l).exp()))
    }

    /// Whether the voxel holding `p_world` is occupied (false outside the window).
    pub fn is_occupied(&self, p_world: Vector3<f64>) -> bool {
        self.state(p_world) == VoxelState::Occupied
    }

    /// Whether `p_world` is within the inflation radius of an occupied voxel
    /// (true for every point within `inflation_radius_m` of an occupied
    /// voxel's centre; `inflation.rs` has the exact rule). False outside
    /// the window, where nothing is known. O(1).
    pub fn is_inflated_occupied(&self, p_world: Vector3<f64>) -> bool {
        self.slot_of_point(p_world)
            .and_then(|slot| self.inflation.get(slot))
            .is_some_and(|&count| count > 0)
    }

    /// Whether `p_world` may be used as a goal: its voxel is known free and
    /// not inflated. False for unknown voxels and outside the window. O(1).
    pub fn is_navigable(&self, p_world: Vector3<f64>) -> bool {
        let Some(slot) = self.slot_of_point(p_world) else {
            return false;
        };
        match (self.log_odds.get(slot), self.inflation.get(slot)) {
            (Some(&stored), Some(&count)) => count == 0 && self.model.is_free(stored),
            _ => false,
        }
    }

    /// The occupied voxel whose centre is nearest to `p_world`, with its
    /// centre and the distance to it, if one lies within
    /// `min(max_m, distance_search_radius_m)`. Unknown voxels are not
    /// obstacles here.
    pub fn nearest_obstacle(
        &self,
        p_world: Vector3<f64>,
        max_m: f64,
    ) -> Option<(Vector3<f64>, f64)> {
        let cap_m = self.distance_cap_m(max_m)?;
        let far = self.offsets.radius_vox() + 1.0;
        let pl = (p_world * self.inv_voxel) - self.window_min_f;
        if !pl.is_finite()
            || pl.any_lt(&Vector3::repeat(-far))
            || pl.any_gt(&self.dims_f.add_scalar(far))
        {
            return None;
        }
        let model = self.model;
        let (best_sq, best) = self.search(pl, cap_m, |slot| {
            slot.and_then(|s| self.log_odds.get(s))
                .is_some_and(|&v| model.is_occupied(v))
        });
        best.map(|l| {
            (
                self.voxel_center(l + self.window.min),
                best_sq.sqrt() * self.voxel_m,
            )
        })
    }

    /// Distance from `p_world` to the nearest occupied voxel centre, capped at
    /// `min(max_m, distance_search_radius_m)`, metres. Unknown voxels (and
    /// space outside the window) do not count as obstacles. Returns 0 for a
    /// non-finite point or a cap that is NaN or not positive.
    pub fn distance_to_obstacle(&self, p_world: Vector3<f64>, max_m: f64) -> f64 {
        let Some(cap_m) = self.distance_cap_m(max_m) else {
            return 0.0;
        };
        if !p_world.is_finite() {
            return 0.0;
        }
        self.nearest_obstacle(p_world, max_m)
            .map_or(cap_m, |(_, d)| d.min(cap_m))
    }

    /// Like [`OccupancyMap::distance_to_obstacle`] but unknown voxels and
    /// space outside the window count as obstacles too: the distance to the
    /// nearest voxel centre that is not known free. 0 when `p_world` is
    /// outside the window.
    pub fn distance_to_non_free(&self, p_world: Vector3<f64>, max_m: f64) -> f64 {
        let Some(cap_m) = self.distance_cap_m(max_m) else {
            return 0.0;
        };
        if !self.contains(p_world) {
            return 0.0;
        }
        let pl = (p_world * self.inv_voxel) - self.window_min_f;
        let model = self.model;
        let (best_sq, best) = self.search(pl, cap_m, |slot| {
            slot.and_then(|s| self.log_odds.get(s))
                .is_none_or(|&v| !model.is_free(v))
        });
        best.map_or(cap_m, |_| (best_sq.sqrt() * self.voxel_m).min(cap_m))
    }

    /// World voxel coordinates of every occupied voxel in the window (a full
    /// sweep of the window: for drawing, logging and tests, not for the 50 Hz
    /// loop).
    pub fn occupied_voxels(&self) -> impl Iterator<Item = Vector3<i32>> + '_ {
        let d = self.dims;
        (0..d.z)
            .flat_map(move |z| {
                (0..d.y).flat_map(move |y| (0..d.x).map(move |x| Vector3::<i32>::new(x, y, z)))
            })
            .filter(move |&l| {
                self.ring
                    .slot(l)
                    .and_then(|s| self.log_odds.get(s))
                    .is_some_and(|&v| self.model.is_occupied(v))
            })
            .map(move |l| l + self.window.min)
    }

    /// The horizontal layer of the window holding height `z_m`; `None` when
    /// `z_m` is outside the window.
    pub fn slice_z(&self, z_m: f64) -> Option<MapSlice> {
        if !z_m.is_finite() {
            return None;
        }
        let lz = (z_m * self.inv_voxel).floor() - self.window_min_f.z;
        if lz < 0.0 || lz >= self.dims_f.z {
            return None;
        }
        let lz = lz as i32;
        let (nx, ny) = (self.dims.x as usize, self.dims.y as usize);
        let mut cells = Vec::with_capacity(nx * ny);
        for ly in 0..self.dims.y {
            for lx in 0..self.dims.x {
                let slot = self.ring.slot(Vector3::<i32>::new(lx, ly, lz));
                cells.push(SliceCell {
                    state: slot.map_or(VoxelState::Unknown, |s| self.stored_state(s)),
                    inflated: slot
                        .and_then(|s| self.inflation.get(s))
                        .is_some_and(|&c| c > 0),
                });
            }
        }
        Some(MapSlice {
            z_voxel: self.window.min.z + lz,
            min_corner_m: Vector2::new(self.window_min_f.x, self.window_min_f.y) * self.voxel_m,
            voxel_size_m: self.voxel_m,
            nx,
            ny,
            cells,
        })
    }

    /// Forgets everything (all voxels unknown); keeps the window and the last
    /// stamp, so time still may not go backwards.
    pub fn clear(&mut self) {
        self.log_odds.fill(UNKNOWN);
        self.inflation.fill(0);
        self.marks.clear();
        for m in &mut self.extra_marks {
            m.clear();
        }
        self.occupied = 0;
    }

    /// Moves the window to be centred on `center_world` (normally the UAV
    /// position). Voxels that stay inside keep their state; the slabs that
    /// scroll out are reset to unknown and the voxels that scroll in start
    /// unknown (with the inflation of occupied voxels next to them). A move of
    /// less than a voxel changes nothing. On error the map is unchanged.
    pub fn recenter(
        &mut self,
        center_world: Vector3<f64>,
    ) -> Result<RecenterReport, RecenterError> {
        let new_min = self.window_min_for(center_world)?;
        self.center = center_world;
        let old = self.window;
        let shift = new_min - old.min;
        if shift == Vector3::<i32>::zeros() {
            return Ok(RecenterReport::default());
        }
        let new = VoxelBox::new(new_min, new_min + self.dims);
        let stay = old.intersection(&new);
        if stay.is_empty() {
            self.clear();
            self.set_window(new);
            return Ok(RecenterReport {
                shift_voxels: shift,
                voxels_cleared: old.volume(),
            });
        }
        let leaving: Vec<VoxelBox> = old
            .difference(&new)
            .iter()
            .map(|b| b.translated(-old.min))
            .collect();
        let mut voxels_cleared = 0;
        {
            let Self {
                ring,
                log_odds,
                inflation,
                kernel,
                model,
                occupied,
                ..
            } = self;
            // 1. Occupied voxels that leave stop inflating the voxels that stay.
            let stay_local = stay.translated(-old.min);
            for part in &leaving {
                part.for_each(|l| {
                    let Some(slot) = ring.slot(l) else { return };
                    if log_odds.get(slot).is_some_and(|&v| model.is_occupied(v)) {
                        kernel.apply(inflation, ring, l, &stay_local, u16::MAX);
                        *occupied = occupied.saturating_sub(1);
                    }
                });
            }
            // 2. Their slots are reset; they are reused by the voxels scrolling in.
            for part in &leaving {
                voxels_cleared += part.volume();
                part.for_each(|l| {
                    let Some(slot) = ring.slot(l) else { return };
                    if let Some(v) = log_odds.get_mut(slot) {
                        *v = UNKNOWN;
                    }
                    if let Some(c) = inflation.get_mut(slot) {
                        *c = 0;
                    }
                });
            }
        }
        // 3. Move the window.
        self.set_window(new);
        // 4. Voxels scrolling in are inflated by occupied voxels that stayed
        //    within the kernel's reach of them.
        {
            let Self {
                ring,
                log_odds,
                inflation,
                kernel,
                model,
                ..
            } = self;
            let entering: Vec<VoxelBox> = new
                .difference(&old)
                .iter()
                .map(|b| b.translated(-new.min))
                .collect();
            let stay_local = stay.translated(-new.min);
            let bands: Vec<VoxelBox> = entering
                .iter()
                .map(|e| e.expanded(kernel.extent()).intersection(&stay_local))
                .collect();
            for (i, band) in bands.iter().enumerate() {
                band.for_each(|l| {
                    if bands[..i].iter().any(|b| b.contains(l)) {
                        return; // already handled by an earlier band
                    }
                    let Some(slot) = ring.slot(l) else { return };
                    if log_odds.get(slot).is_some_and(|&v| model.is_occupied(v)) {
                        for part in &entering {
                            kernel.apply(inflation, ring, l, part, 1);
                        }
                    }
                });
            }
        }
        Ok(RecenterReport {
            shift_voxels: shift,
            voxels_cleared,
        })
    }

    /// Inserts one LiDAR scan: `points_in_lidar` in the LiDAR frame, metres,
    /// taken at `world_from_lidar` at `stamp`. Each valid point's ray is cast
    /// from the sensor origin (clipped to the window and to the max range);
    /// traversed voxels get a miss, the endpoint voxel a hit, one update per
    /// voxel per scan with hits winning. Non-finite and too-close points are
    /// skipped and counted. A stamp older than the last inserted scan's is
    /// refused with the map unchanged; an equal stamp is accepted.
    pub fn insert_scan(
        &mut self,
        points_in_lidar: &[Vector3<f32>],
        world_from_lidar: &Pose,
        stamp: Nanos,
    ) -> Result<ScanReport, ScanError> {
        if let Some(last) = self.last_stamp {
            if stamp < last {
                return Err(ScanError::StampWentBackwards {
                    stamp_nanos: stamp,
                    last_nanos: last,
                });
            }
        }
        self.last_stamp = Some(stamp);
        let mut report = ScanReport {
            points: points_in_lidar.len(),
            ..ScanReport::default()
        };
        if points_in_lidar.is_empty() {
            return Ok(report);
        }
        let tracers = self.trace_scan(points_in_lidar, world_from_lidar, &mut report);
        // All endpoints go into the main scratch; the other tracers' free
        // marks are OR-ed in row by row during the update, and the hit bit
        // wins over any free bit.
        for hits in &mut self.hit_lists {
            self.marks.stamp_hits(hits);
        }
        self.apply_marks(&mut report, tracers.saturating_sub(1));
        Ok(report)
    }

    // ----- internals -------------------------------------------------------

    fn distance_cap_m(&self, max_m: f64) -> Option<f64> {
        // NaN fails the comparison.
        if max_m > 0.0 {
            Some(max_m.min(self.offsets.radius_vox() * self.voxel_m))
        } else {
            None
        }
    }

    /// Nearest voxel (window-local) matching `is_obstacle` to the local point
    /// `pl`, within `cap_m`. `is_obstacle` receives the slot, `None` outside
    /// the window. Returns the squared distance in voxel units.
    fn search(
        &self,
        pl: Vector3<f64>,
        cap_m: f64,
        is_obstacle: impl Fn(Option<usize>) -> bool,
    ) -> (f64, Option<Vector3<i32>>) {
        let cap = cap_m * self.inv_voxel;
        let mut best_sq = cap * cap;
        let mut best = None;
        let v = pl.floor().map(|c| c as i32);
        for o in self.offsets.offsets() {
            if o.bound_sq >= best_sq {
                break;
            }
            let t = v + o.d;
            if is_obstacle(self.ring.slot(t)) {
                let d_sq = (pl - t.map(f64::from).add_scalar(0.5)).norm_squared();
                if d_sq < best_sq {
                    best_sq = d_sq;
                    best = Some(t);
                }
            }
        }
        (best_sq, best)
    }

    fn window_min_for(&self, center: Vector3<f64>) -> Result<Vector3<i32>, RecenterError> {
        let c = center * self.inv_voxel;
        if !c.is_finite() || c.abs().max() >= MAX_ABS_VOXEL_COORD {
            return Err(RecenterError::CenterOutOfRange { center });
        }
        // Even dims: window centre on the voxel boundary nearest the UAV; odd
        // dims: the UAV's voxel is the middle one.
        let mut min = (c - self.dims_f * 0.5)
            .add_scalar(0.5)
            .floor()
            .map(|c| c as i32);
        if let Some(floor) = self.floor_vox {
            min.z = min.z.max(floor);
        }
        Ok(min)
    }

    fn set_window(&mut self, window: VoxelBox) {
        self.window = window;
        self.window_min_f = window.min.map(f64::from);
        self.ring.set_window_min(window.min);
    }

    #[inline]
    fn local_of_point(&self, p: Vector3<f64>) -> Option<Vector3<i32>> {
        if !p.is_finite() {
            return None;
        }
        let l = (p * self.inv_voxel).floor() - self.window_min_f;
        if l.any_lt(&Vector3::zeros()) || l.any_ge(&self.dims_f) {
            return None;
        }
        Some(l.map(|c| c as i32))
    }

    #[inline]
    fn slot_of_point(&self, p: Vector3<f64>) -> Option<usize> {
        self.ring.slot(self.local_of_point(p)?)
    }

    fn slot_of_voxel(&self, voxel: Vector3<i32>) -> Option<usize> {
        if !self.window.contains(voxel) {
            return None;
        }
        self.ring.slot(voxel - self.window.min)
    }

    fn stored_state(&self, slot: usize) -> VoxelState {
        self.log_odds
            .get(slot)
            .map_or(VoxelState::Unknown, |&v| self.model.state(v))
    }

    /// The scan's frame in the tracer's units.
    fn scan_frame(&self, world_from_lidar: &Pose) -> ScanFrame {
        let inv = self.inv_voxel;
        ScanFrame {
            // LiDAR frame (metres) → window-local voxel units, in f32.
            rot: (world_from_lidar
                .rotation()
                .to_rotation_matrix()
                .into_inner()
                * inv)
                .map(|c| c as f32),
            origin: (world_from_lidar.translation() * inv - self.window_min_f).map(|c| c as f32),
            dims: self.dims.map(|c| c as f32),
            max_range_m: self.config.max_range_m,
            min_range_m: self.config.min_range_m,
        }
    }

    /// Pass 1: transform, classify and ray cast every point into the scratch
    /// marks, split over `trace_threads` threads (contiguous chunks of the
    /// scan, each into its own scratch; merged afterwards).
    /// Returns the number of tracers used.
    fn trace_scan(
        &mut self,
        points: &[Vector3<f32>],
        world_from_lidar: &Pose,
        report: &mut ScanReport,
    ) -> usize {
        let frame = self.scan_frame(world_from_lidar);
        // Below this many points per extra thread, spawning costs more than it saves.
        const MIN_POINTS_PER_THREAD: usize = 2048;
        let threads = self
            .hit_lists
            .len()
            .min(points.len() / MIN_POINTS_PER_THREAD)
            .max(1);
        let frame = &frame;
        let chunk = points.len().div_ceil(threads).max(1);
        let mut chunks = points.chunks(chunk);
        let mut hit_lists = self.hit_lists.iter_mut();
        let (Some(own_points), Some(own_hits)) = (chunks.next(), hit_lists.next()) else {
            return 1;
        };
        let main = &mut self.marks;
        let extra = &mut self.extra_marks;
        let reports: Vec<ScanReport> = std::thread::scope(|scope| {
            let handles: Vec<_> = chunks
                .zip(extra.iter_mut())
                .zip(hit_lists)
                .map(|((pts, marks), hits)| {
                    scope.spawn(move || {
                        let mut r = ScanReport::default();
                        trace_points_dispatched(pts, frame, RayTracer { marks, hits }, &mut r);
                        r
                    })
                })
                .collect();
            let mut own = ScanReport::default();
            let tracer = RayTracer {
                marks: main,
                hits: own_hits,
            };
            trace_points_dispatched(own_points, frame, tracer, &mut own);
            let mut all = vec![own];
            // A panicking tracer (a bug) loses its part of the scan, not the map.
            all.extend(handles.into_iter().filter_map(|h| h.join().ok()));
            all
        });
        for r in reports {
            report.inserted += r.inserted;
            report.skipped_non_finite += r.skipped_non_finite;
            report.too_close += r.too_close;
            report.beyond_max_range += r.beyond_max_range;
            report.out_of_window += r.out_of_window;
        }
        threads
    }

    /// Pass 2: one log-odds update per marked voxel (a hit where the hit bit
    /// is set, a miss where only the free bit is); inflation follows
    /// occupancy transitions; the marks are cleared. The first
    /// `extra_tracers` extra scratches are OR-ed into each row first.
    ///
    /// Works a window row at a time: a row of the ring storage is the local
    /// row rotated by the ring origin, i.e. two
    /// contiguous runs, each updated by a branch-free loop the compiler
    /// vectorises; the rare transitions are then handled voxel by voxel.
    fn apply_marks(&mut self, report: &mut ScanReport, extra_tracers: usize) {
        let full = VoxelBox::new(Vector3::<i32>::zeros(), self.dims);
        let (nx, ny, nz) = (
            self.dims.x as usize,
            self.dims.y as usize,
            self.dims.z as usize,
        );
        let plane = nx * ny;
        let Self {
            marks,
            extra_marks,
            log_odds,
            inflation,
            ring,
            kernel,
            model,
            occupied,
            ..
        } = self;
        let ring: &RingAddress = ring;
        let model = *model;
        let layout = PlaneLayout {
            nx,
            ring_origin_x: ring.ring_origin().x as usize,
            y_table: ring.y_table(),
        };
        // One job per local z plane: its scratch plane(s) and its ring plane.
        let mut ring_planes: Vec<Option<&mut [i8]>> =
            log_odds.chunks_mut(plane).map(Some).collect();
        let mut extra_planes: Vec<_> = extra_marks
            .iter_mut()
            .take(extra_tracers)
            .map(|e| e.marks.chunks_mut(plane))
            .collect();
        let mut jobs = Vec::with_capacity(nz);
        for (lz, marks_plane) in marks.marks.chunks_mut(plane).take(nz).enumerate() {
            let extras = extra_planes.iter_mut().filter_map(Iterator::next).collect();
            let ring_z = ring.z_table().get(lz).map_or(0, |z| z / plane);
            let Some(stored) = ring_planes.get_mut(ring_z).and_then(Option::take) else {
                continue;
            };
            jobs.push(PlaneJob {
                lz: lz as i32,
                marks: marks_plane,
                extras,
                stored,
            });
        }
        // The planes are independent: split them over as many threads as
        // traced the scan; occupancy transitions come back as a list.
        let threads = extra_tracers + 1;
        let per_thread = jobs.len().div_ceil(threads).max(1);
        let layout = &layout;
        let results: Vec<PlaneResult> = if threads == 1 {
            vec![update_planes_dispatched(jobs, layout, &model)]
        } else {
            let mut groups = Vec::with_capacity(threads);
            while !jobs.is_empty() {
                let rest = jobs.split_off(per_thread.min(jobs.len()));
                groups.push(std::mem::replace(&mut jobs, rest));
            }
            let mut groups = groups.into_iter();
            let own = groups.next().unwrap_or_default();
            std::thread::scope(|scope| {
                let handles: Vec<_> = groups
                    .map(|g| scope.spawn(move || update_planes_dispatched(g, layout, &model)))
                    .collect();
                let mut all = vec![update_planes_dispatched(own, layout, &model)];
                all.extend(handles.into_iter().filter_map(|h| h.join().ok()));
                all
            })
        };
        for r in results {
            report.voxels_updated += r.updated;
            for (l, now_occupied) in r.transitions {
                if now_occupied {
                    kernel.apply(inflation, ring, l, &full, 1);
                    *occupied += 1;
                    report.became_occupied += 1;
                } else {
                    kernel.apply(inflation, ring, l, &full, u16::MAX);
                    *occupied = occupied.saturating_sub(1);
                    report.became_free += 1;
                }
            }
        }
    }
}

/// Where a window row lives inside a ring z plane.
struct PlaneLayout<'a> {
    nx: usize,
    /// Ring x of local x = 0: a local row is the ring row rotated by this.
    ring_origin_x: usize,
    /// Slot offset within a plane of each local y.
    y_table: &'a [usize],
}

/// One local z plane for the update pass.
struct PlaneJob<'a> {
    lz: i32,
    /// The main scratch plane (local layout).
    marks: &'a mut [u8],
    /// The same plane of the other tracers' scratch.
    extras: Vec<&'a mut [u8]>,
    /// The ring plane holding this local z.
    stored: &'a mut [i8],
}

/// What [`update_planes`] found.
#[derive(Default)]
struct PlaneResult {
    updated: usize,
    /// Window-local voxel and whether it is now occupied.
    transitions: Vec<(Vector3<i32>, bool)>,
}

/// [`update_planes`] compiled for the CPU's widest vector instructions (see `isa.rs`).
fn update_planes_dispatched(
    jobs: Vec<PlaneJob<'_>>,
    layout: &PlaneLayout<'_>,
    model: &LogOddsModel,
) -> PlaneResult {
    struct Update<'j, 'l> {
        jobs: Vec<PlaneJob<'j>>,
        layout: &'l PlaneLayout<'l>,
        model: LogOddsModel,
    }
    impl isa::Kernel for Update<'_, '_> {
        type Output = PlaneResult;
        #[inline(always)]
        fn run(self) -> PlaneResult {
            update_planes(self.jobs, self.layout, &self.model)
        }
    }
    isa::dispatch(Update {
        jobs,
        layout,
        model: *model,
    })
}

/// The update pass over a set of z planes: OR in the other tracers' marks,
/// update each marked voxel once, clear the marks, report the voxels whose
/// occupancy flipped. A row of the ring plane is the local row rotated by the
/// ring origin, i.e. two contiguous runs, each updated by [`update_run`].
#[inline(always)]
fn update_planes(
    jobs: Vec<PlaneJob<'_>>,
    layout: &PlaneLayout<'_>,
    model: &LogOddsModel,
) -> PlaneResult {
    let PlaneLayout {
        nx,
        ring_origin_x: ox,
        y_table,
    } = *layout;
    let split = nx - ox;
    let mut result = PlaneResult::default();
    let mut transitions = vec![0u8; nx];
    for mut job in jobs {
        for (ly, &ring_y) in y_table.iter().enumerate() {
            let row_start = ly * nx;
            let Some(row) = job.marks.get_mut(row_start..row_start + nx) else {
                continue;
            };
            for other in job.extras.iter_mut() {
                if let Some(other) = other.get_mut(row_start..row_start + nx) {
                    for (m, o) in row.iter_mut().zip(other.iter_mut()) {
                        *m |= std::mem::take(o);
                    }
                }
            }
            if row.iter().fold(0u8, |acc, &m| acc | m) == 0 {
                continue;
            }
            let Some(stored) = job.stored.get_mut(ring_y..ring_y + nx) else {
                continue;
            };
            // Local [0, split) lives at ring [ox, nx); local [split, nx) at ring [0, ox).
            let (low, high) = stored.split_at_mut(ox);
            let (t1, t2) = transitions.split_at_mut(split);
            let (r1, r2) = row.split_at_mut(split);
            result.updated += update_run(r1, high, t1, model);
            result.updated += update_run(r2, low, t2, model);
            if transitions.iter().fold(0u8, |acc, &t| acc | t) == 0 {
                continue;
            }
            // Transitions are rare even in a row that has one: skip eight
            // flags at a time.
            for (k, flags) in transitions.chunks_mut(8).enumerate() {
                if flags.iter().fold(0u8, |acc, &t| acc | t) == 0 {
                    continue;
                }
                for (i, t) in flags.iter_mut().enumerate() {
                    if std::mem::take(t) == 0 {
                        continue;
                    }
                    let lx = 8 * k + i;
                    let ring_x = if lx < split { lx + ox } else { lx - split };
                    let now_occupied = stored.get(ring_x).is_some_and(|&v| model.is_occupied(v));
                    result.transitions.push((
                        Vector3::<i32>::new(lx as i32, ly as i32, job.lz),
                        now_occupied,
                    ));
                }
            }
        }
    }
    result
}

/// What the tracer needs to know about a scan's frame.
struct ScanFrame {
    /// `world_from_lidar` rotation scaled to voxel units.
    rot: Matrix3<f32>,
    /// Sensor origin, window-local voxel units.
    origin: Vector3<f32>,
    /// Window size, voxels.
    dims: Vector3<f32>,
    max_range_m: f64,
    min_range_m: f64,
}

/// [`trace_points`] compiled for the CPU's widest vector instructions (see `isa.rs`).
fn trace_points_dispatched(
    points: &[Vector3<f32>],
    frame: &ScanFrame,
    tracer: RayTracer<'_>,
    report: &mut ScanReport,
) {
    struct Trace<'p, 'f, 't, 'r> {
        points: &'p [Vector3<f32>],
        frame: &'f ScanFrame,
        tracer: RayTracer<'t>,
        report: &'r mut ScanReport,
    }
    impl isa::Kernel for Trace<'_, '_, '_, '_> {
        type Output = ();
        #[inline(always)]
        fn run(self) {
            trace_points(self.points, self.frame, self.tracer, self.report);
        }
    }
    isa::dispatch(Trace {
        points,
        frame,
        tracer,
        report,
    });
}

/// Transforms, classifies and queues `points` with `tracer`, then traces
/// them, counting them in `report` (all fields but the voxel counts).
#[inline(always)]
fn trace_points(
    points: &[Vector3<f32>],
    frame: &ScanFrame,
    mut tracer: RayTracer<'_>,
    report: &mut ScanReport,
) {
    classify_points(points, frame, report, |a, b, hit_end| {
        tracer.queue(a, b, hit_end)
    });
    tracer.flush();
}

/// Transforms and classifies `points`, counting them in `report` (all
/// fields but the voxel counts), and hands each segment to cast, window-local
/// and clipped to the window, to `segment(a, b, hit_end)`.
#[inline(always)]
fn classify_points(
    points: &[Vector3<f32>],
    frame: &ScanFrame,
    report: &mut ScanReport,
    mut segment: impl FnMut(Vector3<f32>, Vector3<f32>, bool),
) {
    let ScanFrame {
        rot,
        origin,
        dims,
        max_range_m,
        min_range_m,
    } = *frame;
    let inside = |p: Vector3<f32>| p.all_ge(&Vector3::<f32>::zeros()) && p.all_lt(&dims);
    let origin_inside = inside(origin);
    let max_range_sq = (max_range_m * max_range_m) as f32;
    let min_range_sq = (min_range_m * min_range_m) as f32;
    for &p in points {
        if !p.is_finite() {
            report.skipped_non_finite += 1;
            continue;
        }
        let range_sq = p.norm_squared();
        if range_sq < min_range_sq {
            report.too_close += 1;
            continue;
        }
        let (end, in_range) = if range_sq > max_range_sq {
            // f64 so that huge finite points neither overflow nor lose direction.
            let pd = p.map(f64::from);
            let scaled = (pd * (max_range_m / pd.norm())).map(|c| c as f32);
            (rot * scaled + origin, false)
        } else {
            (rot * p + origin, true)
        };
        let end_inside = in_range && inside(end);
        if end_inside {
            report.inserted += 1;
        } else if in_range {
            report.out_of_window += 1;
        } else {
            report.beyond_max_range += 1;
        }
        if origin_inside && end_inside {
            segment(origin, end, true);
        } else if let Some((t0, t1)) = clip_segment(origin, end, dims) {
            let d = end - origin;
            let a = if t0 > 0.0 { origin + d * t0 } else { origin };
            let b = if end_inside { end } else { origin + d * t1 };
            segment(a, b, end_inside);
        }
    }
}

/// Applies one scan's marks to a contiguous run of stored log-odds, clears
/// the marks, flags the voxels whose occupancy flipped and returns how many
/// voxels were marked. Branch-free so that it vectorises.
#[inline(always)]
fn update_run(
    marks: &mut [u8],
    stored: &mut [i8],
    transitions: &mut [u8],
    model: &LogOddsModel,
) -> usize {
    let mut marked = 0usize;
    // Chunks of 128 so that the marked count can be summed in a u8.
    for ((marks, stored), transitions) in marks
        .chunks_mut(128)
        .zip(stored.chunks_mut(128))
        .zip(transitions.chunks_mut(128))
    {
        let mut n = 0u8;
        for ((m, v), t) in marks
            .iter_mut()
            .zip(stored.iter_mut())
            .zip(transitions.iter_mut())
        {
            let m = std::mem::take(m);
            let old = i16::from(*v);
            let base = if *v == UNKNOWN { 0 } else { old };
            let hit = (base + model.hit).min(model.max);
            let miss = (base + model.miss).max(model.min);
            let new = if m & HIT_MARK != 0 {
                hit
            } else if m != 0 {
                miss
            } else {
                old
            };
            *v = new as i8;
            *t = u8::from((old > model.threshold) != (new > model.threshold));
            n += u8::from(m != 0);
        }
        marked += usize::from(n);
    }
    marked
}

#[cfg(test)]
mod tests;
