//! The examples in `README.md` are real: every documented JSON decodes, and
//! the Python client's metadata is a valid query attachment.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use fly0_proto::cloud_to_edge::{GroundingReply, Outcome};
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::jpeg::header_only_jpeg_for_tests;
use fly0_proto::{parse_grounding, ImageSize};

fn readme() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap()
}

/// The bodies of the fenced blocks tagged `lang`.
fn blocks(text: &str, lang: &str) -> Vec<String> {
    let opening = format!("```{lang}\n");
    text.split(&opening)
        .skip(1)
        .map(|rest| rest.split("```").next().unwrap().to_owned())
        .collect()
}

#[test]
fn documented_json_examples_decode() {
    let json = blocks(&readme(), "json");
    assert!(json.len() >= 3, "the contract example and two replies");
    let mut replies = 0;
    for block in &json {
        if block.contains("\"outcome\"") {
            let reply = GroundingReply::decode(block.as_bytes()).unwrap();
            assert_eq!(reply.request_id, 1);
            replies += 1;
            if block.contains("grounded") {
                assert!(matches!(reply.outcome, Outcome::Grounded { .. }));
            }
        } else {
            parse_grounding(block, ImageSize::GROUNDING).unwrap();
        }
    }
    assert_eq!(replies, 2);
}

#[test]
fn the_python_clients_metadata_is_a_valid_attachment() {
    let python = blocks(&readme(), "python").pop().unwrap();
    let start = python.find("meta = {").unwrap() + "meta = ".len();
    let end = start + python[start..].find("\n}").unwrap() + 2;
    // The dict literal is JSON but for Python's None and its trailing comma.
    let attachment = python[start..end]
        .replace("None", "null")
        .replace(",\n}", "\n}");
    let query =
        GroundingQuery::decode(&header_only_jpeg_for_tests(896, 896), attachment.as_bytes())
            .unwrap();
    assert_eq!(query.clause(), "fly to the front of the red car");
    assert!(python.contains(&format!("\"{}\"", fly0_proto::keys::grounding(query.uav()))));
}
