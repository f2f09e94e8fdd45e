//! Lamp posts from pixels: thin dark vertical bars.
//!
//! A lamp post's pole is a few pixels wide in most views, so colour keys
//! fail on it: 4:2:0 JPEG bleeds the background's chroma into it and rings
//! bright on both sides. Its brightness survives: the dark-grey pole is a
//! luma valley much darker than whatever lies behind it. So the pole is
//! found row by row as a short dark run with brighter pixels on both sides,
//! runs that continue each other downwards become a bar (less the runs
//! that leave its line), and a tall, narrow, grey (not brown, like a
//! trunk) bar is a pole. The lamp head on top (a bright box, beige when
//! seen from below) joins the pole's candidate, so that its box and point
//! cover the whole lamp post; a bar with no head must be taller still.

use std::ops::Range;

use crate::scene::Class;

use super::{Candidate, RgbImage};

/// Pixels darker than this (luma) can be part of a pole.
const DARK_LUMA: f64 = 58.0;
/// How much brighter both sides of a run must be.
const SIDE_CONTRAST: f64 = 12.0;
/// Largest channel spread of a pole pixel (JPEG tints its edges).
const MAX_SPREAD: f64 = 22.0;
/// Widest run (px) a pole can be.
const MAX_WIDTH: usize = 18;
/// Shortest bar (rows).
const MIN_HEIGHT: usize = 24;
/// Least height per pixel of width of a bar under a lamp head. A 5 m lamp
/// post is some 40 pole widths tall (15 and more through JPEG's
/// widening, or with its foot hidden); a car's wheel under a bright body
/// is well under 8.
const MIN_ASPECT: usize = 8;
/// The same for a bar with no head in sight: the dark wheels of a bicycle
/// seen nearly end-on reach 8.
const MIN_HEADLESS_ASPECT: usize = 14;
/// Rows a bar may skip (a JPEG block edge, a bright object behind it).
const MAX_GAP: usize = 2;
/// Longest break (rows) between two pieces of one pole.
const JOIN_GAP: usize = 20;
/// Largest `r − b` and `r − g` of a grey bar's mean colour: trunks and
/// dark bench legs are brown.
const MAX_TINT: f64 = 12.0;

/// One dark run of a row.
#[derive(Debug, Clone, Copy)]
struct Run {
    y: usize,
    x0: usize,
    /// Exclusive.
    x1: usize,
}

/// Runs stacked into a bar.
#[derive(Debug, Clone, Default)]
struct Bar {
    runs: Vec<Run>,
}

impl Bar {
    fn last(&self) -> Option<Run> {
        self.runs.last().copied()
    }
    fn height(&self) -> usize {
        match (self.runs.first(), self.runs.last()) {
            (Some(a), Some(b)) => b.y + 1 - a.y,
            _ => 0,
        }
    }
    /// Mean x of a run's centre, doubled (integers).
    fn centre2(run: Run) -> usize {
        run.x0 + run.x1
    }
    /// Whether the bar leans more than a pole can: a lamp post is nearly
    /// vertical in the image; a dark edge drifting sideways is not one.
    fn upright(&self) -> bool {
        let (Some(a), Some(b)) = (self.runs.first(), self.runs.last()) else {
            return false;
        };
        let drift = Bar::centre2(*a).abs_diff(Bar::centre2(*b)) as f64 / 2.0;
        let x0 = self.runs.iter().map(|r| r.x0).min().unwrap_or(0);
        let x1 = self.runs.iter().map(|r| r.x1).max().unwrap_or(0);
        let width = self.median_width() as f64;
        drift <= 0.12 * self.height() as f64 + 2.0 * width && (x1 - x0) as f64 <= 3.0 * width + 6.0
    }
    /// The bar without the runs that leave the pole's line: where a pole
    /// passes in front of a dark object (a car's wheel, its shadow) the
    /// stacking follows that object's edge away from the pole. The line
    /// runs through the centres of the bar's first- and third-quartile
    /// runs, so a pole leaning with the camera's roll keeps all of its own.
    fn trimmed(self) -> Bar {
        let n = self.runs.len();
        if n < 4 {
            return self;
        }
        let (a, b) = (self.runs[n / 4], self.runs[3 * n / 4]);
        let (ca, cb) = (Bar::centre2(a) as f64 / 2.0, Bar::centre2(b) as f64 / 2.0);
        let lean = if b.y > a.y {
            (cb - ca) / (b.y - a.y) as f64
        } else {
            0.0
        };
        let reach = self.median_width() as f64 + 2.0;
        let runs = self
            .runs
            .into_iter()
            .filter(|r| {
                let on_line = ca + lean * (r.y as f64 - a.y as f64);
                (Bar::centre2(*r) as f64 / 2.0 - on_line).abs() <= reach
            })
            .collect();
        Bar { runs }
    }
    fn median_width(&self) -> usize {
        let mut w: Vec<usize> = self.runs.iter().map(|r| r.x1 - r.x0).collect();
        w.sort_unstable();
        w.get(w.len() / 2).copied().unwrap_or(0)
    }
}

/// Whether a pixel can be part of a pole: dark and nearly grey (a tree's
/// shaded crown is as dark, but green).
fn pole_like(p: [u8; 3], luma: f64) -> bool {
    let max = p.iter().max().copied().unwrap_or(0);
    let min = p.iter().min().copied().unwrap_or(0);
    luma < DARK_LUMA && f64::from(max - min) < MAX_SPREAD
}

/// The dark runs of row `y` with brighter pixels on both sides.
fn runs_of_row(image: &RgbImage, lumas: &[f64], y: usize) -> Vec<Run> {
    let w = image.width;
    let row = &lumas[y * w..(y + 1) * w];
    let like = |x: usize| pole_like(image.pixel(x, y), row[x]);
    let mut out = Vec::new();
    let mut x = 0;
    while x < w {
        if !like(x) {
            x += 1;
            continue;
        }
        let x0 = x;
        while x < w && like(x) {
            x += 1;
        }
        let x1 = x;
        if x1 - x0 > MAX_WIDTH || x0 < 2 || x1 + 2 > w {
            continue;
        }
        let mean = row[x0..x1].iter().sum::<f64>() / (x1 - x0) as f64;
        // JPEG blurs the edge over a pixel: the brighter of the two
        // pixels beside the run counts.
        let left = row[x0 - 1].max(row[x0 - 2]);
        let right = row[x1].max(row[x1 + 1]);
        if left - mean >= SIDE_CONTRAST && right - mean >= SIDE_CONTRAST {
            out.push(Run { y, x0, x1 });
        }
    }
    out
}

/// Stacks the runs of all rows into bars (a run continues the bar whose
/// last run it overlaps, a few rows up at most).
fn stack(image: &RgbImage, lumas: &[f64]) -> Vec<Bar> {
    let mut open: Vec<Bar> = Vec::new();
    let mut done: Vec<Bar> = Vec::new();
    for y in 0..image.height {
        for run in runs_of_row(image, lumas, y) {
            let continues = open.iter_mut().find(|b| {
                b.last().is_some_and(|l| {
                    l.y < y && y - l.y <= MAX_GAP + 1 && run.x0 <= l.x1 && l.x0 <= run.x1
                })
            });
            match continues {
                Some(bar) => bar.runs.push(run),
                None => open.push(Bar { runs: vec![run] }),
            }
        }
        let (still, closed): (Vec<Bar>, Vec<Bar>) = open
            .into_iter()
            .partition(|b| b.last().is_some_and(|l| y - l.y <= MAX_GAP));
        open = still;
        done.extend(closed);
    }
    done.extend(open);
    join_aligned(done)
}

/// Joins a bar to the one continuing it below across a short break (a
/// dark object behind the pole hides its contrast for a few rows).
fn join_aligned(mut bars: Vec<Bar>) -> Vec<Bar> {
    bars.sort_by_key(|b| b.runs.first().map_or(0, |r| r.y));
    let mut out: Vec<Bar> = Vec::new();
    for bar in bars {
        let (Some(first), width) = (bar.runs.first().copied(), bar.median_width()) else {
            continue;
        };
        let joins = out.iter_mut().find(|b| {
            b.last().is_some_and(|l| {
                let gap = first.y.saturating_sub(l.y);
                let reach = 2 * width.max(b.median_width()) + 2;
                l.y < first.y
                    && gap <= JOIN_GAP.max(3 * width)
                    && Bar::centre2(first).abs_diff(Bar::centre2(l)) <= 2 * reach
            })
        });
        match joins {
            Some(b) => b.runs.extend(bar.runs),
            None => out.push(bar),
        }
    }
    out
}

/// Whether a bar is a pole: tall, narrow and grey.
fn is_pole(image: &RgbImage, bar: &Bar) -> bool {
    let width = bar.median_width().max(1);
    if bar.height() < MIN_HEIGHT || bar.height() < MIN_ASPECT * width || !bar.upright() {
        return false;
    }
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    for r in &bar.runs {
        for x in r.x0..r.x1 {
            let p = image.pixel(x, r.y);
            for (s, v) in sum.iter_mut().zip(p) {
                *s += f64::from(v);
            }
            n += 1;
        }
    }
    let [r, g, b] = sum.map(|s| s / n.max(1) as f64);
    // Only a warm tint rules a bar out: the sky's blue or a crown's green
    // bleeds into a thin pole in front of it.
    r - b <= MAX_TINT && r - g <= MAX_TINT
}

/// The pixels where whatever caps a pole lies (a lamp head, a sign
/// plate): a few pole widths around the top of the bar and above it.
fn cap_window(image: &RgbImage, bar: &Bar) -> Option<(Range<usize>, Range<usize>)> {
    let top = bar.runs.first()?;
    let width = bar.median_width().max(1);
    let cx = (top.x0 + top.x1) / 2;
    let reach = 4 * width + 3;
    Some((
        cx.saturating_sub(reach)..(cx + reach + 1).min(image.width),
        top.y.saturating_sub(3 * width + 3)..top.y + 1,
    ))
}

/// The lamp head's pixels: cream-coloured, just above the bar's top
/// within a few pole widths.
fn head_pixels(image: &RgbImage, lumas: &[f64], bar: &Bar) -> Vec<(usize, usize)> {
    let Some((xs, ys)) = cap_window(image, bar) else {
        return Vec::new();
    };
    let w = image.width;
    let mut out = Vec::new();
    for y in ys {
        for x in xs.clone() {
            let [r, g, b] = image.pixel(x, y).map(f64::from);
            // The head's cream [250, 240, 200] is yellower than the beige
            // of buildings and ground behind it: its g − b is four times
            // its r − g, theirs are about equal (2.5 times keeps JPEG noise
            // on the ground out). The sky is blue, trees are green, and a
            // bicycle's yellow frame has next to no blue at all.
            if lumas[y * w + x] >= 70.0
                && r >= b + 8.0
                && r + 6.0 >= g
                && g - b >= 2.5 * (r - g) + 4.0
                && b >= 0.6 * r
            {
                out.push((x, y));
            }
        }
    }
    out
}

/// Whether the bar ends under a blue sign plate (a sign's post, which
/// the segmenter joins to the plate): darker than the sky, and blue, to
/// either side of the pole (the top of a pole against the sky is tinted
/// dark blue by JPEG, but only within a pixel or two of itself).
fn under_plate(image: &RgbImage, lumas: &[f64], bar: &Bar) -> bool {
    let (Some((xs, ys)), Some(top)) = (cap_window(image, bar), bar.runs.first()) else {
        return false;
    };
    let w = image.width;
    let pole = top.x0.saturating_sub(2)..top.x1 + 2;
    let mut blue = 0;
    for y in ys {
        for x in xs.clone().filter(|x| !pole.contains(x)) {
            let [r, g, b] = image.pixel(x, y).map(f64::from);
            if b >= r + 40.0 && b >= g + 15.0 && lumas[y * w + x] < 120.0 {
                blue += 1;
            }
        }
    }
    blue >= bar.median_width().max(2).pow(2)
}

/// Lamp-post candidates of an image.
pub fn lamp_posts(image: &RgbImage, lumas: &[f64]) -> Vec<Candidate> {
    let (w, h) = (image.width, image.height);
    if w < 8 || h < 8 || lumas.len() != w * h {
        return Vec::new();
    }
    stack(image, lumas)
        .into_iter()
        .map(Bar::trimmed)
        .filter(|bar| is_pole(image, bar) && !under_plate(image, lumas, bar))
        .filter_map(|bar| {
            let mut pixels: Vec<(usize, usize)> = bar
                .runs
                .iter()
                .flat_map(|r| (r.x0..r.x1).map(move |x| (x, r.y)))
                .collect();
            let head = head_pixels(image, lumas, &bar);
            // A few bright pixels are JPEG ringing, not a head.
            if head.len() >= bar.median_width().max(2).pow(2) {
                pixels.extend(head);
            } else if bar.height() < MIN_HEADLESS_ASPECT * bar.median_width().max(1) {
                return None;
            }
            Some(candidate(&pixels, w, h))
        })
        .collect()
}

fn candidate(pixels: &[(usize, usize)], w: usize, h: usize) -> Candidate {
    let n = pixels.len().max(1) as f64;
    let (sx, sy) = pixels
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + *x as f64, b + *y as f64));
    let c = [sx / n, sy / n];
    let mut bbox = [f64::INFINITY, f64::INFINITY, 0.0f64, 0.0f64];
    let mut best = (f64::INFINITY, [0.0, 0.0]);
    for (x, y) in pixels {
        let (x, y) = (*x as f64, *y as f64);
        bbox = [
            bbox[0].min(x),
            bbox[1].min(y),
            bbox[2].max(x + 1.0),
            bbox[3].max(y + 1.0),
        ];
        let d = (x - c[0]).powi(2) + (y - c[1]).powi(2);
        if d < best.0 {
            best = (d, [x + 0.5, y + 0.5]);
        }
    }
    Candidate {
        class: Class::LampPost,
        color: "black",
        bbox,
        point: best.1,
        area: pixels.len(),
        at_border: bbox[0] <= 0.0 || bbox[1] <= 0.0 || bbox[2] >= w as f64 || bbox[3] >= h as f64,
    }
}
