//! `fly0-cloud`: run the grounding service (`serve`), ask a model once
//! (`ground`) to check it before a flight, make a deployment's certificates
//! (`certs`) and its router's configuration (`router-config`). `RUST_LOG` sets the log level
//! (default `info`); logs go to stderr.
//!
//! `ground` prints the reply (the wire JSON of `fly0-proto`) on stdout and
//! exits 0 for a grounding, 3 for a rejection (its reason on stderr), 2 for a
//! usage error or when the model server cannot be reached.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use fly0_cloud::config::Config;
use fly0_cloud::json_mode::JsonModeSetting;
use fly0_cloud::ops::{self, OpsState};
use fly0_cloud::profile::ProfileSetting;
use fly0_cloud::{Grounder, Metrics, Service};
use fly0_proto::cloud_to_edge::Outcome;
use fly0_proto::edge_to_cloud::{GroundingQuery, QueryRequest};
use fly0_proto::keys::KeyId;
use fly0_proto::Relation;

#[derive(Parser, Debug)]
#[command(
    name = "fly0-cloud",
    version,
    about = "Fly0 grounding service: zenoh queries in, an OpenAI-compatible MLLM, validated groundings out"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Serve grounding queries over zenoh.
    Serve(ServeArgs),
    /// Ground one image once and print the reply as JSON.
    Ground(GroundArgs),
    /// A deployment's certificates: `init` the authority, `issue` one per
    /// router, drone, replica and operator.
    #[command(subcommand)]
    Certs(CertsCommand),
    /// Print the zenoh router's configuration for a fleet: TLS only,
    /// mutual TLS, access control by certificate common name.
    RouterConfig(RouterConfigArgs),
}

#[derive(Subcommand, Debug)]
enum CertsCommand {
    /// Create the authority (DIR/ca.pem, DIR/ca.key).
    Init {
        /// The PKI folder (created; an existing authority is never replaced).
        #[arg(long)]
        dir: PathBuf,
        /// The authority's common name.
        #[arg(long, default_value = "Fly0 deployment CA")]
        name: String,
        /// Lifetime in days (1 to 36500).
        #[arg(long, default_value_t = fly0_cloud::pki::CA_DAYS_DEFAULT,
              value_parser = clap::value_parser!(u32).range(1..=i64::from(fly0_cloud::pki::MAX_DAYS)))]
        days: u32,
    },
    /// Issue DIR/NAME.pem and DIR/NAME.key, signed by DIR's authority.
    Issue {
        /// The PKI folder holding ca.pem and ca.key.
        #[arg(long)]
        dir: PathBuf,
        /// What the certificate is for.
        #[arg(long, value_enum)]
        role: fly0_cloud::pki::Role,
        /// Its common name: the UAV id, the replica id, an operator's
        /// name, or the router's (file) name.
        #[arg(long)]
        name: String,
        /// Router only: a name clients dial it by (repeatable), e.g.
        /// --san zenohd --san 10.0.0.2.
        #[arg(long)]
        san: Vec<String>,
        /// Lifetime in days (1 to 36500).
        #[arg(long, default_value_t = fly0_cloud::pki::LEAF_DAYS_DEFAULT,
              value_parser = clap::value_parser!(u32).range(1..=i64::from(fly0_cloud::pki::MAX_DAYS)))]
        days: u32,
        /// Write the pair here instead of DIR (the host's folder, or a
        /// rotation's new one); DIR keeps only the authority.
        #[arg(long)]
        out_dir: Option<PathBuf>,
    },
}

#[derive(Args, Debug)]
struct RouterConfigArgs {
    /// A drone's UAV id (repeatable).
    #[arg(long = "uav")]
    uavs: Vec<String>,
    /// A replica id (repeatable).
    #[arg(long = "replica")]
    replicas: Vec<String>,
    /// An operator's common name (repeatable).
    #[arg(long = "operator")]
    operators: Vec<String>,
    /// TLS endpoint to listen on (repeatable).
    #[arg(long, default_value = "tls/0.0.0.0:7447")]
    listen: Vec<String>,
    /// The PKI folder as the router sees it.
    #[arg(long, default_value = "/etc/zenoh/pki")]
    pki_dir: String,
    /// The router certificate's name in that folder.
    #[arg(long, default_value = "zenohd")]
    router_name: String,
    /// Write here instead of stdout.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// What both subcommands can set on top of the config file.
#[derive(Args, Debug)]
struct Common {
    /// Config file (TOML); see deploy/cloud.example.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Model server base URL (`{url}/chat/completions` is called).
    #[arg(long)]
    mllm_url: Option<String>,
    /// Model name.
    #[arg(long)]
    model: Option<String>,
    /// JSON mode: auto, json_schema, json_object or none.
    #[arg(long)]
    json_mode: Option<JsonModeSetting>,
    /// Coordinate profile: auto, pixels, qwen2.5-vl, norm1000, norm1000-yx or unit.
    #[arg(long)]
    coordinates: Option<ProfileSetting>,
    /// Name of the environment variable holding the API key.
    #[arg(long)]
    api_key_env: Option<String>,
}

#[derive(Args, Debug)]
struct ServeArgs {
    #[command(flatten)]
    common: Common,
    /// Replica id (its liveliness token is fly0/cloud/replica/ID).
    #[arg(long)]
    replica: Option<String>,
    /// Zenoh mode: peer, client or router.
    #[arg(long)]
    mode: Option<fly0_cloud::config::ZenohMode>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/zenohd:7447.
    #[arg(long)]
    connect: Vec<String>,
    /// Health and metrics address ("" turns it off).
    #[arg(long)]
    ops: Option<String>,
}

#[derive(Args, Debug)]
struct GroundArgs {
    #[command(flatten)]
    common: Common,
    /// The JPEG to ground (the 896×896 grounding image, or any size).
    #[arg(long)]
    image: PathBuf,
    /// The active clause.
    #[arg(long)]
    clause: String,
    /// For a `between` clause: the two referent phrases.
    #[arg(long, num_args = 2, value_names = ["A", "B"])]
    between: Option<Vec<String>>,
    /// The relation you expect; a mismatch is reported on stderr.
    #[arg(long)]
    relation_hint: Option<Relation>,
    /// Time the model may take, milliseconds.
    #[arg(long, default_value_t = 30_000)]
    budget_ms: u32,
}

fn config(common: &Common) -> Result<Config> {
    let mut config = match &common.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    config.apply_env(|name| std::env::var(name).ok())?;
    if let Some(url) = &common.mllm_url {
        config.mllm.url.clone_from(url);
    }
    if let Some(model) = &common.model {
        config.mllm.model.clone_from(model);
    }
    if let Some(mode) = common.json_mode {
        config.mllm.json_mode = mode;
    }
    if let Some(profile) = common.coordinates {
        config.mllm.coordinates = profile;
    }
    if let Some(name) = &common.api_key_env {
        config.mllm.api_key_env.clone_from(name);
    }
    Ok(config)
}

async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}

async fn serve(args: ServeArgs) -> Result<()> {
    let mut config = config(&args.common)?;
    if let Some(replica) = args.replica {
        config.replica = replica;
    }
    if let Some(mode) = args.mode {
        config.zenoh.mode = mode;
    }
    if !args.listen.is_empty() {
        config.zenoh.listen = args.listen;
    }
    if !args.connect.is_empty() {
        config.zenoh.connect = args.connect;
    }
    if let Some(ops) = args.ops {
        config.ops.listen = ops;
    }
    config.validate()?;
    let key = config.api_key(|name| std::env::var(name).ok());
    let grounder = Arc::new(Grounder::new(&config, key, Arc::new(Metrics::default()))?);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut ops_task = None;
    if !config.ops.listen.is_empty() {
        let listener = tokio::net::TcpListener::bind(&config.ops.listen)
            .await
            .with_context(|| format!("binding the ops endpoint on {}", config.ops.listen))?;
        let local = listener.local_addr()?;
        println!("fly0-cloud ops on http://{local} (/healthz, /metrics)");
        let state = OpsState {
            grounder: grounder.clone(),
            replica: config.replica.clone(),
        };
        let mut stop = stop_rx.clone();
        ops_task = Some(tokio::spawn(ops::serve(listener, state, async move {
            let _ = stop.changed().await;
        })));
    }
    let service = Service::open(&config, grounder).await?;
    println!(
        "fly0-cloud replica {} serving {} with {} at {}",
        config.replica,
        fly0_proto::keys::GROUNDING_ALL_UAVS,
        config.mllm.model,
        config.mllm.endpoint()
    );
    shutdown_signal().await;
    tracing::info!("shutting down");
    service.close().await;
    let _ = stop_tx.send(true);
    if let Some(task) = ops_task {
        let _ = task.await;
    }
    Ok(())
}

fn certs(command: CertsCommand) -> Result<()> {
    use fly0_cloud::pki::{Authority, Validity};
    match command {
        CertsCommand::Init { dir, name, days } => {
            let ca = Authority::create(&dir, &name, Validity::days_from_now(days))?;
            println!(
                "authority {:?} in {} (ca.pem to every host, ca.key offline), valid {days} days",
                name,
                ca.dir().display()
            );
        }
        CertsCommand::Issue {
            dir,
            role,
            name,
            san,
            days,
            out_dir,
        } => {
            let validity = Validity::days_from_now(days);
            let ca = Authority::load(&dir)?;
            let issued = ca.issue_in(
                out_dir.as_deref().unwrap_or(&dir),
                role,
                &name,
                &san,
                validity,
            )?;
            println!(
                "{role:?} {name}: {} and {}, valid {days} days",
                issued.certificate.display(),
                issued.private_key.display()
            );
        }
    }
    Ok(())
}

fn router_config(args: RouterConfigArgs) -> Result<()> {
    use fly0_cloud::router_config::{generate, Fleet, RouterSetup};
    let ids = |names: &[String]| -> Result<Vec<KeyId>> {
        names
            .iter()
            .map(|n| KeyId::new(n.as_str()).with_context(|| format!("{n:?}")))
            .collect()
    };
    let fleet = Fleet {
        uavs: ids(&args.uavs)?,
        replicas: ids(&args.replicas)?,
        operators: ids(&args.operators)?,
    };
    let setup = RouterSetup {
        listen: args.listen,
        pki_dir: args.pki_dir,
        router_name: args.router_name,
    };
    let text = generate(&fleet, &setup)?;
    match &args.out {
        Some(path) => {
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?
        }
        None => print!("{text}"),
    }
    Ok(())
}

/// Exit code 3: the model answered, but no grounding came of it.
const EXIT_REJECTED: u8 = 3;
/// Exit code 2: usage error or the model server unreachable.
const EXIT_USAGE: u8 = 2;

async fn ground(args: GroundArgs) -> Result<u8> {
    let config = config(&args.common)?;
    config.validate()?;
    let jpeg =
        std::fs::read(&args.image).with_context(|| format!("reading {}", args.image.display()))?;
    let between = match args.between {
        Some(pair) => match <[String; 2]>::try_from(pair) {
            Ok(pair) => Some(pair),
            Err(_) => bail!("--between takes exactly two phrases"),
        },
        None => None,
    };
    let request = QueryRequest {
        uav: KeyId::new("cli")?,
        request_id: 1,
        clause: args.clause,
        between,
        capture_stamp_nanos: 0,
        budget_ms: args.budget_ms,
    };
    let query = GroundingQuery::new(request, jpeg).context("building the query")?;
    let key = config.api_key(|name| std::env::var(name).ok());
    let grounder = Grounder::new(&config, key, Arc::new(Metrics::default()))?;
    let receipt = grounder.now_nanos();
    let grounded = grounder.ground(&query, receipt).await;
    println!("{}", String::from_utf8_lossy(&grounded.reply.encode()));
    match &grounded.reply.outcome {
        Outcome::Grounded { grounding, .. } => {
            if let Some(hint) = args.relation_hint {
                if grounding.relation() != hint {
                    eprintln!(
                        "relation hint: expected {hint}, the model said {}",
                        grounding.relation()
                    );
                }
            }
            Ok(0)
        }
        Outcome::Rejected { reason, detail } => {
            eprintln!("rejected: {}: {detail}", reason.as_str());
            if grounded.connection_failed {
                eprintln!("cannot reach the model server at {}", grounder.endpoint());
                Ok(EXIT_USAGE)
            } else {
                Ok(EXIT_REJECTED)
            }
        }
    }
}

/// Logging to stderr and the async runtime, for the commands that talk to
/// zenoh or a model.
fn runtime() -> Option<tokio::runtime::Runtime> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(runtime) => Some(runtime),
        Err(e) => {
            eprintln!("fly0-cloud: cannot start the runtime: {e}");
            None
        }
    }
}

/// The exit code of a command that ends in a plain error.
fn exit(result: Result<()>, code_on_error: ExitCode) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fly0-cloud: {e:#}");
            code_on_error
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        // Offline: no runtime, no log.
        Command::Certs(command) => exit(certs(command), ExitCode::from(EXIT_USAGE)),
        Command::RouterConfig(args) => exit(router_config(args), ExitCode::from(EXIT_USAGE)),
        Command::Serve(args) => match runtime() {
            Some(runtime) => exit(runtime.block_on(serve(args)), ExitCode::FAILURE),
            None => ExitCode::FAILURE,
        },
        Command::Ground(args) => match runtime().map(|r| r.block_on(ground(args))) {
            Some(Ok(code)) => ExitCode::from(code),
            Some(Err(e)) => {
                eprintln!("fly0-cloud: {e:#}");
                ExitCode::from(EXIT_USAGE)
            }
            None => ExitCode::FAILURE,
        },
    }
}
