//! The control API: Toxiproxy's shapes and status codes, our extensions, and bad
//! input (the server answers clearly and keeps running).
// Test helpers outside #[test] functions unwrap too.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

async fn status(s: &Server, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
    let r = s
        .api
        .raw(method, path, body.map(str::as_bytes))
        .await
        .unwrap();
    let v = r.json().unwrap_or(Value::String(r.text()));
    (r.status, v)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn toxiproxy_shapes_and_codes() {
    let s = server(41).await;
    let (echo, _) = tcp_echo().await;

    let (code, v) = status(&s, "GET", "/version", None).await;
    assert_eq!(code, 200);
    assert!(v.as_str().unwrap().starts_with("fly0-chaos"));

    let body =
        format!(r#"{{"name":"redis","listen":"127.0.0.1:0","upstream":"{echo}","enabled":true}}"#);
    let (code, p) = status(&s, "POST", "/proxies", Some(&body)).await;
    assert_eq!(code, 201, "{p}");
    assert_eq!(p["name"], "redis");
    assert_eq!(p["enabled"], true);
    assert_eq!(p["upstream"], echo.to_string());
    assert_eq!(p["toxics"], json!([]));
    let listen: std::net::SocketAddr = p["listen"].as_str().unwrap().parse().unwrap();
    assert_ne!(listen.port(), 0, "the real port is reported");

    let (code, v) = status(&s, "POST", "/proxies", Some(&body)).await;
    assert_eq!((code, v["status"].clone()), (409, json!(409)), "{v}");
    assert!(v["error"].as_str().unwrap().contains("exists"));

    let (code, all) = status(&s, "GET", "/proxies", None).await;
    assert_eq!(code, 200);
    assert_eq!(all["redis"]["listen"], p["listen"]);

    // Toxics: Toxiproxy's defaults and shapes.
    let (code, t) = status(
        &s,
        "POST",
        "/proxies/redis/toxics",
        Some(r#"{"type":"latency","attributes":{"latency":100,"jitter":5}}"#),
    )
    .await;
    assert_eq!(code, 200, "{t}");
    assert_eq!(t["name"], "latency_downstream");
    assert_eq!(t["stream"], "downstream");
    assert_eq!(t["toxicity"], 1.0);
    assert_eq!(t["attributes"]["latency"], 100);
    let (code, _) = status(
        &s,
        "POST",
        "/proxies/redis/toxics",
        Some(r#"{"type":"latency"}"#),
    )
    .await;
    assert_eq!(code, 409);
    let (code, list) = status(&s, "GET", "/proxies/redis/toxics", None).await;
    assert_eq!(code, 200);
    assert_eq!(list.as_array().unwrap().len(), 1);
    let (code, t) = status(
        &s,
        "POST",
        "/proxies/redis/toxics/latency_downstream",
        Some(r#"{"attributes":{"latency":250},"toxicity":0.5}"#),
    )
    .await;
    assert_eq!(code, 200);
    assert_eq!(t["attributes"]["latency"], 250);
    assert_eq!(t["attributes"]["jitter"], 5);
    assert_eq!(t["toxicity"], 0.5);
    let (code, t) = status(&s, "GET", "/proxies/redis/toxics/latency_downstream", None).await;
    assert_eq!(
        (code, t["attributes"]["latency"].clone()),
        (200, json!(250))
    );
    let (code, p) = status(&s, "GET", "/proxies/redis", None).await;
    assert_eq!(code, 200);
    assert_eq!(p["toxics"][0]["name"], "latency_downstream");
    let (code, _) = status(
        &s,
        "DELETE",
        "/proxies/redis/toxics/latency_downstream",
        None,
    )
    .await;
    assert_eq!(code, 204);
    let (code, _) = status(
        &s,
        "DELETE",
        "/proxies/redis/toxics/latency_downstream",
        None,
    )
    .await;
    assert_eq!(code, 404);

    // Disable: the port is closed (connections refused); enable: same port again.
    let (code, p) = status(&s, "POST", "/proxies/redis", Some(r#"{"enabled":false}"#)).await;
    assert_eq!((code, p["enabled"].clone()), (200, json!(false)));
    assert!(TcpStream::connect(listen).await.is_err());
    let (code, p) = status(&s, "POST", "/proxies/redis", Some(r#"{"enabled":true}"#)).await;
    assert_eq!(
        (code, p["listen"].clone()),
        (200, json!(listen.to_string()))
    );
    let mut c = Pinger::connect(listen).await;
    assert!(within!(T, c.ping(T)).is_some());

    // Populate: create or keep, answer {"proxies": [...]}.
    let pop = format!(
        r#"[{{"name":"redis","listen":"{listen}","upstream":"{echo}"}},{{"name":"other","listen":"127.0.0.1:0","upstream":"{echo}","enabled":false}}]"#
    );
    let (code, v) = status(&s, "POST", "/populate", Some(&pop)).await;
    assert_eq!(code, 201, "{v}");
    assert_eq!(v["proxies"].as_array().unwrap().len(), 2);
    assert_eq!(v["proxies"][1]["enabled"], false);

    // Reset: toxics gone, proxies enabled.
    s.toxic("redis", r#"{"type":"blackhole"}"#).await;
    let (code, _) = status(&s, "POST", "/reset", None).await;
    assert_eq!(code, 204);
    let (_, all) = status(&s, "GET", "/proxies", None).await;
    assert_eq!(all["redis"]["toxics"], json!([]));
    assert_eq!(all["other"]["enabled"], true);

    // Delete.
    let (code, _) = status(&s, "DELETE", "/proxies/other", None).await;
    assert_eq!(code, 204);
    let (code, v) = status(&s, "GET", "/proxies/other", None).await;
    assert_eq!((code, v["status"].clone()), (404, json!(404)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_clear_errors_and_server_survives() {
    let s = server(42).await;
    let (echo, _) = tcp_echo().await;
    s.proxy("p", echo, false).await;
    let cases: &[(&str, &str, Option<&str>, u16)] = &[
        ("POST", "/proxies", Some("{not json"), 400),
        ("POST", "/proxies", Some(""), 400),
        ("POST", "/proxies", Some(r#"{"name":"x"}"#), 400),
        (
            "POST",
            "/proxies",
            Some(r#"{"name":"x","upstream":"nohost"}"#),
            400,
        ),
        (
            "POST",
            "/proxies",
            Some(r#"{"name":"x","upstream":"h:99999"}"#),
            400,
        ),
        (
            "POST",
            "/proxies",
            Some(r#"{"name":"x","upstream":"h:1","listen":"bogus"}"#),
            400,
        ),
        (
            "POST",
            "/proxies",
            Some(r#"{"name":"x","upstream":"h:1","colour":"red"}"#),
            400,
        ),
        (
            "POST",
            "/proxies",
            Some(r#"{"name":"a b","upstream":"h:1"}"#),
            400,
        ),
        (
            "POST",
            "/proxies",
            Some(r#"{"name":"x","upstream":"h:1","protocol":"sctp"}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"teleport"}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"latency","attributes":{"latency":-100}}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"latency","attributes":{"latency":1e12}}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"latency","attributes":{"latency":99999999}}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"bandwidth","attributes":{"rate":-1}}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"loss","attributes":{"probability":2}}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"latency","toxicity":7}"#),
            400,
        ),
        (
            "POST",
            "/proxies/p/toxics",
            Some(r#"{"type":"latency","stream":"sideways"}"#),
            400,
        ),
        ("POST", "/proxies/p/toxics", Some("[]"), 400),
        (
            "POST",
            "/proxies/nope/toxics",
            Some(r#"{"type":"latency"}"#),
            404,
        ),
        (
            "POST",
            "/proxies/p/toxics/nope",
            Some(r#"{"toxicity":1}"#),
            404,
        ),
        ("GET", "/proxies/nope", None, 404),
        ("DELETE", "/proxies/nope", None, 404),
        ("GET", "/nowhere", None, 404),
        ("PUT", "/proxies", None, 405),
        ("GET", "/events?since=-1", None, 400),
        ("GET", "/events?colour=red", None, 400),
        ("POST", "/populate", Some(r#"{"x":1}"#), 400),
        ("POST", "/proxies/p", Some(r#"{"upstream":"bad"}"#), 400),
        ("POST", "/proxies/p", Some(r#"{"protocol":"udp"}"#), 400),
    ];
    for (method, path, body, want) in cases {
        let (code, v) = status(&s, method, path, *body).await;
        assert_eq!(code, *want, "{method} {path} {body:?}: {v}");
        assert_eq!(v["status"], json!(want), "{method} {path}: body {v}");
        assert!(
            !v["error"].as_str().unwrap_or("").is_empty(),
            "{method} {path}: no error text"
        );
    }

    // Garbage on the API socket does not hurt it.
    let mut c = within!(T, TcpStream::connect(s.api_addr)).unwrap();
    c.write_all(b"\x00\x01\x02 garbage\r\n\r\n").await.unwrap();
    let mut sink = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(2), c.read_to_end(&mut sink)).await;

    // Binding a taken port: 409, the proxy is not created.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let body = format!(
        r#"{{"name":"clash","upstream":"{echo}","listen":"{}"}}"#,
        taken.local_addr().unwrap()
    );
    let (code, v) = status(&s, "POST", "/proxies", Some(&body)).await;
    assert_eq!(code, 409, "{v}");
    let (code, _) = status(&s, "GET", "/proxies/clash", None).await;
    assert_eq!(code, 404);

    // Still serving, and the proxy still forwards.
    let (code, all) = status(&s, "GET", "/proxies", None).await;
    assert_eq!(code, 200);
    let listen = all["p"]["listen"].as_str().unwrap().parse().unwrap();
    let mut p = Pinger::connect(listen).await;
    assert!(within!(T, p.ping(T)).is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_and_events() {
    let s = server(43).await;
    let (echo, _) = tcp_echo().await;
    let listen = s.proxy("m", echo, false).await;
    let mut p = Pinger::connect(listen).await;
    for _ in 0..10 {
        assert!(within!(T, p.ping(T)).is_some());
    }
    let v = s.api.get("/proxies/m/metrics").await.unwrap();
    assert_eq!(v["upstream"]["bytes_in"], 160);
    assert_eq!(v["downstream"]["bytes_out"], 160);
    assert_eq!(v["connections_total"], 1);
    assert_eq!(v["connections_active"], 1);
    let r = s.api.raw("GET", "/metrics", None).await.unwrap();
    assert_eq!(r.status, 200);
    let text = r.text();
    assert!(
        text.contains(
            r#"fly0_chaos_bytes_in_total{proxy="m",protocol="tcp",direction="upstream"} 160"#
        ),
        "{text}"
    );
    assert!(text.contains(r#"fly0_chaos_connections_active{proxy="m",protocol="tcp"} 1"#));

    s.toxic("m", r#"{"type":"latency","attributes":{"latency":1}}"#)
        .await;
    let page = s.api.get("/events?proxy=m").await.unwrap();
    let evs = page["events"].as_array().unwrap();
    let kinds: Vec<&str> = evs.iter().map(|e| e["kind"].as_str().unwrap()).collect();
    assert_eq!(
        kinds,
        [
            "proxy_enabled",
            "proxy_created",
            "connection_opened",
            "toxic_added"
        ]
    );
    assert_eq!(evs[3]["toxic"], "latency_downstream");
    assert_eq!(evs[3]["type"], "latency");
    let times: Vec<f64> = evs.iter().map(|e| e["t_ms"].as_f64().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    // Paging.
    let next = page["next"].as_u64().unwrap();
    let later = s.api.get(&format!("/events?since={next}")).await.unwrap();
    assert!(later["events"].as_array().unwrap().is_empty());
}
