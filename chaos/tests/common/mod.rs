//! Helpers shared by the integration tests: an in-process server with its API on an
//! ephemeral port, loopback echo/source servers, and statistics. Every wait is bounded.
#![allow(dead_code, missing_docs, clippy::unwrap_used)]

use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use fly0_chaos::client::ApiClient;
use fly0_chaos::{Chaos, ProxySpec, Toxic};
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};

/// Upper bound of any single wait in a test.
pub const T: Duration = Duration::from_secs(20);

/// Await a future for at most a bound, or fail the test naming it.
pub use fly0_tests::within;

/// A server plus its API.
pub struct Server {
    pub chaos: Chaos,
    pub api: ApiClient,
    pub api_addr: SocketAddr,
}

pub async fn server(seed: u64) -> Server {
    let chaos = Chaos::new(seed);
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let api_addr = listener.local_addr().unwrap();
    tokio::spawn(fly0_chaos::api::serve(
        listener,
        chaos.clone(),
        std::future::pending(),
    ));
    Server {
        chaos,
        api: ApiClient::new(api_addr.to_string()),
        api_addr,
    }
}

impl Server {
    /// Create a proxy to `upstream` and return its listen address.
    pub async fn proxy(&self, name: &str, upstream: SocketAddr, udp: bool) -> SocketAddr {
        let view = self
            .chaos
            .create_proxy(ProxySpec {
                name: name.into(),
                upstream: upstream.to_string(),
                protocol: udp.then_some(fly0_chaos::Protocol::Udp),
                ..ProxySpec::default()
            })
            .await
            .unwrap();
        view.listen.parse().unwrap()
    }

    pub async fn toxic(&self, proxy: &str, json: &str) {
        let t = Toxic::from_json(json.as_bytes()).unwrap();
        self.chaos.add_toxic(proxy, t).await.unwrap();
    }

    pub async fn events(&self, proxy: &str) -> Vec<Value> {
        let v = self
            .api
            .get(&format!("/events?proxy={proxy}&limit=10000"))
            .await
            .unwrap();
        v["events"].as_array().cloned().unwrap_or_default()
    }
}

/// A TCP echo server; counts accepted connections.
pub async fn tcp_echo() -> (SocketAddr, Arc<AtomicUsize>) {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    let accepted = Arc::new(AtomicUsize::new(0));
    let count = Arc::clone(&accepted);
    tokio::spawn(async move {
        while let Ok((mut s, _)) = l.accept().await {
            count.fetch_add(1, Ordering::SeqCst);
            let _ = s.set_nodelay(true);
            tokio::spawn(async move {
                let mut buf = vec![0u8; 64 * 1024];
                loop {
                    match s.read(&mut buf).await {
                        Ok(0) | Err(_) => break,
                        Ok(n) => {
                            if s.write_all(&buf[..n]).await.is_err() {
                                break;
                            }
                        }
                    }
                }
            });
        }
    });
    (addr, accepted)
}

/// A TCP server that sends `n` bytes to each client, then closes.
pub async fn tcp_source(n: usize) -> SocketAddr {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    tokio::spawn(async move {
        while let Ok((mut s, _)) = l.accept().await {
            tokio::spawn(async move {
                let chunk = vec![7u8; 64 * 1024];
                let mut left = n;
                while left > 0 {
                    let k = left.min(chunk.len());
                    if s.write_all(&chunk[..k]).await.is_err() {
                        return;
                    }
                    left -= k;
                }
                let _ = s.shutdown().await;
            });
        }
    });
    addr
}

/// A UDP echo server.
pub async fn udp_echo() -> SocketAddr {
    let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = s.local_addr().unwrap();
    tokio::spawn(async move {
        let mut buf = vec![0u8; 65536];
        while let Ok((n, from)) = s.recv_from(&mut buf).await {
            let _ = s.send_to(&buf[..n], from).await;
        }
    });
    addr
}

/// A connected TCP client with small-message ping-pong.
pub struct Pinger {
    pub s: TcpStream,
    seq: u64,
}

impl Pinger {
    pub async fn connect(addr: SocketAddr) -> Self {
        let s = within!(T, TcpStream::connect(addr)).unwrap();
        s.set_nodelay(true).unwrap();
        Self { s, seq: 0 }
    }

    /// One round trip of a 16-byte message; `None` if no full echo within `wait`.
    pub async fn ping(&mut self, wait: Duration) -> Option<Duration> {
        self.seq += 1;
        let msg = [self.seq.to_le_bytes(), (!self.seq).to_le_bytes()].concat();
        let t0 = Instant::now();
        self.s.write_all(&msg).await.ok()?;
        let mut back = [0u8; 16];
        match tokio::time::timeout(wait, self.s.read_exact(&mut back)).await {
            Ok(Ok(_)) => {
                assert_eq!(
                    back.as_slice(),
                    msg.as_slice(),
                    "echo out of order or corrupted"
                );
                Some(t0.elapsed())
            }
            _ => None,
        }
    }
}

pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

pub fn sd(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0)).sqrt()
}

pub fn percentile(v: &[f64], p: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((p / 100.0) * (s.len() - 1) as f64).round() as usize;
    s[i.min(s.len() - 1)]
}
