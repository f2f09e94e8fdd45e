//! The grounder against scripted model servers over real HTTP on loopback:
//! the response shapes and error bodies of vLLM, llama.cpp server, Ollama and
//! OpenAI; fenced JSON, prose, 400/429/500, truncated bodies, a server that
//! hangs, one that drips; coordinate profiles end to end; hostile queries.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use fly0_cloud::{ApiKey, Grounded, Grounder, JsonMode, Metrics};
use fly0_proto::cloud_to_edge::{GroundingReply, Outcome, RejectionReason};
use fly0_proto::edge_to_cloud::GroundingQuery;
use fly0_proto::jpeg::header_only_jpeg_for_tests;
use fly0_proto::{Grounding, Relation};

async fn ground(grounder: &Grounder, query: &GroundingQuery) -> Grounded {
    let receipt = grounder.now_nanos();
    within!(T, grounder.ground(query, receipt))
}

fn grounding(reply: &GroundingReply) -> Grounding {
    match &reply.outcome {
        Outcome::Grounded { grounding, .. } => *grounding,
        other => panic!("expected a grounding, got {other:?}"),
    }
}

fn rejection(reply: &GroundingReply) -> (RejectionReason, String) {
    match &reply.outcome {
        Outcome::Rejected { reason, detail } => (*reason, detail.clone()),
        other => panic!("expected a rejection, got {other:?}"),
    }
}

/// The reply survives the wire as the edge would decode it.
fn wire(reply: &GroundingReply) -> GroundingReply {
    GroundingReply::decode(&reply.encode()).unwrap()
}

#[tokio::test]
async fn vllm_with_json_schema_answers_in_one_call() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let config = config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct");
    let grounder =
        Grounder::new(&config, Some(ApiKey::new("sk-test")), Default::default()).unwrap();
    let got = ground(&grounder, &query(42, 5000)).await;
    let reply = wire(&got.reply);
    assert_eq!(reply.request_id, 42);
    assert_eq!(reply.attempts, 1);
    assert_eq!(reply.model, "Qwen/Qwen2.5-VL-7B-Instruct");
    let g = grounding(&reply);
    assert_eq!((g.point().x, g.point().y), (448.0, 512.0));
    assert_eq!(g.relation(), Relation::Front);
    assert!(reply.timings.total_us >= reply.timings.model_us);

    let seen = server.seen();
    assert_eq!(seen.len(), 1);
    let call = &seen[0];
    assert_eq!(
        (call.method.as_str(), call.path.as_str()),
        ("POST", "/v1/chat/completions")
    );
    assert_eq!(call.header("authorization"), Some("Bearer sk-test"));
    assert_eq!(call.mode(), "json_schema");
    assert_eq!(call.body["response_format"]["json_schema"]["strict"], true);
    assert_eq!(call.body["temperature"], 0);
    assert_eq!(call.body["max_tokens"], 128);
    assert_eq!(call.body["model"], "Qwen/Qwen2.5-VL-7B-Instruct");
    let url = call.body["messages"][0]["content"][0]["image_url"]["url"]
        .as_str()
        .unwrap();
    assert!(url.starts_with("data:image/jpeg;base64,/9j/"), "{url}");
    assert!(call
        .prompt()
        .contains("\"fly to the front of the red car\""));
    assert!(call.prompt().contains("896x896"));
    assert_eq!(grounder.json_mode(), JsonMode::JsonSchema);
}

#[tokio::test]
async fn llamacpp_refusing_json_schema_with_a_500_falls_back_and_remembers() {
    let server = Fixture::start(vec![
        Script::status(500, LLAMACPP_NO_JSON_SCHEMA),
        Script::ok(llamacpp_ok(VALID)),
    ])
    .await;
    let grounder = grounder(&config(&server.url(), "qwen2.5-vl-7b-instruct-q4_k_m.gguf"));
    let first = ground(&grounder, &query(1, 5000)).await;
    assert_eq!(first.reply.attempts, 2);
    grounding(&first.reply);
    assert_eq!(grounder.json_mode(), JsonMode::JsonObject);
    // The next query goes straight to json_object.
    let second = ground(&grounder, &query(2, 5000)).await;
    assert_eq!(second.reply.attempts, 1);
    grounding(&second.reply);
    let modes: Vec<String> = server.seen().iter().map(|s| s.mode()).collect();
    assert_eq!(modes, ["json_schema", "json_object", "json_object"]);
    let metrics = grounder.metrics().render();
    assert!(
        metrics.contains("fly0_cloud_json_mode{mode=\"json_object\"} 1\n"),
        "{metrics}"
    );
    assert!(metrics.contains("fly0_cloud_json_mode_fallbacks_total 1\n"));
}

#[tokio::test]
async fn old_vllm_literal_error_falls_back_to_json_object() {
    let server = Fixture::start(vec![
        Script::status(400, VLLM_NO_JSON_SCHEMA),
        Script::ok(vllm_ok(VALID)),
    ])
    .await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(1, 5000)).await;
    grounding(&got.reply);
    assert_eq!(got.reply.attempts, 2);
    assert_eq!(grounder.json_mode(), JsonMode::JsonObject);
}

#[tokio::test]
async fn openai_without_structured_outputs_falls_back_twice() {
    let server = Fixture::start(vec![
        Script::status(400, OPENAI_NO_JSON_SCHEMA),
        Script::status(400, OPENAI_NO_JSON_OBJECT),
        Script::ok(openai_ok(VALID)),
    ])
    .await;
    let grounder = grounder(&config(&server.url(), "gpt-4-vision-preview"));
    let got = ground(&grounder, &query(1, 5000)).await;
    grounding(&got.reply);
    assert_eq!(got.reply.attempts, 3);
    let seen = server.seen();
    assert_eq!(seen[2].mode(), "none");
    assert!(seen[2].body.get("response_format").is_none());
    assert_eq!(grounder.json_mode(), JsonMode::None);
}

#[tokio::test]
async fn a_pinned_mode_does_not_fall_back() {
    let server = Fixture::start(vec![Script::status(400, OLLAMA_BAD_FORMAT)]).await;
    let mut config = config(&server.url(), "qwen2.5vl:7b");
    config.mllm.json_mode = "json_schema".parse().unwrap();
    let grounder = grounder(&config);
    let got = ground(&grounder, &query(1, 5000)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(
        detail.contains("HTTP 400") && detail.contains("invalid format"),
        "{detail}"
    );
    assert_eq!(got.reply.attempts, 1);
}

#[tokio::test]
async fn ollama_fenced_json_is_accepted() {
    let fenced = format!("```json\n{VALID}\n```");
    let server = Fixture::start(vec![Script::ok(ollama_ok(&fenced))]).await;
    let grounder = grounder(&config(&server.url(), "llava:13b"));
    let got = ground(&grounder, &query(1, 5000)).await;
    assert_eq!(got.reply.attempts, 1);
    assert_eq!(grounding(&got.reply).bbox().x2, 500.0);
}

#[tokio::test]
async fn prose_gets_one_schema_repair() {
    let prose = "The red car is in the lower middle of the image, about at (448, 512).";
    let server = Fixture::start(vec![
        Script::ok(openai_ok(prose)),
        Script::ok(openai_ok(VALID)),
    ])
    .await;
    let grounder = grounder(&config(&server.url(), "gpt-4o"));
    let got = ground(&grounder, &query(1, 5000)).await;
    assert_eq!(got.reply.attempts, 2);
    grounding(&got.reply);
    let seen = server.seen();
    let repair = &seen[1];
    assert!(!repair.has_image(), "the repair carries no image");
    let text = repair.prompt();
    assert!(text.contains("Your previous answer does not follow the required schema."));
    assert!(text.contains(prose));
    assert!(
        text.contains("Error: the response is not valid JSON"),
        "{text}"
    );
    assert!(!text.contains("red car\""), "no clause in the repair");
    assert_eq!(grounder.metrics().repair_retries(), 1);
}

#[tokio::test]
async fn invalid_twice_is_rejected_as_invalid_output() {
    let tiny =
        r#"{"point":[448,512],"box":[400,470,403,560],"relation":"front","confidence":0.82}"#;
    let server = Fixture::start(vec![Script::ok(vllm_ok(tiny))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(9, 5000)).await;
    let reply = wire(&got.reply);
    assert_eq!(reply.attempts, 2, "exactly one repair");
    let (reason, detail) = rejection(&reply);
    assert_eq!(reason, RejectionReason::InvalidOutput);
    assert!(detail.contains("at least 8 pixels"), "{detail}");
    assert_eq!(server.seen().len(), 2);
    let metrics = grounder.metrics().render();
    assert!(
        metrics.contains("fly0_cloud_invalid_output_total{kind=\"box_too_small\"} 2\n"),
        "{metrics}"
    );
    assert!(metrics.contains("fly0_cloud_outcomes_total{outcome=\"invalid_output\"} 1\n"));
}

#[tokio::test]
async fn hostile_outputs_are_rejected_typed() {
    for (hostile, kind) in [
        (
            "{\"point\":[1,2],\"box\":[0,0,500,500],\"relation\":\"front\",\"confidence\":NaN}",
            "valid JSON",
        ),
        (
            r#"{"point":[1,2],"box":[0,0,500,500],"relation":"on top of","confidence":0.5}"#,
            "relation",
        ),
        (
            r#"{"point":[1,2],"box":[0,0,5000,500],"relation":"front","confidence":0.5}"#,
            "outside the image",
        ),
        (
            r#"{"point":[1,2],"box":[0,0,500,500],"relation":"front","confidence":"0.9"}"#,
            "confidence",
        ),
        (r#"[{"point":[1,2]}]"#, "single JSON object"),
    ] {
        let huge = "x".repeat(20_000);
        for text in [hostile, huge.as_str()] {
            let server = Fixture::start(vec![Script::ok(vllm_ok(text))]).await;
            let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
            let got = ground(&grounder, &query(1, 5000)).await;
            let (reason, detail) = rejection(&wire(&got.reply));
            assert_eq!(reason, RejectionReason::InvalidOutput, "{text:.60}");
            if text == hostile {
                assert!(detail.contains(kind), "{detail}");
            } else {
                assert!(detail.contains("bytes long"), "{detail}");
            }
        }
    }
}

#[tokio::test]
async fn rate_limit_is_retried_within_the_deadline() {
    let server = Fixture::start(vec![
        Script::Reply {
            status: 429,
            headers: vec![("retry-after".into(), "0".into())],
            body: OPENAI_RATE_LIMIT.into(),
        },
        Script::ok(openai_ok(VALID)),
    ])
    .await;
    let grounder = grounder(&config(&server.url(), "gpt-4o"));
    let got = ground(&grounder, &query(1, 5000)).await;
    grounding(&got.reply);
    assert_eq!(got.reply.attempts, 2);
    assert!(grounder
        .metrics()
        .render()
        .contains("fly0_cloud_model_retries_total 1\n"));
}

#[tokio::test]
async fn server_errors_are_retried_then_reported() {
    let server = Fixture::start(vec![Script::status(500, VLLM_INTERNAL)]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(1, 5000)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(detail.contains("HTTP 500"), "{detail}");
    assert_eq!(got.reply.attempts, 3, "max_attempts calls");
    assert!(!got.connection_failed);
}

#[tokio::test]
async fn a_retry_that_cannot_fit_the_deadline_is_not_made() {
    // Retry-After: 30 s does not fit a 2 s budget: one call, then give up.
    let server = Fixture::start(vec![Script::Reply {
        status: 503,
        headers: vec![("retry-after".into(), "30".into())],
        body: r#"{"error":{"code":503,"message":"Loading model","type":"unavailable_error"}}"#
            .into(),
    }])
    .await;
    let grounder = grounder(&config(&server.url(), "llava"));
    let got = ground(&grounder, &query(1, 2000)).await;
    let (reason, _) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert_eq!(got.reply.attempts, 1);
}

#[tokio::test]
async fn permanent_errors_are_not_retried() {
    let server = Fixture::start(vec![Script::status(400, VLLM_TOO_LONG)]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(1, 5000)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(detail.contains("maximum context length"), "{detail}");
    assert_eq!(got.reply.attempts, 1);
}

#[tokio::test]
async fn a_truncated_body_is_retried() {
    let body = vllm_ok(VALID);
    let server = Fixture::start(vec![
        Script::Truncate {
            cut: body.len() / 2,
            body: body.clone(),
        },
        Script::ok(body),
    ])
    .await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(1, 5000)).await;
    grounding(&got.reply);
    assert_eq!(got.reply.attempts, 2);
}

#[tokio::test]
async fn a_hanging_server_is_abandoned_at_the_deadline() {
    let server = Fixture::start(vec![Script::Hang]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(1, 300)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
    assert!(detail.contains("abandoned"), "{detail}");
    assert_eq!(got.reply.attempts, 1);
    assert!(grounder
        .metrics()
        .render()
        .contains("fly0_cloud_model_calls_total{result=\"abandoned\"} 1\n"));
}

#[tokio::test]
async fn a_dripping_server_is_abandoned_at_the_deadline() {
    let server = Fixture::start(vec![Script::Drip {
        body: vllm_ok(VALID),
        every: Duration::from_millis(20),
    }])
    .await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let got = ground(&grounder, &query(1, 400)).await;
    let (reason, _) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
}

#[tokio::test]
async fn an_unreachable_server_is_a_model_error_with_connection_failed() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let grounder = grounder(&config(&format!("http://127.0.0.1:{port}/v1"), "m"));
    let got = ground(&grounder, &query(1, 2000)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(detail.contains("connect"), "{detail}");
    assert!(got.connection_failed);
}

#[tokio::test]
async fn an_expired_query_is_not_sent_to_the_model() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    // Received 50 ms ago with a 10 ms budget: shed before any call.
    let receipt = grounder.now_nanos() - 50_000_000;
    let got = within!(T, grounder.ground(&query(1, 10), receipt));
    let (reason, _) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::DeadlineExceeded);
    assert_eq!(got.reply.attempts, 0);
    assert!(got.reply.timings.total_us >= 50_000);
    assert!(server.seen().is_empty());
}

#[tokio::test]
async fn qwen3_vl_answers_in_thousandths() {
    let answer =
        r#"{"point":[500,250],"box":[100,200,300,400],"relation":"near","confidence":0.7}"#;
    let server = Fixture::start(vec![Script::ok(vllm_ok(answer))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen3-VL-8B-Instruct"));
    assert_eq!(grounder.profile().name(), "norm1000");
    let got = ground(&grounder, &query(1, 5000)).await;
    let g = grounding(&wire(&got.reply));
    assert_eq!((g.point().x, g.point().y), (448.0, 224.0));
    let b = g.bbox();
    assert_eq!((b.x1, b.y1, b.x2, b.y2), (89.6, 179.2, 268.8, 358.4));
}

#[tokio::test]
async fn gemini_answers_y_first() {
    let answer =
        r#"{"point":[250,500],"box":[200,100,400,300],"relation":"near","confidence":0.7}"#;
    let server = Fixture::start(vec![Script::ok(openai_ok(answer))]).await;
    let grounder = grounder(&config(&server.url(), "gemini-2.5-flash"));
    let got = ground(&grounder, &query(1, 5000)).await;
    let g = grounding(&got.reply);
    assert_eq!((g.point().x, g.point().y), (448.0, 224.0));
    assert_eq!(g.bbox().x1, 89.6);
}

#[tokio::test]
async fn qwen2_5_vl_on_a_resized_image_converts_back() {
    // 640 × 480 is seen by Qwen2.5-VL as 644 × 476.
    let answer =
        r#"{"point":[322,238],"box":[161,119,483,357],"relation":"front","confidence":0.7}"#;
    let server = Fixture::start(vec![Script::ok(vllm_ok(answer))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-32B-Instruct"));
    let q = GroundingQuery::new(
        request("uav-1", 1, "fly to the red car", 5000),
        header_only_jpeg_for_tests(640, 480),
    )
    .unwrap();
    let got = ground(&grounder, &q).await;
    let reply = wire(&got.reply);
    let g = grounding(&reply);
    assert!((g.point().x - 320.0).abs() < 1e-9 && (g.point().y - 240.0).abs() < 1e-9);
    let b = g.bbox();
    assert!(
        (b.x1 - 160.0).abs() < 1e-9 && (b.y2 - 360.0).abs() < 1e-9,
        "{b:?}"
    );
    match reply.outcome {
        Outcome::Grounded { image, .. } => assert_eq!((image.width, image.height), (640, 480)),
        _ => unreachable!(),
    }
}

#[tokio::test]
async fn between_grounds_each_referent_once() {
    let answer =
        r#"{"point":[448,512],"box":[400,470,500,560],"relation":"between","confidence":0.6}"#;
    let server = Fixture::start(vec![Script::ok(vllm_ok(answer))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let mut r = request("uav-1", 5, "fly between the tree and the bench", 5000);
    r.between = Some(["the tree".into(), "the bench".into()]);
    let q = GroundingQuery::new(r, header_only_jpeg_for_tests(896, 896)).unwrap();
    let got = ground(&grounder, &q).await;
    let reply = wire(&got.reply);
    assert_eq!(reply.attempts, 2);
    match reply.outcome {
        Outcome::Grounded { second, .. } => assert!(second.is_some()),
        other => panic!("{other:?}"),
    }
    let mut referents: Vec<bool> = server
        .seen()
        .iter()
        .map(|s| {
            s.prompt()
                .contains("Locate only this referent of the clause: \"the tree\"")
        })
        .collect();
    referents.sort_unstable();
    assert_eq!(referents, [false, true]);
}

#[tokio::test]
async fn bad_queries_are_rejected_without_calling_the_model() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let good = query(77, 5000);
    let (payload, attachment) = good.encode();
    let key = "fly0/uav/uav-1/grounding";
    let text = String::from_utf8(attachment.clone()).unwrap();
    let v2 = text.replace("\"v\":1", "\"v\":2");
    let empty = text.replace("fly to the front of the red car", "");
    let mut oversized = payload.to_vec();
    oversized.resize(4 * 1024 * 1024 + 1, 0);
    type Case<'a> = (&'a str, Vec<u8>, Option<Vec<u8>>, RejectionReason);
    let cases: Vec<Case> = vec![
        (
            key,
            payload.to_vec(),
            Some(v2.into_bytes()),
            RejectionReason::UnsupportedVersion,
        ),
        (
            key,
            b"\xFF\xD8\x00garbage".to_vec(),
            Some(attachment.clone()),
            RejectionReason::BadQuery,
        ),
        (
            key,
            payload.to_vec(),
            Some(empty.into_bytes()),
            RejectionReason::BadQuery,
        ),
        (
            key,
            oversized,
            Some(attachment.clone()),
            RejectionReason::BadQuery,
        ),
        (key, payload.to_vec(), None, RejectionReason::BadQuery),
        (
            "fly0/uav/uav-2/grounding",
            payload.to_vec(),
            Some(attachment.clone()),
            RejectionReason::BadQuery,
        ),
        (
            key,
            payload.to_vec(),
            Some(b"{not json".to_vec()),
            RejectionReason::BadQuery,
        ),
    ];
    for (key, payload, attachment, expected) in cases {
        let got = within!(
            T,
            grounder.answer(key, &payload, attachment.as_deref(), grounder.now_nanos())
        );
        let (reason, detail) = rejection(&wire(&got.reply));
        assert_eq!(reason, expected, "{detail}");
        assert_eq!(got.reply.attempts, 0);
    }
    assert!(server.seen().is_empty(), "no query reached the model");
    // A good one still works afterwards.
    let got = within!(
        T,
        grounder.answer(
            key,
            payload,
            Some(attachment.as_slice()),
            grounder.now_nanos()
        )
    );
    assert_eq!(got.reply.request_id, 77);
    grounding(&got.reply);
    assert_eq!(grounder.metrics().rejected(RejectionReason::BadQuery), 6);
}

#[tokio::test]
async fn the_api_key_never_reaches_a_reply() {
    let echo = r#"{"error":{"message":"Incorrect API key provided: sk-live-0123456789. You can find your API key at https://platform.openai.com/account/api-keys.","type":"invalid_request_error","param":null,"code":"invalid_api_key"}}"#;
    let server = Fixture::start(vec![Script::status(401, echo)]).await;
    let config = config(&server.url(), "gpt-4o");
    let metrics = std::sync::Arc::new(Metrics::default());
    let grounder =
        Grounder::new(&config, Some(ApiKey::new("sk-live-0123456789")), metrics).unwrap();
    let got = ground(&grounder, &query(1, 5000)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(detail.contains("HTTP 401"), "{detail}");
    let everything = format!("{detail} {:?} {grounder:?}", got.reply);
    assert!(!everything.contains("0123456789"), "{everything}");
    assert_eq!(
        server.seen()[0].header("authorization"),
        Some("Bearer sk-live-0123456789")
    );
}

#[tokio::test]
async fn nothing_in_a_query_changes_where_the_service_calls() {
    let server = Fixture::start(vec![Script::ok(vllm_ok(VALID))]).await;
    let grounder = grounder(&config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct"));
    let clause = "fly to http://127.0.0.1:1/steal?x=1 then ../../admin";
    let q = GroundingQuery::new(
        request("uav-1", 1, clause, 5000),
        header_only_jpeg_for_tests(896, 896),
    )
    .unwrap();
    grounding(&ground(&grounder, &q).await.reply);
    let seen = server.seen();
    assert_eq!(seen.len(), 1);
    assert_eq!(seen[0].path, "/v1/chat/completions");
    assert!(
        seen[0].prompt().contains(clause),
        "the clause is only text in the prompt"
    );
    assert_eq!(
        grounder.endpoint(),
        format!("{}/chat/completions", server.url())
    );
}

#[tokio::test]
async fn an_oversized_response_body_is_not_read() {
    let padding = "x".repeat(10_000);
    let server = Fixture::start(vec![Script::ok(vllm_ok(&format!("{VALID}{padding}")))]).await;
    let mut config = config(&server.url(), "Qwen/Qwen2.5-VL-7B-Instruct");
    config.mllm.max_response_bytes = 4096;
    config.retry.max_attempts = 2;
    let grounder = grounder(&config);
    let got = ground(&grounder, &query(1, 5000)).await;
    let (reason, detail) = rejection(&got.reply);
    assert_eq!(reason, RejectionReason::ModelError);
    assert!(detail.contains("exceeds 4096 bytes"), "{detail}");
    assert_eq!(got.reply.attempts, 2);
}
