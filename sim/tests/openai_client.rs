//! The real `fly0-sim mllm` binary over HTTP: the PyPI `openai` client
//! (`openai_client.py` beside this file) grounds a rendered frame with
//! `json_schema`, lists the models and gets OpenAI-style errors; raw TCP
//! requests cover wrong methods and paths, huge bodies and the fault
//! switches.
//!
//! Needs `FLY0_PYTHON` pointing at a python with the PyPI `openai` package
//! (`./ci.sh` installs it from `tools/python-requirements.txt`). Without it
//! the test fails.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fly0_proto::{ImageSize, Relation};

mod common;

use common::mllm_server::{frame, start, MODEL, WAIT};

fn python_with_openai() -> String {
    common::python::python_with("openai")
}

/// Runs the child to completion within `WAIT`, or kills it.
fn output_within(mut child: Child) -> (bool, String, String) {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut out = String::new();
            let mut err = String::new();
            child
                .stdout
                .take()
                .unwrap()
                .read_to_string(&mut out)
                .unwrap();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            return (status.success(), out, err);
        }
        if started.elapsed() > Duration::from_secs(90) {
            let _ = child.kill();
            panic!("the Python client did not finish within 90 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_openai_python_client_grounds_a_frame() {
    let python = python_with_openai();
    let server = start(&[]);
    let (jpeg, truth) = frame();
    let dir = std::env::temp_dir().join(format!("fly0-openai-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("frame.jpg"), &jpeg).unwrap();
    let prompt = fly0_proto::prompt::grounding_prompt(
        "fly to the front of the red car",
        None,
        ImageSize::GROUNDING,
    );
    std::fs::write(dir.join("prompt.txt"), prompt).unwrap();
    let child = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/openai_client.py"
        ))
        .arg(format!("http://{}/v1", server.addr))
        .arg(MODEL)
        .arg(dir.join("frame.jpg"))
        .arg(dir.join("prompt.txt"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    let (ok, out, err) = output_within(child);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(ok, "python failed:\n{err}\n{out}");
    let seen: serde_json::Value = serde_json::from_str(out.trim()).expect(&out);
    assert_eq!(seen["models"], serde_json::json!([MODEL]));
    assert_eq!(seen["model"], MODEL);
    assert_eq!(seen["finish_reason"], "stop");
    let text = seen["content"].as_str().unwrap();
    let g = fly0_proto::parse_grounding(text, ImageSize::GROUNDING).expect(text);
    assert_eq!(g.relation(), Relation::Front);
    let p = g.point();
    assert!(
        p.x >= truth[0] - 20.0
            && p.x <= truth[2] + 20.0
            && p.y >= truth[1] - 20.0
            && p.y <= truth[3] + 20.0,
        "{text} vs the car at {truth:?}"
    );
    let usage = seen["usage"].as_array().unwrap();
    assert!(
        usage[0].as_u64().unwrap() > 1024,
        "image tokens counted: {usage:?}"
    );
    assert_eq!(
        usage[2].as_u64(),
        Some(usage[0].as_u64().unwrap() + usage[1].as_u64().unwrap())
    );
    assert_eq!(seen["short_finish_reason"], "length");
    assert_eq!(seen["unknown_model"][0], 404);
    assert_eq!(seen["unknown_model"][1], "NotFoundError");
    assert!(seen["unknown_model"][2]
        .as_str()
        .unwrap()
        .contains("does not exist"));
    assert_eq!(seen["no_image"][0], 400);
    assert_eq!(seen["no_image"][1], "BadRequestError");
    assert_eq!(seen["bad_base64"][0], 400);
}

/// One raw HTTP/1.1 exchange; the whole answer (or the read error).
fn raw(addr: SocketAddr, request: &[u8]) -> std::io::Result<String> {
    let mut stream = TcpStream::connect_timeout(&addr, WAIT)?;
    stream.set_read_timeout(Some(WAIT))?;
    stream.set_write_timeout(Some(WAIT))?;
    stream.write_all(request)?;
    let mut out = Vec::new();
    stream.read_to_end(&mut out)?;
    Ok(String::from_utf8_lossy(&out).into_owned())
}

/// The payload of a chunked body.
fn dechunk(mut rest: &str) -> String {
    let mut out = String::new();
    while let Some((size, tail)) = rest.split_once("\r\n") {
        let Ok(n) = usize::from_str_radix(size.trim(), 16) else {
            break;
        };
        if n == 0 || tail.len() < n {
            break;
        }
        out.push_str(&tail[..n]);
        rest = tail[n..].trim_start_matches("\r\n");
    }
    out
}

fn post(body: &str, extra_headers: &str) -> Vec<u8> {
    format!(
        "POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\n{extra_headers}Content-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

#[test]
fn wrong_methods_paths_and_huge_bodies_are_refused_like_vllm() {
    let server = start(&[]);
    let got = raw(
        server.addr,
        b"GET /v1/chat/completions HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .unwrap();
    assert!(got.starts_with("HTTP/1.1 405"), "{got}");
    assert!(got.contains(r#"{"detail":"Method Not Allowed"}"#), "{got}");
    let got = raw(
        server.addr,
        b"GET /v2/nothing HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .unwrap();
    assert!(got.starts_with("HTTP/1.1 404"), "{got}");
    // A declared 64 MiB body is refused before it is sent.
    let huge = b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: 67108864\r\n\r\n{";
    let got = raw(server.addr, huge).unwrap();
    assert!(got.starts_with("HTTP/1.1 413"), "{got}");
    assert!(got.contains("\"code\":413"), "{got}");
    let got = raw(server.addr, &post("{\"model\": 1", "")).unwrap();
    assert!(got.starts_with("HTTP/1.1 400"), "{got}");
    assert!(got.contains("\"type\":\"BadRequestError\""), "{got}");
    let got = raw(
        server.addr,
        b"GET /v1/models HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
    )
    .unwrap();
    assert!(
        got.starts_with("HTTP/1.1 200") && got.contains(MODEL),
        "{got}"
    );
}

#[test]
fn fault_switches_answer_as_configured() {
    let body =
        r#"{"model":"Qwen/Qwen2.5-VL-32B-Instruct","messages":[{"role":"user","content":"x"}]}"#;
    let server = start(&[
        "--fault",
        "429:every=2,retry-after=3",
        "--fault",
        "500:every=3",
    ]);
    let first = raw(server.addr, &post(body, "")).unwrap();
    assert!(
        first.starts_with("HTTP/1.1 400"),
        "request 1 reaches the model: {first}"
    );
    let second = raw(server.addr, &post(body, "")).unwrap();
    assert!(second.starts_with("HTTP/1.1 429"), "{second}");
    assert!(
        second.to_ascii_lowercase().contains("retry-after: 3"),
        "{second}"
    );
    assert!(second.contains("RateLimitError"), "{second}");
    let third = raw(server.addr, &post(body, "")).unwrap();
    assert!(third.starts_with("HTTP/1.1 500"), "{third}");
    drop(server);

    let server = start(&["--fault", "reset"]);
    let got = raw(server.addr, &post(body, ""));
    match got {
        Err(e) => assert_eq!(e.kind(), std::io::ErrorKind::ConnectionReset, "{e}"),
        Ok(text) => panic!("expected a reset, got {text:?}"),
    }
    drop(server);

    let server = start(&["--fault", "content-type"]);
    let got = raw(server.addr, &post(body, "")).unwrap();
    assert!(
        got.to_ascii_lowercase().contains("content-type: text/html"),
        "{got}"
    );
    drop(server);

    let server = start(&["--fault", "drip:delay-ms=20"]);
    let mut stream = TcpStream::connect_timeout(&server.addr, WAIT).unwrap();
    stream.set_read_timeout(Some(WAIT)).unwrap();
    stream.write_all(&post(body, "")).unwrap();
    let (mut got, mut reads, mut buf) = (Vec::new(), 0, [0u8; 4096]);
    loop {
        let n = stream.read(&mut buf).unwrap();
        if n == 0 {
            break;
        }
        reads += 1;
        got.extend_from_slice(&buf[..n]);
    }
    let got = String::from_utf8_lossy(&got).into_owned();
    assert!(
        got.to_ascii_lowercase()
            .contains("transfer-encoding: chunked"),
        "{got}"
    );
    let body_text = dechunk(got.split("\r\n\r\n").nth(1).unwrap_or_default());
    assert!(body_text.contains("needs an image"), "{got}");
    // 16-byte chunks 20 ms apart arrive one read at a time.
    assert!(reads >= 5, "{reads} reads");
    drop(server);

    let server = start(&["--fault", "hang"]);
    let mut stream = TcpStream::connect_timeout(&server.addr, WAIT).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    stream.write_all(&post(body, "")).unwrap();
    let mut buf = [0u8; 16];
    let err = stream
        .read(&mut buf)
        .expect_err("a hung server sends nothing");
    assert!(
        matches!(
            err.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ),
        "{err}"
    );
}
