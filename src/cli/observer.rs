//! `flexid discretise` and `flexid observe`.

use super::{
    BoxError, ColumnsArgs, NoiseArgs, ParamArgs, PeriodArgs, create, period_of, read_mapped,
};
use crate::observer::{ObserverSet, TcpObserver};
use serde_json::json;
use std::io::Write;
use std::path::Path;

fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

/// Prints the observer matrices (text or JSON).
pub fn discretise(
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

/// Runs the observer over a recording.
pub fn observe(
    input: &Path,
    columns: &ColumnsArgs,
    params: &ParamArgs,
    period: &PeriodArgs,
    noise: &NoiseArgs,
    out: &Path,
) -> Result<(), BoxError> {
    let p = params.params()?;
    let (samples, _) = read_mapped(input, columns.columns.as_ref())?;
    let period = period_of(&samples, period)?;
    let mut observer =
        TcpObserver::new(ObserverSet::design(p, period, &noise.gain())?, samples[0].u);
    let mut w = create(out)?;
    writeln!(w, "t,y_hat,dy_hat,ddy_hat,u_hat")?;
    for s in &samples {
        let e = observer.step(s);
        writeln!(w, "{},{},{},{},{}", e.t, e.y, e.dy, e.ddy_total, e.u)?;
    }
    w.flush()?;
    eprintln!(
        "flexid: {} samples at T = {period} s -> {}",
        samples.len(),
        out.display()
    );
    Ok(())
}
