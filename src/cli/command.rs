//! The `flexid` command line: its arguments and what each command runs.

use crate::cli;
use clap::{Parser, Subcommand};
use cli::identify::{IdentifyArgs, identify};
use cli::observer::{discretise, observe};
use cli::report::{ReportArgs, report};
use cli::simulate::{scenarios, simulate};
use cli::{BoxError, NoiseArgs, ParamArgs};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "flexid",
    version,
    about = "Online identification of flexible feed axes and a TCP observer kept tuned to them"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a simulated axis and write what its sensors give (and the truth) as CSV.
    Simulate {
        /// A built-in scenario name (see `flexid scenarios`) or a .toml / .json file.
        #[arg(long)]
        scenario: String,
        /// Samples as `t,u,f,ddy,y` CSV (SI units).
        #[arg(long)]
        out: PathBuf,
        /// The truth as `t,wn_rad_s,xi,m1_kg,mu,y,dy,ddy` CSV.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Override the scenario's duration [s].
        #[arg(long, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Override the scenario's noise seed.
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Discretise the equation (3) observer and compute its Kalman gain.
    Discretise {
        #[command(flatten)]
        params: ParamArgs,
        /// Sample period [s].
        #[arg(long, default_value_t = 1e-4)]
        period: f64,
        #[command(flatten)]
        noise: NoiseArgs,
        /// Print JSON (keys G, H, C, K_I, Kf, Q, R, poles; row-major nested arrays).
        #[arg(long)]
        json: bool,
    },
    /// Run the TCP observer over a recording (`t,u,f,ddy[,y]` CSV) and write
    /// `t,y_hat,dy_hat,ddy_hat,u_hat`.
    Observe {
        /// The recording.
        #[arg(long)]
        input: PathBuf,
        #[command(flatten)]
        columns: cli::ColumnsArgs,
        #[command(flatten)]
        params: ParamArgs,
        #[command(flatten)]
        period: cli::PeriodArgs,
        #[command(flatten)]
        noise: NoiseArgs,
        /// The estimates.
        #[arg(long)]
        out: PathBuf,
    },
    /// Identify wn, xi, M1, mu from a recording (`t,u,f,ddy[,y]` CSV) by the EKF, RLS or
    /// modal analysis; a recording without `ddy` gets the rigid-axis fit.
    Identify(IdentifyArgs),
    /// Reproduce the paper's figures and claims (simulated scenarios, or your recordings)
    /// as REPORT.md and SVG figures.
    Report(ReportArgs),
    /// Run the HTTP service.
    Serve {
        /// Address to listen on (anything but loopback needs a token).
        #[arg(long, default_value = "127.0.0.1:8080")]
        bind: std::net::SocketAddr,
        /// SQLite database file.
        #[arg(long, default_value = "flexid.db")]
        db: PathBuf,
        /// Log as JSON lines instead of text.
        #[arg(long)]
        log_json: bool,
        /// Be a worker of a flexid cluster on these NATS JetStream servers (comma-separated,
        /// e.g. nats://10.0.0.1:4222,nats://10.0.0.2:4222): samples also arrive on
        /// flexid.samples.<axis>, axes are created cluster-wide, each applied by the worker
        /// holding its lease and taken over when that worker dies, parameters go out on
        /// flexid.params.<axis>. Without it: a single process.
        #[arg(long, value_name = "URL[,URL…]", env = "FLEXID_NATS")]
        nats: Option<String>,
        /// The worker's name in the cluster (in the leases it holds); a worker restarted
        /// with the same name takes its leases back at once. One name per running worker.
        #[arg(long, value_name = "NAME", env = "FLEXID_WORKER", requires = "nats")]
        worker: Option<String>,
        #[command(flatten)]
        nats_auth: cli::NatsAuthArgs,
        #[command(flatten)]
        access: cli::AccessArgs,
    },
    /// Run the service with a simulated axis streaming into it, printing the parameters as
    /// they converge.
    Demo {
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:8080")]
        bind: std::net::SocketAddr,
        /// SQLite database file.
        #[arg(long, default_value = "flexid-demo.db")]
        db: PathBuf,
        /// Stop after this many seconds (default: run until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Simulated seconds per real second.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Log as JSON lines instead of text.
        #[arg(long)]
        log_json: bool,
        #[command(flatten)]
        access: cli::AccessArgs,
    },
    /// List the built-in scenarios, or print one as a TOML scenario file.
    Scenarios {
        /// Print this scenario as TOML (a starting point for a scenario file).
        #[arg(long)]
        show: Option<String>,
    },
}

fn runtime() -> Result<tokio::runtime::Runtime, BoxError> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

/// Logs to stderr: text by default, JSON lines with `--log-json`; `RUST_LOG` overrides
/// the level.
fn init_logging(json: bool, default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    if json {
        builder.json().init();
    } else {
        builder.init();
    }
}

/// The `flexid` binary's `main` (`src/main.rs`): parses the arguments, runs the command and
/// says how it ended (2 for a usage error, as clap's own).
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flexid: {e}");
            // A usage error the input reveals (as clap's own usage errors): 2.
            if e.is::<cli::PeriodContradiction>() || e.is::<cli::UsageError>() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn run(command: Command) -> Result<(), BoxError> {
    match command {
        Command::Simulate {
            scenario,
            out,
            truth,
            duration,
            seed,
        } => simulate(&scenario, &out, truth.as_deref(), duration, seed),
        Command::Discretise {
            params,
            period,
            noise,
            json,
        } => discretise(&params, period, &noise, json),
        Command::Observe {
            input,
            columns,
            params,
            period,
            noise,
            out,
        } => observe(&input, &columns, &params, &period, &noise, &out),
        Command::Identify(args) => identify(&args),
        Command::Report(args) => report(&args),
        Command::Serve {
            bind,
            db,
            log_json,
            nats,
            worker,
            nats_auth,
            access,
        } => {
            init_logging(log_json, "info");
            let cfg = access.config(bind, Some(db))?;
            let cluster = nats
                .map(|urls| {
                    crate::service::cluster::ClusterConfig::new(
                        &urls,
                        worker.as_deref().unwrap_or("flexid"),
                    )
                    .map(|c| crate::service::cluster::ClusterConfig {
                        auth: nats_auth.into_auth(),
                        ..c
                    })
                })
                .transpose()?;
            runtime()?.block_on(async move {
                crate::service::ignore_file_size_signal();
                // Before "serving": a SIGTERM from then on is a clean shutdown.
                let mut shutdown = Box::pin(crate::service::shutdown_signal());
                let state = tokio::task::spawn_blocking(move || cfg.open_state()).await??;
                if let Some(c) = cluster {
                    // Joining may wait for the cluster (up to a minute): a signal meanwhile
                    // stops the process, which has taken nothing in yet.
                    tokio::select! {
                        joined = crate::service::cluster::start(state.clone(), c) => { joined?; }
                        _ = &mut shutdown => {
                            tracing::info!("stopped before joining the cluster");
                            return Ok(());
                        }
                    }
                }
                let listener = tokio::net::TcpListener::bind(bind)
                    .await
                    .map_err(|e| format!("cannot listen on {bind}: {e}"))?;
                tracing::info!(address = %listener.local_addr()?, token = state.token.is_some(), "serving");
                crate::service::serve(listener, state, shutdown).await?;
                Ok::<(), BoxError>(())
            })
        }
        Command::Demo {
            bind,
            db,
            duration,
            speed,
            log_json,
            access,
        } => {
            init_logging(log_json, "warn");
            let duration = match duration {
                Some(d) if d.is_finite() && d > 0.0 => Some(std::time::Duration::from_secs_f64(d)),
                Some(d) => return Err(format!("--duration {d}: must be > 0").into()),
                None => None,
            };
            let cfg = access.config(bind, Some(db))?;
            runtime()?.block_on(crate::service::demo::run(cfg, duration, speed))
        }
        Command::Scenarios { show } => scenarios(show.as_deref()),
    }
}
