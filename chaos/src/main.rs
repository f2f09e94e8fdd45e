//! `fly0-chaos`: run the fault-injecting proxy (`serve`) or drive a running one
//! (`ctl`). `RUST_LOG` sets the log level (default `info`).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use fly0_chaos::client::ApiClient;
use fly0_chaos::config::Config;
use fly0_chaos::{Chaos, Scenario};
use serde_json::{json, Map, Value};

#[derive(Parser, Debug)]
#[command(
    name = "fly0-chaos",
    version,
    about = "Fault-injecting TCP/UDP proxy with a Toxiproxy-compatible API"
)]
struct Cli {
    /// Control API address: where `serve` listens and `ctl` connects.
    #[arg(long, global = true, default_value = "127.0.0.1:8474")]
    api: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the proxy server and its API.
    Serve {
        /// Config file (TOML, or JSON such as a Toxiproxy config).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Default seed of every proxy's jitter, loss and toxicity rolls.
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Measure the proxy's own overhead (no fault) against direct connections.
    Bench {
        /// A short run (seconds) instead of the full one (about a minute).
        #[arg(long)]
        quick: bool,
    },
    /// Talk to a running server.
    Ctl {
        #[command(subcommand)]
        command: Ctl,
    },
}

#[derive(Subcommand, Debug)]
enum Ctl {
    /// List proxies.
    List,
    /// Show one proxy.
    Show {
        /// Proxy name.
        name: String,
    },
    /// Create a proxy.
    Create(CreateArgs),
    /// Delete a proxy.
    Delete {
        /// Proxy name.
        name: String,
    },
    /// Start listening.
    Enable {
        /// Proxy name.
        name: String,
    },
    /// Stop listening and close connections.
    Disable {
        /// Proxy name.
        name: String,
    },
    /// Manage toxics.
    Toxic {
        #[command(subcommand)]
        command: ToxicCmd,
    },
    /// Play, inspect or stop a scenario.
    Timeline {
        #[command(subcommand)]
        command: TimelineCmd,
    },
    /// Print the event log.
    Events {
        /// Only events with a sequence number at least this.
        #[arg(long, default_value_t = 0)]
        since: u64,
        /// Only events of this proxy.
        #[arg(long)]
        proxy: Option<String>,
    },
    /// Counters: Prometheus text, or one proxy's as JSON.
    Metrics {
        /// Proxy name.
        name: Option<String>,
    },
    /// Create proxies from a file (Toxiproxy's populate).
    Populate {
        /// Config file (TOML or JSON).
        file: PathBuf,
    },
    /// Remove every toxic and enable every proxy.
    Reset,
    /// Server version.
    Version,
}

#[derive(Args, Debug)]
struct CreateArgs {
    /// Proxy name.
    name: String,
    /// Listen address.
    #[arg(long, short, default_value = "127.0.0.1:0")]
    listen: String,
    /// Upstream host:port.
    #[arg(long, short)]
    upstream: String,
    /// Forward UDP instead of TCP.
    #[arg(long)]
    udp: bool,
    /// Create without listening.
    #[arg(long)]
    disabled: bool,
}

#[derive(Subcommand, Debug)]
enum ToxicCmd {
    /// List a proxy's toxics.
    List {
        /// Proxy name.
        proxy: String,
    },
    /// Add a toxic: `toxic add zenoh -t latency -a latency=100 -a jitter=10`.
    Add {
        /// Proxy name.
        proxy: String,
        /// Toxic type (latency, bandwidth, loss, blackhole, reset, timeout, slicer,
        /// limit_data, reset_peer, slow_close).
        #[arg(long = "type", short = 't')]
        kind: String,
        /// Toxic name (default `<type>_<stream>`).
        #[arg(long, short)]
        name: Option<String>,
        /// upstream or downstream.
        #[arg(long, short, default_value = "downstream")]
        stream: String,
        /// Probability it applies.
        #[arg(long)]
        toxicity: Option<f64>,
        /// Attribute `key=value` (value parsed as JSON, else a string).
        #[arg(long = "attribute", short = 'a')]
        attributes: Vec<String>,
    },
    /// Update a toxic's toxicity or attributes.
    Update {
        /// Proxy name.
        proxy: String,
        /// Toxic name.
        name: String,
        /// New toxicity.
        #[arg(long)]
        toxicity: Option<f64>,
        /// Attribute `key=value`.
        #[arg(long = "attribute", short = 'a')]
        attributes: Vec<String>,
    },
    /// Remove a toxic.
    Remove {
        /// Proxy name.
        proxy: String,
        /// Toxic name.
        name: String,
    },
}

#[derive(Subcommand, Debug)]
enum TimelineCmd {
    /// Play a scenario file (TOML or JSON) on a proxy.
    Run {
        /// Proxy name.
        proxy: String,
        /// Scenario file.
        file: PathBuf,
    },
    /// Where the proxy's timeline is.
    Status {
        /// Proxy name.
        proxy: String,
    },
    /// Stop it and remove its toxics.
    Stop {
        /// Proxy name.
        proxy: String,
    },
}

fn attributes(list: &[String]) -> Result<Map<String, Value>> {
    let mut m = Map::new();
    for a in list {
        let Some((k, v)) = a.split_once('=') else {
            bail!("attribute `{a}` is not key=value");
        };
        let v = serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.to_owned()));
        m.insert(k.to_owned(), v);
    }
    Ok(m)
}

fn print(v: &Value) -> Result<()> {
    match v {
        Value::String(s) => println!("{s}"),
        Value::Null => {}
        other => println!("{}", serde_json::to_string_pretty(other)?),
    }
    Ok(())
}

async fn ctl(api: &str, cmd: Ctl) -> Result<()> {
    let c = ApiClient::new(api);
    let v = match cmd {
        Ctl::List => c.get("/proxies").await?,
        Ctl::Show { name } => c.get(&format!("/proxies/{name}")).await?,
        Ctl::Create(a) => {
            let mut body = json!({"name": a.name, "listen": a.listen, "upstream": a.upstream, "enabled": !a.disabled});
            if a.udp {
                body["protocol"] = json!("udp");
            }
            c.post("/proxies", &body).await?
        }
        Ctl::Delete { name } => c.delete(&format!("/proxies/{name}")).await?,
        Ctl::Enable { name } => {
            c.post(&format!("/proxies/{name}"), &json!({"enabled": true}))
                .await?
        }
        Ctl::Disable { name } => {
            c.post(&format!("/proxies/{name}"), &json!({"enabled": false}))
                .await?
        }
        Ctl::Toxic { command } => match command {
            ToxicCmd::List { proxy } => c.get(&format!("/proxies/{proxy}/toxics")).await?,
            ToxicCmd::Add {
                proxy,
                kind,
                name,
                stream,
                toxicity,
                attributes: attrs,
            } => {
                let mut body =
                    json!({"type": kind, "stream": stream, "attributes": attributes(&attrs)?});
                if let Some(n) = name {
                    body["name"] = json!(n);
                }
                if let Some(t) = toxicity {
                    body["toxicity"] = json!(t);
                }
                c.post(&format!("/proxies/{proxy}/toxics"), &body).await?
            }
            ToxicCmd::Update {
                proxy,
                name,
                toxicity,
                attributes: attrs,
            } => {
                let mut body = json!({});
                if !attrs.is_empty() {
                    body["attributes"] = Value::Object(attributes(&attrs)?);
                }
                if let Some(t) = toxicity {
                    body["toxicity"] = json!(t);
                }
                c.post(&format!("/proxies/{proxy}/toxics/{name}"), &body)
                    .await?
            }
            ToxicCmd::Remove { proxy, name } => {
                c.delete(&format!("/proxies/{proxy}/toxics/{name}")).await?
            }
        },
        Ctl::Timeline { command } => match command {
            TimelineCmd::Run { proxy, file } => {
                let scenario = Scenario::load(&file)?;
                c.post(
                    &format!("/proxies/{proxy}/timeline"),
                    &serde_json::to_value(scenario)?,
                )
                .await?
            }
            TimelineCmd::Status { proxy } => c.get(&format!("/proxies/{proxy}/timeline")).await?,
            TimelineCmd::Stop { proxy } => c.delete(&format!("/proxies/{proxy}/timeline")).await?,
        },
        Ctl::Events { since, proxy } => {
            let mut path = format!("/events?since={since}");
            if let Some(p) = proxy {
                path.push_str(&format!("&proxy={p}"));
            }
            c.get(&path).await?
        }
        Ctl::Metrics { name: None } => c.get("/metrics").await?,
        Ctl::Metrics { name: Some(n) } => c.get(&format!("/proxies/{n}/metrics")).await?,
        Ctl::Populate { file } => {
            let cfg = Config::load(&file)?;
            let list: Vec<Value> = cfg
                .proxies
                .iter()
                .map(|p| {
                    let mut v = json!({"name": p.name, "upstream": p.upstream});
                    if let Some(l) = &p.listen {
                        v["listen"] = json!(l);
                    }
                    if let Some(e) = p.enabled {
                        v["enabled"] = json!(e);
                    }
                    if let Some(pr) = p.protocol {
                        v["protocol"] = json!(pr);
                    }
                    if !p.toxics.is_empty() {
                        v["toxics"] = json!(p.toxics);
                    }
                    v
                })
                .collect();
            c.post("/populate", &Value::Array(list)).await?
        }
        Ctl::Reset => c.post("/reset", &json!({})).await?,
        Ctl::Version => c.get("/version").await?,
    };
    print(&v)
}

async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

async fn serve(
    api: String,
    config: Option<PathBuf>,
    seed: Option<u64>,
    api_explicit: bool,
) -> Result<()> {
    let cfg = match &config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let seed = seed.or(cfg.seed).unwrap_or(0);
    let api = match (&cfg.api, api_explicit) {
        (Some(a), false) => a.clone(),
        _ => api,
    };
    let chaos = Chaos::new(seed);
    let listener = tokio::net::TcpListener::bind(&api)
        .await
        .with_context(|| format!("binding the API on {api}"))?;
    let local = listener.local_addr()?;
    cfg.apply(&chaos).await.context("applying the config")?;
    tracing::info!(api = %local, seed, "fly0-chaos API listening");
    // One line on stdout for scripts and tests that asked for port 0.
    println!("fly0-chaos API listening on {local}");
    fly0_chaos::api::serve(listener, chaos.clone(), shutdown_signal()).await?;
    chaos.shutdown().await;
    tracing::info!("fly0-chaos stopped");
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    let api_explicit = std::env::args().any(|a| a == "--api" || a.starts_with("--api="));
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Command::Serve { config, seed } => serve(cli.api, config, seed, api_explicit).await,
        Command::Ctl { command } => ctl(&cli.api, command).await,
        Command::Bench { quick } => {
            let cfg = if quick {
                fly0_chaos::bench::BenchConfig::QUICK
            } else {
                fly0_chaos::bench::BenchConfig::FULL
            };
            // The measurement runs its own runtime and blocking sockets.
            let report =
                tokio::task::spawn_blocking(move || fly0_chaos::bench::overhead(cfg)).await??;
            println!("{report}");
            Ok(())
        }
    }
}
