//! Where the simulated model's grounding errors come from: the calibration
//! cases (`fly0_sim::mllm::calibrate::case_for`), segmented and picked with
//! no profile noise, scored per class as *no candidate of the class*,
//! *picked but > 20 px from the truth point*, or *within 20 px*. Not a
//! test: a tool for tuning the segmenter. Run it in release.
//!
//! ```sh
//! cargo run --release -p fly0-sim --example segment_diagnose -- 300 0 [DIR] [CLASS]
//! ```
//!
//! With `DIR`, the failing frames (of `CLASS`, or all) are written there as
//! PPM images: truth point a magenta cross, candidates of the class green boxes,
//! the pick's point a cyan cross, beside the key map (`-keys.ppm`) and the
//! decoded frame as the segmenter saw it (`-raw.ppm`). `FRAMES=12,40`
//! scores those frames only. It also counts the candidates of 150 px or
//! more whose point lies on an object of another class (a blue car taken
//! for a sign), by pair.

use std::collections::BTreeMap;

use fly0_sim::camera::CameraConfig;
use fly0_sim::mllm::answer::pick;
use fly0_sim::mllm::calibrate::{case_for, truth_point};
use fly0_sim::mllm::clause::understand;
use fly0_sim::mllm::image::{decode_jpeg, encode_jpeg, RgbImage};
use fly0_sim::mllm::segment::{key_name, pixel_key_names, segment, Candidate};
use fly0_sim::mllm::Profile;
use fly0_sim::rng::Rng;
use fly0_sim::scene::generate::generate;
use fly0_sim::scene::{object_index, Scene, SceneKind, GROUND_ID};
use fly0_sim::trace::Tracer;

#[derive(Default)]
struct Tally {
    n: usize,
    none: usize,
    far: usize,
    near: usize,
    errors: Vec<f64>,
}

fn paint(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as usize) < img.width && (y as usize) < img.height {
        let i = 3 * (y as usize * img.width + x as usize);
        img.rgb[i..i + 3].copy_from_slice(&c);
    }
}

fn cross(img: &mut RgbImage, p: [f64; 2], c: [u8; 3]) {
    let (x, y) = (p[0] as i64, p[1] as i64);
    for d in -8..=8 {
        paint(img, x + d, y, c);
        paint(img, x, y + d, c);
    }
}

fn rect(img: &mut RgbImage, b: [f64; 4], c: [u8; 3]) {
    let [x0, y0, x1, y1] = b.map(|v| v as i64);
    for x in x0..x1 {
        paint(img, x, y0, c);
        paint(img, x, y1 - 1, c);
    }
    for y in y0..y1 {
        paint(img, x0, y, c);
        paint(img, x1 - 1, y, c);
    }
}

/// What the instance buffer's `id` is: an object's class, the ground or
/// the sky.
fn surface(scene: &Scene, id: u32) -> &'static str {
    match object_index(id).and_then(|k| scene.objects.get(k)) {
        Some(o) => o.class.name(),
        None if id == GROUND_ID => "ground",
        None => "sky",
    }
}

/// An RGB image as a binary PPM file.
fn ppm(width: usize, height: usize, rgb: &[u8]) -> Vec<u8> {
    let mut out = format!("P6\n{width} {height}\n255\n").into_bytes();
    out.extend_from_slice(rgb);
    out
}

/// The palette key of each pixel in false colour.
fn key_map(img: &RgbImage) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(3 * img.width * img.height);
    for name in pixel_key_names(img) {
        let c = match name.as_str() {
            "None" => [0, 0, 0],
            "Sky" => [150, 200, 255],
            "Grass" => [150, 255, 150],
            "Road" => [90, 90, 90],
            "Tree" => [0, 100, 0],
            "Bush" => [180, 255, 0],
            "Bench" => [200, 120, 40],
            "Gate" => [120, 60, 0],
            "Trunk" => [80, 40, 0],
            "Building" => [255, 220, 180],
            "Fountain" => [0, 255, 255],
            "Blue" => [0, 0, 255],
            "Bin" => [0, 160, 100],
            "Fence" => [255, 160, 0],
            "Yellow" => [255, 255, 0],
            "Pink" => [255, 0, 200],
            "Skin" => [255, 180, 150],
            "LampHead" => [255, 255, 200],
            "Red" => [255, 0, 0],
            "GreenPaint" => [0, 200, 0],
            "Neutral" => [200, 200, 200],
            "Ground" => [130, 100, 70],
            _ => [255, 0, 255],
        };
        rgb.extend_from_slice(&c);
    }
    ppm(img.width, img.height, &rgb)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let frames: usize = args.first().map_or(Ok(300), |s| s.parse())?;
    let seed: u64 = args.get(1).map_or(Ok(0), |s| s.parse())?;
    let dir = args.get(2).cloned();
    let only = args.get(3).cloned();
    if let Some(d) = &dir {
        std::fs::create_dir_all(d)?;
    }
    // `FRAMES=12,40` looks at those frames only.
    let only_frames: Vec<usize> = std::env::var("FRAMES")
        .unwrap_or_default()
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let mut profile = Profile::default_profile();
    profile.wrong_instance_rate = 0.0;
    let camera = CameraConfig::default();
    // The same stream as `calibrate`, so the cases are the same frames.
    let mut rng = Rng::stream(seed, 0xCA11B);
    let mut pick_rng = Rng::stream(seed, 7);
    let kinds = [SceneKind::Campus, SceneKind::Park, SceneKind::Street];
    let mut tally: BTreeMap<&'static str, Tally> = BTreeMap::new();
    let mut keys: BTreeMap<&'static str, BTreeMap<String, usize>> = BTreeMap::new();
    let mut confusions: BTreeMap<(&'static str, &'static str), usize> = BTreeMap::new();
    let (mut scored, mut scene_no, mut attempts) = (0usize, 0u64, 0usize);
    while scored < frames && attempts < frames * 40 {
        let kind = kinds[(scene_no % 3) as usize];
        let scene = generate(kind, seed.wrapping_mul(1000).wrapping_add(scene_no))?;
        scene_no += 1;
        let tracer = Tracer::new(&scene);
        let mut per_scene = 0;
        while per_scene < 12 && scored < frames && attempts < frames * 40 {
            attempts += 1;
            let index = rng.below(scene.objects.len());
            let Some(case) = case_for(&scene, &tracer, &camera, index, &mut rng)? else {
                continue;
            };
            per_scene += 1;
            scored += 1;
            if !only_frames.is_empty() && !only_frames.contains(&scored) {
                continue;
            }
            let f = &case.frame;
            let jpeg = encode_jpeg(f.width, f.height, &f.rgb, 85)?;
            let img = decode_jpeg(&jpeg)?;
            let candidates = segment(&img);
            for (i, id) in f.instance.iter().enumerate() {
                let truth = surface(&scene, *id);
                let key = key_name(img.pixel(i % img.width, i / img.width));
                *keys.entry(truth).or_default().entry(key).or_default() += 1;
            }
            // What each candidate's point lies on, where it is not its class.
            for c in candidates.iter().filter(|c| c.area >= 150) {
                let (x, y) = (c.point[0] as usize, c.point[1] as usize);
                let Some(id) = f.instance.get(y * f.width as usize + x) else {
                    continue;
                };
                let on = surface(&scene, *id);
                if on != c.class.name() {
                    *confusions.entry((c.class.name(), on)).or_default() += 1;
                }
            }
            let Some(truth) = truth_point(f, case.target) else {
                continue;
            };
            let t = tally.entry(case.class.name()).or_default();
            t.n += 1;
            let query = understand(&case.clause, None);
            let picked = query
                .as_ref()
                .and_then(|q| pick(&candidates, q, &profile, &mut pick_rng));
            let err = picked
                .as_ref()
                .map(|p| (p.candidate.point[0] - truth[0]).hypot(p.candidate.point[1] - truth[1]));
            let ok = match err {
                None => {
                    t.none += 1;
                    false
                }
                Some(e) if e > 20.0 => {
                    t.far += 1;
                    t.errors.push(e);
                    false
                }
                Some(e) => {
                    t.near += 1;
                    t.errors.push(e);
                    true
                }
            };
            let wanted = only.as_deref().is_none_or(|c| c == case.class.name());
            if let (Some(d), false, true) = (&dir, ok, wanted) {
                let mut out = img.clone();
                let of_class: Vec<&Candidate> = candidates
                    .iter()
                    .filter(|c| c.class == case.class)
                    .collect();
                for c in &of_class {
                    rect(&mut out, c.bbox, [0, 255, 0]);
                }
                cross(&mut out, truth, [255, 0, 255]);
                if let Some(p) = &picked {
                    cross(&mut out, p.candidate.point, [0, 255, 255]);
                }
                let name = format!("{d}/{scored:04}-{}.ppm", case.class.name());
                std::fs::write(&name, ppm(out.width, out.height, &out.rgb))?;
                std::fs::write(name.replace(".ppm", "-keys.ppm"), key_map(&img))?;
                std::fs::write(
                    name.replace(".ppm", "-raw.ppm"),
                    ppm(img.width, img.height, &img.rgb),
                )?;
                let classes: Vec<String> = candidates
                    .iter()
                    .take(12)
                    .map(|c| {
                        format!(
                            "{}:{}:{}@{:.0},{:.0}",
                            c.class.name(),
                            c.color,
                            c.area,
                            c.point[0],
                            c.point[1]
                        )
                    })
                    .collect();
                let at_truth: Vec<String> = candidates
                    .iter()
                    .filter(|c| {
                        (c.bbox[0]..c.bbox[2]).contains(&truth[0])
                            && (c.bbox[1]..c.bbox[3]).contains(&truth[1])
                    })
                    .map(|c| format!("{}:{}{:?}", c.class.name(), c.area, c.bbox))
                    .collect();
                println!(
                    "{name}: \"{}\" err {:?} truth {:?} candidates {} | boxing the truth {}",
                    case.clause,
                    err.map(|e| e.round()),
                    truth,
                    classes.join(" "),
                    at_truth.join(" ")
                );
            }
        }
    }
    for (truth, hist) in &keys {
        let total: usize = hist.values().sum();
        let mut v: Vec<(&String, &usize)> = hist.iter().collect();
        v.sort_by(|a, b| b.1.cmp(a.1));
        let top: Vec<String> = v
            .iter()
            .take(6)
            .map(|(k, n)| format!("{k} {:.1}%", 100.0 * **n as f64 / total as f64))
            .collect();
        println!("keys of {truth:<11} {}", top.join(", "));
    }
    let mut worst: Vec<(&(&str, &str), &usize)> = confusions.iter().collect();
    worst.sort_by(|a, b| b.1.cmp(a.1));
    let top: Vec<String> = worst
        .iter()
        .take(24)
        .map(|((seen, on), n)| format!("{seen} on {on} {n}"))
        .collect();
    println!(
        "candidates (>= 150 px) whose point lies on another class: {}",
        top.join(", ")
    );
    println!(
        "{:<12} {:>4} {:>5} {:>5} {:>5} {:>8} {:>6}",
        "class", "n", "none", "far", "near", "med err", "far≤40"
    );
    let (mut n, mut near) = (0, 0);
    for (class, t) in &mut tally {
        t.errors.sort_by(f64::total_cmp);
        let med = t
            .errors
            .get(t.errors.len() / 2)
            .copied()
            .unwrap_or(f64::NAN);
        // Misses by a little: the right object, its point pulled off.
        let just_off = t
            .errors
            .iter()
            .filter(|e| (20.0..=40.0).contains(*e))
            .count();
        println!(
            "{class:<12} {:>4} {:>5} {:>5} {:>5} {:>8.1} {:>6}",
            t.n, t.none, t.far, t.near, med, just_off
        );
        n += t.n;
        near += t.near;
    }
    println!(
        "all {n}: {near} within 20 px ({:.1} %)",
        100.0 * near as f64 / n.max(1) as f64
    );
    Ok(())
}
