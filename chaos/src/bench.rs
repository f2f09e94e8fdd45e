//! Overhead measurement (`fly0-chaos bench`, and the `proxy` criterion bench): with
//! no fault active, ping-pong RTT of small messages and bulk throughput through the
//! proxy against a direct connection, in the same run, for TCP and UDP.
//!
//! Clients and servers are blocking std sockets on their own threads; only the
//! proxy runs on tokio (2 worker threads), as it would in its own process.

use std::fmt;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::server::{Chaos, ProxySpec};
use crate::toxic::Protocol;

/// How much to measure.
#[derive(Clone, Copy, Debug)]
pub struct BenchConfig {
    /// Round trips per RTT measurement (after 200 warm-up round trips).
    pub round_trips: usize,
    /// Bytes per TCP throughput run.
    pub tcp_bytes: u64,
    /// Datagrams per UDP throughput run.
    pub datagrams: u64,
}

impl BenchConfig {
    /// The full run: 20 000 round trips, 1 GiB, 200 000 datagrams.
    pub const FULL: Self = Self {
        round_trips: 20_000,
        tcp_bytes: 1 << 30,
        datagrams: 200_000,
    };
    /// A quick smoke run.
    pub const QUICK: Self = Self {
        round_trips: 500,
        tcp_bytes: 16 << 20,
        datagrams: 5_000,
    };
}

/// RTT percentiles, µs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Rtt {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
}

/// Delivered UDP throughput.
#[derive(Clone, Copy, Debug, Default)]
pub struct UdpRate {
    /// Datagram size, bytes.
    pub size: usize,
    /// Delivered Gbit/s over the sending time.
    pub gbps: f64,
    /// Fraction of bytes not delivered (kernel drops on loopback).
    pub lost: f64,
}

/// The measurements.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// TCP RTT direct.
    pub tcp_direct: Rtt,
    /// TCP RTT via the proxy.
    pub tcp_proxied: Rtt,
    /// UDP RTT direct.
    pub udp_direct: Rtt,
    /// UDP RTT via the proxy.
    pub udp_proxied: Rtt,
    /// TCP Gbit/s direct.
    pub tcp_direct_gbps: f64,
    /// TCP Gbit/s via the proxy.
    pub tcp_proxied_gbps: f64,
    /// Bytes per TCP run.
    pub tcp_bytes: u64,
    /// UDP throughput direct, per datagram size.
    pub udp_direct_rates: Vec<UdpRate>,
    /// UDP throughput via the proxy, per datagram size.
    pub udp_proxied_rates: Vec<UdpRate>,
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "fly0-chaos overhead, no fault active (loopback, same run)"
        )?;
        writeln!(
            f,
            "{:<36} {:>10} {:>10}",
            "ping-pong RTT, 64 B", "P50 µs", "P99 µs"
        )?;
        let row = |f: &mut fmt::Formatter<'_>, name: &str, r: Rtt| {
            writeln!(f, "{name:<36} {:>10.1} {:>10.1}", r.p50_us, r.p99_us)
        };
        for (proto, d, p) in [
            ("TCP", self.tcp_direct, self.tcp_proxied),
            ("UDP", self.udp_direct, self.udp_proxied),
        ] {
            row(f, &format!("{proto} direct"), d)?;
            row(f, &format!("{proto} via proxy"), p)?;
            let added = Rtt {
                p50_us: p.p50_us - d.p50_us,
                p99_us: p.p99_us - d.p99_us,
            };
            row(f, &format!("{proto} added by the proxy"), added)?;
        }
        writeln!(f, "{:<36} {:>10} {:>10}", "throughput", "Gbit/s", "lost")?;
        let mib = self.tcp_bytes >> 20;
        writeln!(
            f,
            "{:<36} {:>10.2} {:>10}",
            format!("TCP direct, {mib} MiB"),
            self.tcp_direct_gbps,
            "-"
        )?;
        writeln!(
            f,
            "{:<36} {:>10.2} {:>10}",
            format!("TCP via proxy, {mib} MiB"),
            self.tcp_proxied_gbps,
            "-"
        )?;
        for (d, p) in self.udp_direct_rates.iter().zip(&self.udp_proxied_rates) {
            for (how, r) in [("direct", d), ("via proxy", p)] {
                writeln!(
                    f,
                    "{:<36} {:>10.2} {:>9.1}%",
                    format!("UDP {how}, {} B datagrams", r.size),
                    r.gbps,
                    r.lost * 100.0
                )?;
            }
        }
        Ok(())
    }
}

fn tcp_echo() -> Result<SocketAddr> {
    let l = TcpListener::bind("127.0.0.1:0")?;
    let addr = l.local_addr()?;
    std::thread::spawn(move || {
        for mut s in l.incoming().flatten() {
            let _ = s.set_nodelay(true);
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 64 * 1024];
                while let Ok(n) = s.read(&mut buf) {
                    if n == 0 || s.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
            });
        }
    });
    Ok(addr)
}

fn tcp_sink() -> Result<(SocketAddr, mpsc::Receiver<(u64, Instant)>)> {
    let l = TcpListener::bind("127.0.0.1:0")?;
    let addr = l.local_addr()?;
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for mut s in l.incoming().flatten() {
            let tx = tx.clone();
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 256 * 1024];
                let mut total = 0u64;
                while let Ok(n) = s.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    total += n as u64;
                }
                let _ = tx.send((total, Instant::now()));
            });
        }
    });
    Ok((addr, rx))
}

fn udp_echo() -> Result<SocketAddr> {
    let s = UdpSocket::bind("127.0.0.1:0")?;
    let addr = s.local_addr()?;
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        while let Ok((n, from)) = s.recv_from(&mut buf) {
            let _ = s.send_to(&buf[..n], from);
        }
    });
    Ok(addr)
}

fn udp_sink() -> Result<(SocketAddr, Arc<AtomicU64>)> {
    let s = UdpSocket::bind("127.0.0.1:0")?;
    let addr = s.local_addr()?;
    let count = Arc::new(AtomicU64::new(0));
    let c = Arc::clone(&count);
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        while let Ok(n) = s.recv(&mut buf) {
            c.fetch_add(n as u64, Relaxed);
        }
    });
    Ok((addr, count))
}

fn percentiles(mut v: Vec<f64>) -> Rtt {
    if v.is_empty() {
        return Rtt::default();
    }
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Rtt {
        p50_us: at(0.50),
        p99_us: at(0.99),
    }
}

fn tcp_rtts(addr: SocketAddr, n: usize) -> Result<Rtt> {
    let mut s = TcpStream::connect(addr)?;
    s.set_nodelay(true)?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    let msg = [42u8; 64];
    let mut back = [0u8; 64];
    let mut out = Vec::with_capacity(n);
    for i in 0..n + 200 {
        let t = Instant::now();
        s.write_all(&msg)?;
        s.read_exact(&mut back)?;
        if i >= 200 {
            out.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    Ok(percentiles(out))
}

fn udp_rtts(addr: SocketAddr, n: usize) -> Result<Rtt> {
    let s = UdpSocket::bind("127.0.0.1:0")?;
    s.connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(1)))?;
    let msg = [42u8; 64];
    let mut back = [0u8; 64];
    let mut out = Vec::with_capacity(n);
    for i in 0..n + 200 {
        let t = Instant::now();
        s.send(&msg)?;
        // A loopback drop is not counted (and would show as a timeout).
        if s.recv(&mut back).is_ok() && i >= 200 {
            out.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    Ok(percentiles(out))
}

fn tcp_throughput(
    addr: SocketAddr,
    rx: &mpsc::Receiver<(u64, Instant)>,
    bytes: u64,
) -> Result<f64> {
    let mut s = TcpStream::connect(addr)?;
    let chunk = vec![7u8; 256 * 1024];
    let t = Instant::now();
    let mut left = bytes;
    while left > 0 {
        let k = left.min(chunk.len() as u64) as usize;
        s.write_all(&chunk[..k])?;
        left -= k as u64;
    }
    drop(s);
    let (got, done) = rx
        .recv_timeout(Duration::from_secs(300))
        .map_err(|_| Error::Client("TCP sink did not finish".into()))?;
    if got != bytes {
        return Err(Error::Client(format!(
            "TCP sink got {got} of {bytes} bytes"
        )));
    }
    Ok(got as f64 * 8.0 / (done - t).as_secs_f64() / 1e9)
}

fn udp_throughput(addr: SocketAddr, sink: &AtomicU64, size: usize, count: u64) -> Result<UdpRate> {
    let s = UdpSocket::bind("127.0.0.1:0")?;
    s.connect(addr)?;
    let msg = vec![1u8; size];
    let before = sink.load(Relaxed);
    let t = Instant::now();
    for _ in 0..count {
        // ENOBUFS and friends under overload: the datagram is lost, as on a wire.
        let _ = s.send(&msg);
    }
    let sent_for = t.elapsed();
    std::thread::sleep(Duration::from_millis(300));
    let got = sink.load(Relaxed) - before;
    Ok(UdpRate {
        size,
        gbps: got as f64 * 8.0 / sent_for.as_secs_f64() / 1e9,
        lost: 1.0 - got as f64 / (size as u64 * count) as f64,
    })
}

/// Measure the proxy's overhead (blocking; builds its own tokio runtime).
pub fn overhead(cfg: BenchConfig) -> Result<Report> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let chaos = Chaos::new(1);
    let proxy = |name: &str, upstream: SocketAddr, protocol: Protocol| -> Result<SocketAddr> {
        let view = rt.block_on(chaos.create_proxy(ProxySpec {
            name: name.into(),
            upstream: upstream.to_string(),
            protocol: Some(protocol),
            ..ProxySpec::default()
        }))?;
        view.listen
            .parse()
            .map_err(|_| Error::Client(format!("bad listen {}", view.listen)))
    };
    let mut r = Report {
        tcp_bytes: cfg.tcp_bytes,
        ..Report::default()
    };
    let echo = tcp_echo()?;
    let via = proxy("tcp-echo", echo, Protocol::Tcp)?;
    r.tcp_direct = tcp_rtts(echo, cfg.round_trips)?;
    r.tcp_proxied = tcp_rtts(via, cfg.round_trips)?;
    let uecho = udp_echo()?;
    let uvia = proxy("udp-echo", uecho, Protocol::Udp)?;
    r.udp_direct = udp_rtts(uecho, cfg.round_trips)?;
    r.udp_proxied = udp_rtts(uvia, cfg.round_trips)?;
    let (sink, rx) = tcp_sink()?;
    let svia = proxy("tcp-sink", sink, Protocol::Tcp)?;
    r.tcp_direct_gbps = tcp_throughput(sink, &rx, cfg.tcp_bytes)?;
    r.tcp_proxied_gbps = tcp_throughput(svia, &rx, cfg.tcp_bytes)?;
    let (usink, count) = udp_sink()?;
    let uvia = proxy("udp-sink", usink, Protocol::Udp)?;
    for size in [1400usize, 8192] {
        r.udp_direct_rates
            .push(udp_throughput(usink, &count, size, cfg.datagrams)?);
        r.udp_proxied_rates
            .push(udp_throughput(uvia, &count, size, cfg.datagrams)?);
    }
    rt.block_on(chaos.shutdown());
    Ok(r)
}
