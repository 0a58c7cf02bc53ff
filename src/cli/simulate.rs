//! `flexid simulate` and `flexid scenarios`.

use super::{BoxError, create};
use crate::exchange::{SampleWriter, TruthWriter};
use crate::sim::{Scenario, Simulator, builtin};
use std::io::Write;
use std::path::Path;

/// Lists the built-in scenarios, or prints one as TOML.
pub fn scenarios(show: Option<&str>) -> Result<(), BoxError> {
    match show {
        None => {
            let mut stdout = std::io::stdout().lock();
            // The working machine's scenarios too: they are what the identifiers are
            // tested against (a cut, reversals, a slow drive, dropouts, a second mode).
            for name in builtin::all_names() {
                let s = builtin::by_name(name).expect("listed names exist");
                writeln!(
                    stdout,
                    "{name:<12} {:>5.1} s  {}",
                    s.duration_s, s.description
                )?;
            }
        }
        Some(name) => {
            let s = Scenario::resolve(name)?;
            print!("{}", toml::to_string(&s)?);
        }
    }
    Ok(())
}

/// Runs a scenario and writes samples (and truth) as CSV.
pub fn simulate(
    name: &str,
    out: &Path,
    truth: Option<&Path>,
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
