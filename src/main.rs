//! The `flexid` command line.

use clap::{Args, Parser, Subcommand};
use flexid::exchange::{SampleReader, SampleWriter, TruthWriter};
use flexid::model::ModalParams;
use flexid::observer::{GainDesign, ObserverSet, SensorNoise, TcpObserver};
use flexid::sim::{Scenario, Simulator, builtin};
use serde_json::json;
use std::fs::File;
use std::io::{BufWriter, Write};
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
        params: ParamArgs,
        /// Sample period [s] (default: the median time step of the recording).
        #[arg(long)]
        period: Option<f64>,
        #[command(flatten)]
        noise: NoiseArgs,
        /// The estimates.
        #[arg(long)]
        out: PathBuf,
    },
    /// List the built-in scenarios, or print one as a TOML scenario file.
    Scenarios {
        /// Print this scenario as TOML (a starting point for a scenario file).
        #[arg(long)]
        show: Option<String>,
    },
}

/// The modal parameters of the axis.
#[derive(Args)]
struct ParamArgs {
    /// Natural frequency fn = wn/2π [Hz].
    #[arg(long = "wn-hz", allow_negative_numbers = true)]
    fn_hz: f64,
    /// Damping ratio.
    #[arg(long, allow_negative_numbers = true)]
    xi: f64,
    /// Slide mass M1 [kg].
    #[arg(long, allow_negative_numbers = true)]
    m1: f64,
    /// Mass ratio M2/M1.
    #[arg(long, allow_negative_numbers = true)]
    mu: f64,
}

impl ParamArgs {
    fn params(&self) -> Result<ModalParams, flexid::ParamError> {
        ModalParams::from_fn_hz(self.fn_hz, self.xi, self.m1, self.mu)
    }
}

/// The sensor figures behind the default Q and R.
#[derive(Args)]
struct NoiseArgs {
    /// Accelerometer noise, standard deviation per sample [m/s²].
    #[arg(long, default_value_t = SensorNoise::default().acc_noise_m_s2)]
    acc_noise: f64,
    /// Motor-force noise, standard deviation per sample [N].
    #[arg(long, default_value_t = SensorNoise::default().force_noise_n)]
    force_noise: f64,
    /// Linear-scale resolution [m].
    #[arg(long, default_value_t = SensorNoise::default().scale_resolution_m)]
    scale_resolution: f64,
    /// Unmodelled slide forces (friction, ripple), standard deviation [N].
    #[arg(long, default_value_t = SensorNoise::default().unmodelled_force_n)]
    unmodelled_force: f64,
}

impl NoiseArgs {
    fn gain(&self) -> GainDesign {
        GainDesign::Kalman(SensorNoise {
            acc_noise_m_s2: self.acc_noise,
            force_noise_n: self.force_noise,
            scale_resolution_m: self.scale_resolution,
            unmodelled_force_n: self.unmodelled_force,
        })
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("flexid: {e}");
            ExitCode::FAILURE
        }
    }
}

type BoxError = Box<dyn std::error::Error>;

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
            params,
            period,
            noise,
            out,
        } => observe(&input, &params, period, &noise, &out),
        Command::Scenarios { show: None } => {
            let mut stdout = std::io::stdout().lock();
            for name in builtin::NAMES {
                let s = builtin::by_name(name).expect("listed names exist");
                writeln!(
                    stdout,
                    "{name:<12} {:>5.1} s  {}",
                    s.duration_s, s.description
                )?;
            }
            Ok(())
        }
        Command::Scenarios { show: Some(name) } => {
            let s = Scenario::resolve(&name)?;
            print!("{}", toml::to_string(&s)?);
            Ok(())
        }
    }
}

fn create(path: &std::path::Path) -> Result<BufWriter<File>, BoxError> {
    let f = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

fn simulate(
    name: &str,
    out: &std::path::Path,
    truth: Option<&std::path::Path>,
    duration: Option<f64>,
    seed: Option<u64>,
) -> Result<(), BoxError> {
    let mut scenario = Scenario::resolve(name)?;
    if let Some(d) = duration {
        scenario.duration_s = d;
    }
    if let Some(s) = seed {
        scenario.seed = s;
    }
    let sim = Simulator::new(&scenario)?;
    let n = sim.len();
    let mut samples = SampleWriter::new(create(out)?)?;
    let mut truths = match truth {
        Some(p) => Some(TruthWriter::new(create(p)?)?),
        None => None,
    };
    for r in sim {
        samples.write(&r.sample)?;
        if let Some(t) = &mut truths {
            t.write(&r.truth)?;
        }
    }
    samples.finish()?;
    if let Some(t) = truths {
        t.finish()?;
    }
    eprintln!(
        "flexid: {} ({} s, seed {}): {n} samples -> {}{}",
        scenario.name,
        scenario.duration_s,
        scenario.seed,
        out.display(),
        truth.map_or(String::new(), |p| format!(", truth -> {}", p.display()))
    );
    Ok(())
}

fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

fn discretise(
    params: &ParamArgs,
    period: f64,
    noise: &NoiseArgs,
    json: bool,
) -> Result<(), BoxError> {
    let p = params.params()?;
    let set = ObserverSet::design(p, period, &noise.gain())?;
    if json {
        let poles: Vec<_> = set
            .poles
            .iter()
            .map(|z| json!({"re": z.re, "im": z.im, "abs": z.norm()}))
            .collect();
        let doc = json!({
            "parameters": {"wn_rad_s": p.wn(), "fn_hz": p.fn_hz(), "xi": p.xi(), "m1_kg": p.m1(), "mu": p.mu()},
            "sample_period_s": period,
            "G": rows(&set.G), "H": rows(&set.H), "C": rows(&set.C),
            "K_I": rows(&set.K), "Kf": rows(&set.Kf), "Q": rows(&set.Q), "R": rows(&set.R),
            "poles": poles,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!("{p}, T = {period} s");
        for (name, m) in [
            ("G", rows(&set.G)),
            ("H", rows(&set.H)),
            ("C", rows(&set.C)),
            ("K_I", rows(&set.K)),
            ("Q", rows(&set.Q)),
            ("R", rows(&set.R)),
        ] {
            println!("{name} =");
            for r in m {
                println!(
                    "  {}",
                    r.iter()
                        .map(|v| format!("{v:>14.6e}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
            }
        }
        println!("observer poles (z-plane):");
        for z in &set.poles {
            println!("  {:+.9} {:+.9}i  |z| = {:.9}", z.re, z.im, z.norm());
        }
    }
    Ok(())
}

fn observe(
    input: &std::path::Path,
    params: &ParamArgs,
    period: Option<f64>,
    noise: &NoiseArgs,
    out: &std::path::Path,
) -> Result<(), BoxError> {
    let p = params.params()?;
    let file = File::open(input).map_err(|e| format!("cannot open {}: {e}", input.display()))?;
    let samples = SampleReader::new(std::io::BufReader::new(file))?.read_all()?;
    if samples.len() < 2 {
        return Err(format!("{}: need at least two samples", input.display()).into());
    }
    let period = match period {
        Some(t) => t,
        None => median_step(&samples),
    };
    let irregular = samples
        .windows(2)
        .filter(|w| ((w[1].t - w[0].t) / period - 1.0).abs() > 0.01)
        .count();
    if irregular > 0 {
        eprintln!(
            "flexid: warning: {irregular} time steps differ from T = {period} s by more than 1 %"
        );
    }
    let mut observer =
        TcpObserver::new(ObserverSet::design(p, period, &noise.gain())?, samples[0].u);
    let mut w = create(out)?;
    writeln!(w, "t,y_hat,dy_hat,ddy_hat,u_hat")?;
    for s in &samples {
        let e = observer.step(s);
        writeln!(w, "{},{},{},{},{}", e.t, e.y, e.dy, e.ddy, e.u)?;
    }
    w.flush()?;
    eprintln!(
        "flexid: {} samples at T = {period} s -> {}",
        samples.len(),
        out.display()
    );
    Ok(())
}

fn median_step(samples: &[flexid::Sample]) -> f64 {
    let mut dt: Vec<f64> = samples
        .windows(2)
        .take(10_001)
        .map(|w| w[1].t - w[0].t)
        .collect();
    dt.sort_by(f64::total_cmp);
    dt[dt.len() / 2]
}
