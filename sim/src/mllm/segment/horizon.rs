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

use super::{dist, object_key_of, Key, RgbImage};

/// Columns are pooled in this many bins to find where the sky ends.
const BINS: usize = 16;
/// The horizon tilts by at most this (rows per column): a drone's roll of
/// about 15°.
const MAX_SLOPE: f64 = 0.27;
/// Rows just above the horizon line left alone: JPEG mixes the two there.
const MARGIN_ROWS: f64 = 2.0;
/// How far (RGB) a pixel below the horizon may differ from the wall face
/// above it: JPEG noise on a flat face.
const FACE_TOLERANCE: f64 = 6.0;
/// Pixels averaged for a face's colour, just above the horizon.
const FACE_ROWS: usize = 6;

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
}

/// Carries the face that ends at row `top` of column `x` on downwards
/// over ground-keyed pixels of its colour.
fn follow_face_down(image: &RgbImage, keys: &mut [Key], x: usize, top: usize) {
    let (w, h) = (image.width, image.height);
    if top < FACE_ROWS || top >= h {
        return;
    }
    let key = keys[(top - 1) * w + x];
    if matches!(key, Key::None | Key::Sky | Key::Ground) {
        return;
    }
    let rows = top - FACE_ROWS..top;
    if rows.clone().any(|y| keys[y * w + x] != key) {
        return;
    }
    let mut face = [0.0; 3];
    for y in rows {
        let p = image.pixel(x, y);
        for c in 0..3 {
            face[c] += f64::from(p[c]) / FACE_ROWS as f64;
        }
    }
    let mut misses = 0;
    for y in top..h {
        let i = y * w + x;
        match keys[i] {
            Key::Ground if dist(image.pixel(x, y).map(f64::from), face) <= FACE_TOLERANCE => {
                keys[i] = key;
                misses = 0;
            }
            k if k == key => misses = 0,
            // One or two pixels of JPEG noise, not the face's edge.
            Key::Ground | Key::None if misses < 2 => misses += 1,
            _ => break,
        }
    }
}

/// Where the sky meets what stands below it: the lowest row of the sky
/// that reaches down from the top of each column, pooled per bin of
/// columns, and the line that lies on or below every bin's value (objects
/// standing in front of the horizon only lift a bin) with the least area
/// between. `None` when too little sky is seen to place it.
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
    let mut best: Option<(f64, Horizon)> = None;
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
            let area: f64 = gaps.iter().sum();
            if best.is_none_or(|(a, _)| area < a) {
                best = Some((area, line));
            }
        }
    }
    best.map(|(_, line)| line)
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
    fn no_horizon_without_enough_sky() {
        let (w, h) = (320, 200);
        let keys = keys_with_sky_to(w, h, |x| if x < 30 { 50 } else { 0 });
        assert_eq!(horizon(&keys, w, h), None);
    }
}
