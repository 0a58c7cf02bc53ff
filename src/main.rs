//! The `flexid` command line.

use clap::{Parser, Subcommand};
use flexid::exchange::{SampleWriter, TruthWriter};
use flexid::sim::{Scenario, Simulator, builtin};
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
    /// List the built-in scenarios, or print one as a TOML scenario file.
    Scenarios {
        /// Print this scenario as TOML (a starting point for a scenario file).
        #[arg(long)]
        show: Option<String>,
    },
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
