//! `flexid report`: runs the report (the library computes it), shows progress on stderr
//! and writes `REPORT.md` and the SVG figures.

use super::{BoxError, period_of, read_mapped};
use crate::report::{Progress, Report, ReportOptions, compute};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `flexid report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Folder for REPORT.md and the figures (created if missing).
    #[arg(long, default_value = "report")]
    out: PathBuf,
    /// Analyse these recordings (`t,u,f,ddy[,y]` CSV) instead of the built-in scenarios;
    /// may be given several times.
    #[arg(long)]
    input: Vec<PathBuf>,
    /// Shortened long scenarios (`traverse` 10 s, `sweep` 8.5 s), for a quick look.
    #[arg(long)]
    quick: bool,
    /// Noise seed of the simulated scenarios.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The recordings' sample period (default: each one's median time step).
    #[command(flatten)]
    period: super::PeriodArgs,
    /// Where the recordings' fields are (as for `identify`).
    #[command(flatten)]
    columns: super::ColumnsArgs,
    /// Parameters for the recordings' observer and identifiers (default: a modal fit of
    /// each recording).
    #[command(flatten)]
    init: super::InitArgs,
}

/// Progress bars on a terminal, one line per stage otherwise.
struct Bars {
    bar: Option<ProgressBar>,
    terminal: bool,
    name: String,
    started: Instant,
}

impl Bars {
    fn new() -> Self {
        Self {
            bar: None,
            terminal: std::io::stderr().is_terminal(),
            name: String::new(),
            started: Instant::now(),
        }
    }
}

impl Progress for Bars {
    fn stage(&mut self, name: &str, samples: u64) {
        self.name = name.to_string();
        self.started = Instant::now();
        if self.terminal {
            let bar = ProgressBar::new(samples.max(1));
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix:<44} [{bar:30}] {percent:>3} % {elapsed_precise}",
                )
                .expect("a valid template")
                .progress_chars("=> "),
            );
            bar.set_prefix(name.to_string());
            self.bar = Some(bar);
        } else {
            eprintln!("flexid report: {name} ...");
        }
    }

    fn advance(&mut self, samples: u64) {
        if let Some(b) = &self.bar {
            b.inc(samples);
        }
    }

    fn done(&mut self) {
        let secs = self.started.elapsed().as_secs_f64();
        match self.bar.take() {
            Some(b) => {
                b.finish_and_clear();
                eprintln!("flexid report: {} done in {secs:.2} s", self.name);
            }
            None => eprintln!("flexid report: {} done in {secs:.2} s", self.name),
        }
    }
}

/// The machine, in words: CPU model, cores, OS, and how the binary was built.
fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let build = if cfg!(debug_assertions) {
        "a debug-assertions build (dev or test profile)"
    } else {
        "a release build"
    };
    format!(
        "{cpu}, {cores} cores available, {} ({build} of flexid {})",
        std::env::consts::OS,
        env!("CARGO_PKG_VERSION")
    )
}

/// Runs `flexid report`.
pub fn report(args: &ReportArgs) -> Result<(), BoxError> {
    let started = Instant::now();
    let options = ReportOptions {
        quick: args.quick,
        seed: args.seed,
        machine: machine(),
    };
    let initial = args.init.params()?;
    let mut progress = Bars::new();
    let mut sections = vec![];
    if args.input.is_empty() {
        sections.push(compute::simulated(&options, &mut progress)?);
    } else {
        for path in &args.input {
            let (samples, _) = read_mapped(path, args.columns.columns.as_ref())?;
            let period = period_of(&samples, &args.period)?;
            let name = path.file_name().map_or_else(
                || path.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            sections.push(
                compute::recording(&name, &samples, period, initial, &mut progress)
                    .map_err(|e| format!("{}: {e}", path.display()))?,
            );
        }
    }
    let report = Report { options, sections };
    let files = report.files()?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    for (name, content) in &files {
        let path = args.out.join(name);
        std::fs::write(&path, content)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    println!(
        "wrote {} ({} figures) in {:.1} s",
        args.out.join("REPORT.md").display(),
        files.len() - 1,
        started.elapsed().as_secs_f64()
    );
    for s in &report.sections {
        let c = &s.claims;
        if let Some(d) = &c.deflection {
            println!(
                "  deflection error {:.1} % less than the scale (paper 70 %): {}",
                d.less_pct(),
                if d.meets() { "meets" } else { "does not meet" }
            );
        }
        if let Some(d) = &c.damping {
            println!(
                "  velocity-loop damping {:+.1} % (paper +40 %): {}",
                d.rise_pct(),
                if d.meets() { "meets" } else { "does not meet" }
            );
        }
        if let Some(k) = &c.stiffness {
            println!(
                "  stiffness {:.2}x (paper about 3x): {}",
                k.estimated,
                if k.meets() { "meets" } else { "does not meet" }
            );
        }
        for k in &s.skipped {
            println!("  skipped {}: {}", k.figure, k.reason);
        }
    }
    Ok(())
}
