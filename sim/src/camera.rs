//! The RGB-D camera: a pinhole ray caster with ZED-2i-like intrinsics,
//! rendering colour, aligned z-depth and an instance-id buffer.
//!
//! * **Intrinsics** (default): 896 × 896 px, f = 616.6 px (72° horizontal
//!   and vertical field of view, the ZED 2i's 4 mm lens horizontally), the
//!   principal point at the centre. Frames are rendered directly at the
//!   grounding size, so the edge's letterbox framing is the identity.
//! * **Mount**: optical axis along body x, 0.10 m forward and 0.05 m above
//!   the body origin (`fly0_edge::camera::forward_camera_mount`).
//! * **Colour**: the class colour of the surface hit, Lambert-shaded by a
//!   fixed sun (ambient 0.45), fading into a sky gradient with distance
//!   (fog, x/(1+x) of range/350 m); sky above the horizon. sRGB, 8 bits,
//!   row-major, `[r, g, b]`.
//! * **Depth**: z-depth in the optical frame (m, `f32`), what
//!   `fly0_edge::lift::DepthFrame` expects. Stereo-like noise grows with
//!   the square of the depth, `σ = k·z²` with `k = σ_d / (f·b)` =
//!   0.1 px / (616.6 px · 0.12 m) ≈ 1.35e-3 m⁻¹ (0.14 m at 10 m, 1.65 m at
//!   35 m), from a per-pixel hash so that a frame is the same however it is
//!   split across threads (an Irwin–Hall approximation of the normal,
//!   bounded at ±3.5 σ). Invalid (NaN): sky, beyond 35 m, nearer than
//!   0.3 m, and at depth edges (a 4-neighbour whose true depth differs by
//!   more than 8 % + 5 cm, or is sky).
//! * **Instances**: `u32` per pixel, [`crate::scene::SKY_ID`],
//!   [`crate::scene::GROUND_ID`] or the object id; for metrics only, never
//!   sent to the edge or the MLLM.

use fly0_edge::geometry::FloatComponentwise;
use std::io::BufWriter;
use std::path::Path;

use fly0_edge::camera::{forward_camera_mount, Intrinsics};
use fly0_edge::geometry::Pose;
use fly0_edge::time::Nanos;
use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

use crate::geometry::Aabb;
use crate::rng::mix64;
use crate::scene::SKY_ID;
use crate::trace::{cone_half_angle, Candidate, Snapshot};

/// Why an image could not be written.
#[derive(Debug, Error)]
pub enum ImageError {
    /// The file cannot be created.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("{path}: png: {message}")]
    Png {
        /// The file.
        path: String,
        /// The encoder's message.
        message: String,
    },
    /// The buffer does not match the size.
    #[error("buffer of {len} for {width}x{height}")]
    Size {
        /// Buffer length.
        len: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
}

/// Camera parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraConfig {
    /// Pinhole intrinsics (also the image size).
    pub intrinsics: Intrinsics,
    /// The camera's optical frame in the body frame.
    pub body_from_camera: Pose,
    /// Nearest valid depth (m).
    pub depth_min_m: f64,
    /// Farthest valid depth (m): beyond it depth is invalid.
    pub depth_max_m: f64,
    /// `k` of the depth noise `σ = k·z²` (1/m); 0 for exact depth.
    pub depth_noise_k: f64,
    /// Relative depth jump that marks a depth edge (invalid), plus 5 cm.
    pub edge_jump_fraction: f64,
    /// Farthest surface drawn in colour (m).
    pub render_range_m: f64,
    /// Seed of the depth noise.
    pub seed: u64,
    /// Worker threads for rendering (1 = the calling thread only).
    pub threads: usize,
}

impl Default for CameraConfig {
    fn default() -> Self {
        let f = 448.0 / 36f64.to_radians().tan();
        CameraConfig {
            intrinsics: Intrinsics {
                fx: f,
                fy: f,
                cx: 448.0,
                cy: 448.0,
                width: 896,
                height: 896,
            },
            body_from_camera: forward_camera_mount(Vector3::new(0.10, 0.0, 0.05))
                .expect("a constant rotation matrix is a valid pose"),
            depth_min_m: 0.3,
            depth_max_m: 35.0,
            depth_noise_k: 0.1 / (f * 0.12),
            edge_jump_fraction: 0.08,
            render_range_m: 400.0,
            seed: 0,
            threads: 1,
        }
    }
}

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// sRGB, `[r, g, b]` per pixel, row-major.
    pub rgb: Vec<u8>,
    /// z-depth (m), NaN where invalid, row-major.
    pub depth_m: Vec<f32>,
    /// Instance id per pixel (metrics only).
    pub instance: Vec<u32>,
    /// Capture time.
    pub stamp: Nanos,
    /// The camera pose used (ground truth).
    pub world_from_camera: Pose,
}

const SUN: Vector3<f64> = Vector3::new(0.35, 0.25, 0.9);
const SKY_HORIZON: [f64; 3] = [205.0, 222.0, 240.0];
const SKY_ZENITH: [f64; 3] = [95.0, 150.0, 225.0];
const FOG_RANGE_M: f64 = 350.0;
/// Side of the pixel tiles that share one candidate list.
const TILE: usize = 16;

fn sky_color(dir: Vector3<f64>) -> [f64; 3] {
    let f = dir.z.clamp(0.0, 1.0).sqrt();
    [0, 1, 2].map(|i| SKY_HORIZON[i] + (SKY_ZENITH[i] - SKY_HORIZON[i]) * f)
}

/// A box nearer the camera than this (m) may be hit by any pixel's ray
/// (its hits can be at any tiny range, even 0 from inside).
const NEAR_BOX_M: f64 = 1e-3;

/// The pixels (inclusive column and row ranges) whose centre rays may meet
/// an axis-aligned box, widened by a pixel against rounding.
#[derive(Debug, Clone)]
struct PixelRect {
    columns: Span,
    rows: Span,
}

/// Inclusive pixel indices `first..=last`; empty when `first > last`.
#[derive(Debug, Clone, Copy)]
struct Span {
    first: usize,
    last: usize,
}

impl Span {
    const ALL: Span = Span {
        first: 0,
        last: usize::MAX,
    };
    const EMPTY: Span = Span { first: 1, last: 0 };

    #[inline]
    fn contains(self, i: usize) -> bool {
        self.first <= i && i <= self.last
    }
}

/// What [`PixelRect::of`] needs of the camera.
struct Projector {
    origin: Vector3<f64>,
    rotation: Matrix3<f64>,
    k: Intrinsics,
    /// Every point a pixel's ray reaches beyond [`NEAR_BOX_M`] lies at
    /// least this far (m) in front of the camera plane.
    z_clip_m: f64,
}

impl Projector {
    fn new(origin: Vector3<f64>, rotation: Matrix3<f64>, k: Intrinsics) -> Self {
        // The ray of largest angle to the axis goes through an image
        // corner; a point at range r along a ray lies r·cos(angle) in front.
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        let cos_min = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .map(|(u, v)| {
                let (su, sv) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
                1.0 / (su * su + sv * sv + 1.0).sqrt()
            })
            .into_iter()
            .fold(1.0, f64::min);
        Projector {
            origin,
            rotation,
            k,
            z_clip_m: 0.5 * NEAR_BOX_M * cos_min,
        }
    }
}

impl PixelRect {
    /// The bounding rectangle of the box's image: its corners in front of
    /// the plane `z = z_clip` and, where an edge crosses that plane, the
    /// crossing, projected. The box is convex, so its part beyond the
    /// plane (all that a pixel ray can reach) projects inside the hull of
    /// those points. A box within [`NEAR_BOX_M`] of the camera may cover
    /// any pixel.
    fn of(bounds: &Aabb, camera: &Projector) -> PixelRect {
        let everywhere = PixelRect {
            columns: Span::ALL,
            rows: Span::ALL,
        };
        let gap_m = camera
            .origin
            .sup(&bounds.min)
            .inf(&bounds.max)
            .metric_distance(&camera.origin);
        if gap_m.is_nan() || gap_m < NEAR_BOX_M {
            return everywhere;
        }
        // Corner `i` takes max x, y, z where bits 0, 1, 2 of `i` are set;
        // in the optical frame (x right, y down, z forward; the matrix's
        // columns are those axes in the world).
        let r = camera.rotation;
        let corners: [Vector3<f64>; 8] = std::array::from_fn(|i| {
            let p = Vector3::new(
                if i & 1 == 0 {
                    bounds.min.x
                } else {
                    bounds.max.x
                },
                if i & 2 == 0 {
                    bounds.min.y
                } else {
                    bounds.max.y
                },
                if i & 4 == 0 {
                    bounds.min.z
                } else {
                    bounds.max.z
                },
            ) - camera.origin;
            Vector3::new(
                p.dot(&r.column(0)),
                p.dot(&r.column(1)),
                p.dot(&r.column(2)),
            )
        });
        if corners.iter().any(|c| !c.is_finite()) {
            return everywhere;
        }
        let k = &camera.k;
        let z_clip = camera.z_clip_m;
        let (mut u_min, mut u_max) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut v_min, mut v_max) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut finite = true;
        let mut extend = |x: f64, y: f64, z: f64| {
            let u = k.cx + k.fx * x / z;
            let v = k.cy + k.fy * y / z;
            // min and max would drop a NaN silently.
            finite &= u.is_finite() && v.is_finite();
            u_min = u_min.min(u);
            u_max = u_max.max(u);
            v_min = v_min.min(v);
            v_max = v_max.max(v);
        };
        for (i, a) in corners.iter().enumerate() {
            if a.z >= z_clip {
                extend(a.x, a.y, a.z);
            }
            // The 12 edges: corner i to the corner one bit above it.
            for bit in [1, 2, 4] {
                if i & bit != 0 {
                    continue;
                }
                let b = corners[i | bit];
                if (a.z >= z_clip) != (b.z >= z_clip) {
                    let s = (z_clip - a.z) / (b.z - a.z);
                    let p = *a + (b - *a) * s;
                    extend(p.x, p.y, z_clip);
                }
            }
        }
        if !finite {
            return everywhere;
        }
        // Pixel `u`'s centre ray projects to u + 0.5; one pixel of margin.
        // No point in front (u_min = ∞, u_max = −∞): an empty span.
        let range = |lo: f64, hi: f64, size: u32| {
            let size = f64::from(size);
            let first = (lo - 1.5).floor().clamp(-1.0, size + 1.0);
            let last = (hi + 0.5).ceil().clamp(-1.0, size + 1.0);
            if first > last || last < 0.0 || first > size {
                return Span::EMPTY;
            }
            Span {
                first: first.max(0.0) as usize,
                last: last as usize,
            }
        };
        PixelRect {
            columns: range(u_min, u_max, k.width),
            rows: range(v_min, v_max, k.height),
        }
    }

    /// Whether it shares a pixel with columns `u0..u1` and rows `v0..v1`.
    fn meets(&self, u0: usize, u1: usize, v0: usize, v1: usize) -> bool {
        self.columns.first < u1
            && self.columns.last >= u0
            && self.rows.first < v1
            && self.rows.last >= v0
    }
}

/// Renders the scene snapshot from `world_from_body` at `stamp`.
pub fn render(
    config: &CameraConfig,
    snapshot: &Snapshot<'_>,
    world_from_body: &Pose,
    stamp: Nanos,
) -> RgbdFrame {
    let k = config.intrinsics;
    let width = k.width as usize;
    let height = k.height as usize;
    let world_from_camera = world_from_body.compose(&config.body_from_camera);
    let origin = world_from_camera.translation();
    let rotation = world_from_camera
        .rotation()
        .to_rotation_matrix()
        .into_inner();
    let sun = SUN.normalize();
    let (inv_fx, inv_fy) = (1.0 / k.fx, 1.0 / k.fy);
    let ray_cam =
        |u: f64, v: f64| Vector3::new((u - k.cx) * inv_fx, (v - k.cy) * inv_fy, 1.0).normalize();
    // Pixel-centre ray slopes, once per column and row.
    let slope_u: Vec<f64> = (0..width)
        .map(|u| (u as f64 + 0.5 - k.cx) * inv_fx)
        .collect();
    let slope_v: Vec<f64> = (0..height)
        .map(|v| (v as f64 + 0.5 - k.cy) * inv_fy)
        .collect();
    let projector = Projector::new(origin, rotation, k);
    // One band of TILE rows (`rgb`, `true_depth`, `instance` are its
    // slices of the frame's buffers; sky is what they start as, bar the
    // colour): per TILE × TILE tile, the primitives its cone of rays may
    // hit, then each pixel among those only.
    let shade_band = |band: usize, rgb: &mut [u8], true_depth: &mut [f32], instance: &mut [u32]| {
        let mut candidates = Vec::new();
        let mut in_tile: Vec<(Candidate, PixelRect)> = Vec::new();
        let mut row: Vec<Candidate> = Vec::new();
        let mut row_columns: Vec<Span> = Vec::new();
        let v0 = band * TILE;
        let rows = true_depth.len() / width.max(1);
        for u0 in (0..width).step_by(TILE) {
            let u1 = (u0 + TILE).min(width);
            let v1 = v0 + rows;
            let axis = rotation * ray_cam((u0 + u1) as f64 * 0.5, (v0 + v1) as f64 * 0.5);
            let corners = [
                (u0 as f64, v0 as f64),
                (u1 as f64, v0 as f64),
                (u0 as f64, v1 as f64),
                (u1 as f64, v1 as f64),
            ]
            .map(|(u, v)| rotation * ray_cam(u, v));
            let half = cone_half_angle(axis, corners) + 1e-6;
            snapshot.cone_candidates(origin, axis, half, config.render_range_m, &mut candidates);
            // The cone test is loose (bounding spheres, a round cone round a
            // square tile): most candidates cover only part of the tile, or
            // none of it. Keep those whose pixel rectangle meets the tile,
            // in their order (the order settles exact ties).
            in_tile.clear();
            for c in &candidates {
                let rect = PixelRect::of(&snapshot.candidate_bounds(c), &projector);
                if rect.meets(u0, u1, v0, v1) {
                    in_tile.push((*c, rect));
                }
            }
            for r in 0..rows {
                let v = v0 + r;
                let sv = slope_v[v];
                row.clear();
                row_columns.clear();
                for (c, rect) in &in_tile {
                    if rect.rows.contains(v) {
                        row.push(*c);
                        row_columns.push(rect.columns);
                    }
                }
                // R·(su, sv, 1) = su·R₀ + (sv·R₁ + R₂), normalised; for the
                // row's pixels of the tile at once, a loop the compiler can
                // vectorise (the same operations, so the same bits).
                let row_base = sv * rotation.column(1) + rotation.column(2);
                let columns = u1 - u0;
                // The cosine between the ray and the optical axis: z-depth
                // = range · cos_axis.
                let mut cos_axis = [0.0; TILE];
                for (c, su) in cos_axis.iter_mut().zip(&slope_u[u0..u1]) {
                    *c = 1.0 / (su * su + sv * sv + 1.0).sqrt();
                }
                let mut dirs = [Vector3::zeros(); TILE];
                for ((d, su), c) in dirs.iter_mut().zip(&slope_u[u0..u1]).zip(&cos_axis) {
                    *d = (*su * rotation.column(0) + row_base) * *c;
                }
                for j in 0..columns {
                    let u = u0 + j;
                    let (dir, cos_axis) = (dirs[j], cos_axis[j]);
                    // A candidate whose rectangle misses this pixel cannot
                    // be hit by its ray: skipping it gives the same hit.
                    let hit =
                        snapshot.cast_among_where(&row, origin, dir, config.render_range_m, |i| {
                            row_columns[i].contains(u)
                        });
                    let i = r * width + u;
                    let out = &mut rgb[3 * i..3 * i + 3];
                    let Some(hit) = hit else {
                        for (o, c) in out.iter_mut().zip(sky_color(dir)) {
                            *o = c as u8;
                        }
                        continue;
                    };
                    let lambert = hit.normal.dot(&sun).max(0.0);
                    let light = 0.45 + 0.55 * lambert;
                    // Fog x/(1+x) with x = range/350 m: the shape of
                    // 1 − e^(−x) without the exponential; it takes the
                    // horizon colour.
                    let x = hit.range_m / FOG_RANGE_M;
                    let fog = x / (1.0 + x);
                    for ((o, surface), sky) in out.iter_mut().zip(hit.color).zip(SKY_HORIZON) {
                        let c = f64::from(surface) * light;
                        // `as u8` saturates; + 0.5 rounds the non-negative value.
                        *o = (c + (sky - c) * fog + 0.5) as u8;
                    }
                    true_depth[i] = (hit.range_m * cos_axis) as f32;
                    instance[i] = hit.instance;
                }
            }
        }
    };
    let n = width * height;
    let mut rgb = vec![0u8; n * 3];
    // The true z-depth (∞ for sky) until the depth pass below turns it,
    // row by row, into the measured depth.
    let mut depth_m = vec![f32::INFINITY; n];
    let mut instance = vec![SKY_ID; n];
    let band_px = (TILE * width).max(1);
    let bands: Vec<_> = rgb
        .chunks_mut(3 * band_px)
        .zip(depth_m.chunks_mut(band_px))
        .zip(instance.chunks_mut(band_px))
        .enumerate()
        .collect();
    let threads = config.threads.clamp(1, 64);
    if threads == 1 || bands.len() < 2 {
        for (band, ((rgb, depth), ids)) in bands {
            shade_band(band, rgb, depth, ids);
        }
    } else {
        let per_thread = bands.len().div_ceil(threads);
        let mut groups: Vec<Vec<_>> = Vec::new();
        for (i, b) in bands.into_iter().enumerate() {
            if i % per_thread == 0 {
                groups.push(Vec::new());
            }
            if let Some(g) = groups.last_mut() {
                g.push(b);
            }
        }
        std::thread::scope(|scope| {
            for group in groups {
                let shade_band = &shade_band;
                scope.spawn(move || {
                    for (band, ((rgb, depth), ids)) in group {
                        shade_band(band, rgb, depth, ids);
                    }
                });
            }
        });
    }
    // Depth validity, edges and noise, in place: row v's true depths and
    // row v − 1's are kept aside (`here`, `above`) before they are
    // overwritten; row v + 1 is still the true depth in the frame.
    let jump = config.edge_jump_fraction as f32;
    let (z_min, z_max) = (config.depth_min_m as f32, config.depth_max_m as f32);
    let noise = PixelNoise::new(config.seed, stamp as u64, width);
    let is_edge = |z: f32, zn: f32| !zn.is_finite() || (z - zn).abs() > jump * z.min(zn) + 0.05;
    let mut above = vec![f32::INFINITY; width];
    let mut here = vec![f32::INFINITY; width];
    for v in 0..height {
        here.copy_from_slice(&depth_m[v * width..(v + 1) * width]);
        for u in 0..width {
            let i = v * width + u;
            let z = here[u];
            depth_m[i] = f32::NAN;
            if !(z >= z_min && z <= z_max) {
                continue;
            }
            let edge = (u > 0 && is_edge(z, here[u - 1]))
                || (u + 1 < width && is_edge(z, here[u + 1]))
                || (v > 0 && is_edge(z, above[u]))
                || (v + 1 < height && is_edge(z, depth_m[i + width]));
            if edge {
                continue;
            }
            let zd = f64::from(z);
            let sigma = config.depth_noise_k * zd * zd;
            let noisy = zd + sigma * noise.gaussian(u, v);
            depth_m[i] = noisy.max(config.depth_min_m) as f32;
        }
        std::mem::swap(&mut above, &mut here);
    }
    RgbdFrame {
        width: k.width,
        height: k.height,
        rgb,
        depth_m,
        instance,
        stamp,
        world_from_camera,
    }
}

/// `hash_gaussian_fast(seed, stamp, u, v)` for every pixel of a frame, with
/// the hash's rounds that do not depend on the row done once: `hash3`
/// folds its arguments in one by one (a SplitMix64 finaliser after each),
/// so the seed's and the stamp's rounds are the frame's and the column's
/// round is the column's, leaving one round per pixel instead of four.
/// The values are the same bits (tested against `hash_gaussian_fast`).
struct PixelNoise {
    /// The state after the seed, stamp and column rounds, per column.
    column: Vec<u64>,
}

impl PixelNoise {
    // The constants of `crate::rng::hash3`.
    const SEED: u64 = 0x51_7CC1_B727_220A;
    const A: u64 = 0x9E37_79B9_7F4A_7C15;
    const B: u64 = 0xC2B2_AE3D_27D4_EB4F;
    const C: u64 = 0x1656_67B1_9E37_79F9;

    fn new(seed: u64, stamp: u64, width: usize) -> Self {
        let frame = mix64(mix64(seed ^ Self::SEED) ^ stamp.wrapping_mul(Self::A));
        PixelNoise {
            column: (0..width as u64)
                .map(|u| mix64(frame ^ u.wrapping_mul(Self::B)))
                .collect(),
        }
    }

    /// As `hash_gaussian_fast(seed, stamp, u, v)`.
    #[inline]
    fn gaussian(&self, u: usize, v: usize) -> f64 {
        let h = mix64(self.column[u] ^ (v as u64).wrapping_mul(Self::C));
        let sum = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
        // Four uniforms on [0, 1): mean 2, variance 4/12.
        (sum as f64 / 65_536.0 - 2.0) * 3f64.sqrt()
    }
}

impl RgbdFrame {
    /// The depth as the edge's lifting input.
    pub fn depth_frame(
        &self,
    ) -> Result<fly0_edge::lift::DepthFrame, fly0_edge::camera::CameraError> {
        fly0_edge::lift::DepthFrame::new(self.width, self.height, self.depth_m.clone())
    }

    /// Fraction of pixels with valid depth.
    pub fn valid_depth_fraction(&self) -> f64 {
        let valid = self.depth_m.iter().filter(|d| d.is_finite()).count();
        valid as f64 / self.depth_m.len().max(1) as f64
    }
}

fn png_file(path: &Path) -> Result<BufWriter<std::fs::File>, ImageError> {
    std::fs::File::create(path)
        .map(BufWriter::new)
        .map_err(|source| ImageError::Io {
            path: path.display().to_string(),
            source,
        })
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), ImageError> {
    let png_error = |e: png::EncodingError| ImageError::Png {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let mut encoder = png::Encoder::new(png_file(path)?, width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().map_err(png_error)?;
    writer.write_image_data(data).map_err(png_error)?;
    writer.finish().map_err(png_error)
}

/// Writes 8-bit sRGB as a PNG.
pub fn write_rgb_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ImageError> {
    if rgb.len() != width as usize * height as usize * 3 {
        return Err(ImageError::Size {
            len: rgb.len(),
            width,
            height,
        });
    }
    write_png(
        path,
        width,
        height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        rgb,
    )
}

/// Writes depth as a 16-bit grey PNG in millimetres (0 = invalid), the
/// usual depth-image convention (saturates at 65.535 m).
pub fn write_depth_png(
    path: &Path,
    width: u32,
    height: u32,
    depth_m: &[f32],
) -> Result<(), ImageError> {
    let mm = depth_m.iter().map(|d| {
        if d.is_finite() && *d > 0.0 {
            (f64::from(*d) * 1000.0).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        }
    });
    write_grey16_png(path, width, height, depth_m.len(), mm)
}

/// Writes the instance buffer as a 16-bit grey PNG (ids above 65535
/// saturate).
pub fn write_instance_png(
    path: &Path,
    width: u32,
    height: u32,
    instance: &[u32],
) -> Result<(), ImageError> {
    let ids = instance
        .iter()
        .map(|id| u16::try_from(*id).unwrap_or(u16::MAX));
    write_grey16_png(path, width, height, instance.len(), ids)
}

/// A 16-bit grey PNG of `len` samples, which must be `width × height`.
fn write_grey16_png(
    path: &Path,
    width: u32,
    height: u32,
    len: usize,
    samples: impl Iterator<Item = u16>,
) -> Result<(), ImageError> {
    if len != width as usize * height as usize {
        return Err(ImageError::Size { len, width, height });
    }
    let bytes: Vec<u8> = samples.flat_map(u16::to_be_bytes).collect();
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{object_id, Class, Scene, SceneKind, SceneObject, GROUND_ID};
    use crate::trace::Tracer;
    use nalgebra::UnitQuaternion;

    fn wall_scene(distance_m: f64) -> Scene {
        // A 20 m wide, 20 m tall wall whose near face is `distance_m` ahead
        // of the camera (the camera sits 0.10 m ahead of the body origin).
        Scene {
            name: "wall".into(),
            kind: SceneKind::Custom,
            seed: None,
            extent_m: [100.0, 100.0],
            objects: vec![SceneObject::new(
                Class::Building,
                [0.10 + distance_m + 1.0, 0.0, 0.0],
                0.0,
                [2.0, 20.0, 20.0],
            )],
        }
    }

    fn small(config: CameraConfig) -> CameraConfig {
        let f = 64.0 / 36f64.to_radians().tan();
        CameraConfig {
            intrinsics: Intrinsics {
                fx: f,
                fy: f,
                cx: 64.0,
                cy: 64.0,
                width: 128,
                height: 128,
            },
            ..config
        }
    }

    #[test]
    fn known_box_at_known_distance_gives_known_depth() {
        let scene = wall_scene(8.0);
        let tracer = Tracer::new(&scene);
        let config = small(CameraConfig {
            depth_noise_k: 0.0,
            ..CameraConfig::default()
        });
        // Body 9.95 m up, facing east; camera 10 m up: the wall fills the view.
        let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 9.95), 0.0).expect("pose");
        let frame = render(&config, &tracer.at(0.0), &body, 0);
        let centre = 64 * 128 + 64;
        // z-depth is the same across a fronto-parallel wall.
        for i in [centre, 10 * 128 + 10, 100 * 128 + 30] {
            assert!(
                (frame.depth_m[i] - 8.0).abs() < 1e-4,
                "pixel {i}: {}",
                frame.depth_m[i]
            );
            assert_eq!(frame.instance[i], object_id(0));
        }
        // Noise on: the mean stays at the true depth and the spread is k·z².
        let noisy = small(CameraConfig::default());
        let frame = render(&noisy, &tracer.at(0.0), &body, 7);
        let vals: Vec<f64> = frame
            .depth_m
            .iter()
            .filter(|d| d.is_finite())
            .map(|d| f64::from(*d))
            .collect();
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        let var = vals.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / vals.len() as f64;
        let sigma = noisy.depth_noise_k * 64.0;
        assert!((mean - 8.0).abs() < 0.01, "mean {mean}");
        assert!(
            (var.sqrt() - sigma).abs() < 0.2 * sigma,
            "sd {} vs {sigma}",
            var.sqrt()
        );
    }

    #[test]
    fn far_sky_and_edges_are_invalid() {
        // Wall at 40 m: beyond the 35 m limit, still drawn in colour.
        let scene = wall_scene(40.0);
        let tracer = Tracer::new(&scene);
        let config = small(CameraConfig::default());
        let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 10.0), 0.0).expect("pose");
        let frame = render(&config, &tracer.at(0.0), &body, 0);
        let centre = 64 * 128 + 64;
        assert_eq!(frame.instance[centre], object_id(0));
        assert!(frame.depth_m[centre].is_nan());
        // Looking up: sky, invalid depth, sky id.
        let up = Pose::new(
            Vector3::new(0.0, 0.0, 2.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -1.2),
        )
        .expect("pose");
        let frame = render(&config, &tracer.at(0.0), &up, 0);
        assert_eq!(frame.instance[5 * 128 + 64], SKY_ID);
        assert!(frame.depth_m[5 * 128 + 64].is_nan());
        // A wall edge: the wall's side edge at 8 m leaves a column of holes.
        let scene = Scene {
            objects: vec![SceneObject::new(
                Class::Building,
                [9.1, 10.0, 0.0],
                0.0,
                [2.0, 20.0, 20.0],
            )],
            ..wall_scene(8.0)
        };
        let tracer = Tracer::new(&scene);
        let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 3.0), 0.0).expect("pose");
        let frame = render(
            &small(CameraConfig {
                depth_noise_k: 0.0,
                ..CameraConfig::default()
            }),
            &tracer.at(0.0),
            &body,
            0,
        );
        let row = 40 * 128;
        let edge = (0..127)
            .find(|&u| frame.instance[row + u] != frame.instance[row + u + 1])
            .expect("an edge in the row");
        assert!(frame.depth_m[row + edge].is_nan() || frame.depth_m[row + edge + 1].is_nan());
        let ground = (0..128 * 128).find(|&i| frame.instance[i] == GROUND_ID);
        assert!(ground.is_some());
    }

    #[test]
    fn threads_do_not_change_the_frame() {
        let scene = crate::scene::generate::generate(SceneKind::Street, 2).expect("gen");
        let tracer = Tracer::new(&scene);
        let body = Pose::from_position_yaw(Vector3::new(0.0, 0.0, 2.0), 0.3).expect("pose");
        let one = render(&small(CameraConfig::default()), &tracer.at(1.0), &body, 5);
        let two = render(
            &small(CameraConfig {
                threads: 3,
                ..CameraConfig::default()
            }),
            &tracer.at(1.0),
            &body,
            5,
        );
        assert_eq!(one.rgb, two.rgb);
        assert_eq!(one.instance, two.instance);
        assert!(one
            .depth_m
            .iter()
            .zip(&two.depth_m)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(one.depth_frame().is_ok());
    }

    /// The renderer as it was before the per-pixel culling and the
    /// hoisted noise hash (kept as the oracle): per 16 × 16 tile the cone's
    /// candidate list, every pixel cast among all of it, then shading and
    /// the depth pass written out plainly. The frames must stay equal bit
    /// for bit: the simulated MLLM is calibrated on these pixels and the
    /// flight determinism tests on them. (Not the full-BVH `cast`: where
    /// two surfaces tie exactly, such as overlapping road slabs, the tile's
    /// sorted list decides which instance is seen, and that is the frame
    /// everything downstream was tuned on.)
    fn render_reference(
        config: &CameraConfig,
        snapshot: &Snapshot<'_>,
        world_from_body: &Pose,
        stamp: Nanos,
    ) -> RgbdFrame {
        let k = config.intrinsics;
        let (width, height) = (k.width as usize, k.height as usize);
        let world_from_camera = world_from_body.compose(&config.body_from_camera);
        let origin = world_from_camera.translation();
        let rotation = world_from_camera
            .rotation()
            .to_rotation_matrix()
            .into_inner();
        let sun = SUN.normalize();
        let (inv_fx, inv_fy) = (1.0 / k.fx, 1.0 / k.fy);
        let ray_cam = |u: f64, v: f64| {
            Vector3::new((u - k.cx) * inv_fx, (v - k.cy) * inv_fy, 1.0).normalize()
        };
        let n = width * height;
        let mut rgb = vec![0u8; n * 3];
        let mut true_depth = vec![f32::INFINITY; n];
        let mut instance = vec![SKY_ID; n];
        let mut candidates = Vec::new();
        for v0 in (0..height).step_by(TILE) {
            let v1 = (v0 + TILE).min(height);
            for u0 in (0..width).step_by(TILE) {
                let u1 = (u0 + TILE).min(width);
                let axis = rotation * ray_cam((u0 + u1) as f64 * 0.5, (v0 + v1) as f64 * 0.5);
                let corners = [(u0, v0), (u1, v0), (u0, v1), (u1, v1)]
                    .map(|(u, v)| rotation * ray_cam(u as f64, v as f64));
                let half = cone_half_angle(axis, corners) + 1e-6;
                snapshot.cone_candidates(
                    origin,
                    axis,
                    half,
                    config.render_range_m,
                    &mut candidates,
                );
                for v in v0..v1 {
                    for u in u0..u1 {
                        let su = (u as f64 + 0.5 - k.cx) * inv_fx;
                        let sv = (v as f64 + 0.5 - k.cy) * inv_fy;
                        let cos_axis = 1.0 / (su * su + sv * sv + 1.0).sqrt();
                        let dir = (su * rotation.column(0)
                            + (sv * rotation.column(1) + rotation.column(2)))
                            * cos_axis;
                        let i = v * width + u;
                        match snapshot.cast_among(&candidates, origin, dir, config.render_range_m) {
                            None => {
                                let sky = sky_color(dir).map(|c| c as u8);
                                rgb[3 * i..3 * i + 3].copy_from_slice(&sky);
                            }
                            Some(hit) => {
                                let light = 0.45 + 0.55 * hit.normal.dot(&sun).max(0.0);
                                let x = hit.range_m / FOG_RANGE_M;
                                let fog = x / (1.0 + x);
                                for c in 0..3 {
                                    let lit = f64::from(hit.color[c]) * light;
                                    rgb[3 * i + c] =
                                        (lit + (SKY_HORIZON[c] - lit) * fog + 0.5) as u8;
                                }
                                true_depth[i] = (hit.range_m * cos_axis) as f32;
                                instance[i] = hit.instance;
                            }
                        }
                    }
                }
            }
        }
        let mut depth_m = vec![f32::NAN; n];
        let jump = config.edge_jump_fraction as f32;
        let is_edge = |z: f32, zn: f32| !zn.is_finite() || (z - zn).abs() > jump * z.min(zn) + 0.05;
        for v in 0..height {
            for u in 0..width {
                let i = v * width + u;
                let z = true_depth[i];
                if !(z >= config.depth_min_m as f32 && z <= config.depth_max_m as f32) {
                    continue;
                }
                let mut neighbours = Vec::new();
                if u > 0 {
                    neighbours.push(i - 1);
                }
                if u + 1 < width {
                    neighbours.push(i + 1);
                }
                if v > 0 {
                    neighbours.push(i - width);
                }
                if v + 1 < height {
                    neighbours.push(i + width);
                }
                if neighbours.iter().any(|&j| is_edge(z, true_depth[j])) {
                    continue;
                }
                let zd = f64::from(z);
                let sigma = config.depth_noise_k * zd * zd;
                let g =
                    crate::rng::hash_gaussian_fast(config.seed, stamp as u64, u as u64, v as u64);
                depth_m[i] = (zd + sigma * g).max(config.depth_min_m) as f32;
            }
        }
        RgbdFrame {
            width: k.width,
            height: k.height,
            rgb,
            depth_m,
            instance,
            stamp,
            world_from_camera,
        }
    }

    fn assert_same_frame(a: &RgbdFrame, b: &RgbdFrame, what: &str) {
        assert_eq!((a.width, a.height), (b.width, b.height), "{what}");
        let first_rgb = a.rgb.iter().zip(&b.rgb).position(|(x, y)| x != y);
        assert_eq!(first_rgb, None, "{what}: rgb byte differs");
        let first_id = a.instance.iter().zip(&b.instance).position(|(x, y)| x != y);
        assert_eq!(first_id, None, "{what}: instance differs");
        let first_depth =
            (a.depth_m.iter().zip(&b.depth_m)).position(|(x, y)| x.to_bits() != y.to_bits());
        assert_eq!(first_depth, None, "{what}: depth differs");
        assert_eq!(a.world_from_camera, b.world_from_camera, "{what}");
    }

    /// A camera of `width × height` px with the default 72° field (focal
    /// length scaled) and the principal point at `centre` (fractions).
    fn sized(width: u32, height: u32, centre: [f64; 2], seed: u64) -> CameraConfig {
        let f = f64::from(width) * 0.5 / 36f64.to_radians().tan();
        CameraConfig {
            intrinsics: Intrinsics {
                fx: f,
                fy: f,
                cx: f64::from(width) * centre[0],
                cy: f64::from(height) * centre[1],
                width,
                height,
            },
            seed,
            ..CameraConfig::default()
        }
    }

    /// The fast renderer gives the reference's frame, bit for bit, on
    /// poses that see sky, open ground, road slabs, thin poles and posts
    /// close by, building edges (depth holes), moving people and bicycles,
    /// from near the ground, looking down, rolled, and with image sizes
    /// that are not whole tiles.
    #[test]
    fn frames_equal_the_reference_renderer() {
        let mut rng = crate::rng::Rng::new(21);
        for (kind, seed) in [
            (SceneKind::Campus, 1),
            (SceneKind::Park, 3),
            (SceneKind::Street, 2),
        ] {
            let scene = crate::scene::generate::generate(kind, seed).expect("gen");
            let tracer = Tracer::new(&scene);
            // Hand-picked: level at 3 m (the benchmark pose), at 0.4 m,
            // straight down from 25 m, up at the sky, then random ones.
            let mut poses = vec![
                (
                    Vector3::new(0.0, -5.0, 3.0),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.57),
                ),
                (
                    Vector3::new(1.0, 2.0, 0.4),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.6),
                ),
                (
                    Vector3::new(3.0, -2.0, 25.0),
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.5),
                ),
                (
                    Vector3::new(0.0, 0.0, 2.0),
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.9),
                ),
            ];
            for _ in 0..6 {
                let [ex, ey] = scene.extent_m;
                poses.push((
                    Vector3::new(
                        rng.range(-0.4 * ex, 0.4 * ex),
                        rng.range(-0.4 * ey, 0.4 * ey),
                        rng.range(0.4, 12.0),
                    ),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.range(-3.2, 3.2))
                        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rng.range(-0.6, 1.0))
                        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rng.range(-0.3, 0.3)),
                ));
            }
            for (i, (position, rotation)) in poses.into_iter().enumerate() {
                let body = Pose::new(position, rotation).expect("pose");
                let config = match i % 3 {
                    0 => sized(256, 256, [0.5, 0.5], i as u64),
                    1 => sized(200, 150, [0.47, 0.55], i as u64),
                    _ => sized(224, 224, [0.5, 0.5], i as u64),
                };
                let snapshot = tracer.at(0.8 * i as f64);
                let stamp = 1_000_000_007 * i as i64;
                let fast = render(&config, &snapshot, &body, stamp);
                let reference = render_reference(&config, &snapshot, &body, stamp);
                assert_same_frame(&fast, &reference, &format!("{kind:?} pose {i}"));
            }
        }
    }

    /// The per-column split of the noise hash gives `hash_gaussian_fast`'s
    /// bits.
    #[test]
    fn pixel_noise_is_hash_gaussian_fast() {
        let mut rng = crate::rng::Rng::new(5);
        for _ in 0..200 {
            let (seed, stamp) = (rng.next_u64(), rng.next_u64());
            let noise = PixelNoise::new(seed, stamp, 900);
            for _ in 0..20 {
                let (u, v) = (rng.below(900), rng.below(5000));
                let want = crate::rng::hash_gaussian_fast(seed, stamp, u as u64, v as u64);
                assert_eq!(noise.gaussian(u, v).to_bits(), want.to_bits());
            }
        }
    }

    /// The same at the full 896 × 896 size on the benchmark's frame.
    #[test]
    fn full_size_frame_equals_the_reference_renderer() {
        let scene = crate::scene::generate::generate(SceneKind::Campus, 1).expect("gen");
        let tracer = Tracer::new(&scene);
        let body = Pose::from_position_yaw(Vector3::new(0.0, -5.0, 3.0), 1.57).expect("pose");
        let config = CameraConfig::default();
        let fast = render(&config, &tracer.at(1.0), &body, 3);
        let reference = render_reference(&config, &tracer.at(1.0), &body, 3);
        assert_same_frame(&fast, &reference, "896 x 896");
    }

    #[test]
    fn png_files_are_written() {
        let dir = std::env::temp_dir().join(format!("fly0-sim-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let rgb = vec![10u8; 4 * 3 * 3];
        write_rgb_png(&dir.join("rgb.png"), 4, 3, &rgb).expect("rgb");
        write_depth_png(&dir.join("d.png"), 4, 3, &[1.5f32; 12]).expect("depth");
        write_instance_png(&dir.join("i.png"), 4, 3, &[7u32; 12]).expect("ids");
        assert!(write_rgb_png(&dir.join("bad.png"), 5, 3, &rgb).is_err());
        let bytes = std::fs::read(dir.join("d.png")).expect("read");
        assert_eq!(&bytes[1..4], b"PNG");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
