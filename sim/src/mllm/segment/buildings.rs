//! Buildings that stand together: one wall colour, told apart by their faces.
//!
//! Every building is painted the same beige, so a row of them, or one
//! behind another, is one component of one key, and "the leftmost building"
//! points at the pair. The renderer shades a face by its normal alone (no
//! cast shadows), so a face is a region of one luma that drifts only with
//! its fog, and luma steps where two faces meet. Two walls of one building
//! meet at a corner: an upright edge that both reach up to the same top;
//! the roof, lit from above, meets the walls along their tops. Where a
//! nearer building hides part of another, the edge between their faces is
//! the near one's outline instead, and the far one's top goes on above it
//! or ends at another height. So faces are joined across corners and roof
//! edges only, and each group of faces is one building.
//!
//! Fog would tell the depth step too, but not well enough: the wall colour
//! and the horizon's are so nearly parallel that an 8-bit face fits fogs
//! 0.02 apart equally well.

use rustc_hash::FxHashMap;

use super::{root, Comp, Key, RgbImage};
use crate::scene::Class;

/// Luma step between neighbouring pixels of one face: JPEG noise on a
/// flat face moves luma by a level, an edge between faces steps by more
/// across each of its two or three blurred pixels.
const FACE_STEP: f64 = 1.5;
/// Luma step over four pixels that marks an edge between faces, whose
/// pixels belong to no face. A face's fog drifts far less over four
/// pixels; a wall 10 m behind another of the same shade at 30 m is some
/// 3.5 levels lighter.
const EDGE_STEP: f64 = 3.0;
/// Faces smaller than this, or narrower or shorter than
/// [`MIN_FACE_SIDE`], are edge pixels and noise (the blurred edge of a
/// wall can be a long strip of its own luma): they go with the face they
/// touch.
const MIN_FACE_PX: usize = 150;
const MIN_FACE_SIDE: usize = 6;
/// Components smaller than this are left whole.
const MIN_SPLIT_PX: usize = 2000;
/// Pixel pairs across a boundary that make two faces neighbours.
const MIN_CONTACT: usize = 8;
/// Columns each side of an edge through which a face's top is fitted,
/// beyond the [`CORNER_GAP`] columns next to it, where the edge's blur
/// leaves it to whichever wall the spread reached first.
const CORNER_COLUMNS: usize = 8;
const CORNER_GAP: usize = 3;
/// The tops of two walls at their corner meet within this (px).
const CORNER_TOLERANCE: f64 = 4.0;
/// Mean luma above which a face is a roof: lit at 0.95 from above, a roof
/// is brighter than a wall (lit at most 0.64) at any fog of the view.
const ROOF_LUMA: f64 = 152.0;

/// Not a pixel of the component being split.
const OUTSIDE: u32 = u32::MAX;
/// A pixel of it no face has reached yet.
const UNSEEN: u32 = u32::MAX - 1;

/// Splits each large building component into the buildings its faces
/// make, appending a component for every building after the largest.
pub(super) fn split_buildings(
    image: &RgbImage,
    lumas: &[f64],
    label: &mut [u32],
    comps: &mut Vec<Comp>,
) {
    let roots: Vec<usize> = (0..comps.len()).map(|i| root(comps, i)).collect();
    let mut pixels: FxHashMap<usize, Vec<usize>> = FxHashMap::default();
    for (i, l) in label.iter().enumerate() {
        let Some(&r) = roots.get(*l as usize) else {
            continue;
        };
        if comps[r].class == Some(Class::Building) && comps[r].area >= MIN_SPLIT_PX {
            pixels.entry(r).or_default().push(i);
        }
    }
    if pixels.is_empty() {
        return;
    }
    let mut targets: Vec<(usize, Vec<usize>)> = pixels.into_iter().collect();
    targets.sort_unstable_by_key(|(r, _)| *r);
    let mut slot = vec![OUTSIDE; label.len()];
    for (r, px) in targets {
        let rows =
            px.first().map_or(0, |i| i / image.width)..px.last().map_or(0, |i| i / image.width + 1);
        let mut split = Split {
            width: image.width,
            height: image.height,
            lumas,
            slot: &mut slot,
            rows,
        };
        let groups = split.buildings(&px);
        // The largest building keeps the component.
        let largest =
            (0..groups.len()).max_by(|a, b| groups[*a].len().cmp(&groups[*b].len()).then(b.cmp(a)));
        for (k, group) in groups.iter().enumerate() {
            let comp = comp_of(group, k as u32, image, &slot);
            if Some(k) == largest {
                comps[r] = comp;
            } else {
                let id = comps.len() as u32;
                for i in group {
                    label[*i] = id;
                }
                comps.push(comp);
            }
        }
        for i in &px {
            slot[*i] = OUTSIDE;
        }
    }
}

/// The faces of one component being split; `slot` holds a face id (or
/// a building index, at the end) for each of its pixels.
struct Split<'a> {
    width: usize,
    height: usize,
    lumas: &'a [f64],
    slot: &'a mut [u32],
    /// The rows the component spans.
    rows: std::ops::Range<usize>,
}

impl Split<'_> {
    /// The pixel groups of each building (each pixel's index among them
    /// left in `slot`); none when the component is one building.
    fn buildings(&mut self, px: &[usize]) -> Vec<Vec<usize>> {
        for i in px {
            self.slot[*i] = UNSEEN;
        }
        let faces = self.faces(px);
        let walls: Vec<usize> = (0..faces.len())
            .filter(|f| self.is_wall(&faces[*f]))
            .collect();
        if walls.len() < 2 {
            return Vec::new();
        }
        self.spread(px, &faces, &walls);
        let mut group: Vec<usize> = (0..faces.len()).collect();
        for (a, b) in self.joined_faces(px, &faces) {
            let (ra, rb) = (find(&mut group, a), find(&mut group, b));
            group[ra.max(rb)] = ra.min(rb);
        }
        let mut index: FxHashMap<usize, u32> = FxHashMap::default();
        for f in &walls {
            let g = find(&mut group, *f);
            let next = index.len() as u32;
            index.entry(g).or_insert(next);
        }
        if index.len() < 2 {
            return Vec::new();
        }
        let mut groups = vec![Vec::new(); index.len()];
        for &i in px {
            // Pieces the spread could not reach go with the first
            // building.
            let k = match self.slot[i] {
                UNSEEN => 0,
                f => index[&find(&mut group, f as usize)],
            };
            self.slot[i] = k;
            groups[k as usize].push(i);
        }
        groups
    }

    /// Regions of the component off its edges whose neighbouring pixels
    /// differ in luma by at most [`FACE_STEP`]; their ids are left in
    /// `slot`.
    fn faces(&mut self, px: &[usize]) -> Vec<Vec<usize>> {
        let mut faces: Vec<Vec<usize>> = Vec::new();
        let mut stack = Vec::new();
        for &start in px {
            if self.slot[start] != UNSEEN || self.on_edge(start) {
                continue;
            }
            let id = faces.len() as u32;
            let mut face = Vec::new();
            self.slot[start] = id;
            stack.push(start);
            while let Some(i) = stack.pop() {
                face.push(i);
                for j in self.near(i) {
                    if self.slot[j] == UNSEEN
                        && (self.lumas[j] - self.lumas[i]).abs() <= FACE_STEP
                        && !self.on_edge(j)
                    {
                        self.slot[j] = id;
                        stack.push(j);
                    }
                }
            }
            faces.push(face);
        }
        faces
    }

    /// Whether luma steps by [`EDGE_STEP`] across pixel `i` (from two
    /// pixels before it to two after, along its row or column): JPEG
    /// blurs the edge between two walls of one shade at different fogs
    /// into steps that [`FACE_STEP`] alone lets through.
    fn on_edge(&self, i: usize) -> bool {
        let (w, h) = (self.width, self.height);
        let (x, y) = (i % w, i / w);
        let step = |a: usize, b: usize| (self.lumas[a] - self.lumas[b]).abs() >= EDGE_STEP;
        (x >= 2 && x + 2 < w && step(i - 2, i + 2))
            || (y >= 2 && y + 2 < h && step(i - 2 * w, i + 2 * w))
    }

    /// The 4-neighbours of pixel `i`.
    fn near(&self, i: usize) -> impl Iterator<Item = usize> {
        let (w, h) = (self.width, self.height);
        let (x, y) = (i % w, i / w);
        [
            (x > 0).then(|| i - 1),
            (x + 1 < w).then(|| i + 1),
            (y > 0).then(|| i - w),
            (y + 1 < h).then(|| i + w),
        ]
        .into_iter()
        .flatten()
    }

    /// Whether a face is a wall or roof rather than edge pixels.
    fn is_wall(&self, face: &[usize]) -> bool {
        if face.len() < MIN_FACE_PX {
            return false;
        }
        let w = self.width;
        let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
        for &i in face {
            (x0, x1) = (x0.min(i % w), x1.max(i % w));
            (y0, y1) = (y0.min(i / w), y1.max(i / w));
        }
        x1 + 1 - x0 >= MIN_FACE_SIDE && y1 + 1 - y0 >= MIN_FACE_SIDE
    }

    /// Gives every pixel of the small faces (the blurred edges) to the
    /// wall that reaches it first, spreading out from all walls at once,
    /// so that neighbouring walls touch along the whole edge between them.
    fn spread(&mut self, px: &[usize], faces: &[Vec<usize>], walls: &[usize]) {
        for i in px {
            self.slot[*i] = UNSEEN;
        }
        let mut queue = std::collections::VecDeque::new();
        for &f in walls {
            for &i in &faces[f] {
                self.slot[i] = f as u32;
                queue.push_back(i);
            }
        }
        while let Some(i) = queue.pop_front() {
            let f = self.slot[i];
            for j in self.reach(i) {
                if self.slot[j] == UNSEEN {
                    self.slot[j] = f;
                    queue.push_back(j);
                }
            }
        }
    }

    /// The pixels up to [`super::TOUCH_PX`] away from pixel `i` along a
    /// row or column: the parts of a component were joined across gaps
    /// that wide.
    fn reach(&self, i: usize) -> impl Iterator<Item = usize> {
        let (w, h) = (self.width, self.height);
        let (x, y) = (i % w, i / w);
        (1..=super::TOUCH_PX).flat_map(move |d| {
            [
                (x >= d).then(|| i - d),
                (x + d < w).then(|| i + d),
                (y >= d).then(|| i - d * w),
                (y + d < h).then(|| i + d * w),
            ]
            .into_iter()
            .flatten()
        })
    }

    /// Pairs of walls that are one building's: walls meeting at a corner,
    /// or a roof on its walls (`slot` holds each pixel's wall).
    fn joined_faces(&self, px: &[usize], faces: &[Vec<usize>]) -> Vec<(usize, usize)> {
        let w = self.width;
        // (left, right) → (pixel pairs, sum of their columns);
        // (upper, lower) → pixel pairs.
        let mut beside: FxHashMap<(usize, usize), (usize, usize)> = FxHashMap::default();
        let mut above: FxHashMap<(usize, usize), usize> = FxHashMap::default();
        for &i in px {
            let (x, y) = (i % w, i / w);
            let a = self.slot[i];
            if a == UNSEEN {
                continue;
            }
            if x + 1 < w {
                let b = self.slot[i + 1];
                if b < UNSEEN && b != a {
                    let e = beside.entry((a as usize, b as usize)).or_insert((0, 0));
                    e.0 += 1;
                    e.1 += x;
                }
            }
            if y + 1 < self.height {
                let b = self.slot[i + w];
                if b < UNSEEN && b != a {
                    *above.entry((a as usize, b as usize)).or_insert(0) += 1;
                }
            }
        }
        let mut pairs = Vec::new();
        for ((l, r), (count, xsum)) in beside {
            if count >= MIN_CONTACT && self.corner(l as u32, r as u32, xsum / count) {
                pairs.push((l, r));
            }
        }
        for ((upper, lower), count) in above {
            if count >= MIN_CONTACT && mean_luma(self.lumas, &faces[upper]) >= ROOF_LUMA {
                pairs.push((upper, lower));
            }
        }
        pairs.sort_unstable();
        pairs
    }

    /// Whether the walls left and right of column `x` reach the same top
    /// there, as two walls do at their corner (both cut off by the image's
    /// top edge counts as the same). A wall seen at a slant has a sloping
    /// top, and the edge's blur hides the columns next to the corner, so
    /// each top is a line through the outline beside the edge, and the
    /// two must meet within twice [`CORNER_GAP`] columns of it.
    fn corner(&self, left: u32, right: u32, x: usize) -> bool {
        let near = x.saturating_sub(CORNER_GAP);
        let (Some(l), Some(r)) = (
            self.top_line(left, near.saturating_sub(CORNER_COLUMNS)..near),
            self.top_line(
                right,
                x + 1 + CORNER_GAP..x + 1 + CORNER_GAP + CORNER_COLUMNS,
            ),
        ) else {
            return false;
        };
        let at = |line: (f64, f64), u: f64| (line.0 + line.1 * u).max(0.0);
        (x.saturating_sub(2 * CORNER_GAP)..=x + 2 * CORNER_GAP).any(|u| {
            let (a, b) = (at(l, u as f64), at(r, u as f64));
            (a <= 1.0 && b <= 1.0) || (a - b).abs() <= CORNER_TOLERANCE
        })
    }

    /// The line `row = a + b·column` through the component's outline top
    /// in `columns`, if `wall` is what shows at that top in at least half
    /// of them. (Where a nearer, lower building stands in front, the wall
    /// behind it holds the top of the columns above it.)
    fn top_line(&self, wall: u32, columns: std::ops::Range<usize>) -> Option<(f64, f64)> {
        let w = self.width;
        let mut owned = 0;
        let mut points: Vec<(f64, f64)> = Vec::new();
        for u in columns.clone().filter(|u| *u < w) {
            let Some(v) = self.rows.clone().find(|v| self.slot[v * w + u] != OUTSIDE) else {
                continue;
            };
            owned += usize::from(self.slot[v * w + u] == wall);
            points.push((u as f64, v as f64));
        }
        if owned * 2 < columns.len() {
            return None;
        }
        let n = points.len() as f64;
        if points.is_empty() {
            return None;
        }
        let (mx, my) = (
            points.iter().map(|p| p.0).sum::<f64>() / n,
            points.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let slope = if points.len() >= 3 && sxx > 0.0 {
            sxy / sxx
        } else {
            0.0
        };
        Some((my - slope * mx, slope))
    }
}

fn find(group: &mut [usize], mut f: usize) -> usize {
    while group[f] != f {
        group[f] = group[group[f]];
        f = group[f];
    }
    f
}

fn mean_luma(lumas: &[f64], face: &[usize]) -> f64 {
    face.iter().map(|i| lumas[*i]).sum::<f64>() / face.len().max(1) as f64
}

/// The component of building `k`'s pixels (`slot` holds each pixel's
/// building).
fn comp_of(pixels: &[usize], k: u32, image: &RgbImage, slot: &[u32]) -> Comp {
    Comp {
        class: Some(Class::Building),
        ..Comp::of_pixels(pixels, Key::Building, image, |j| slot[j] == k)
    }
}
