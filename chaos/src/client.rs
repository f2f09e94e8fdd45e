//! A small HTTP/1.1 client for the control API (used by `fly0-chaos ctl` and the
//! tests): one request per connection, JSON in and out, every call under a timeout.

use std::time::Duration;

use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::error::{Error, Result};

/// Largest response accepted.
pub const MAX_RESPONSE: usize = 64 << 20;

/// A client of one API address.
#[derive(Clone, Debug)]
pub struct ApiClient {
    addr: String,
    timeout: Duration,
}

/// A raw response.
#[derive(Clone, Debug)]
pub struct ApiResponse {
    /// HTTP status.
    pub status: u16,
    /// Body bytes (de-chunked).
    pub body: Vec<u8>,
}

impl ApiResponse {
    /// The body as text (lossy).
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    /// The body as JSON (`null` for an empty body).
    pub fn json(&self) -> Result<Value> {
        if self.body.is_empty() {
            return Ok(Value::Null);
        }
        serde_json::from_slice(&self.body)
            .map_err(|e| Error::Client(format!("response is not JSON ({e}): {}", self.text())))
    }
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

fn dechunk(mut body: &[u8]) -> Result<Vec<u8>> {
    let bad = || Error::Client("bad chunked encoding".into());
    let mut out = Vec::new();
    loop {
        let line_end = find(body, b"\r\n").ok_or_else(bad)?;
        let size_text = std::str::from_utf8(&body[..line_end]).map_err(|_| bad())?;
        let size_text = size_text.split(';').next().unwrap_or("").trim();
        let size = usize::from_str_radix(size_text, 16).map_err(|_| bad())?;
        body = &body[line_end + 2..];
        if size == 0 {
            return Ok(out);
        }
        out.extend_from_slice(body.get(..size).ok_or_else(bad)?);
        body = body.get(size + 2..).ok_or_else(bad)?;
    }
}

impl ApiClient {
    /// A client of `addr` (`host:port`), 10 s per request.
    pub fn new(addr: impl Into<String>) -> Self {
        Self {
            addr: addr.into(),
            timeout: Duration::from_secs(10),
        }
    }

    /// Change the per-request timeout.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// The API address.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// Send one request with an optional raw body.
    pub async fn raw(&self, method: &str, path: &str, body: Option<&[u8]>) -> Result<ApiResponse> {
        tokio::time::timeout(self.timeout, self.raw_inner(method, path, body))
            .await
            .map_err(|_| {
                Error::Client(format!(
                    "{method} {path}: timed out after {:?}",
                    self.timeout
                ))
            })?
    }

    async fn raw_inner(
        &self,
        method: &str,
        path: &str,
        body: Option<&[u8]>,
    ) -> Result<ApiResponse> {
        let mut s = TcpStream::connect(&self.addr)
            .await
            .map_err(|e| Error::Client(format!("connect {}: {e}", self.addr)))?;
        let body = body.unwrap_or(&[]);
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nUser-Agent: fly0-chaos\r\nAccept: */*\r\n\
             Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            self.addr,
            body.len()
        );
        s.write_all(head.as_bytes()).await?;
        s.write_all(body).await?;
        let mut buf = Vec::new();
        (&mut s)
            .take(MAX_RESPONSE as u64)
            .read_to_end(&mut buf)
            .await?;
        let bad = |m: &str| Error::Client(format!("{method} {path}: {m}"));
        let split = find(&buf, b"\r\n\r\n").ok_or_else(|| bad("no HTTP header in response"))?;
        let head = std::str::from_utf8(&buf[..split]).map_err(|_| bad("header is not UTF-8"))?;
        let mut lines = head.split("\r\n");
        let status = lines
            .next()
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|c| c.parse::<u16>().ok())
            .ok_or_else(|| bad("bad status line"))?;
        let mut chunked = false;
        let mut length = None;
        for l in lines {
            if let Some((k, v)) = l.split_once(':') {
                let (k, v) = (k.trim().to_ascii_lowercase(), v.trim());
                if k == "transfer-encoding" && v.eq_ignore_ascii_case("chunked") {
                    chunked = true;
                } else if k == "content-length" {
                    length = v.parse::<usize>().ok();
                }
            }
        }
        let rest = &buf[split + 4..];
        let body = if chunked {
            dechunk(rest)?
        } else {
            rest[..length.unwrap_or(rest.len()).min(rest.len())].to_vec()
        };
        Ok(ApiResponse { status, body })
    }

    /// Send one request with a JSON body; non-2xx answers become `Error::Client` with
    /// the server's error text.
    pub async fn call(&self, method: &str, path: &str, body: Option<&Value>) -> Result<Value> {
        let bytes = body
            .map(serde_json::to_vec)
            .transpose()
            .map_err(|e| Error::Client(e.to_string()))?;
        let r = self.raw(method, path, bytes.as_deref()).await?;
        if !(200..300).contains(&r.status) {
            let msg = r
                .json()
                .ok()
                .and_then(|v| v.get("error").and_then(Value::as_str).map(str::to_owned))
                .unwrap_or_else(|| r.text());
            return Err(Error::Client(format!(
                "{method} {path}: {} {msg}",
                r.status
            )));
        }
        if r.body.starts_with(b"{") || r.body.starts_with(b"[") {
            r.json()
        } else {
            Ok(Value::String(r.text()))
        }
    }

    /// `GET`.
    pub async fn get(&self, path: &str) -> Result<Value> {
        self.call("GET", path, None).await
    }

    /// `POST` with a JSON body.
    pub async fn post(&self, path: &str, body: &Value) -> Result<Value> {
        self.call("POST", path, Some(body)).await
    }

    /// `DELETE`.
    pub async fn delete(&self, path: &str) -> Result<Value> {
        self.call("DELETE", path, None).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dechunks() {
        assert_eq!(
            dechunk(b"3\r\nabc\r\n2;x=y\r\nde\r\n0\r\n\r\n").unwrap(),
            b"abcde"
        );
        assert!(dechunk(b"zz\r\n").is_err());
        assert!(dechunk(b"5\r\nab").is_err());
    }
}
