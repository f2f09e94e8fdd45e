//! Fails when a wire encoding changes without a `PROTOCOL_VERSION` bump.
//!
//! The fingerprint is a hash of canonical encodings of every wire message and
//! of the JSON schema. If this test fails after you changed a wire type:
//! bump `PROTOCOL_VERSION` in `src/wire.rs`, document the change in
//! `README.md`, and add the printed fingerprint for the new version below.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason, Timings};
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::jpeg::header_only_jpeg_for_tests;
use fly0_proto::keys::KeyId;
use fly0_proto::schema::grounding_schema;
use fly0_proto::{Grounding, ImageSize, Relation, PROTOCOL_VERSION};

/// Known fingerprints, one per protocol version.
const FINGERPRINTS: &[(u32, u64)] = &[(1, 0xd7f6_0015_df12_4bed)];

/// FNV-1a, 64 bit: stable across Rust releases, unlike `DefaultHasher`.
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for byte in part.iter().chain(b"\x00") {
            hash ^= u64::from(*byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

fn canonical_encodings() -> Vec<Vec<u8>> {
    let query = GroundingQuery::new(
        QueryRequest {
            uav: KeyId::new("uav-1").unwrap(),
            request_id: 42,
            clause: "fly between the tree and the bench".into(),
            between: Some(["the tree".into(), "the bench".into()]),
            capture_stamp_nanos: 1_234_567_890,
            budget_ms: 1500,
        },
        header_only_jpeg_for_tests(896, 896),
    )
    .unwrap();
    let grounding = Grounding::new(
        [448.0, 512.0],
        [400.0, 470.0, 500.0, 560.0],
        Relation::Between,
        0.82,
        ImageSize::GROUNDING,
    )
    .unwrap();
    let grounded = GroundingReply {
        request_id: 42,
        model: "m".into(),
        attempts: 1,
        timings: Timings {
            queue_us: 1,
            model_us: 2,
            total_us: 3,
        },
        outcome: Outcome::Grounded {
            image: ImageSize::GROUNDING,
            grounding,
            second: Some(grounding),
        },
    };
    let rejected = GroundingReply {
        outcome: Outcome::Rejected {
            reason: RejectionReason::DeadlineExceeded,
            detail: "d".into(),
        },
        ..grounded.clone()
    };
    vec![
        query.encode().1,
        grounded.encode(),
        rejected.encode(),
        grounding_schema().to_string().into_bytes(),
    ]
}

#[test]
fn wire_types_match_the_protocol_version() {
    let encodings = canonical_encodings();
    let parts: Vec<&[u8]> = encodings.iter().map(Vec::as_slice).collect();
    let actual = fnv1a(&parts);
    let expected = FINGERPRINTS
        .iter()
        .find(|(version, _)| *version == PROTOCOL_VERSION)
        .map(|(_, fingerprint)| *fingerprint);
    assert_eq!(
        expected,
        Some(actual),
        "the wire encoding changed: bump PROTOCOL_VERSION (now {PROTOCOL_VERSION}) and add \
         ({}, {actual:#018x}) to FINGERPRINTS",
        PROTOCOL_VERSION + 1
    );
}
