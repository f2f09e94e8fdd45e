//! Walls in the ground's colour: ground cover lies below the horizon.
//!
//! A wall lit at 0.62–0.73 has the beige of bare ground at some fog (the
//! sunniest wall is the ground about 50 m away), so the per-pixel ground
//! rule takes whole walls for ground, and the building they belong to
//! loses them or vanishes. The horizon settles it, as it does for a person
//! looking at the picture: the ground ends where the sky begins, so a
//! "ground" pixel above that line is an object. The face goes on below the
//! line in the same colour (the range to a wall barely changes down a
//! column, while the ground's fog drops row by row), so each column of it
//! is followed down while the colour holds.
//!
//! Below the horizon the same fact works the other way round. Flat ground
//! `r` rows below the line is at one range, so it shows one fog: fitting
//! the ground's fog by row ([`GroundFog`]) tells a grey car's shaded side,
//! which has the road's colour some 90 m away, from the road 8 m away
//! beside it. Pixels whose fog is not their row's are objects; the rows of
//! such a face that happen to match their row are taken back by following
//! the face up and down its column.

use std::ops::Range;

use super::{dist, ground_cover_fog, object_key_of, Key, RgbImage};

/// Columns are pooled in this many bins to find where the sky ends.
const BINS: usize = 16;
/// The horizon tilts by at most this (rows per column): a drone's roll of
/// about 15°.
const MAX_SLOPE: f64 = 0.27;
/// A bin whose sky ends this close above the horizon line lies on it
/// (the line is fitted to bins some 56 px wide: JPEG and the bin's
/// deepest column move its value by a row or two).
const MEETS_ROWS: f64 = 3.0;
/// Rows just above the horizon line left alone: JPEG mixes the two there.
const MARGIN_ROWS: f64 = 2.0;
/// How far (RGB) a pixel below the horizon may differ from the wall face
/// above it: JPEG noise on a flat face.
const FACE_TOLERANCE: f64 = 6.0;
/// Pixels averaged for a face's colour, just above the horizon.
const FACE_ROWS: usize = 6;
/// How far a ground-cover pixel's fog may stray from the ground's at its
/// row before it is taken for an object (JPEG noise on one pixel's fog is
/// about 0.01).
const FOG_TOLERANCE: f64 = 0.03;
/// Rows whose ground is nearer than this fog (about 7 m) are left out of
/// the fit: their fog is lost in the colour's rounding.
const MIN_FIT_FOG: f64 = 0.02;
/// How far from an edge between keys a pixel's fog is trusted (px).
const EDGE_PX: usize = 2;
/// Rows whose median proposes a fog model (spread over all rows).
const PROPOSAL_ROWS: usize = 30;
/// Ground-cover pixels a row needs to count in the fit.
const MIN_ROW_PIXELS: usize = 16;
/// The most rows the sky may end below the true horizon (the ground plane
/// ends 50 m away seen from 4 m up).
const MAX_DELTA_ROWS: u32 = 50;

/// The fog of flat ground `r` rows below the horizon line. Ground there is
/// at a range ∝ 1/(r + δ) (δ: how far below the true horizon the sky
/// ends), and fog is `x/(1 + x)` of range/350 m, so `u = (1 − f)/f` is a
/// line in `r`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GroundFog {
    slope: f64,
    offset: f64,
}

impl GroundFog {
    fn at(&self, r: f64) -> f64 {
        let u = self.slope * r + self.offset;
        if u <= 0.0 {
            1.0
        } else {
            1.0 / (1.0 + u)
        }
    }
}

/// The horizon as a line in the image: row `a + b · column`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Horizon {
    a: f64,
    b: f64,
}

impl Horizon {
    fn row_at(&self, x: usize) -> f64 {
        self.a + self.b * x as f64
    }
}

/// Re-keys the "ground" pixels of objects: those above the horizon, and
/// below it those that carry on the colour of the face above.
pub(super) fn unground_walls(image: &RgbImage, keys: &mut [Key]) {
    let (w, h) = (image.width, image.height);
    if w == 0 || keys.len() != w * h {
        return;
    }
    let Some(line) = horizon(keys, w, h) else {
        return;
    };
    for x in 0..w {
        let top = (line.row_at(x) - MARGIN_ROWS).floor();
        if top < 1.0 {
            continue;
        }
        let top = (top as usize).min(h);
        for y in 0..top {
            let i = y * w + x;
            if keys[i] == Key::Ground {
                keys[i] = object_key_of(image.pixel(x, y));
            }
        }
        follow_face_down(image, keys, x, top);
    }
    unground_by_fog(image, keys, line);
}

/// Re-keys ground-cover pixels whose fog is not the ground's at their row.
/// Only pixels amid their own key are judged: where two covers meet, JPEG
/// mixes them into colours of no fog at all.
fn unground_by_fog(image: &RgbImage, keys: &mut [Key], line: Horizon) {
    let (w, h) = (image.width, image.height);
    // Each ground-cover pixel's fog and its rows below the line, once.
    let fogs: Vec<Option<(f64, f64)>> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let r = y as f64 - line.row_at(x);
            let f = ground_cover_fog(image.pixel(x, y), keys[i])?;
            (r >= 1.0).then_some((r, f))
        })
        .collect();
    let Some(model) = ground_fog(&fogs, h) else {
        return;
    };
    let judged = keys.to_vec();
    let mut rekeyed = vec![false; keys.len()];
    let amid = |x: usize, y: usize| {
        let key = judged[y * w + x];
        x >= EDGE_PX
            && y >= EDGE_PX
            && x + EDGE_PX < w
            && y + EDGE_PX < h
            && [
                (x - EDGE_PX, y),
                (x + EDGE_PX, y),
                (x, y - EDGE_PX),
                (x, y + EDGE_PX),
            ]
            .iter()
            .all(|(u, v)| judged[v * w + u] == key)
    };
    for (i, fog) in fogs.iter().enumerate() {
        let Some((r, f)) = *fog else { continue };
        let (x, y) = (i % w, i / w);
        if !amid(x, y) {
            continue;
        }
        // Near the horizon the fog changes fast from row to row: allow for
        // two rows of error in the line.
        let slack = (model.at(r - 2.0) - model.at(r + 2.0)).abs();
        if (f - model.at(r)).abs() > FOG_TOLERANCE + slack {
            keys[i] = object_key_of(image.pixel(x, y));
            rekeyed[i] = keys[i] != Key::None;
        }
    }
    follow_rekeyed_faces(image, keys, &rekeyed);
}

/// Resolution of the fog histograms the fit counts votes in (a tenth of
/// a pixel's JPEG noise).
const FOG_BIN: f64 = 0.001;
/// Bins of fog 0 to 1.
const FOG_BINS: usize = 1001;

/// The ground-cover fogs of one row as a cumulative histogram, so that
/// counting those near a model's fog is two loads instead of a search.
struct RowFogs {
    /// Row below the line (centre).
    r: f64,
    /// `cum[b]`: pixels whose fog falls in a bin below `b`.
    cum: Vec<u32>,
}

impl RowFogs {
    fn new(r: usize, fogs: &[f64]) -> Self {
        let mut cum = vec![0u32; FOG_BINS + 1];
        for f in fogs {
            cum[fog_bin(*f) + 1] += 1;
        }
        for b in 1..cum.len() {
            cum[b] += cum[b - 1];
        }
        RowFogs {
            r: r as f64 + 0.5,
            cum,
        }
    }
    fn len(&self) -> u32 {
        self.cum[FOG_BINS]
    }
    /// The fog half of the row's pixels are below (to a bin).
    fn median(&self) -> f64 {
        let half = self.len() / 2;
        let b = self.cum.partition_point(|c| *c <= half).saturating_sub(1);
        b as f64 * FOG_BIN
    }
    /// Pixels within [`FOG_TOLERANCE`] of fog `f`.
    fn near(&self, f: f64) -> u32 {
        let lo = fog_bin(f - FOG_TOLERANCE);
        let hi = fog_bin(f + FOG_TOLERANCE);
        self.cum[hi + 1] - self.cum[lo]
    }
}

fn fog_bin(f: f64) -> usize {
    ((f / FOG_BIN).round().max(0.0) as usize).min(FOG_BINS - 1)
}

/// The ground's fog by row, fitted so that an object in the ground's
/// colour cannot bend it even where it crowds the ground out of most of a
/// row: each row's median fog proposes a model for each offset `δ`, and
/// the model most ground-cover pixels agree with (within
/// [`FOG_TOLERANCE`]) wins.
fn ground_fog(fogs: &[Option<(f64, f64)>], h: usize) -> Option<GroundFog> {
    let mut by_row: Vec<Vec<f64>> = vec![Vec::new(); h];
    for (r, f) in fogs.iter().flatten() {
        if let Some(row) = by_row.get_mut(*r as usize) {
            row.push(*f);
        }
    }
    let rows: Vec<RowFogs> = by_row
        .iter()
        .enumerate()
        .filter(|(_, fogs)| !fogs.is_empty())
        .map(|(r, fogs)| RowFogs::new(r, fogs))
        .collect();
    let proposals: Vec<(f64, f64)> = rows
        .iter()
        .filter(|row| row.len() as usize >= MIN_ROW_PIXELS)
        .map(|row| (row.r, row.median()))
        .filter(|(_, f)| *f >= MIN_FIT_FOG)
        .map(|(r, f)| (r, (1.0 - f) / f))
        .collect();
    if proposals.len() < 8 {
        return None;
    }
    let agreeing =
        |model: &GroundFog| -> u32 { rows.iter().map(|row| row.near(model.at(row.r))).sum() };
    let step = proposals.len().div_ceil(PROPOSAL_ROWS).max(1);
    let mut best: Option<(u32, GroundFog)> = None;
    for delta in (0..=MAX_DELTA_ROWS).step_by(5) {
        let delta = f64::from(delta);
        for (r, u) in proposals.iter().step_by(step) {
            let slope = u / (r + delta);
            let model = GroundFog {
                slope,
                offset: slope * delta,
            };
            let votes = agreeing(&model);
            if best.is_none_or(|(v, _)| votes > v) {
                best = Some((votes, model));
            }
        }
    }
    best.map(|(_, model)| model)
}

/// Carries the face that ends at row `top` of column `x` on downwards
/// over ground-keyed pixels of its colour.
fn follow_face_down(image: &RgbImage, keys: &mut [Key], x: usize, top: usize) {
    if top >= FACE_ROWS {
        follow_face(image, keys, x, top - FACE_ROWS..top, true);
    }
}

/// Carries a face of one key seen in `rows` of column `x` on (down, or
/// up) over ground-cover pixels within JPEG noise of its mean colour,
/// stepping over a pixel or two of noise.
fn follow_face(image: &RgbImage, keys: &mut [Key], x: usize, rows: Range<usize>, down: bool) {
    let (w, h) = (image.width, image.height);
    if rows.end > h || rows.is_empty() {
        return;
    }
    let key = keys[rows.start * w + x];
    if matches!(key, Key::None | Key::Sky) || is_ground_cover(key) {
        return;
    }
    if rows.clone().any(|y| keys[y * w + x] != key) {
        return;
    }
    let n = rows.len() as f64;
    let mut face = [0.0; 3];
    for y in rows.clone() {
        let p = image.pixel(x, y);
        for c in 0..3 {
            face[c] += f64::from(p[c]) / n;
        }
    }
    let onward: Box<dyn Iterator<Item = usize>> = if down {
        Box::new(rows.end..h)
    } else {
        Box::new((0..rows.start).rev())
    };
    let mut misses = 0;
    for y in onward {
        let i = y * w + x;
        let near = dist(image.pixel(x, y).map(f64::from), face) <= FACE_TOLERANCE;
        match keys[i] {
            k if is_ground_cover(k) && near => {
                keys[i] = key;
                misses = 0;
            }
            k if k == key => misses = 0,
            // One or two pixels of JPEG noise, not the face's edge.
            k if (is_ground_cover(k) || k == Key::None) && misses < 2 => misses += 1,
            _ => break,
        }
    }
}

fn is_ground_cover(key: Key) -> bool {
    matches!(key, Key::Ground | Key::Road | Key::Grass)
}

/// Carries each run of at least [`FACE_ROWS`] pixels that the fog rule
/// took from the ground on up and down its column: the rows of a face
/// whose colour happens to be the ground's at that row are no less part
/// of it.
fn follow_rekeyed_faces(image: &RgbImage, keys: &mut [Key], rekeyed: &[bool]) {
    let (w, h) = (image.width, image.height);
    for x in 0..w {
        let mut y = 0;
        while y < h {
            if !rekeyed[y * w + x] {
                y += 1;
                continue;
            }
            let start = y;
            while y < h && rekeyed[y * w + x] && keys[y * w + x] == keys[start * w + x] {
                y += 1;
            }
            if y - start >= FACE_ROWS {
                follow_face(image, keys, x, start..start + FACE_ROWS, false);
                follow_face(image, keys, x, y - FACE_ROWS..y, true);
            }
        }
    }
}

/// Where the sky meets what stands below it: the lowest row of the sky
/// that reaches down from the top of each column, pooled per bin of
/// columns, and the line that lies on or below every bin's value and
/// meets the most of them (within [`MEETS_ROWS`]), then has the least area
/// between. Objects standing in front of the horizon only lift the bins
/// they stand in; the bins they leave alone all lie on the true line. (The
/// least area alone tilts the line towards a row of buildings that lift
/// half the bins.) `None` when too little sky is seen to place it.
pub(super) fn horizon(keys: &[Key], w: usize, h: usize) -> Option<Horizon> {
    let bin_w = w.div_ceil(BINS).max(1);
    let mut deepest: Vec<Option<(f64, f64)>> = vec![None; w.div_ceil(bin_w)];
    for x in 0..w {
        let run = (0..h).take_while(|y| keys[y * w + x] == Key::Sky).count();
        if run == 0 || run == h {
            continue;
        }
        let slot = &mut deepest[x / bin_w];
        if slot.is_none_or(|(_, y)| run as f64 > y) {
            *slot = Some((x as f64, run as f64));
        }
    }
    let points: Vec<(f64, f64)> = deepest.into_iter().flatten().collect();
    if points.len() * 4 < BINS {
        return None;
    }
    let mut best: Option<(usize, f64, Horizon)> = None;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i..] {
            let b = if q.0 > p.0 {
                (q.1 - p.1) / (q.0 - p.0)
            } else {
                0.0
            };
            if b.abs() > MAX_SLOPE {
                continue;
            }
            let line = Horizon {
                a: p.1 - b * p.0,
                b,
            };
            let gaps: Vec<f64> = points.iter().map(|r| line.a + line.b * r.0 - r.1).collect();
            if gaps.iter().any(|g| *g < -0.5) {
                continue;
            }
            let meets = gaps.iter().filter(|g| **g <= MEETS_ROWS).count();
            let area: f64 = gaps.iter().sum();
            if best.is_none_or(|(m, a, _)| meets > m || (meets == m && area < a)) {
                best = Some((meets, area, line));
            }
        }
    }
    best.map(|(_, _, line)| line)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys_with_sky_to(w: usize, h: usize, sky_rows: impl Fn(usize) -> usize) -> Vec<Key> {
        let mut keys = vec![Key::Ground; w * h];
        for x in 0..w {
            for y in 0..sky_rows(x) {
                keys[y * w + x] = Key::Sky;
            }
        }
        keys
    }

    #[test]
    fn the_horizon_is_where_the_sky_ends_whatever_stands_on_it() {
        // A tilted horizon with two buildings rising above it.
        let (w, h) = (320, 200);
        let true_row = |x: usize| 100.0 + 0.1 * x as f64;
        let keys = keys_with_sky_to(w, h, |x| {
            let row = true_row(x) as usize;
            if (40..90).contains(&x) || (200..260).contains(&x) {
                row - 50
            } else {
                row
            }
        });
        let line = horizon(&keys, w, h).expect("a horizon");
        for x in [0, 60, 160, 230, 319] {
            assert!(
                (line.row_at(x) - true_row(x)).abs() <= 1.5,
                "column {x}: {} vs {}",
                line.row_at(x),
                true_row(x)
            );
        }
    }

    #[test]
    fn buildings_over_most_of_the_view_do_not_tilt_the_horizon() {
        // A level horizon at row 460; buildings rise over the left ten
        // bins of sixteen, with a gap between two at column 552 where the
        // sky ends a row early. The two bins either side of the gap would
        // tilt the line by a row in eight columns.
        let (w, h) = (896, 896);
        let keys = keys_with_sky_to(w, h, |x| match x {
            552 => 459,
            0..560 => 260 + x / 4,
            _ => 460,
        });
        let line = horizon(&keys, w, h).expect("a horizon");
        for x in [0, 300, 600, 895] {
            assert!(
                (line.row_at(x) - 460.0).abs() <= 1.5,
                "column {x}: {}",
                line.row_at(x)
            );
        }
    }

    #[test]
    fn no_horizon_without_enough_sky() {
        let (w, h) = (320, 200);
        let keys = keys_with_sky_to(w, h, |x| if x < 30 { 50 } else { 0 });
        assert_eq!(horizon(&keys, w, h), None);
    }
}
