//! The calibration check: generated scenes, frames rendered looking at
//! objects, clauses built for known instances from the instance buffer
//! (allowed here: this is the evaluator, not the model), each frame sent
//! through [`SimMllm::respond`] as the cloud would send it (JPEG data URL,
//! the proto prompt, `json_schema`, 128 tokens), and the answers scored
//! against the instance buffer.
//!
//! * **Truth point**: the instance pixel nearest the centroid of the
//!   instance's visible pixels.
//! * **Point accuracy @20 px, recall @50 px, mean and median pixel
//!   error**: over the answers the contract parser accepts.
//! * **Invalid**: answers the parser rejects, over all answers.
//! * **Wrong instance**: over frames where the class repeats (another
//!   visible instance of ≥ 150 px), answers whose point lies on another
//!   instance of the class.

use fly0_edge::geometry::Pose;
use fly0_proto::{parse_grounding, ImageSize, Relation};
use nalgebra::Vector3;
use serde_json::{json, Value};
use thiserror::Error;

use super::answer::qwen_resized;
use super::clause::nouns_for;
use super::image::{encode_jpeg, jpeg_data_url};
use super::profile::{Convention, Profile};
use super::SimMllm;
use crate::camera::{render, CameraConfig, RgbdFrame};
use crate::rng::Rng;
use crate::scene::generate::generate;
use crate::scene::{object_id, object_index, Class, Scene, SceneKind};
use crate::trace::Tracer;

/// Why calibration could not run.
#[derive(Debug, Error)]
pub enum CalibrateError {
    /// Scene generation failed.
    #[error("scene: {0}")]
    Scene(#[from] crate::scene::generate::GenerateError),
    /// A pose was not valid.
    #[error("pose: {0}")]
    Pose(String),
    /// Encoding a frame failed.
    #[error("{0}")]
    Jpeg(#[from] super::image::EncodeError),
}

/// Calibration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrateOptions {
    /// Frames to score.
    pub frames: usize,
    /// Seed of scenes, viewpoints, clauses and the model.
    pub seed: u64,
    /// Render threads.
    pub threads: usize,
    /// JPEG quality of the frames (the edge's encoder setting).
    pub jpeg_quality: u8,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            frames: 200,
            seed: 0,
            threads: 1,
            jpeg_quality: 85,
        }
    }
}

/// What was measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The profile.
    pub profile: Profile,
    /// Frames scored.
    pub frames: usize,
    /// Frames where the class repeats.
    pub repeated_frames: usize,
    /// Point accuracy @20 px (valid answers).
    pub point_acc_20px: f64,
    /// Mean pixel error (valid answers).
    pub mean_pixel_error_px: f64,
    /// Median pixel error (valid answers).
    pub median_pixel_error_px: f64,
    /// Recall @50 px: valid answers within 50 px.
    pub recall_50px: f64,
    /// Invalid rate.
    pub invalid_rate: f64,
    /// Wrong-instance rate over repeated frames.
    pub wrong_instance_rate: f64,
    /// Latency mean (ms).
    pub latency_mean_ms: f64,
    /// Latency P95 (ms).
    pub latency_p95_ms: f64,
    /// Per class: `(class, frames, valid answers within 20 px)`.
    pub per_class: Vec<(Class, usize, usize)>,
}

/// One frame with a known target.
pub struct Case {
    /// The rendered frame.
    pub frame: RgbdFrame,
    /// The clause.
    pub clause: String,
    /// The relation the clause asks for.
    pub relation: Relation,
    /// Instance id of the target.
    pub target: u32,
    /// Class of the target.
    pub class: Class,
    /// Other visible instances of the class.
    pub repeats: Vec<u32>,
}

/// Truth point of an instance: its pixel nearest its centroid.
pub fn truth_point(frame: &RgbdFrame, id: u32) -> Option<[f64; 2]> {
    let w = frame.width as usize;
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for (i, v) in frame.instance.iter().enumerate() {
        if *v == id {
            sx += (i % w) as f64;
            sy += (i / w) as f64;
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let c = [sx / n as f64, sy / n as f64];
    let mut best = (f64::INFINITY, [0.0, 0.0]);
    for (i, v) in frame.instance.iter().enumerate() {
        if *v == id {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let d = (x - c[0]).powi(2) + (y - c[1]).powi(2);
            if d < best.0 {
                best = (d, [x + 0.5, y + 0.5]);
            }
        }
    }
    Some(best.1)
}

/// Instance bounding box `[x1, y1, x2, y2]` (exclusive) and pixel count.
pub fn truth_box(frame: &RgbdFrame, id: u32) -> Option<([f64; 4], usize)> {
    let w = frame.width as usize;
    let mut b = [usize::MAX, usize::MAX, 0, 0];
    let mut n = 0;
    for (i, v) in frame.instance.iter().enumerate() {
        if *v == id {
            let (x, y) = (i % w, i / w);
            b = [b[0].min(x), b[1].min(y), b[2].max(x + 1), b[3].max(y + 1)];
            n += 1;
        }
    }
    (n > 0).then(|| (b.map(|v| v as f64), n))
}

fn paint_word(rgb: [u8; 3]) -> &'static str {
    let [r, g, b] = rgb.map(i32::from);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    if max - min < 30 {
        return if max > 200 {
            "white"
        } else if max < 60 {
            "black"
        } else {
            "grey"
        };
    }
    if r > 150 && g > 150 {
        "yellow"
    } else if r >= g && r >= b {
        "red"
    } else if b >= g {
        "blue"
    } else {
        "green"
    }
}

const TEMPLATES: [(&str, Relation); 10] = [
    ("fly to the {}", Relation::None),
    ("go to the {}", Relation::None),
    ("fly to the front of the {}", Relation::Front),
    ("hover above the {}", Relation::Above),
    ("go behind the {}", Relation::Behind),
    ("fly to the left side of the {}", Relation::Left),
    ("move to the right of the {}", Relation::Right),
    ("fly near the {}", Relation::Near),
    ("circle around the {}", Relation::Around),
    ("approach the {}", Relation::None),
];

/// Builds one case looking at object `index` of `scene`, or `None` when
/// the view does not show it well or it cannot be described uniquely.
pub fn case_for(
    scene: &Scene,
    tracer: &Tracer,
    camera: &CameraConfig,
    index: usize,
    rng: &mut Rng,
) -> Result<Option<Case>, CalibrateError> {
    let Some(object) = scene.objects.get(index) else {
        return Ok(None);
    };
    if object.class.is_ground_cover() || object.class == Class::Fence {
        return Ok(None);
    }
    let [sx, sy, sz] = object.size_m;
    let extent = sx.max(sy).max(sz);
    let distance = rng.range(1.6, 3.2) * extent + rng.range(3.0, 7.0);
    let bearing = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
    let target = Vector3::new(object.position_m[0], object.position_m[1], 0.0);
    let eye = target + Vector3::new(bearing.cos(), bearing.sin(), 0.0) * distance;
    let z = (sz * 0.5 + rng.range(0.5, 2.5)).clamp(1.5, 8.0);
    let yaw = (target - eye).y.atan2((target - eye).x) + rng.range(-0.25, 0.25);
    let body = Pose::from_position_yaw(Vector3::new(eye.x, eye.y, z), yaw)
        .map_err(|e| CalibrateError::Pose(e.to_string()))?;
    let frame = render(camera, &tracer.at(0.0), &body, 0);
    let id = object_id(index);
    let mut areas = std::collections::HashMap::new();
    for v in &frame.instance {
        *areas.entry(*v).or_insert(0usize) += 1;
    }
    let Some((bbox, area)) = truth_box(&frame, id) else {
        return Ok(None);
    };
    if area < 300 || bbox[2] - bbox[0] < 12.0 || bbox[3] - bbox[1] < 12.0 {
        return Ok(None);
    }
    let visible = |cls: Class, min_area: usize| -> Vec<u32> {
        let mut ids: Vec<u32> = areas
            .iter()
            .filter(|(i, a)| {
                **a >= min_area
                    && object_index(**i)
                        .and_then(|k| scene.objects.get(k))
                        .is_some_and(|o| o.class == cls)
            })
            .map(|(i, _)| *i)
            .collect();
        ids.sort_unstable();
        ids
    };
    let repeats: Vec<u32> = visible(object.class, 150)
        .into_iter()
        .filter(|i| *i != id)
        .collect();
    // "Leftmost" and "rightmost" are judged against every instance a model
    // could see, however small.
    let seen: Vec<u32> = visible(object.class, super::segment::MIN_AREA_PX)
        .into_iter()
        .filter(|i| *i != id)
        .collect();
    let nouns = nouns_for(object.class);
    let Some(noun) = rng.pick(&nouns).copied() else {
        return Ok(None);
    };
    let mut phrase = noun.to_owned();
    if object.class == Class::Car {
        let word = paint_word(object.color);
        let same_paint = seen.iter().any(|r| {
            object_index(*r)
                .and_then(|k| scene.objects.get(k))
                .is_some_and(|o| paint_word(o.color) == word)
        });
        if same_paint {
            return Ok(None);
        }
        phrase = format!("{word} {noun}");
    } else if !seen.is_empty() {
        let cx = |i: u32| truth_box(&frame, i).map_or(0.0, |(b, _)| 0.5 * (b[0] + b[2]));
        let me = cx(id);
        let others: Vec<f64> = seen.iter().map(|r| cx(*r)).collect();
        if others.iter().all(|o| *o > me + 40.0) {
            phrase = format!("leftmost {noun}");
        } else if others.iter().all(|o| *o < me - 40.0) {
            phrase = format!("rightmost {noun}");
        } else {
            return Ok(None);
        }
    }
    let Some((template, relation)) = rng.pick(&TEMPLATES).copied() else {
        return Ok(None);
    };
    Ok(Some(Case {
        clause: template.replace("{}", &phrase),
        relation,
        target: id,
        class: object.class,
        repeats,
        frame,
    }))
}

/// The body the cloud sends for a frame and clause.
pub fn request_body(model: &str, jpeg: &[u8], clause: &str) -> Vec<u8> {
    let prompt = fly0_proto::prompt::grounding_prompt(clause, None, ImageSize::GROUNDING);
    let body = json!({
        "model": model,
        "messages": [{"role": "user", "content": [
            {"type": "image_url", "image_url": {"url": jpeg_data_url(jpeg)}},
            {"type": "text", "text": prompt}
        ]}],
        "temperature": 0,
        "max_tokens": 128,
        "stream": false,
        "response_format": fly0_proto::schema::json_schema_response_format(),
    });
    serde_json::to_vec(&body).unwrap_or_default()
}

/// The answer text of a completion body.
pub fn answer_text(body: &[u8]) -> Option<String> {
    let v: Value = serde_json::from_slice(body).ok()?;
    v.get("choices")?
        .get(0)?
        .get("message")?
        .get("content")?
        .as_str()
        .map(str::to_owned)
}

/// Parses an answer in the family's convention into image pixels:
/// validated in the model's own coordinate space (where the 2 px and 8 px
/// rules of the contract are nearly the same), then mapped.
pub fn parse_in_pixels(
    text: &str,
    convention: Convention,
    width: f64,
    height: f64,
) -> Option<([f64; 2], [f64; 4])> {
    let (mw, mh) = match convention {
        Convention::Pixels => (width, height),
        Convention::QwenPixels => qwen_resized(width, height),
        Convention::Norm1000 | Convention::Norm1000Yx => (1000.0, 1000.0),
    };
    let yx = convention == Convention::Norm1000Yx;
    let size = if yx {
        ImageSize {
            width: mh as u32,
            height: mw as u32,
        }
    } else {
        ImageSize {
            width: mw as u32,
            height: mh as u32,
        }
    };
    let g = parse_grounding(text, size).ok()?;
    let (p, b) = (g.point(), g.bbox());
    let (sx, sy) = (width / mw, height / mh);
    Some(if yx {
        (
            [p.y * sx, p.x * sy],
            [b.y1 * sx, b.x1 * sy, b.y2 * sx, b.x2 * sy],
        )
    } else {
        (
            [p.x * sx, p.y * sy],
            [b.x1 * sx, b.y1 * sy, b.x2 * sx, b.y2 * sy],
        )
    })
}

/// Runs the calibration for `profile`.
pub fn calibrate(profile: Profile, options: CalibrateOptions) -> Result<Report, CalibrateError> {
    let model = SimMllm::new(profile, options.seed);
    let camera = CameraConfig {
        threads: options.threads.max(1),
        ..CameraConfig::default()
    };
    let mut rng = Rng::stream(options.seed, 0xCA11B);
    let kinds = [SceneKind::Campus, SceneKind::Park, SceneKind::Street];
    let (mut scored, mut valid, mut within) = (0usize, 0usize, 0usize);
    let mut errors = Vec::new();
    let (mut repeated, mut wrong) = (0usize, 0usize);
    let mut latencies = Vec::new();
    let mut per_class: std::collections::BTreeMap<Class, (usize, usize)> = Default::default();
    let mut scene_no = 0u64;
    let mut attempts = 0usize;
    while scored < options.frames && attempts < options.frames * 40 {
        let kind = kinds[(scene_no % 3) as usize];
        let scene = generate(kind, options.seed.wrapping_mul(1000).wrapping_add(scene_no))?;
        scene_no += 1;
        let tracer = Tracer::new(&scene);
        // A handful of views per scene keeps the mix of scenes wide.
        let mut per_scene = 0;
        while per_scene < 12 && scored < options.frames && attempts < options.frames * 40 {
            attempts += 1;
            let index = rng.below(scene.objects.len());
            let Some(case) = case_for(&scene, &tracer, &camera, index, &mut rng)? else {
                continue;
            };
            per_scene += 1;
            scored += 1;
            let jpeg = encode_jpeg(
                case.frame.width,
                case.frame.height,
                &case.frame.rgb,
                options.jpeg_quality,
            )?;
            let response = model.respond(&request_body(model.model(), &jpeg, &case.clause));
            latencies.push(response.latency_nanos as f64 * 1e-6);
            let (w, h) = (f64::from(case.frame.width), f64::from(case.frame.height));
            let parsed = answer_text(&response.body)
                .and_then(|t| parse_in_pixels(&t, profile.convention, w, h));
            if !case.repeats.is_empty() {
                repeated += 1;
            }
            per_class.entry(case.class).or_default().0 += 1;
            let Some((point, _)) = parsed else {
                continue;
            };
            valid += 1;
            if let Some(truth) = truth_point(&case.frame, case.target) {
                let e = (point[0] - truth[0]).hypot(point[1] - truth[1]);
                errors.push(e);
                if e <= 20.0 {
                    within += 1;
                    per_class.entry(case.class).or_default().1 += 1;
                }
            }
            if !case.repeats.is_empty() {
                let (x, y) = (point[0] as usize, point[1] as usize);
                let at = case
                    .frame
                    .instance
                    .get(
                        y.min(case.frame.height as usize - 1) * case.frame.width as usize
                            + x.min(case.frame.width as usize - 1),
                    )
                    .copied();
                if at.is_some_and(|i| case.repeats.contains(&i)) {
                    wrong += 1;
                }
            }
        }
    }
    latencies.sort_by(f64::total_cmp);
    let p95 = latencies
        .get(((latencies.len() as f64 * 0.95).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(0.0);
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    errors.sort_by(f64::total_cmp);
    let near = errors.iter().filter(|e| **e <= 50.0).count();
    Ok(Report {
        profile,
        frames: scored,
        repeated_frames: repeated,
        point_acc_20px: ratio(within, valid),
        mean_pixel_error_px: errors.iter().sum::<f64>() / errors.len().max(1) as f64,
        median_pixel_error_px: errors.get(errors.len() / 2).copied().unwrap_or(0.0),
        recall_50px: ratio(near, valid),
        invalid_rate: ratio(scored - valid, scored),
        wrong_instance_rate: ratio(wrong, repeated),
        latency_mean_ms: latencies.iter().sum::<f64>() / latencies.len().max(1) as f64,
        latency_p95_ms: p95,
        per_class: per_class
            .into_iter()
            .map(|(c, (n, ok))| (c, n, ok))
            .collect(),
    })
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let t = &self.profile.targets;
        let opt = |v: Option<f64>, scale: f64, unit: &str| {
            v.map_or("— (paper: none)".to_owned(), |v| {
                format!("{:.1}{unit}", v * scale)
            })
        };
        writeln!(
            f,
            "profile {} — {} frames ({} with a repeated class)",
            self.profile, self.frames, self.repeated_frames
        )?;
        writeln!(f, "{:<26} {:>10} {:>18}", "metric", "measured", "target")?;
        writeln!(
            f,
            "{:<26} {:>9.1}% {:>18}",
            "point accuracy @20 px",
            self.point_acc_20px * 100.0,
            format!("{:.1}%", t.point_acc_20px * 100.0)
        )?;
        writeln!(
            f,
            "{:<26} {:>8.1}px {:>18}",
            "mean pixel error",
            self.mean_pixel_error_px,
            opt(t.mean_pixel_error_px, 1.0, "px")
        )?;
        writeln!(
            f,
            "{:<26} {:>8.1}px {:>18}",
            "median pixel error", self.median_pixel_error_px, "— (paper: none)"
        )?;
        writeln!(
            f,
            "{:<26} {:>9.1}% {:>18}",
            "recall @50 px",
            self.recall_50px * 100.0,
            opt(t.recall_50px, 100.0, "%")
        )?;
        writeln!(
            f,
            "{:<26} {:>9.1}% {:>18}",
            "invalid output",
            self.invalid_rate * 100.0,
            opt(t.invalid_rate, 100.0, "%")
        )?;
        writeln!(
            f,
            "{:<26} {:>9.1}% {:>18}",
            "wrong instance (repeated)",
            self.wrong_instance_rate * 100.0,
            format!("{:.1}%", t.wrong_instance_rate * 100.0)
        )?;
        writeln!(
            f,
            "{:<26} {:>8.0}ms {:>18}",
            "latency mean",
            self.latency_mean_ms,
            format!("{:.0}ms", t.latency_mean_ms)
        )?;
        writeln!(
            f,
            "{:<26} {:>8.0}ms {:>18}",
            "latency P95",
            self.latency_p95_ms,
            opt(t.latency_p95_ms, 1.0, "ms")
        )?;
        let classes: Vec<String> = self
            .per_class
            .iter()
            .map(|(c, n, ok)| format!("{} {ok}/{n}", c.name()))
            .collect();
        write!(f, "within 20 px by class: {}", classes.join(", "))
    }
}
