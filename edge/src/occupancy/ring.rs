//! Window geometry and ring-buffer addressing.
//!
//! A world voxel `w` (integer coordinates, `floor(p / voxel_size)`) lives in
//! storage slot `r.x + dims.x * (r.y + dims.y * r.z)` with `r = w mod dims`
//! (Euclidean modulo, per axis). The slot of a voxel therefore never depends
//! on where the window is: moving the window changes which world voxels are
//! *valid*, not where any of them is stored, so recentring copies nothing.
//!
//! Inside the hot loops we avoid the three divisions of the modulo by working
//! in *window-local* coordinates `l = w - window.min` (each in `[0, dims)`) and
//! per-axis lookup tables that map `l` to that axis' share of the slot index.

use crate::geometry::Componentwise;
use nalgebra::Vector3;

/// A half-open box of integer voxel coordinates `[min, max)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct VoxelBox {
    pub(crate) min: Vector3<i32>,
    pub(crate) max: Vector3<i32>,
}

impl VoxelBox {
    pub(crate) const fn new(min: Vector3<i32>, max: Vector3<i32>) -> Self {
        VoxelBox { min, max }
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.max.any_le(&self.min)
    }

    pub(crate) fn contains(&self, v: Vector3<i32>) -> bool {
        v.all_ge(&self.min) && v.all_lt(&self.max)
    }

    pub(crate) fn intersection(&self, other: &VoxelBox) -> VoxelBox {
        VoxelBox::new(self.min.sup(&other.min), self.max.inf(&other.max))
    }

    pub(crate) fn expanded(&self, by: i32) -> VoxelBox {
        VoxelBox::new(
            self.min - Vector3::<i32>::repeat(by),
            self.max + Vector3::<i32>::repeat(by),
        )
    }

    pub(crate) fn translated(&self, by: Vector3<i32>) -> VoxelBox {
        VoxelBox::new(self.min + by, self.max + by)
    }

    /// Number of voxels in the box (0 when empty).
    pub(crate) fn volume(&self) -> usize {
        if self.is_empty() {
            0
        } else {
            let d = self.max - self.min;
            d.x as usize * d.y as usize * d.z as usize
        }
    }

    /// `self \ other` as at most six disjoint boxes.
    pub(crate) fn difference(&self, other: &VoxelBox) -> Vec<VoxelBox> {
        let mut out = Vec::with_capacity(6);
        if self.is_empty() {
            return out;
        }
        let inter = self.intersection(other);
        if inter.is_empty() {
            out.push(*self);
            return out;
        }
        let mut rest = *self;
        for axis in 0..3 {
            if rest.min[axis] < inter.min[axis] {
                let mut part = rest;
                part.max[axis] = inter.min[axis];
                out.push(part);
                rest.min[axis] = inter.min[axis];
            }
            if rest.max[axis] > inter.max[axis] {
                let mut part = rest;
                part.min[axis] = inter.max[axis];
                out.push(part);
                rest.max[axis] = inter.max[axis];
            }
        }
        out
    }

    /// Calls `f` for every voxel of the box, x fastest.
    pub(crate) fn for_each(&self, mut f: impl FnMut(Vector3<i32>)) {
        for z in self.min.z..self.max.z {
            for y in self.min.y..self.max.y {
                for x in self.min.x..self.max.x {
                    f(Vector3::<i32>::new(x, y, z));
                }
            }
        }
    }
}

/// Maps window-local voxel coordinates to ring-buffer slots.
#[derive(Debug, Clone)]
pub(crate) struct RingAddress {
    dims: Vector3<i32>,
    /// `window.min mod dims`: the ring coordinate of local coordinate 0.
    ring_origin: Vector3<i32>,
    x: Vec<usize>,
    y: Vec<usize>,
    z: Vec<usize>,
}

impl RingAddress {
    pub(crate) fn new(dims: Vector3<i32>, window_min: Vector3<i32>) -> Self {
        let mut ring = RingAddress {
            dims,
            ring_origin: Vector3::<i32>::zeros(),
            x: vec![0; dims.x as usize],
            y: vec![0; dims.y as usize],
            z: vec![0; dims.z as usize],
        };
        ring.set_window_min(window_min);
        ring
    }

    /// Ring coordinate of window-local coordinate 0 (`window.min mod dims`).
    pub(crate) fn ring_origin(&self) -> Vector3<i32> {
        self.ring_origin
    }

    /// Linear strides of the slot index along x, y, z.
    pub(crate) fn strides(&self) -> [usize; 3] {
        let dx = self.dims.x as usize;
        [1, dx, dx * self.dims.y as usize]
    }

    /// Rebuilds the local-to-slot tables for a window whose minimum corner is
    /// the world voxel `window_min`.
    pub(crate) fn set_window_min(&mut self, window_min: Vector3<i32>) {
        self.ring_origin = window_min.zip_map(&self.dims, i32::rem_euclid);
        let strides = self.strides();
        let (o, d) = (self.ring_origin, self.dims);
        fill_axis(&mut self.x, o.x, d.x, strides[0]);
        fill_axis(&mut self.y, o.y, d.y, strides[1]);
        fill_axis(&mut self.z, o.z, d.z, strides[2]);
    }

    /// The slot of window-local voxel `l`; `None` when `l` is outside `[0, dims)`.
    #[inline]
    pub(crate) fn slot(&self, l: Vector3<i32>) -> Option<usize> {
        let x = self.x.get(usize::try_from(l.x).ok()?)?;
        let y = self.y.get(usize::try_from(l.y).ok()?)?;
        let z = self.z.get(usize::try_from(l.z).ok()?)?;
        Some(x + y + z)
    }

    /// Slot shares of a row of local x coordinates, for kernel loops.
    #[inline]
    pub(crate) fn x_table(&self) -> &[usize] {
        &self.x
    }

    /// Slot share (within a z plane) of each local y coordinate.
    #[inline]
    pub(crate) fn y_table(&self) -> &[usize] {
        &self.y
    }

    /// Ring z plane of each local z coordinate, as a slot offset.
    #[inline]
    pub(crate) fn z_table(&self) -> &[usize] {
        &self.z
    }

    /// Slot share of local `(y, z)`; `None` when outside the window.
    #[inline]
    pub(crate) fn yz_base(&self, ly: i32, lz: i32) -> Option<usize> {
        let y = self.y.get(usize::try_from(ly).ok()?)?;
        let z = self.z.get(usize::try_from(lz).ok()?)?;
        Some(y + z)
    }

    /// The window-local coordinates of a slot (inverse of [`RingAddress::slot`]).
    #[cfg(test)]
    pub(crate) fn local_of_slot(&self, slot: usize) -> Vector3<i32> {
        let dx = self.dims.x as usize;
        let dy = self.dims.y as usize;
        let ring = Vector3::<i32>::new(
            (slot % dx) as i32,
            ((slot / dx) % dy) as i32,
            (slot / (dx * dy)) as i32,
        );
        (ring - self.ring_origin).zip_map(&self.dims, i32::rem_euclid)
    }
}

fn fill_axis(table: &mut [usize], ring_origin: i32, dim: i32, stride: usize) {
    for (l, entry) in table.iter_mut().enumerate() {
        let mut r = ring_origin + l as i32;
        if r >= dim {
            r -= dim;
        }
        *entry = r as usize * stride;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slot_is_world_coordinate_modulo_dims() {
        let dims = Vector3::<i32>::new(5, 4, 3);
        let min = Vector3::<i32>::new(-7, 9, -1);
        let ring = RingAddress::new(dims, min);
        let window = VoxelBox::new(min, min + dims);
        let mut seen = vec![false; window.volume()];
        window.for_each(|w| {
            let r = w.zip_map(&dims, i32::rem_euclid);
            let expected = (r.x + dims.x * (r.y + dims.y * r.z)) as usize;
            let slot = ring.slot(w - min);
            assert_eq!(slot, Some(expected));
            assert_eq!(ring.local_of_slot(expected), w - min);
            seen[expected] = true;
        });
        assert!(seen.iter().all(|&s| s), "every slot is used exactly once");
        assert_eq!(ring.slot(Vector3::<i32>::new(-1, 0, 0)), None);
        assert_eq!(ring.slot(Vector3::<i32>::new(0, 4, 0)), None);
    }

    #[test]
    fn difference_covers_exactly_the_complement() {
        let a = VoxelBox::new(Vector3::<i32>::new(0, 0, 0), Vector3::<i32>::new(6, 5, 4));
        for shift in [
            Vector3::<i32>::new(2, 0, 0),
            Vector3::<i32>::new(-1, 3, 1),
            Vector3::<i32>::new(1, 1, -2),
            Vector3::<i32>::new(9, 0, 0),
        ] {
            let b = a.translated(shift);
            let parts = a.difference(&b);
            a.for_each(|v| {
                let hits = parts.iter().filter(|p| p.contains(v)).count();
                assert_eq!(hits, usize::from(!b.contains(v)), "voxel {v} shift {shift}");
            });
        }
        let inner = VoxelBox::new(Vector3::<i32>::repeat(1), Vector3::<i32>::repeat(3));
        let parts = a.difference(&inner);
        assert_eq!(
            parts.iter().map(VoxelBox::volume).sum::<usize>(),
            a.volume() - inner.volume()
        );
    }
}
