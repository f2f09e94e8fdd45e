//! Candidate objects from pixels alone.
//!
//! The renderer paints each object part in a flat colour, shaded by
//! `light ∈ [0.45, 1]` and faded towards the horizon colour by fog. So a
//! pixel `p` of a part of colour `c` is `p ≈ s·c + f·h` with `s` a shading
//! factor and `f` a small fog weight (`h` the horizon colour). Each pixel is
//! matched against a palette of colours a model "knows" (class colours,
//! common car paints, the recurring part colours such as trunks, tyres and
//! lamp heads) by fitting `s` for a few fog weights; the best fit within a
//! tolerance that covers JPEG noise gives the pixel a colour *key*. That
//! makes the match depend on chromaticity, not on brightness, so shading
//! does not split an object.
//!
//! Flat ground cover (bare ground, road, grass) is lit from straight above,
//! so it has one shading and only its fog is free: a pixel on that line in
//! colour space (within JPEG noise) is ground cover before any object colour
//! is tried. Without that rule the ground's beige fits building walls, fences
//! and skin at some shading and fog, and the ground swallows what stands
//! on it. The sunniest walls still pass for ground on their own; above the
//! horizon nothing is ground, and below it flat ground has one fog per row:
//! [`horizon`] gives those walls, and grey cars on the road, back.
//! Very dark pixels whose chroma JPEG has bled are dark grey.
//!
//! Connected regions of one key become components; a component with
//! almost no interior pixels is a seam along an edge, not an object. Keys
//! shared by several classes are resolved by shape (a blue *wide* blob with a grey pole below
//! is a car, not a sign; a thin tall grey blob is a pole), and part
//! components (trunks, tyres, lamp heads, sign posts, fountain basins) are
//! merged into the object they touch (and the pieces of a sign post that
//! a ground edge cuts apart into the plate they hang under), so that a box
//! covers the whole object as a human annotator would draw it. Buildings
//! all share one beige, so a component of it is split into the buildings
//! its faces make ([`buildings`]). Lamp posts, a few pixels wide, come from
//! the bar detector of [`bars`] instead.

use rustc_hash::FxHashMap;
use std::sync::OnceLock;

mod bars;
mod buildings;
mod horizon;

use crate::scene::Class;

use super::image::RgbImage;

/// Colour keys of the palette.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
enum Key {
    None = 0,
    Sky,
    Grass,
    Road,
    Tree,
    Bush,
    Bench,
    Gate,
    Trunk,
    Building,
    Fountain,
    Blue,
    Bin,
    Fence,
    Yellow,
    Pink,
    Skin,
    LampHead,
    Red,
    GreenPaint,
    Neutral,
    Ground,
}

const KEYS: [Key; 22] = [
    Key::None,
    Key::Sky,
    Key::Grass,
    Key::Road,
    Key::Tree,
    Key::Bush,
    Key::Bench,
    Key::Gate,
    Key::Trunk,
    Key::Building,
    Key::Fountain,
    Key::Blue,
    Key::Bin,
    Key::Fence,
    Key::Yellow,
    Key::Pink,
    Key::Skin,
    Key::LampHead,
    Key::Red,
    Key::GreenPaint,
    Key::Neutral,
    Key::Ground,
];

/// `(colour, key, lowest shading, highest shading)` of object parts. Dark
/// variants of parts (bench legs, fence posts at 0.45 of the colour, car
/// cabins at 0.8) widen the lower bound of their key.
const PALETTE: [([f64; 3], Key, f64, f64); 22] = [
    ([46.0, 125.0, 50.0], Key::Tree, 0.30, 0.97),
    ([104.0, 159.0, 56.0], Key::Bush, 0.30, 0.97),
    ([141.0, 85.0, 36.0], Key::Bench, 0.35, 0.97),
    ([90.0, 60.0, 40.0], Key::Gate, 0.30, 0.97),
    // Trunks, and the dark legs of benches (0.45 of the bench colour).
    ([101.0, 67.0, 33.0], Key::Trunk, 0.15, 0.97),
    ([190.0, 170.0, 150.0], Key::Building, 0.45, 0.97),
    ([150.0, 190.0, 220.0], Key::Fountain, 0.35, 0.97),
    ([30.0, 90.0, 200.0], Key::Blue, 0.30, 0.97),
    ([30.0, 60.0, 200.0], Key::Blue, 0.25, 0.97),
    ([20.0, 110.0, 60.0], Key::Bin, 0.30, 0.97),
    ([180.0, 150.0, 90.0], Key::Fence, 0.18, 0.97),
    ([240.0, 200.0, 0.0], Key::Yellow, 0.30, 0.97),
    ([230.0, 200.0, 20.0], Key::Yellow, 0.25, 0.97),
    ([230.0, 100.0, 160.0], Key::Pink, 0.30, 0.97),
    ([224.0, 172.0, 140.0], Key::Skin, 0.35, 0.97),
    ([250.0, 240.0, 200.0], Key::LampHead, 0.80, 1.00),
    ([200.0, 30.0, 30.0], Key::Red, 0.25, 0.97),
    ([30.0, 140.0, 60.0], Key::GreenPaint, 0.25, 0.97),
    ([255.0, 255.0, 255.0], Key::Neutral, 0.03, 0.97),
    ([255.0, 255.0, 240.0], Key::Neutral, 0.03, 0.97),
    ([235.0, 235.0, 255.0], Key::Neutral, 0.03, 0.97),
    ([255.0, 250.0, 245.0], Key::Neutral, 0.03, 0.97),
];

const HORIZON: [f64; 3] = [205.0, 222.0, 240.0];
const ZENITH: [f64; 3] = [95.0, 150.0, 225.0];
const FOG_STEPS: [f64; 7] = [0.0, 0.02, 0.04, 0.07, 0.1, 0.14, 0.18];
/// Quantisation of the lookup table: 6 bits a channel.
const Q_SHIFT: u32 = 2;
/// Components smaller than this are JPEG edge noise, not objects.
pub const MIN_AREA_PX: usize = 40;
/// Components this close along a row or column touch: JPEG leaves a seam
/// of unmatched pixels up to this wide between two parts of one object.
const TOUCH_PX: usize = 3;

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Light on an upward face: `0.45 + 0.55 · sun_z` for the renderer's sun
/// `(0.35, 0.25, 0.9)` normalised.
const TOP_LIGHT: f64 = 0.9462;

/// Flat ground cover (`colour`, key): lit from straight above, so one
/// shading, and only the fog free.
const GROUND_COVER: [([f64; 3], Key); 3] = [
    ([128.0, 112.0, 92.0], Key::Ground),
    ([70.0, 70.0, 75.0], Key::Road),
    ([120.0, 180.0, 80.0], Key::Grass),
];

/// Ground cover fits closer than this (JPEG noise on a flat area) win
/// before any object colour is tried.
const GROUND_COVER_TOLERANCE: f64 = 6.0;

/// The distance of `p` to the colours ground cover of colour `c` takes
/// under any fog: `p(f) = (1 − f)·L·c + f·h`, a line in colour space.
fn ground_cover_distance(p: [f64; 3], c: [f64; 3]) -> f64 {
    ground_cover_fit(p, c).0
}

/// The distance of `p` to the fog line of ground cover `c`, and the fog
/// weight of the nearest point on it.
fn ground_cover_fit(p: [f64; 3], c: [f64; 3]) -> (f64, f64) {
    let lit = c.map(|v| v * TOP_LIGHT);
    let dir = [0, 1, 2].map(|i| HORIZON[i] - lit[i]);
    let rel = [0, 1, 2].map(|i| p[i] - lit[i]);
    let dd: f64 = dir.iter().map(|v| v * v).sum();
    let f = ([0, 1, 2].map(|i| rel[i] * dir[i]).iter().sum::<f64>() / dd).clamp(0.0, 0.95);
    (dist(rel, dir.map(|v| v * f)), f)
}

/// The fog weight a pixel of ground cover `key` shows (`None` for other
/// keys).
fn ground_cover_fog(rgb: [u8; 3], key: Key) -> Option<f64> {
    let (c, _) = GROUND_COVER.iter().find(|(_, k)| *k == key)?;
    Some(ground_cover_fit(rgb.map(f64::from), *c).1)
}

/// The key of one colour (the slow path behind the lookup table).
fn classify_color(p: [f64; 3]) -> Key {
    let ground = GROUND_COVER
        .iter()
        .map(|(c, key)| (ground_cover_distance(p, *c), *key))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match ground {
        Some((d, key)) if d <= GROUND_COVER_TOLERANCE => key,
        _ => classify_object_color(p),
    }
}

/// The key of one colour among sky and object parts only: what a pixel is
/// where it cannot be ground cover.
fn classify_object_color(p: [f64; 3]) -> Key {
    let norm = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let tolerance = 9.0 + 0.07 * norm;
    let mut best = (f64::INFINITY, Key::None);
    // Sky: unshaded, on the horizon–zenith segment.
    let hz = [0, 1, 2].map(|i| ZENITH[i] - HORIZON[i]);
    let hz2: f64 = hz.iter().map(|v| v * v).sum();
    let t = ([0, 1, 2]
        .map(|i| (p[i] - HORIZON[i]) * hz[i])
        .iter()
        .sum::<f64>()
        / hz2)
        .clamp(0.0, 1.0);
    let sky = [0, 1, 2].map(|i| HORIZON[i] + t * hz[i]);
    let d = dist(p, sky);
    if d < best.0 {
        best = (d, Key::Sky);
    }
    for (c, key, s_min, s_max) in PALETTE {
        let cc: f64 = c.iter().map(|v| v * v).sum();
        for &f in &FOG_STEPS {
            let q = [0, 1, 2].map(|i| p[i] - f * HORIZON[i]);
            let s = ([0, 1, 2].map(|i| q[i] * c[i]).iter().sum::<f64>() / cc)
                .clamp(s_min * (1.0 - f), s_max * (1.0 - f) + 0.02);
            // Grey fits every colour a little: specific colours win ties.
            let bias = if key == Key::Neutral { 4.0 } else { 0.0 };
            let d = dist(q, c.map(|v| v * s)) + bias;
            if d < best.0 {
                best = (d, key);
            }
        }
    }
    if best.0 <= tolerance {
        best.1
    } else if norm < DARK_NORM {
        // Dark and thin (a lamp post, a tyre seen edge on): 4:2:0 JPEG
        // bleeds the neighbours' chroma into it, but it stays dark.
        Key::Neutral
    } else {
        Key::None
    }
}

/// Colours darker than this (norm of the RGB vector) count as dark grey
/// whatever their chroma.
const DARK_NORM: f64 = 75.0;

/// A lookup table of `classify` over the quantised colour cube.
fn table(classify: fn([f64; 3]) -> Key) -> Vec<u8> {
    let n = 1usize << (8 - Q_SHIFT);
    let mut table = vec![0u8; n * n * n];
    let half = f64::from(1u32 << Q_SHIFT) / 2.0;
    for r in 0..n {
        for g in 0..n {
            for b in 0..n {
                let p = [r, g, b].map(|v| ((v << Q_SHIFT) as f64) + half);
                table[(r * n + g) * n + b] = classify(p) as u8;
            }
        }
    }
    table
}

fn lookup(table: &[u8], rgb: [u8; 3]) -> Key {
    let n = 1usize << (8 - Q_SHIFT);
    let [r, g, b] = rgb.map(|v| usize::from(v >> Q_SHIFT));
    let code = table.get((r * n + g) * n + b).copied().unwrap_or(0);
    KEYS.get(usize::from(code)).copied().unwrap_or(Key::None)
}

fn key_of(rgb: [u8; 3]) -> Key {
    static LUT: OnceLock<Vec<u8>> = OnceLock::new();
    lookup(LUT.get_or_init(|| table(classify_color)), rgb)
}

/// [`key_of`] where ground cover is ruled out.
fn object_key_of(rgb: [u8; 3]) -> Key {
    static LUT: OnceLock<Vec<u8>> = OnceLock::new();
    lookup(LUT.get_or_init(|| table(classify_object_color)), rgb)
}

/// One object the model can see.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// What it looks like.
    pub class: Class,
    /// Its colour word ("red", "white", …).
    pub color: &'static str,
    /// `[x1, y1, x2, y2]` in pixels, exclusive right and bottom edges.
    pub bbox: [f64; 4],
    /// A representative pixel: the component pixel nearest its centroid
    /// (inside the object even for a concave shape).
    pub point: [f64; 2],
    /// Pixel count.
    pub area: usize,
    /// Whether it touches the image border (possibly cut off).
    pub at_border: bool,
}

impl Candidate {
    /// Box width (px).
    pub fn width(&self) -> f64 {
        self.bbox[2] - self.bbox[0]
    }

    /// Box height (px).
    pub fn height(&self) -> f64 {
        self.bbox[3] - self.bbox[1]
    }

    /// Box centre.
    pub fn center(&self) -> [f64; 2] {
        [
            0.5 * (self.bbox[0] + self.bbox[2]),
            0.5 * (self.bbox[1] + self.bbox[3]),
        ]
    }
}

#[derive(Debug, Clone)]
struct Comp {
    key: Key,
    area: usize,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
    luma_sum: f64,
    /// Pixels brighter than any face of a grey paint can be
    /// ([`WHITE_LUMA`]).
    bright: usize,
    /// Pixels whose four neighbours share the key: JPEG seams along an
    /// edge are one or two pixels thick and have almost none.
    interior: usize,
    class: Option<Class>,
    /// Merged into another component.
    parent: Option<usize>,
}

impl Comp {
    fn w(&self) -> usize {
        self.x1 + 1 - self.x0
    }
    fn h(&self) -> usize {
        self.y1 + 1 - self.y0
    }
    fn fill(&self) -> f64 {
        self.area as f64 / (self.w() * self.h()).max(1) as f64
    }
    /// An empty component of `key`, no class yet.
    fn new(key: Key) -> Comp {
        Comp {
            key,
            area: 0,
            x0: usize::MAX,
            y0: usize::MAX,
            x1: 0,
            y1: 0,
            luma_sum: 0.0,
            bright: 0,
            interior: 0,
            class: None,
            parent: None,
        }
    }

    /// Counts pixel `i` in; `inside(j)` says whether pixel `j` is of the
    /// component too, for the interior count.
    fn add(&mut self, image: &RgbImage, i: usize, inside: impl Fn(usize) -> bool) {
        let (w, h) = (image.width, image.height);
        let (x, y) = (i % w, i / w);
        self.area += 1;
        self.x0 = self.x0.min(x);
        self.y0 = self.y0.min(y);
        self.x1 = self.x1.max(x);
        self.y1 = self.y1.max(y);
        let l = luma(image.pixel(x, y));
        self.luma_sum += l;
        self.bright += usize::from(l >= WHITE_LUMA);
        let interior = x > 0
            && x + 1 < w
            && y > 0
            && y + 1 < h
            && [i - 1, i + 1, i - w, i + w].into_iter().all(inside);
        self.interior += usize::from(interior);
    }

    /// The component of `pixels`, all of `key`; `inside(j)` says whether
    /// pixel `j` is one of them.
    fn of_pixels(
        pixels: &[usize],
        key: Key,
        image: &RgbImage,
        inside: impl Fn(usize) -> bool,
    ) -> Comp {
        let mut comp = Comp::new(key);
        for &i in pixels {
            comp.add(image, i, &inside);
        }
        comp
    }

    fn absorb(&mut self, other: &Comp) {
        self.area += other.area;
        self.x0 = self.x0.min(other.x0);
        self.y0 = self.y0.min(other.y0);
        self.x1 = self.x1.max(other.x1);
        self.y1 = self.y1.max(other.y1);
        self.luma_sum += other.luma_sum;
        self.bright += other.bright;
        self.interior += other.interior;
    }
}

/// Luma that grey car paint (160, 165, 170) does not reach even on its
/// roof (about 156), and white paint's roof (about 222) does.
const WHITE_LUMA: f64 = 180.0;

/// Rec. 601 luma.
fn luma(p: [u8; 3]) -> f64 {
    0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])
}

/// Segments an image into candidate objects (largest first; the order
/// [`with_lamp_posts`] sorts them in).
pub fn segment(image: &RgbImage) -> Vec<Candidate> {
    let (w, h) = (image.width, image.height);
    let n = w * h;
    let keys = pixel_keys(image);
    // Connected components of one key (4-neighbours).
    let mut label = vec![u32::MAX; n];
    let mut comps: Vec<Comp> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..n {
        let key = keys[start];
        if matches!(key, Key::None | Key::Sky | Key::Ground) || label[start] != u32::MAX {
            continue;
        }
        let id = comps.len() as u32;
        let mut comp = Comp::new(key);
        label[start] = id;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            comp.add(image, i, |j| keys[j] == key);
            let mut visit = |j: usize| {
                if keys[j] == key && label[j] == u32::MAX {
                    label[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        comps.push(comp);
    }
    for (id, comp) in comps.iter_mut().enumerate() {
        if comp.key == Key::Bush {
            trim_to_dome(image, &mut label, comp, id as u32);
        }
    }
    // Which components touch (across unmatched JPEG edge pixels).
    let mut touching: FxHashMap<(usize, usize), usize> = FxHashMap::default();
    for y in 0..h {
        for x in 0..w {
            let a = label[y * w + x];
            if a == u32::MAX {
                continue;
            }
            for d in 1..=TOUCH_PX {
                for (nx, ny) in [(x + d, y), (x, y + d)] {
                    if nx >= w || ny >= h {
                        continue;
                    }
                    let b = label[ny * w + nx];
                    if b != u32::MAX && b != a {
                        let pair = (a.min(b) as usize, a.max(b) as usize);
                        *touching.entry(pair).or_insert(0) += 1;
                    }
                }
            }
        }
    }
    // Faces of one object split by a seam of JPEG-blurred pixels are one
    // component again.
    let mut pairs: Vec<((usize, usize), usize)> = touching.iter().map(|(k, v)| (*k, *v)).collect();
    pairs.sort_unstable();
    for ((a, b), count) in &pairs {
        if comps[*a].key == comps[*b].key && *count >= 4 && !seam_onto_bush(&comps, *a, *b) {
            merge(&mut comps, *b, *a);
        }
    }
    let mut by_root: FxHashMap<(usize, usize), usize> = FxHashMap::default();
    for ((a, b), count) in pairs {
        let (ra, rb) = (root(&comps, a), root(&comps, b));
        if ra != rb {
            *by_root.entry((ra.min(rb), ra.max(rb))).or_insert(0) += count;
        }
    }
    let mut neighbours: Vec<Vec<(usize, usize)>> = vec![Vec::new(); comps.len()];
    for ((a, b), count) in by_root {
        neighbours[a].push((b, count));
        neighbours[b].push((a, count));
    }
    for list in &mut neighbours {
        list.sort_unstable_by(|p, q| q.1.cmp(&p.1).then(p.0.cmp(&q.0)));
    }
    cut_poles_off_grey_bodies(&label, &mut comps, w);
    classify(&mut comps, &neighbours);
    join_sign_posts(&mut comps);
    join_plinths(&mut comps, &neighbours);
    // One luma map for the two passes that read luma across pixels.
    let lumas: Vec<f64> = (0..n).map(|i| luma(image.pixel(i % w, i / w))).collect();
    buildings::split_buildings(image, &lumas, &mut label, &mut comps);
    with_lamp_posts(candidates(image, &label, &comps), image, &lumas)
}

/// The smallest grey block taken for a car seen end on (a car 30 m away
/// is some 27 × 22 px); a statue's head alone is smaller.
const MIN_SQUARE_CAR_PX: usize = 600;
/// A row of a grey body narrower than this share of its widest row is a
/// pole's: a lamp post 6 px wide behind a car 190 px long.
const POLE_ROW_SHARE: usize = 4;
/// Grey components smaller than this keep their box.
const MIN_BODY_PX: usize = 200;

/// A lamp post standing behind a grey car, or a flag pole beside it, is
/// one grey component with the car: the box of the pair is as tall as the
/// pole and the car reads as a pole or a statue. Where the rows narrower
/// than a quarter of the widest hold little of the component (a tenth at
/// most) and stretch its box by half again, the box is the body's rows
/// alone; the pole's few pixels stay in the count.
fn cut_poles_off_grey_bodies(label: &[u32], comps: &mut [Comp], w: usize) {
    let roots: Vec<usize> = (0..comps.len()).map(|i| root(comps, i)).collect();
    let mut rows: FxHashMap<usize, Vec<usize>> = FxHashMap::default();
    for (i, c) in comps.iter().enumerate() {
        if roots[i] == i && c.key == Key::Neutral && c.area >= MIN_BODY_PX {
            rows.insert(i, vec![0; c.h()]);
        }
    }
    if rows.is_empty() {
        return;
    }
    for (i, l) in label.iter().enumerate() {
        let Some(r) = roots.get(*l as usize) else {
            continue;
        };
        let y0 = comps[*r].y0;
        if let Some(n) = rows
            .get_mut(r)
            .and_then(|counts| counts.get_mut((i / w).checked_sub(y0)?))
        {
            *n += 1;
        }
    }
    for (i, counts) in rows {
        let widest = counts.iter().copied().max().unwrap_or(0);
        let wide = |n: &usize| *n * POLE_ROW_SHARE >= widest;
        let (Some(top), Some(bottom)) =
            (counts.iter().position(wide), counts.iter().rposition(wide))
        else {
            continue;
        };
        let body: usize = counts[top..=bottom].iter().sum();
        let comp = &mut comps[i];
        if body * 10 >= comp.area * 9 && comp.h() * 2 >= (bottom + 1 - top) * 3 {
            let y0 = comp.y0;
            comp.y0 = y0 + top;
            comp.y1 = y0 + bottom;
        }
    }
}

/// Whether joining bush components `a` and `b` would join a dome to a
/// grass edge's seam (the pair filling less than [`MIN_BUSH_FILL`] of
/// their box), which the trim of [`trim_to_dome`] had cut off.
fn seam_onto_bush(comps: &[Comp], a: usize, b: usize) -> bool {
    let (a, b) = (&comps[root(comps, a)], &comps[root(comps, b)]);
    if a.key != Key::Bush {
        return false;
    }
    let w = a.x1.max(b.x1) + 1 - a.x0.min(b.x0);
    let h = a.y1.max(b.y1) + 1 - a.y0.min(b.y0);
    ((a.area + b.area) as f64) < MIN_BUSH_FILL * (w * h) as f64
}

/// A bush's dome fills about three quarters of its box; one that fills
/// less than this has a seam attached (see [`trim_to_dome`]).
const MIN_BUSH_FILL: f64 = 0.4;
/// Less than this, even after the trim, is no bush at all.
const MIN_BUSH_SHAPE_FILL: f64 = 0.25;
/// Pixels deep in their own kind in the smallest dome worth cutting out:
/// a bush 14 px wide has some 30.
const MIN_DOME_CORE_PX: usize = 20;
/// How deep in the component a dome's core pixel is (px): deeper than a
/// seam is thick.
const DOME_DEPTH_PX: usize = 2;
/// Bush components this large are no bush without a dome's core: a dome
/// this size has a core of some 30 pixels, a strip of seam along a grass
/// edge none.
const MIN_STRIP_PX: usize = 150;

/// Cuts a bush component down to its dome. Where grass meets bare ground
/// or road, JPEG mixes their colours into a bush's yellow-green, a seam up
/// to four pixels thick that joins every bush on the edge and stretches
/// its box along the edge. The dome is the largest region of pixels deep
/// in their own kind (the whole square [`DOME_DEPTH_PX`] around them in
/// the component, which no seam has) with the ring that deep around it;
/// the rest leaves the component.
fn trim_to_dome(image: &RgbImage, label: &mut [u32], comp: &mut Comp, id: u32) {
    let w = image.width;
    let member = |label: &[u32], x: usize, y: usize| label[y * w + x] == id;
    let d = DOME_DEPTH_PX;
    let inner = |label: &[u32], x: usize, y: usize| {
        x >= comp.x0 + d
            && x + d <= comp.x1
            && y >= comp.y0 + d
            && y + d <= comp.y1
            && (y - d..=y + d).all(|v| (x - d..=x + d).all(|u| member(label, u, v)))
    };
    // The largest 8-connected region of inner pixels.
    let mut piece = vec![u32::MAX; comp.w() * comp.h()];
    let at = |x: usize, y: usize| (y - comp.y0) * comp.w() + (x - comp.x0);
    let (mut best, mut best_size, mut next) = (u32::MAX, 0usize, 0u32);
    let mut stack = Vec::new();
    for y in comp.y0..=comp.y1 {
        for x in comp.x0..=comp.x1 {
            if piece[at(x, y)] != u32::MAX || !inner(label, x, y) {
                continue;
            }
            let mut size = 0;
            piece[at(x, y)] = next;
            stack.push((x, y));
            while let Some((x, y)) = stack.pop() {
                size += 1;
                for v in y.saturating_sub(1)..=(y + 1).min(comp.y1) {
                    for u in x.saturating_sub(1)..=(x + 1).min(comp.x1) {
                        if u >= comp.x0
                            && v >= comp.y0
                            && piece[at(u, v)] == u32::MAX
                            && inner(label, u, v)
                        {
                            piece[at(u, v)] = next;
                            stack.push((u, v));
                        }
                    }
                }
            }
            if size > best_size {
                (best, best_size) = (next, size);
            }
            next += 1;
        }
    }
    // A seam alone is no bush: one thick in spots has almost no interior,
    // and [`candidates`] drops it as a seam; a strip as thick as a seam
    // along a whole grass edge has interior, but no core; a speck of it
    // four pixels thick has not one core pixel (a dome 15 px wide has a
    // few). A small dome with a small core stays whole.
    if best_size < MIN_DOME_CORE_PX {
        if comp.area >= MIN_STRIP_PX || best_size == 0 {
            comp.key = Key::None;
        }
        return;
    }
    // The dome and the ring of members around it stay.
    let keep = |x: usize, y: usize| {
        (y.saturating_sub(d)..=(y + d).min(comp.y1)).any(|v| {
            (x.saturating_sub(d)..=(x + d).min(comp.x1))
                .any(|u| u >= comp.x0 && v >= comp.y0 && piece[at(u, v)] == best)
        })
    };
    let mut kept: Vec<usize> = Vec::new();
    for y in comp.y0..=comp.y1 {
        for x in comp.x0..=comp.x1 {
            if !member(label, x, y) {
                continue;
            }
            if keep(x, y) {
                kept.push(y * w + x);
            } else {
                label[y * w + x] = u32::MAX;
            }
        }
    }
    *comp = Comp::of_pixels(&kept, comp.key, image, |j| label[j] == id);
}

/// Lamp posts come from the bar detector ([`bars`]) first: a thin
/// component that overlaps one of its bars is a piece of that post. The
/// components it missed keep the class their darkness gave them.
fn with_lamp_posts(mut out: Vec<Candidate>, image: &RgbImage, lumas: &[f64]) -> Vec<Candidate> {
    let posts = bars::lamp_posts(image, lumas);
    let overlaps = |a: &Candidate, b: &Candidate| {
        a.bbox[0] < b.bbox[2]
            && b.bbox[0] < a.bbox[2]
            && a.bbox[1] < b.bbox[3]
            && b.bbox[1] < a.bbox[3]
    };
    out.retain(|c| {
        !(matches!(c.class, Class::LampPost | Class::Pole) && posts.iter().any(|p| overlaps(c, p)))
    });
    out.extend(posts);
    out.sort_by(|a, b| {
        b.area
            .cmp(&a.area)
            .then(a.bbox[0].total_cmp(&b.bbox[0]))
            .then(a.bbox[1].total_cmp(&b.bbox[1]))
    });
    out
}

/// The root of a merged component.
fn root(comps: &[Comp], mut i: usize) -> usize {
    let mut guard = 0;
    while let Some(p) = comps[i].parent {
        i = p;
        guard += 1;
        if guard > comps.len() {
            break;
        }
    }
    i
}

fn merge(comps: &mut [Comp], part: usize, into: usize) {
    let (part, into) = (root(comps, part), root(comps, into));
    if part == into {
        return;
    }
    let absorbed = comps[part].clone();
    comps[into].absorb(&absorbed);
    comps[part].parent = Some(into);
}

fn classify(comps: &mut [Comp], neighbours: &[Vec<(usize, usize)>]) {
    // Objects whose colour names the class, or whose shape decides it.
    for c in comps.iter_mut().filter(|c| c.parent.is_none()) {
        let wide = |c: &Comp, ratio: f64| c.w() as f64 >= ratio * c.h() as f64;
        c.class = match c.key {
            Key::Tree => Some(Class::Tree),
            Key::Bush => Some(Class::Bush),
            Key::Bench => Some(Class::Bench),
            Key::Gate => Some(Class::Gate),
            Key::Building => Some(Class::Building),
            Key::Fountain => Some(Class::Fountain),
            Key::Fence => Some(Class::Fence),
            Key::Pink => Some(Class::Pedestrian),
            Key::Red => Some(Class::Car),
            Key::Grass => Some(Class::Grass),
            Key::Road => Some(Class::Road),
            Key::Blue => Some(if wide(c, 1.5) {
                Class::Car
            } else {
                Class::Sign
            }),
            // A bicycle is open (tubes, spokes, dark tyres) and fills
            // under half its box; a yellow car's paint fills more.
            Key::Yellow => Some(
                if c.fill() >= MIN_CAR_PAINT_FILL || (wide(c, 1.3) && c.fill() >= 0.45) {
                    Class::Car
                } else {
                    Class::Bicycle
                },
            ),
            // A bin stands twice as tall as it is wide; a green car seen
            // end on, roof and all, is about as tall as it is wide.
            Key::Bin | Key::GreenPaint => Some(if c.h() as f64 >= BIN_TALL * c.w() as f64 {
                Class::Bin
            } else {
                Class::Car
            }),
            Key::None
            | Key::Sky
            | Key::Ground
            | Key::Trunk
            | Key::Skin
            | Key::LampHead
            | Key::Neutral => None,
        };
    }
    // Parts join the object they touch.
    let order: Vec<usize> = {
        let mut o: Vec<usize> = (0..comps.len()).collect();
        o.sort_by(|a, b| comps[*b].area.cmp(&comps[*a].area).then(a.cmp(b)));
        o
    };
    for &i in &order {
        if comps[i].parent.is_some() {
            continue;
        }
        let key = comps[i].key;
        let pick = |want: &dyn Fn(&Comp) -> bool, comps: &[Comp]| {
            neighbours[i]
                .iter()
                .map(|(j, _)| root(comps, *j))
                .find(|j| *j != i && want(&comps[*j]))
        };
        match key {
            Key::Trunk | Key::Bench | Key::Gate => {
                // Trunk, bench and gate browns are alike in shadow: a thin
                // brown part hanging below a crown is the tree's trunk.
                let me = comps[i].clone();
                let trunk = |c: &Comp| {
                    c.class == Some(Class::Tree) && me.w() * 2 <= c.w() && me.y0 > c.y0 + c.h() / 3
                };
                // Dark brown legs and posts belong to the larger brown
                // object they touch.
                let owner = |c: &Comp| {
                    c.area >= me.area
                        && match c.class {
                            Some(Class::Bench | Class::Fence) => key != Key::Bench,
                            Some(Class::Gate) => key == Key::Trunk,
                            _ => false,
                        }
                };
                if let Some(j) = pick(&trunk, comps) {
                    merge(comps, i, j);
                } else if let Some(j) = pick(&owner, comps) {
                    merge(comps, i, j);
                } else if key == Key::Bench && me.h() * 2 > me.w() * 3 {
                    // Benches are wider than tall.
                    comps[i].class = None;
                }
            }
            Key::Skin => {
                // A head sits on a body larger than itself. A wall in
                // shade has the skin's colour at some fog, in bands that
                // can cut it from top to bottom: the band joins the wall
                // on either side.
                let area = comps[i].area;
                let body = |c: &Comp| c.class == Some(Class::Pedestrian) && c.area >= area;
                if let Some(j) = pick(&body, comps) {
                    merge(comps, i, j);
                    continue;
                }
                let walls: Vec<usize> = neighbours[i]
                    .iter()
                    .map(|(j, _)| root(comps, *j))
                    .filter(|j| {
                        *j != i
                            && comps[*j].class == Some(Class::Building)
                            && comps[*j].area >= area
                    })
                    .collect();
                for j in walls {
                    merge(comps, j, i);
                }
                if comps[i].area > area {
                    comps[i].class = Some(Class::Building);
                }
            }
            Key::Neutral => {
                let me = comps[i].clone();
                let thin = me.w() * 3 <= me.h();
                let dark = me.luma_sum / me.area.max(1) as f64 <= 50.0;
                // A lamp head caps a thin grey pole; seen from below it is
                // in shadow and beige like a building. (A white car's
                // sunlit panel or a statue's head has the lamp's cream,
                // but neither is thin under its cap.)
                let head = |c: &Comp| {
                    thin && c.y1 <= me.y0 + me.h() / 5
                        && (c.key == Key::LampHead
                            || (c.key == Key::Building && c.area * 2 <= me.area.max(1) * 3))
                };
                let owner = |c: &Comp| match c.class {
                    Some(Class::Sign) => hangs_below(&me, c),
                    Some(Class::Car | Class::Bench) => dark && me.area <= 2 * c.area,
                    // A bicycle's dark wheels outweigh its thin frame, each
                    // about four times over from the side; a black car
                    // beside a yellow fringe of JPEG outweighs it by far more.
                    Some(Class::Bicycle) => dark && me.area <= 8 * c.area,
                    // The grey basin is wider than the blue jet above it.
                    Some(Class::Fountain) => me.area <= 12 * c.area,
                    _ => false,
                };
                // A bicycle's dark wheels stand thin under its frame, which
                // a lamp head's test can take for a cap: the frame decides.
                let bicycle = |c: &Comp| c.class == Some(Class::Bicycle) && owner(c);
                if let Some(j) = pick(&bicycle, comps) {
                    merge(comps, i, j);
                } else if let Some(j) = pick(&head, comps) {
                    comps[i].class = Some(if dark_pole(&me) {
                        Class::LampPost
                    } else {
                        Class::Pole
                    });
                    merge(comps, j, i);
                } else if let Some(j) = pick(&owner, comps) {
                    merge(comps, i, j);
                } else {
                    let (cw, ch) = (me.w() as f64, me.h() as f64);
                    comps[i].class = if cw * 4.0 <= ch && dark_pole(&me) {
                        Some(Class::LampPost)
                    } else if cw * 4.0 <= ch {
                        Some(Class::Pole)
                    } else if ch >= 1.3 * cw {
                        Some(Class::Statue)
                    } else if cw >= 1.3 * ch && me.area >= 200 {
                        Some(Class::Car)
                    } else if me.area >= MIN_SQUARE_CAR_PX && me.fill() >= 0.6 {
                        // A car seen end on is about as tall as it is
                        // wide, and so is one half hidden.
                        Some(Class::Car)
                    } else {
                        None
                    };
                }
            }
            _ => {}
        }
    }
}

/// Whether `post` could hold up the sign `plate`: centred under it, much
/// narrower on average (a grey seam along the plate's lower edge may join
/// it, so not its box), starting no higher than the plate's upper third
/// (the post ends at the plate's middle). A lamp post behind a blue JPEG
/// fringe reaches above it.
fn hangs_below(post: &Comp, plate: &Comp) -> bool {
    let cx = (post.x0 + post.x1) / 2;
    (plate.x0..=plate.x1).contains(&cx)
        && post.area * 3 <= post.h() * plate.w()
        && post.y0 >= plate.y0 + plate.h() / 3
}

/// A sign's post below the plate is often cut into pieces where it crosses
/// the horizon or a ground edge (JPEG mixes it with what lies behind): grey
/// pieces that hang below the sign, each starting within half a plate of
/// the bottom reached so far, join it from the top down.
///
/// A large blue plate (0.7 × 0.56 m) that found no post under it, or only
/// a short one, is no sign: it is a blue car seen end on, 1.8 m wide and
/// some 1.3 m tall of paint, whose dark wheels may hang below it as a
/// stub. (On the calibration frames this takes 38 of the 81 blue-car
/// candidates back from signs, and 29 sign candidates, their posts hidden
/// behind something, for cars; a post of 1.5 plates does worse.)
fn join_sign_posts(comps: &mut [Comp]) {
    let signs: Vec<usize> = (0..comps.len())
        .filter(|i| comps[*i].parent.is_none() && comps[*i].class == Some(Class::Sign))
        .collect();
    for s in signs {
        let plate = comps[s].clone();
        let gap = (plate.h() / 2).max(6);
        loop {
            let bottom = comps[s].y1;
            let next = (0..comps.len())
                .filter(|j| *j != s && comps[*j].parent.is_none())
                .filter(|j| {
                    let c = &comps[*j];
                    // Whatever it was taken for: the beige JPEG seam under
                    // the plate can pass for a lamp head.
                    c.key == Key::Neutral
                        && hangs_below(c, &plate)
                        && c.y0 <= bottom + gap
                        && c.y1 > bottom
                })
                .min_by_key(|j| comps[*j].y0);
            let Some(j) = next else { break };
            merge(comps, j, s);
        }
        if plate.area >= MIN_POSTLESS_CAR_PX
            && (comps[s].h() as f64) < MIN_POST_PLATES * plate.h() as f64
        {
            comps[s].class = Some(Class::Car);
        }
    }
}

/// A bicycle's yellow frame fills under this share of its box (about a
/// third, rarely over 0.45); a yellow car's paint, seen any way, more.
const MIN_CAR_PAINT_FILL: f64 = 0.5;
/// A bin (0.5 m across, 1 m tall) is at least this many times as tall
/// as it is wide in the image, even seen from above; a car is not.
const BIN_TALL: f64 = 1.3;
/// A sign's post is three and a half times as long as its plate is
/// tall; a sign whose post below reaches less than this many plates (the
/// plate included) stands on none.
const MIN_POST_PLATES: f64 = 2.0;
/// A sign's plate this large is nearer than some 10 m, where its post is
/// some 120 px long and rarely all hidden.
const MIN_POSTLESS_CAR_PX: usize = 1500;

/// A statue stands on a plinth of grey stone (150, 150, 150), which
/// in the shade has the road's colour: a small patch of "road" under the
/// statue's body. It joins the statue it carries when it is centred under
/// it, starts below the statue's upper third and ends below it, and is no
/// larger than twice the statue (a stretch of real road beside it is).
fn join_plinths(comps: &mut [Comp], neighbours: &[Vec<(usize, usize)>]) {
    for r in 0..comps.len() {
        if comps[r].parent.is_some() || comps[r].class != Some(Class::Road) {
            continue;
        }
        let plinth = comps[r].clone();
        let cx = (plinth.x0 + plinth.x1) / 2;
        let carries = |s: &Comp| {
            s.class == Some(Class::Statue)
                && (s.x0..=s.x1).contains(&cx)
                && plinth.y0 >= s.y0 + s.h() / 3
                && plinth.y1 > s.y1
                && plinth.area <= 2 * s.area
        };
        let statue = neighbours[r]
            .iter()
            .map(|(j, _)| root(comps, *j))
            .find(|j| *j != r && carries(&comps[*j]));
        if let Some(s) = statue {
            merge(comps, r, s);
        }
    }
}

/// Mean luma below which a thin grey part is a lamp post's dark-grey
/// pole (luma 32–54 lit, up to 70 through the fog 40 m away) rather than a
/// light-grey flag pole (96–160).
const DARK_POLE_LUMA: f64 = 70.0;

fn dark_pole(comp: &Comp) -> bool {
    comp.luma_sum / comp.area.max(1) as f64 <= DARK_POLE_LUMA
}

fn color_word(comp: &Comp) -> &'static str {
    let mean = comp.luma_sum / comp.area.max(1) as f64;
    match (comp.key, comp.class) {
        (Key::Red, _) => "red",
        (Key::Blue, _) => "blue",
        (Key::Yellow, _) => "yellow",
        (Key::GreenPaint | Key::Tree | Key::Bush | Key::Bin | Key::Grass, _) => "green",
        (Key::Bench | Key::Gate | Key::Trunk, _) => "brown",
        (Key::Pink, _) => "pink",
        (Key::Building | Key::Fence | Key::Skin | Key::LampHead, _) => "beige",
        (Key::Fountain, _) => "blue",
        (Key::Road, _) => "grey",
        // A white car in shade is as dark as a grey one in the sun, but
        // its roof or sunny side is brighter than grey paint ever gets.
        (Key::Neutral, Some(Class::Car)) if mean > 115.0 || comp.bright * 20 >= comp.area => {
            "white"
        }
        (Key::Neutral, Some(Class::Car)) if mean < 40.0 => "black",
        (Key::Neutral, Some(Class::Statue)) => "white",
        _ => "grey",
    }
}

/// Classes whose parts can be a few pixels wide in a whole view.
fn thin_shaped(class: Class) -> bool {
    matches!(
        class,
        Class::Pole | Class::LampPost | Class::Sign | Class::Fence | Class::Bicycle
    )
}

fn candidates(image: &RgbImage, label: &[u32], comps: &[Comp]) -> Vec<Candidate> {
    let (w, h) = (image.width, image.height);
    let roots: Vec<usize> = (0..comps.len()).map(|i| root(comps, i)).collect();
    let mut sum = vec![(0.0f64, 0.0f64); comps.len()];
    for (i, l) in label.iter().enumerate() {
        if let Some(r) = roots.get(*l as usize) {
            sum[*r].0 += (i % w) as f64;
            sum[*r].1 += (i / w) as f64;
        }
    }
    let centroid: Vec<[f64; 2]> = (0..comps.len())
        .map(|i| {
            let a = comps[i].area.max(1) as f64;
            [sum[i].0 / a, sum[i].1 / a]
        })
        .collect();
    let mut nearest = vec![(f64::INFINITY, [0.0, 0.0]); comps.len()];
    for (i, l) in label.iter().enumerate() {
        if let Some(r) = roots.get(*l as usize) {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let c = centroid[*r];
            let d = (x - c[0]).powi(2) + (y - c[1]).powi(2);
            if d < nearest[*r].0 {
                nearest[*r] = (d, [x + 0.5, y + 0.5]);
            }
        }
    }
    comps
        .iter()
        .enumerate()
        .filter(|(i, c)| c.parent.is_none() && roots[*i] == *i && c.area >= MIN_AREA_PX)
        .filter_map(|(i, c)| {
            let class = c.class?;
            // A seam of edge pixels, not an object: almost no interior
            // (a thin pole of 3 px still has a third).
            let min_interior = if thin_shaped(class) { 1 } else { 3 };
            if c.interior * 10 < c.area * min_interior {
                return None;
            }
            // A dome fills some three quarters of its box and a hedge of
            // domes little less: a line of bush green this sparse is the
            // shaded side of a grass patch, seen along its edge.
            if class == Class::Bush && c.fill() < MIN_BUSH_SHAPE_FILL {
                return None;
            }
            Some(Candidate {
                class,
                color: color_word(c),
                bbox: [
                    c.x0 as f64,
                    c.y0 as f64,
                    (c.x1 + 1) as f64,
                    (c.y1 + 1) as f64,
                ],
                point: nearest[i].1,
                area: c.area,
                at_border: c.x0 == 0 || c.y0 == 0 || c.x1 + 1 >= w || c.y1 + 1 >= h,
            })
        })
        .collect()
}

/// The key of each pixel, row-major.
fn pixel_keys(image: &RgbImage) -> Vec<Key> {
    let w = image.width.max(1);
    let mut keys: Vec<Key> = (0..image.width * image.height)
        .map(|i| key_of(image.pixel(i % w, i / w)))
        .collect();
    horizon::unground_walls(image, &mut keys);
    keys
}

/// The key names of each pixel as [`segment`] sees them (for
/// diagnostics), row-major.
pub fn pixel_key_names(image: &RgbImage) -> Vec<String> {
    pixel_keys(image)
        .into_iter()
        .map(|k| format!("{k:?}"))
        .collect()
}

/// The palette key's name of a colour (for diagnostics).
pub fn key_name(rgb: [u8; 3]) -> String {
    format!("{:?}", key_of(rgb))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rendered(c: [f64; 3], light: f64, fog: f64) -> [f64; 3] {
        [0, 1, 2].map(|i| c[i] * light * (1.0 - fog) + HORIZON[i] * fog)
    }

    #[test]
    fn ground_cover_keys_at_any_fog_and_building_faces_stay_buildings() {
        for fog in [0.0, 0.03, 0.1, 0.3, 0.6] {
            let ground = rendered([128.0, 112.0, 92.0], TOP_LIGHT, fog);
            assert_eq!(classify_color(ground), Key::Ground, "fog {fog}");
            let road = rendered([70.0, 70.0, 75.0], TOP_LIGHT, fog);
            assert_eq!(classify_color(road), Key::Road, "fog {fog}");
        }
        // A wall facing away from the sun has nearly the ground's beige;
        // ground cover is only ever lit from above, so the wall is a wall.
        // (The sunniest wall, light 0.69, is the ground's colour at fog
        // 0.12, about 48 m away: no rule on one pixel tells them apart;
        // the horizon does, in `horizon`.)
        for light in [0.5, 0.6] {
            let wall = rendered([190.0, 170.0, 150.0], light, 0.02);
            assert_eq!(classify_color(wall), Key::Building, "light {light}");
        }
    }

    fn image(w: usize, h: usize, paint: impl Fn(usize, usize) -> [u8; 3]) -> RgbImage {
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&paint(x, y));
            }
        }
        RgbImage {
            width: w,
            height: h,
            rgb,
        }
    }

    const GRASS: [u8; 3] = [114, 170, 76];

    fn of_class(found: &[Candidate], class: Class) -> Vec<Candidate> {
        found.iter().filter(|c| c.class == class).cloned().collect()
    }

    #[test]
    fn a_wall_in_the_grounds_colour_is_a_building_above_and_below_the_horizon() {
        let rgb = |c: [f64; 3]| c.map(|v| v.round() as u8);
        // The sunniest wall side, 20 m away: the ground's beige at fog 0.13.
        let wall = rgb(rendered([190.0, 170.0, 150.0], 0.69, 0.054));
        assert_eq!(key_of(wall), Key::Ground, "the pixel rule alone is fooled");
        // Its foot is where the ground is 20 m away, seen from 1.5 m up.
        let on_wall = |x: usize, y: usize| (100..180).contains(&x) && (60..166).contains(&y);
        let scene = flat_ground(240, [128.0, 112.0, 92.0], |x, y| {
            on_wall(x, y).then_some(wall)
        });
        let buildings = of_class(&segment(&scene), Class::Building);
        assert_eq!(buildings.len(), 1, "{buildings:?}");
        assert_eq!(buildings[0].bbox, [100.0, 60.0, 180.0, 166.0]);
    }

    /// Flat ground cover of colour `cover` seen from 1.5 m up, 320 px
    /// wide and `h` high with the horizon at mid-height (its fog falling
    /// row by row), sky above, and `object` painted over it.
    fn flat_ground(
        h: usize,
        cover: [f64; 3],
        object: impl Fn(usize, usize) -> Option<[u8; 3]>,
    ) -> RgbImage {
        let rgb = |c: [f64; 3]| c.map(|v| v.round() as u8);
        let horizon = h / 2;
        image(320, h, |x, y| {
            if let Some(c) = object(x, y) {
                c
            } else if y < horizon {
                rgb(HORIZON)
            } else {
                let range = 616.0 * 1.5 / (y as f64 + 0.5 - horizon as f64);
                let x = range / 350.0;
                rgb(rendered(cover, TOP_LIGHT, x / (1.0 + x)))
            }
        })
    }

    /// A street seen from 1.5 m up, horizon at row 160.
    fn street(object: impl Fn(usize, usize) -> Option<[u8; 3]>) -> RgbImage {
        flat_ground(320, [70.0, 70.0, 75.0], object)
    }

    #[test]
    fn a_grey_car_in_the_roads_colour_is_told_apart_by_its_rows() {
        // Grey paint on the shaded side of a car 1.2 m tall, 8 m away: the
        // road's colour some 90 m away, so every pixel passes for road on
        // its own.
        let side = rendered([160.0, 165.0, 170.0], 0.6, 0.0224).map(|v| v.round() as u8);
        assert_eq!(key_of(side), Key::Road, "the pixel rule alone is fooled");
        let body = |x: usize, y: usize| (60..260).contains(&x) && (183..275).contains(&y);
        let found = segment(&street(|x, y| body(x, y).then_some(side)));
        let cars = of_class(&found, Class::Car);
        assert_eq!(cars.len(), 1, "{found:?}");
        assert_eq!(cars[0].bbox, [60.0, 183.0, 260.0, 275.0], "{found:?}");
        assert_eq!(cars[0].color, "grey");
    }

    #[test]
    fn a_white_car_in_shade_is_white_by_its_roof() {
        let side = rendered([235.0, 235.0, 235.0], 0.45, 0.02).map(|v| v.round() as u8);
        let roof = rendered([235.0, 235.0, 235.0], TOP_LIGHT, 0.02).map(|v| v.round() as u8);
        let found = segment(&street(|x, y| {
            // A strip of roof over a tall shaded side: darker on average
            // than a grey car in the sun.
            ((60..260).contains(&x) && (190..290).contains(&y)).then_some(if y < 196 {
                roof
            } else {
                side
            })
        }));
        let cars = of_class(&found, Class::Car);
        assert_eq!(cars.len(), 1, "{found:?}");
        assert_eq!(cars[0].color, "white", "{found:?}");
    }

    #[test]
    fn a_sign_post_cut_by_a_ground_edge_joins_its_plate() {
        let plate = |x: usize, y: usize| (100..140).contains(&x) && (40..72).contains(&y);
        // The post, cut at rows 100..104 as the horizon cuts it.
        let post = |x: usize, y: usize| {
            (118..122).contains(&x) && (72..160).contains(&y) && !(100..104).contains(&y)
        };
        let sign = image(240, 180, |x, y| {
            if plate(x, y) {
                [18, 54, 120]
            } else if post(x, y) {
                [40, 40, 44]
            } else {
                GRASS
            }
        });
        let found = segment(&sign);
        let signs = of_class(&found, Class::Sign);
        assert_eq!(signs.len(), 1, "{found:?}");
        assert_eq!(signs[0].bbox, [100.0, 40.0, 140.0, 160.0], "{found:?}");
        assert!(of_class(&found, Class::Pole).is_empty(), "{found:?}");
    }

    #[test]
    fn a_thin_grey_part_is_a_lamp_post_when_dark_and_a_flag_pole_when_light() {
        // Each pole stands in front of a shaded crown as dark as itself on
        // its right, so the bar detector (which wants brighter pixels on
        // both sides) misses it: its darkness alone must name it.
        let crown = [20, 62, 26];
        let scene = |pole: [u8; 3]| {
            image(240, 200, |x, y| {
                if (118..122).contains(&x) && (30..190).contains(&y) {
                    pole
                } else if (122..200).contains(&x) && (20..170).contains(&y) {
                    crown
                } else {
                    GRASS
                }
            })
        };
        let dark = segment(&scene([40, 41, 45]));
        let posts = of_class(&dark, Class::LampPost);
        assert_eq!(posts.len(), 1, "{dark:?}");
        assert_eq!(posts[0].bbox, [118.0, 30.0, 122.0, 190.0], "{dark:?}");
        assert!(of_class(&dark, Class::Pole).is_empty(), "{dark:?}");
        // Flag-pole grey (160) in light 0.85.
        let light = segment(&scene([136, 136, 136]));
        assert_eq!(of_class(&light, Class::Pole).len(), 1, "{light:?}");
        assert!(of_class(&light, Class::LampPost).is_empty(), "{light:?}");
    }

    #[test]
    fn a_cream_patch_on_a_wide_grey_body_is_no_lamp_head() {
        // A white car with a sunlit panel the lamp's cream: not thin under
        // its cap, so no pole of either kind.
        let car = image(240, 160, |x, y| {
            if (60..80).contains(&x) && (50..58).contains(&y) {
                [250, 240, 200]
            } else if (60..180).contains(&x) && (50..100).contains(&y) {
                [200, 200, 200]
            } else {
                GRASS
            }
        });
        let found = segment(&car);
        let cars = of_class(&found, Class::Car);
        assert_eq!(cars.len(), 1, "{found:?}");
        assert!(
            found
                .iter()
                .all(|c| !matches!(c.class, Class::Pole | Class::LampPost)),
            "{found:?}"
        );
    }

    #[test]
    fn a_skin_coloured_band_of_a_wall_is_no_persons_head() {
        let rgb = |c: [f64; 3]| c.map(|v| v.round() as u8);
        let wall = rgb(rendered([190.0, 170.0, 150.0], 0.5, 0.02));
        // A wall in shade has the skin's colour at some fog, in a band,
        // and JPEG leaves a speck of pink on its edge.
        let band = rgb(rendered([224.0, 172.0, 140.0], 0.5, 0.05));
        let pink = rgb(rendered([230.0, 100.0, 160.0], 0.7, 0.02));
        let head = rgb(rendered([224.0, 172.0, 140.0], 0.8, 0.02));
        assert_eq!(key_of(band), Key::Skin);
        assert_eq!(key_of(head), Key::Skin);
        let person = |x: usize, y: usize| (200..208).contains(&x) && (92..150).contains(&y);
        let scene = flat_ground(240, [128.0, 112.0, 92.0], |x, y| {
            if person(x, y) {
                Some(if y < 100 { head } else { pink })
            } else if (170..174).contains(&x) && (60..72).contains(&y) {
                Some(pink)
            } else if (140..170).contains(&x) && (40..150).contains(&y) {
                Some(band)
            } else {
                ((40..280).contains(&x) && (40..150).contains(&y)).then_some(wall)
            }
        });
        let found = segment(&scene);
        let people = of_class(&found, Class::Pedestrian);
        // The largest is the one "the person" means.
        assert_eq!(
            people.first().map(|p| p.bbox),
            Some([200.0, 92.0, 208.0, 150.0]),
            "{found:?}"
        );
        let walls = of_class(&found, Class::Building);
        assert_eq!(walls.len(), 1, "{found:?}");
        assert!(
            walls[0].area > 110 * 240 - 1000,
            "the band is wall: {found:?}"
        );
    }

    #[test]
    fn a_seam_along_a_grass_edge_is_cut_off_the_bush_it_touches() {
        let bush = rendered([104.0, 159.0, 56.0], 0.8, 0.02).map(|v| v.round() as u8);
        assert_eq!(key_of(bush), Key::Bush);
        // A dome 40 px wide on the ground line, and the seam JPEG draws
        // along a grass edge in the bush's colour: two pixels thick,
        // running 120 px off to the left.
        let dome = |x: usize, y: usize| {
            let (dx, dy) = (x as f64 - 200.0, y as f64 - 170.0);
            dx * dx + dy * dy <= 400.0 && y <= 170
        };
        let seam = |x: usize, y: usize| (60..185).contains(&x) && (169..171).contains(&y);
        let scene = flat_ground(240, [128.0, 112.0, 92.0], |x, y| {
            (dome(x, y) || seam(x, y)).then_some(bush)
        });
        let found = segment(&scene);
        let bushes = of_class(&found, Class::Bush);
        assert_eq!(bushes.len(), 1, "{found:?}");
        // The dome's own box, give or take its outermost pixels.
        let dome_box = [180.0, 150.0, 221.0, 171.0];
        let off = bushes[0]
            .bbox
            .iter()
            .zip(dome_box)
            .map(|(a, b)| (a - b).abs());
        assert!(off.fold(0.0, f64::max) <= 1.0, "{found:?}");
    }

    #[test]
    fn the_shaded_side_of_a_grass_patch_is_no_bush() {
        // The patch's side, seen along its edge, is a line of the bush's
        // green in shade, four pixels thick and running across the
        // ground to within 2 px of a dome 40 px wide; and a straight
        // strip of seam, as thick, along a grass edge further down.
        let shade = rendered([104.0, 159.0, 56.0], 0.5, 0.02).map(|v| v.round() as u8);
        let lit = rendered([104.0, 159.0, 56.0], 0.8, 0.02).map(|v| v.round() as u8);
        assert_eq!(key_of(shade), Key::Bush);
        let side = |x: usize, y: usize| {
            x <= 228 && (y as f64 - 150.0 + (228.0 - x as f64) / 3.0).abs() < 2.0
        };
        let dome = |x: usize, y: usize| {
            let (dx, dy) = (x as f64 - 250.0, y as f64 - 150.0);
            dx * dx + dy * dy <= 400.0 && y <= 150
        };
        let scene = flat_ground(240, [128.0, 112.0, 92.0], |x, y| {
            if dome(x, y) {
                Some(lit)
            } else {
                let strip = (20..220).contains(&x) && (200..204).contains(&y);
                (strip || (x >= 60 && side(x, y))).then_some(shade)
            }
        });
        let found = segment(&scene);
        let bushes = of_class(&found, Class::Bush);
        assert_eq!(bushes.len(), 1, "{found:?}");
        assert!(bushes[0].bbox[0] >= 229.0, "{found:?}");
    }

    #[test]
    fn a_car_is_a_car_end_on_and_with_a_lamp_post_behind_it() {
        let white = rendered([235.0, 235.0, 235.0], 0.8, 0.01).map(|v| v.round() as u8);
        let post = rendered([60.0, 60.0, 60.0], 0.7, 0.01).map(|v| v.round() as u8);
        // Seen from the side, with a post 6 px wide rising from its roof
        // to the top of the image: one grey component 240 px tall.
        let body = |x: usize, y: usize| (60..260).contains(&x) && (190..260).contains(&y);
        let pole = |x: usize, y: usize| (150..156).contains(&x) && y < 190;
        let found = segment(&street(|x, y| {
            if body(x, y) {
                Some(white)
            } else {
                pole(x, y).then_some(post)
            }
        }));
        let cars = of_class(&found, Class::Car);
        assert_eq!(cars.len(), 1, "{found:?}");
        assert_eq!(cars[0].bbox, [60.0, 190.0, 260.0, 260.0], "{found:?}");
        // Seen from behind: about as tall as wide. A block of a statue's
        // head's size is no car.
        let rear = |x: usize, y: usize| (120..200).contains(&x) && (190..260).contains(&y);
        let head = |x: usize, y: usize| (250..270).contains(&x) && (200..220).contains(&y);
        let found = segment(&street(|x, y| (rear(x, y) || head(x, y)).then_some(white)));
        let cars = of_class(&found, Class::Car);
        assert_eq!(cars.len(), 1, "{found:?}");
        assert_eq!(cars[0].bbox, [120.0, 190.0, 200.0, 260.0], "{found:?}");
    }

    #[test]
    fn painted_cars_seen_end_on_are_cars_and_signs_bins_and_bicycles_keep_their_shapes() {
        let paint = |c: [f64; 3]| rendered(c, 0.8, 0.01).map(|v| v.round() as u8);
        let classes = |shape: &dyn Fn(usize, usize) -> Option<[u8; 3]>| -> Vec<Class> {
            let found = segment(&street(shape));
            let mut out: Vec<Class> = found
                .iter()
                .filter(|c| !c.class.is_ground_cover())
                .map(|c| c.class)
                .collect();
            out.dedup();
            out
        };
        // The rear of a car, roof and all: 80 px wide, 70 tall.
        let rear = |x: usize, y: usize| (120..200).contains(&x) && (190..260).contains(&y);
        for color in [
            [30.0, 60.0, 200.0],
            [30.0, 140.0, 60.0],
            [230.0, 200.0, 20.0],
        ] {
            let car = paint(color);
            assert_eq!(
                classes(&|x, y| rear(x, y).then_some(car)),
                [Class::Car],
                "{color:?}"
            );
        }
        // A blue car cut by the image's edge is taller than wide, but
        // has no post.
        let blue = paint([30.0, 60.0, 200.0]);
        let cut = |x: usize, y: usize| x >= 280 && (190..260).contains(&y);
        assert_eq!(classes(&|x, y| cut(x, y).then_some(blue)), [Class::Car]);
        // A sign's plate on its post, a bin twice as tall as wide and a
        // bicycle's open frame keep their class.
        let plate = |x: usize, y: usize| (140..180).contains(&x) && (120..152).contains(&y);
        let post = |x: usize, y: usize| (158..162).contains(&x) && (152..240).contains(&y);
        let (sign, grey) = (paint([30.0, 90.0, 200.0]), paint([60.0, 60.0, 60.0]));
        let signs = classes(&|x, y| plate(x, y).then_some(sign).or(post(x, y).then_some(grey)));
        assert_eq!(signs, [Class::Sign]);
        let bin = paint([20.0, 110.0, 60.0]);
        let tall = |x: usize, y: usize| (150..172).contains(&x) && (200..244).contains(&y);
        assert_eq!(classes(&|x, y| tall(x, y).then_some(bin)), [Class::Bin]);
        // A bicycle's yellow parts: the top tube, the post at the front
        // wheel and the handlebar across it (the wheels are black).
        let frame = paint([240.0, 200.0, 0.0]);
        let bicycle = |x: usize, y: usize| {
            let (tube, post) = ((130..190).contains(&x), (186..190).contains(&x));
            (tube && (222..226).contains(&y))
                || (post && (205..250).contains(&y))
                || ((180..196).contains(&x) && (203..206).contains(&y))
        };
        assert_eq!(
            classes(&|x, y| bicycle(x, y).then_some(frame)),
            [Class::Bicycle]
        );
    }

    #[test]
    fn a_two_pixel_seam_is_not_an_object_and_a_blob_is() {
        let grass = [114, 170, 76];
        let bush = [94, 143, 50];
        let seam = image(
            200,
            120,
            |_, y| if y == 60 || y == 61 { bush } else { grass },
        );
        let found = segment(&seam);
        assert!(found.iter().all(|c| c.class != Class::Bush), "{found:?}");
        let blob = image(200, 120, |x, y| {
            if (80..120).contains(&x) && (40..80).contains(&y) {
                bush
            } else {
                grass
            }
        });
        let bushes: Vec<Candidate> = segment(&blob)
            .into_iter()
            .filter(|c| c.class == Class::Bush)
            .collect();
        assert_eq!(bushes.len(), 1, "{bushes:?}");
        assert_eq!(bushes[0].bbox, [80.0, 40.0, 120.0, 80.0]);
    }

    #[test]
    fn a_speck_four_pixels_thick_is_no_bush_and_a_small_dome_is() {
        let grass = [114, 170, 76];
        let bush = [94, 143, 50];
        // A speck of JPEG seam (120 px), and a dome 15 px wide, 8 tall.
        let speck = |x: usize, y: usize| (40..70).contains(&x) && (60..64).contains(&y);
        let dome = |x: usize, y: usize| {
            let (dx, dy) = ((x as f64 - 140.0) / 7.5, (y as f64 - 68.0) / 8.0);
            y < 68 && dx * dx + dy * dy <= 1.0
        };
        let scene = image(200, 120, |x, y| {
            if speck(x, y) || dome(x, y) {
                bush
            } else {
                grass
            }
        });
        let found = segment(&scene);
        let bushes = of_class(&found, Class::Bush);
        assert_eq!(bushes.len(), 1, "{found:?}");
        assert!(bushes[0].bbox[0] >= 132.0, "{bushes:?}");
    }
}
