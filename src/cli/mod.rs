//! The command line (`flexid::cli`; the `flexid` binary's `main` is `cli::main`): argument
//! groups, file helpers, and one module per family of commands. Only here and in the
//! service is anything printed, written, or formatted as JSON.

mod command;
pub mod identify;
pub mod observer;
pub mod report;
pub mod simulate;

pub use command::main;

use crate::Sample;
use crate::exchange::{ColumnMap, SampleReader};
use crate::model::ModalParams;
use crate::observer::{GainDesign, SensorNoise};
use clap::Args;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Errors of the commands, shown to the user as they are.
pub type BoxError = Box<dyn std::error::Error>;

/// The modal parameters of the axis.
#[derive(Args)]
pub struct ParamArgs {
    /// Natural frequency fn = wn/2π [Hz].
    #[arg(long = "wn-hz", allow_negative_numbers = true)]
    pub fn_hz: f64,
    /// Damping ratio.
    #[arg(long, allow_negative_numbers = true)]
    pub xi: f64,
    /// Slide mass M1 [kg].
    #[arg(long, allow_negative_numbers = true)]
    pub m1: f64,
    /// Mass ratio M2/M1.
    #[arg(long, allow_negative_numbers = true)]
    pub mu: f64,
}

impl ParamArgs {
    pub fn params(&self) -> Result<ModalParams, crate::ParamError> {
        ModalParams::from_fn_hz(self.fn_hz, self.xi, self.m1, self.mu)
    }
}

/// The sensor figures behind the default Q and R.
#[derive(Args)]
pub struct NoiseArgs {
    /// Accelerometer noise, standard deviation per sample [m/s²].
    #[arg(long, default_value_t = SensorNoise::default().acc_noise_m_s2)]
    pub acc_noise: f64,
    /// Motor-force noise, standard deviation per sample [N].
    #[arg(long, default_value_t = SensorNoise::default().force_noise_n)]
    pub force_noise: f64,
    /// Linear-scale resolution [m].
    #[arg(long, default_value_t = SensorNoise::default().scale_resolution_m)]
    pub scale_resolution: f64,
    /// Unmodelled slide forces (friction, ripple), standard deviation [N].
    #[arg(long, default_value_t = SensorNoise::default().unmodelled_force_n)]
    pub unmodelled_force: f64,
}

impl NoiseArgs {
    pub fn gain(&self) -> GainDesign {
        GainDesign::Kalman(SensorNoise {
            acc_noise_m_s2: self.acc_noise,
            force_noise_n: self.force_noise,
            scale_resolution_m: self.scale_resolution,
            unmodelled_force_n: self.unmodelled_force,
            acc_bandwidth_hz: None,
        })
    }
}

/// Creates `path` for buffered writing, the error naming the file.
pub fn create(path: &Path) -> Result<BufWriter<File>, BoxError> {
    let f = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

/// Where a recording's fields are: `--columns`.
#[derive(Debug, Args)]
pub struct ColumnsArgs {
    /// Which column gives each field, `field=header[unit]*scale`, e.g.
    /// "t=t_s,u=qm_m,f=vir_V*35.15" or "u=X_mm[mm]" (units s, ms, us; m, mm, um; N, kN;
    /// m/s^2, mm/s^2); fields left out are read from their own names.
    #[arg(long)]
    pub columns: Option<ColumnMap>,
}

/// Reads a recording with its fields where `columns` says, the error naming the file;
/// prints the reader's notes (ignored columns, delimiter, units) on stderr.
pub fn read_mapped(
    path: &Path,
    columns: Option<&ColumnMap>,
) -> Result<(Vec<Sample>, bool), BoxError> {
    let file = File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut reader = SampleReader::with_columns(file, columns.cloned())
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let has_ddy = reader.has_ddy();
    let samples: Result<Vec<Sample>, _> = reader.by_ref().collect();
    for note in reader.notes() {
        eprintln!("flexid: {}: {note}", path.display());
    }
    let samples = samples.map_err(|e| format!("{}: {e}", path.display()))?;
    if samples.len() < 2 {
        return Err(format!("{}: need at least two samples", path.display()).into());
    }
    Ok((samples, has_ddy))
}

/// The sample period of a recording: `--period` and `--force-period`.
#[derive(Debug, Args)]
pub struct PeriodArgs {
    /// Sample period [s] (default: the median time step of the recording). One that the
    /// time stamps contradict (their median step differs by more than 1 %) is refused.
    #[arg(long)]
    pub period: Option<f64>,
    /// Use --period even where the time stamps contradict it.
    #[arg(long, requires = "period")]
    pub force_period: bool,
}

/// A usage error that the input reveals, as clap's own usage errors (exit status 2): a
/// method the recording cannot feed.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// A `--period` the recording's time stamps contradict (exit status 2).
#[derive(Debug, thiserror::Error)]
#[error(
    "--period {} s contradicts the recording: its median time step is {} s \
     (give --force-period to use {} s anyway)",
    short(*given),
    short(*median),
    short(*given)
)]
pub struct PeriodContradiction {
    /// The period given.
    pub given: f64,
    /// The median time step of the recording.
    pub median: f64,
}

/// The sample period: the one given, or the median time step of the recording. A given
/// period the median step differs from by more than 1 % is a [`PeriodContradiction`]
/// unless forced; warns about irregular steps.
pub fn period_of(samples: &[Sample], args: &PeriodArgs) -> Result<f64, BoxError> {
    let median = median_step(samples);
    let period = args.period.unwrap_or(median);
    if !(period.is_finite() && period > 0.0) {
        return Err(format!("sample period {period} s: must be finite and > 0").into());
    }
    if args.period.is_some() && !args.force_period && !((median / period - 1.0).abs() <= 0.01) {
        return Err(PeriodContradiction {
            given: period,
            median,
        }
        .into());
    }
    let irregular = samples
        .windows(2)
        .filter(|w| ((w[1].t - w[0].t) / period - 1.0).abs() > 0.01)
        .count();
    if irregular > 0 {
        eprintln!(
            "flexid: warning: {irregular} time steps differ from T = {period} s by more than 1 %"
        );
    }
    Ok(period)
}

/// A figure with six significant digits, in its shortest form (`1e-4`).
fn short(x: f64) -> String {
    let rounded: f64 = format!("{x:.5e}").parse().unwrap_or(x);
    format!("{rounded:e}")
}

fn median_step(samples: &[Sample]) -> f64 {
    let mut dt: Vec<f64> = samples
        .windows(2)
        .take(10_001)
        .map(|w| w[1].t - w[0].t)
        .collect();
    dt.sort_by(f64::total_cmp);
    dt[dt.len() / 2]
}

/// Who may use the service and how much: `flexid serve` and `flexid demo`.
/// How a worker authenticates to the NATS servers (`flexid serve --nats …`; without
/// `--nats` these are not used, so that the environment may hold them for every process).
/// No `Debug`: it holds secrets.
#[derive(clap::Args, Clone)]
pub struct NatsAuthArgs {
    /// The token the NATS servers ask of clients (`authorization { token: … }`); better in
    /// the environment than on a command line others can read.
    #[arg(long, env = "FLEXID_NATS_TOKEN", hide_env_values = true)]
    pub nats_token: Option<String>,
    /// A NATS user (with --nats-password).
    #[arg(long, env = "FLEXID_NATS_USER", requires = "nats_password")]
    pub nats_user: Option<String>,
    /// The NATS user's password.
    #[arg(
        long,
        env = "FLEXID_NATS_PASSWORD",
        hide_env_values = true,
        requires = "nats_user"
    )]
    pub nats_password: Option<String>,
    /// A PEM file of the certificate authorities the NATS servers' certificates are
    /// checked against (TLS then required; a tls:// URL alone checks the system's roots).
    #[arg(long, value_name = "FILE", env = "FLEXID_NATS_CA")]
    pub nats_ca: Option<PathBuf>,
    /// This worker's PEM certificate, for servers that verify their clients (with
    /// --nats-key).
    #[arg(long, value_name = "FILE", requires = "nats_key")]
    pub nats_cert: Option<PathBuf>,
    /// The key of --nats-cert.
    #[arg(long, value_name = "FILE", requires = "nats_cert")]
    pub nats_key: Option<PathBuf>,
}

impl NatsAuthArgs {
    /// The cluster's view of these flags.
    pub fn into_auth(self) -> crate::service::cluster::NatsAuth {
        crate::service::cluster::NatsAuth {
            token: self.nats_token,
            user_password: self.nats_user.zip(self.nats_password),
            ca_file: self.nats_ca,
            client_cert: self.nats_cert.zip(self.nats_key),
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct AccessArgs {
    /// Bearer token every route but /healthz then needs (`Authorization: Bearer T`).
    #[arg(long, env = "FLEXID_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Largest request body [bytes].
    #[arg(long, default_value_t = crate::service::Limits::default().max_body_bytes)]
    pub max_body_bytes: u64,
    /// Most records in one request.
    #[arg(long, default_value_t = crate::service::Limits::default().max_records)]
    pub max_records: usize,
    /// Most axes.
    #[arg(long, default_value_t = crate::service::Limits::default().max_axes)]
    pub max_axes: usize,
    /// Longest a streamed request or WebSocket may last [s].
    #[arg(long, default_value_t = crate::service::Limits::default().max_stream_s)]
    pub max_stream_s: f64,
    /// Longest a request body may stall [s].
    #[arg(long, default_value_t = crate::service::Limits::default().idle_timeout_s)]
    pub idle_timeout: f64,
    /// Ingestion requests per axis at once, applying or waiting (429 beyond).
    #[arg(long, default_value_t = crate::service::Limits::default().queue_depth)]
    pub queue_depth: usize,
    /// Samples between two snapshots of an axis (each an acknowledged, durable commit).
    #[arg(long, default_value_t = crate::service::Limits::default().snapshot_every)]
    pub snapshot_every: u64,
    /// Longest a whole (not streamed) body may take to arrive [s].
    #[arg(long, default_value_t = crate::service::Limits::default().max_body_s)]
    pub max_body_s: f64,
    /// Most connections at once (default: the descriptor limit, raised at start, less 64).
    #[arg(long)]
    pub max_connections: Option<usize>,
    /// Longest a connection may wait for a whole request head [s] (a half-sent head, or
    /// idle between two requests).
    #[arg(long, default_value_t = crate::service::Limits::default().header_timeout_s)]
    pub header_timeout: f64,
    /// Longest the connections may take to finish at shutdown before they are closed and
    /// the final snapshots taken [s].
    #[arg(long, default_value_t = crate::service::Limits::default().shutdown_grace_s)]
    pub shutdown_grace: f64,
    /// Snapshots kept per axis (the newest).
    #[arg(long, default_value_t = crate::service::Limits::default().retention.snapshots)]
    pub keep_snapshots: u64,
    /// Besides, one snapshot per hour (of the axis's time) kept for this many days.
    #[arg(long, default_value_t = crate::service::Limits::default().retention.hourly_days)]
    pub keep_hourly_days: f64,
    /// Observer swaps kept per axis (the newest).
    #[arg(long, default_value_t = crate::service::Limits::default().retention.swaps)]
    pub keep_swaps: u64,
    /// Drift alarms kept per axis (the newest).
    #[arg(long, default_value_t = crate::service::Limits::default().retention.alarms)]
    pub keep_alarms: u64,
    /// How the store commits: `full` (on disk before the answer, survives a power loss) or
    /// `normal` (survives a crash of the process, not a power loss; cheaper).
    #[arg(long, default_value = "full", value_parser = ["full", "normal"])]
    pub synchronous: String,
}

impl AccessArgs {
    /// The service settings, checked (a non-loopback bind without a token is refused).
    pub fn config(
        &self,
        bind: std::net::SocketAddr,
        db: Option<std::path::PathBuf>,
    ) -> Result<crate::service::ServeConfig, BoxError> {
        let cfg = crate::service::ServeConfig {
            bind,
            db,
            token: self.token.clone(),
            limits: crate::service::Limits {
                max_body_bytes: self.max_body_bytes,
                max_records: self.max_records,
                max_axes: self.max_axes,
                max_stream_s: self.max_stream_s,
                idle_timeout_s: self.idle_timeout,
                queue_depth: self.queue_depth,
                snapshot_every: self.snapshot_every,
                max_body_s: self.max_body_s,
                max_connections: self.max_connections,
                header_timeout_s: self.header_timeout,
                shutdown_grace_s: self.shutdown_grace,
                retention: crate::service::store::Retention {
                    snapshots: self.keep_snapshots,
                    hourly_days: self.keep_hourly_days,
                    swaps: self.keep_swaps,
                    alarms: self.keep_alarms,
                },
                durable: self.synchronous == "full",
            },
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// An initial guess given on the command line: all four flags or none.
#[derive(Debug, Args)]
pub struct InitArgs {
    /// Initial natural frequency [Hz].
    #[arg(long = "init-wn-hz")]
    pub init_fn_hz: Option<f64>,
    /// Initial damping ratio.
    #[arg(long)]
    pub init_xi: Option<f64>,
    /// Initial slide mass [kg].
    #[arg(long)]
    pub init_m1: Option<f64>,
    /// Initial mass ratio M2/M1.
    #[arg(long)]
    pub init_mu: Option<f64>,
}

impl InitArgs {
    /// The guess when all four are given, `None` when none is; an error otherwise.
    pub fn params(&self) -> Result<Option<ModalParams>, BoxError> {
        match (self.init_fn_hz, self.init_xi, self.init_m1, self.init_mu) {
            (Some(f), Some(x), Some(m), Some(u)) => Ok(Some(ModalParams::from_fn_hz(f, x, m, u)?)),
            (None, None, None, None) => Ok(None),
            _ => Err(
                "give all four of --init-wn-hz, --init-xi, --init-m1, --init-mu, or none".into(),
            ),
        }
    }
}
