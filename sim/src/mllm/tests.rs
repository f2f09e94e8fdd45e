//! Tests of the whole model on rendered frames.
#![allow(clippy::unwrap_used, clippy::expect_used)]
