//! From candidates and a clause to the answer text: pick the referent, add
//! the profile's errors (pixel noise, wrong instance, invalid outputs),
//! rate the confidence, and write the JSON in the family's coordinate
//! convention.

use fly0_proto::Relation;

use super::clause::{Hint, Query, Spatial};
use super::profile::{Convention, Profile};
use super::segment::Candidate;
use crate::rng::Rng;

/// What the request asked for in `response_format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `json_schema`: constrained decoding, always schema-valid JSON.
    JsonSchema,
    /// `json_object`: always a JSON object, not necessarily schema-valid.
    JsonObject,
    /// None: free text.
    Text,
}

impl Format {
    /// How much more often the model breaks the contract than in
    /// `json_schema` mode (a choice: a weaker constraint, more failures).
    fn invalid_factor(self) -> f64 {
        match self {
            Format::JsonSchema => 1.0,
            Format::JsonObject => 2.0,
            Format::Text => 4.0,
        }
    }
}

/// The referent the model settled on, before noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Pick {
    /// The candidate.
    pub candidate: Candidate,
    /// How many candidates matched class (and colour).
    pub matching: usize,
    /// The clause had what it takes to tell them apart.
    pub resolved: bool,
    /// The colour word matched no candidate of the class.
    pub color_missed: bool,
    /// Another instance than the one the clause describes (an error draw).
    pub wrong_instance: bool,
}

/// The kinds of invalid outputs (each one the proto parser rejects).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Invalid {
    /// A box edge far outside the image.
    OutOfImage,
    /// A box narrower than 8 px.
    TinyBox,
    /// `x1 > x2`.
    SwappedBox,
    /// Numbers as strings.
    WrongType,
    /// `relation` left out.
    MissingField,
    /// A relation outside the vocabulary (`in_front_of`).
    UnknownRelation,
    /// Confidence as a percentage.
    ConfidencePercent,
    /// "Here is the JSON: {…}".
    Prose,
    /// An object cut in the middle.
    Truncated,
    /// A fence followed by an explanation.
    FenceAndProse,
}

impl Invalid {
    /// Every kind of invalid output.
    pub const ALL: [Invalid; 10] = [
        Invalid::OutOfImage,
        Invalid::TinyBox,
        Invalid::SwappedBox,
        Invalid::WrongType,
        Invalid::MissingField,
        Invalid::UnknownRelation,
        Invalid::ConfidencePercent,
        Invalid::Prose,
        Invalid::Truncated,
        Invalid::FenceAndProse,
    ];

    fn choices(format: Format) -> &'static [Invalid] {
        const SCHEMA: &[Invalid] = &[Invalid::OutOfImage, Invalid::TinyBox, Invalid::SwappedBox];
        const OBJECT: &[Invalid] = &[
            Invalid::OutOfImage,
            Invalid::TinyBox,
            Invalid::SwappedBox,
            Invalid::WrongType,
            Invalid::MissingField,
            Invalid::UnknownRelation,
            Invalid::ConfidencePercent,
        ];
        match format {
            Format::JsonSchema => SCHEMA,
            Format::JsonObject => OBJECT,
            // Free text can go wrong in every way.
            Format::Text => &Invalid::ALL,
        }
    }
}

fn image_distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// How badly `t` fails "`t` is `spatial` of `r`" (0 is a perfect fit;
/// a violated direction costs a large constant so any fitting one wins).
fn spatial_cost(spatial: Spatial, t: &Candidate, r: &Candidate) -> f64 {
    let (tc, rc) = (t.center(), r.center());
    let d = image_distance(tc, rc);
    let violated = |ok: bool| if ok { 0.0 } else { 1e6 };
    match spatial {
        Spatial::LeftOf => violated(tc[0] < rc[0]) + d,
        Spatial::RightOf => violated(tc[0] > rc[0]) + d,
        Spatial::Near => d,
        Spatial::Behind => violated(t.bbox[3] < r.bbox[3]) + (tc[0] - rc[0]).abs(),
        Spatial::InFrontOf => violated(t.bbox[3] > r.bbox[3]) + (tc[0] - rc[0]).abs(),
        Spatial::Above => violated(tc[1] < rc[1]) + d,
        Spatial::Below => violated(tc[1] > rc[1]) + d,
    }
}

/// Picks the referent of `query` among `candidates`, with the profile's
/// wrong-instance rate when the class repeats. `None`: nothing of the
/// class is visible.
pub fn pick(
    candidates: &[Candidate],
    query: &Query,
    profile: &Profile,
    rng: &mut Rng,
) -> Option<Pick> {
    let of_class: Vec<&Candidate> = candidates
        .iter()
        .filter(|c| c.class == query.target.class)
        .collect();
    if of_class.is_empty() {
        return None;
    }
    let (pool, color_missed) = match query.target.color {
        Some(color) => {
            let colored: Vec<&Candidate> = of_class
                .iter()
                .copied()
                .filter(|c| c.color == color)
                .collect();
            if colored.is_empty() {
                (of_class, true)
            } else {
                (colored, false)
            }
        }
        None => (of_class, false),
    };
    let mut resolved = pool.len() == 1;
    // The pool in the order the clause ranks it, best first.
    let mut order: Vec<usize> = (0..pool.len()).collect();
    if pool.len() > 1 {
        let mut rank = |f: &dyn Fn(&Candidate) -> f64| {
            order.sort_by(|a, b| f(pool[*a]).total_cmp(&f(pool[*b])).then(a.cmp(b)));
        };
        let refs: Vec<&Candidate> = match query.anchor {
            Some((_, phrase)) => candidates
                .iter()
                .filter(|c| {
                    c.class == phrase.class && phrase.color.is_none_or(|col| c.color == col)
                })
                .collect(),
            None => Vec::new(),
        };
        if let (Some((spatial, _)), false) = (query.anchor, refs.is_empty()) {
            rank(&|t: &Candidate| {
                refs.iter()
                    .filter(|r| *r != &t)
                    .map(|r| spatial_cost(spatial, t, r))
                    .fold(f64::INFINITY, f64::min)
            });
            resolved = true;
        } else if let Some(hint) = query.hint {
            match hint {
                Hint::Leftmost => rank(&|c: &Candidate| c.center()[0]),
                Hint::Rightmost => rank(&|c: &Candidate| -c.center()[0]),
                Hint::Biggest => rank(&|c: &Candidate| -(c.area as f64)),
                Hint::Smallest => rank(&|c: &Candidate| c.area as f64),
                Hint::Nearest => rank(&|c: &Candidate| -c.bbox[3]),
                Hint::Farthest => rank(&|c: &Candidate| c.bbox[3]),
            }
            resolved = true;
        } else {
            // No way to tell them apart: the most salient (the largest).
            rank(&|c: &Candidate| -(c.area as f64));
        }
    }
    // A model that takes the wrong instance takes the runner-up of the
    // clause's own ranking (the second from the left for "the leftmost"),
    // not any instance at all.
    let wrong_instance = pool.len() > 1 && rng.chance(profile.wrong_instance_rate);
    let best = order.get(usize::from(wrong_instance)).copied()?;
    let candidate = pool.get(best).map(|c| (*c).clone())?;
    Some(Pick {
        candidate,
        matching: pool.len(),
        resolved,
        color_missed,
        wrong_instance,
    })
}

/// The model's confidence for a pick: high for a large, unambiguous, fully
/// visible referent; lower when instances repeat, the colour did not match,
/// the object is small or cut by the border.
pub fn confidence(pick: &Pick, profile: &Profile, rng: &mut Rng) -> f64 {
    let mut c = profile.base_confidence;
    if pick.matching > 1 {
        c -= if pick.resolved { 0.05 } else { 0.15 };
    }
    if pick.color_missed {
        c -= 0.15;
    }
    if pick.candidate.at_border {
        c -= 0.10;
    }
    if pick.wrong_instance {
        c -= 0.05;
    }
    let area = pick.candidate.area as f64;
    c -= 0.15 * ((1500.0 - area) / 1500.0).clamp(0.0, 1.0);
    c += 0.04 * rng.gaussian();
    (c.clamp(0.05, 0.99) * 100.0).round() / 100.0
}

/// A grounding in image pixels, before it is written out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Raw {
    /// `[x, y]`.
    pub point: [f64; 2],
    /// `[x1, y1, x2, y2]`.
    pub bbox: [f64; 4],
    /// The relation token.
    pub relation: Relation,
    /// Confidence.
    pub confidence: f64,
}

/// The picked candidate with the profile's pixel noise (σ grows mildly
/// with the object's size: pointing at a large object is vaguer).
pub fn noisy(
    pick: &Pick,
    relation: Relation,
    conf: f64,
    profile: &Profile,
    temperature: f64,
    size: (f64, f64),
    rng: &mut Rng,
) -> Raw {
    let c = &pick.candidate;
    let diag = c.width().hypot(c.height());
    let sigma = profile.point_sigma_px
        * (diag / 150.0).sqrt().clamp(0.7, 1.4)
        * (1.0 + 0.5 * temperature.clamp(0.0, 2.0));
    let (w, h) = size;
    let point = [
        (c.point[0] + sigma * rng.gaussian()).clamp(0.0, w - 1.0),
        (c.point[1] + sigma * rng.gaussian()).clamp(0.0, h - 1.0),
    ];
    let jitter = |side: f64, rng: &mut Rng| (profile.box_jitter * side + 1.0) * rng.gaussian();
    let (bw, bh) = (c.width(), c.height());
    let mut bbox = [
        c.bbox[0] + jitter(bw, rng),
        c.bbox[1] + jitter(bh, rng),
        c.bbox[2] + jitter(bw, rng),
        c.bbox[3] + jitter(bh, rng),
    ];
    bbox[0] = bbox[0].clamp(0.0, w);
    bbox[2] = bbox[2].clamp(0.0, w);
    bbox[1] = bbox[1].clamp(0.0, h);
    bbox[3] = bbox[3].clamp(0.0, h);
    // A model's box is never inside out and never thinner than the object
    // it saw (the 8 px rule is for outliers, which come from `Invalid`).
    if bbox[2] - bbox[0] < 8.0 {
        let cx = 0.5 * (bbox[0] + bbox[2]);
        bbox[0] = (cx - 4.5).max(0.0);
        bbox[2] = (bbox[0] + 9.0).min(w);
    }
    if bbox[3] - bbox[1] < 8.0 {
        let cy = 0.5 * (bbox[1] + bbox[3]);
        bbox[1] = (cy - 4.5).max(0.0);
        bbox[3] = (bbox[1] + 9.0).min(h);
    }
    Raw {
        point,
        bbox,
        relation,
        confidence: conf,
    }
}

/// A guess when the class is not visible: a box of the scene with a low
/// confidence, as models answer rather than admit it. Not any box: models
/// lean to what stands out, large objects near the middle of the image
/// (the centre bias of people's photos and of the models trained on
/// them), so an object (road and grass are none) is drawn with weight
/// `√area · exp(−2 d²)`, `d` its distance from the centre over half the
/// shorter side.
pub fn guess(candidates: &[Candidate], relation: Relation, size: (f64, f64), rng: &mut Rng) -> Raw {
    let (w, h) = size;
    let confidence = (rng.range(0.05, 0.25) * 100.0).round() / 100.0;
    let half = 0.5 * w.min(h).max(1.0);
    let salience = |c: &Candidate| {
        let d = image_distance(c.center(), [0.5 * w, 0.5 * h]) / half;
        (c.area as f64).sqrt() * (-2.0 * d * d).exp()
    };
    let boxable: Vec<(&Candidate, f64)> = candidates
        .iter()
        .filter(|c| !c.class.is_ground_cover() && c.width() >= 12.0 && c.height() >= 12.0)
        .map(|c| (c, salience(c)))
        .collect();
    match rng.pick_weighted(&boxable, |(_, s)| *s) {
        Some((c, _)) => Raw {
            point: c.point,
            bbox: c.bbox,
            relation,
            confidence,
        },
        None => Raw {
            point: [w * 0.5, h * 0.5],
            bbox: [w * 0.35, h * 0.35, w * 0.65, h * 0.65],
            relation,
            confidence,
        },
    }
}

/// Qwen2.5-VL's resize of an image side pair to multiples of 28 within
/// its default pixel budget (the processor's published rule; the cloud's
/// coordinate profile inverts it).
pub fn qwen_resized(width: f64, height: f64) -> (f64, f64) {
    let factor: f64 = 28.0;
    let (min_px, max_px) = (56.0 * 56.0, 16384.0 * 28.0 * 28.0);
    let round_even = |v: f64| {
        let r = v.round();
        if (v - v.trunc()).abs() == 0.5 && r % 2.0 != 0.0 {
            r - v.signum()
        } else {
            r
        }
    };
    let mut w = factor.max(round_even(width / factor) * factor);
    let mut h = factor.max(round_even(height / factor) * factor);
    if w * h > max_px {
        let beta = (width * height / max_px).sqrt();
        w = factor.max((width / beta / factor).floor() * factor);
        h = factor.max((height / beta / factor).floor() * factor);
    } else if w * h < min_px {
        let beta = (min_px / (width * height)).sqrt();
        w = (width * beta / factor).ceil() * factor;
        h = (height * beta / factor).ceil() * factor;
    }
    (w, h)
}

/// Image pixels to the family's numbers: `(point, box)`, pairs in the
/// family's axis order, rounded as the family writes them (integers).
pub fn to_convention(raw: &Raw, convention: Convention, size: (f64, f64)) -> ([f64; 2], [f64; 4]) {
    let (w, h) = size;
    let [px, py] = raw.point;
    let [x1, y1, x2, y2] = raw.bbox;
    match convention {
        Convention::Pixels => (
            [px.round(), py.round()],
            [x1.round(), y1.round(), x2.round(), y2.round()],
        ),
        Convention::QwenPixels => {
            let (rw, rh) = qwen_resized(w, h);
            let (sx, sy) = (rw / w, rh / h);
            (
                [(px * sx).round(), (py * sy).round()],
                [
                    (x1 * sx).round(),
                    (y1 * sy).round(),
                    (x2 * sx).round(),
                    (y2 * sy).round(),
                ],
            )
        }
        Convention::Norm1000 | Convention::Norm1000Yx => {
            let nx = |x: f64| (x / w * 1000.0).round();
            let ny = |y: f64| (y / h * 1000.0).round();
            if convention == Convention::Norm1000 {
                ([nx(px), ny(py)], [nx(x1), ny(y1), nx(x2), ny(y2)])
            } else {
                ([ny(py), nx(px)], [ny(y1), nx(x1), ny(y2), nx(x2)])
            }
        }
    }
}

fn num(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e9 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

/// The JSON text of an answer in the family's convention.
pub fn json_text(raw: &Raw, convention: Convention, size: (f64, f64)) -> String {
    let (p, b) = to_convention(raw, convention, size);
    format!(
        "{{\"point\": [{}, {}], \"box\": [{}, {}, {}, {}], \"relation\": \"{}\", \"confidence\": {}}}",
        num(p[0]),
        num(p[1]),
        num(b[0]),
        num(b[1]),
        num(b[2]),
        num(b[3]),
        raw.relation.as_str(),
        num(raw.confidence)
    )
}

/// Decides whether this answer breaks the contract, and how.
pub fn draw_invalid(
    profile: &Profile,
    format: Format,
    temperature: f64,
    rng: &mut Rng,
) -> Option<Invalid> {
    let p = profile.invalid_rate * format.invalid_factor() * (1.0 + temperature.clamp(0.0, 2.0));
    if rng.chance(p) {
        rng.pick(Invalid::choices(format)).copied()
    } else {
        None
    }
}

/// The text of an invalid answer of kind `kind` built from a valid one.
pub fn invalid_text(
    kind: Invalid,
    raw: &Raw,
    convention: Convention,
    size: (f64, f64),
    rng: &mut Rng,
) -> String {
    let (w, h) = size;
    let mut bad = *raw;
    match kind {
        Invalid::OutOfImage => {
            if rng.chance(0.5) {
                bad.bbox[2] = w + rng.range(20.0, 90.0);
            } else {
                bad.bbox[3] = h + rng.range(20.0, 90.0);
            }
            json_text(&bad, convention, size)
        }
        Invalid::TinyBox => {
            let cx = 0.5 * (raw.bbox[0] + raw.bbox[2]);
            bad.bbox[0] = (cx - 2.0).max(0.0);
            bad.bbox[2] = bad.bbox[0] + rng.range(1.0, 5.0).round();
            json_text(&bad, convention, size)
        }
        Invalid::SwappedBox => {
            bad.bbox.swap(0, 2);
            json_text(&bad, convention, size)
        }
        Invalid::WrongType => {
            let (p, b) = to_convention(raw, convention, size);
            format!(
                "{{\"point\": \"[{}, {}]\", \"box\": \"[{}, {}, {}, {}]\", \"relation\": \"{}\", \"confidence\": \"{}\"}}",
                num(p[0]), num(p[1]), num(b[0]), num(b[1]), num(b[2]), num(b[3]), raw.relation, num(raw.confidence)
            )
        }
        Invalid::MissingField => {
            let (p, b) = to_convention(raw, convention, size);
            format!(
                "{{\"point\": [{}, {}], \"box\": [{}, {}, {}, {}], \"confidence\": {}}}",
                num(p[0]),
                num(p[1]),
                num(b[0]),
                num(b[1]),
                num(b[2]),
                num(b[3]),
                num(raw.confidence)
            )
        }
        Invalid::UnknownRelation => {
            let token = match raw.relation {
                Relation::Front => "in_front_of",
                Relation::Behind => "back",
                Relation::Left => "left_of",
                Relation::Right => "right_of",
                Relation::Above => "on_top",
                Relation::Below => "under",
                Relation::Near => "next_to",
                Relation::Around => "surrounding",
                Relation::Inside => "in",
                Relation::Between => "middle",
                Relation::None => "target",
            };
            json_text(raw, convention, size).replace(
                &format!("\"relation\": \"{}\"", raw.relation),
                &format!("\"relation\": \"{token}\""),
            )
        }
        Invalid::ConfidencePercent => {
            bad.confidence = (raw.confidence * 100.0).round().max(2.0);
            json_text(&bad, convention, size)
        }
        Invalid::Prose => format!(
            "Here is the target in the image:\n{}\nThe object is clearly visible.",
            json_text(raw, convention, size)
        ),
        Invalid::Truncated => {
            let text = json_text(raw, convention, size);
            let cut = (text.len() as f64 * rng.range(0.3, 0.85)) as usize;
            let mut end = cut.min(text.len());
            while !text.is_char_boundary(end) {
                end -= 1;
            }
            text[..end].to_owned()
        }
        Invalid::FenceAndProse => format!(
            "```json\n{}\n```\nI chose the object that best matches the instruction.",
            json_text(raw, convention, size)
        ),
    }
}

/// A refusal, as models write when they cannot find the object and no
/// JSON mode holds them to the format.
pub fn refusal(noun: &str) -> String {
    format!("I'm sorry, but I can't find {noun} in this image, so I cannot provide its location.")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Class;

    fn candidate(class: Class, bbox: [f64; 4]) -> Candidate {
        let [x1, y1, x2, y2] = bbox;
        Candidate {
            class,
            color: "grey",
            bbox,
            point: [0.5 * (x1 + x2), 0.5 * (y1 + y2)],
            area: ((x2 - x1) * (y2 - y1)) as usize,
            at_border: false,
        }
    }

    #[test]
    fn a_wrong_instance_is_the_runner_up_of_the_clauses_ranking() {
        let benches: Vec<Candidate> = [100.0, 300.0, 600.0]
            .map(|x| candidate(Class::Bench, [x, 400.0, x + 60.0, 430.0]))
            .to_vec();
        let query = crate::mllm::clause::understand("fly to the leftmost bench", None).unwrap();
        let mut profile = Profile::default_profile();
        let mut rng = Rng::new(5);
        profile.wrong_instance_rate = 0.0;
        let right = pick(&benches, &query, &profile, &mut rng).unwrap();
        assert_eq!(right.candidate.bbox[0], 100.0);
        assert!(!right.wrong_instance);
        profile.wrong_instance_rate = 1.0;
        for _ in 0..20 {
            let wrong = pick(&benches, &query, &profile, &mut rng).unwrap();
            assert_eq!(wrong.candidate.bbox[0], 300.0, "the second from the left");
            assert!(wrong.wrong_instance);
        }
    }

    #[test]
    fn a_guess_lands_on_a_large_object_near_the_middle_not_on_the_ground() {
        let size = (896.0, 896.0);
        let middle = candidate(Class::Bench, [400.0, 420.0, 480.0, 470.0]);
        let corner = candidate(Class::Bin, [10.0, 10.0, 60.0, 60.0]);
        let road = candidate(Class::Road, [0.0, 500.0, 896.0, 896.0]);
        let all = [corner.clone(), road, middle.clone()];
        let mut rng = Rng::new(3);
        let draws = 400;
        let on_middle = (0..draws)
            .filter(|_| guess(&all, Relation::None, size, &mut rng).bbox == middle.bbox)
            .count();
        // Weights 63 against 50 · e^(−2·1.3²) ≈ 1.7: about 97 % middle;
        // a uniform draw over the three would give a third.
        assert!(on_middle > draws * 9 / 10, "{on_middle} of {draws}");
        let only_road = [candidate(Class::Road, [0.0, 500.0, 896.0, 896.0])];
        let g = guess(&only_road, Relation::None, size, &mut rng);
        assert_eq!(
            g.point,
            [448.0, 448.0],
            "the ground is no answer: the middle is"
        );
        let g = guess(
            std::slice::from_ref(&corner),
            Relation::None,
            size,
            &mut rng,
        );
        assert_eq!(
            g.bbox, corner.bbox,
            "a lone object is the guess wherever it is"
        );
        assert!(g.confidence <= 0.25);
    }
}
