//! Fixtures of the edge's own types, for its tests and benches and for the
//! tests of the crates that use it (feature `test-support`; always in this
//! crate's unit tests).
//!
//! They live here, in the crate that owns the types, not in `fly0-tests`:
//! a fixture there would be built against the library's copy of
//! `fly0-edge`, and this crate's unit tests (a second copy, built with
//! `cfg(test)`) could not use its values.

use crate::camera::Intrinsics;

/// The camera of the grounding image in the tests: 896 × 896 pixels, the
/// principal point at the centre and a focal length of half the width, so
/// a 90° field of view and simple numbers to reason about (the pixel 448 px
/// off centre looks 45° aside).
pub fn intrinsics_896() -> Intrinsics {
    Intrinsics {
        fx: 448.0,
        fy: 448.0,
        cx: 448.0,
        cy: 448.0,
        width: 896,
        height: 896,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_test_camera_is_valid_and_sees_45_degrees_aside_at_its_edge() {
        let k = intrinsics_896();
        k.validate().unwrap();
        let edge = k.back_project(896.0, 448.0, 1.0);
        assert!((edge.x - 1.0).abs() < 1e-12, "{edge:?}");
    }
}
