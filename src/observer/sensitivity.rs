//! The sensitivity of the TCP estimate to parameter errors: the paper's figure 5
//! (`docs/model.md` §4).
//!
//! For each parameter `p` in `{wn, xi, M1, M2}` and error `e`, the observer runs over the
//! same samples with `p` scaled by `1 + e` (an error in `M2` scales `mu` with `M1` and `wn`
//! kept; an error in `M1` keeps `M2`, so `mu` scales by `1/(1+e)`), and
//! `ratio(p, e) = std(ŷ - y | correct) / std(ŷ - y | p scaled)` (1 at `e = 0`, smaller
//! is worse). Without a TCP reference `y`, the table gives instead how far the estimate
//! moves: `shift(p, e) = std(ŷ_scaled - ŷ_correct)` [m].

use super::set::{GainDesign, ObserverError, ObserverSet};
use super::tcp::TcpObserver;
use crate::model::ModalParams;
use crate::sample::Sample;

/// A parameter of figure 5.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parameter {
    /// Natural frequency.
    Wn,
    /// Damping ratio.
    Xi,
    /// Slide mass.
    M1,
    /// Headstock mass.
    M2,
}

impl Parameter {
    /// All four, in the paper's order.
    pub const ALL: [Parameter; 4] = [Parameter::Wn, Parameter::Xi, Parameter::M1, Parameter::M2];

    /// The name used in reports (`wn`, `xi`, `m1`, `m2`).
    pub fn name(self) -> &'static str {
        match self {
            Parameter::Wn => "wn",
            Parameter::Xi => "xi",
            Parameter::M1 => "m1",
            Parameter::M2 => "m2",
        }
    }

    /// `params` with this parameter scaled by `1 + e`, the others as `docs/model.md` §4
    /// says. `None` when the result is not physical (`xi >= 1`, a mass `<= 0`).
    pub fn scaled(self, p: &ModalParams, e: f64) -> Option<ModalParams> {
        let f = 1.0 + e;
        let (wn, xi, m1, mu) = (p.wn(), p.xi(), p.m1(), p.mu());
        match self {
            Parameter::Wn => ModalParams::new(wn * f, xi, m1, mu),
            Parameter::Xi => ModalParams::new(wn, xi * f, m1, mu),
            Parameter::M1 => ModalParams::new(wn, xi, m1 * f, mu / f),
            Parameter::M2 => ModalParams::new(wn, xi, m1, mu * f),
        }
        .ok()
    }
}

/// The errors of figure 5: ±5, 10, 20, 30 and 50 %.
pub const DEFAULT_ERRORS: [f64; 10] = [-0.5, -0.3, -0.2, -0.1, -0.05, 0.05, 0.1, 0.2, 0.3, 0.5];

/// One row of the table: a parameter and its figure at every error.
#[derive(Debug, Clone, PartialEq)]
pub struct SensitivityRow {
    /// The parameter.
    pub parameter: Parameter,
    /// `ratio(p, e)` per error (`None` without TCP reference or for a non-physical set).
    pub ratio: Vec<Option<f64>>,
    /// `std(ŷ_scaled - ŷ_correct)` per error [m].
    pub shift_m: Vec<Option<f64>>,
}

/// The whole table.
#[derive(Debug, Clone, PartialEq)]
pub struct SensitivityTable {
    /// The relative errors (columns).
    pub errors: Vec<f64>,
    /// `std(ŷ - y)` with the correct parameters [m] (`None` without TCP reference).
    pub baseline_error_m: Option<f64>,
    /// Samples used (after the warm-up).
    pub samples: usize,
    /// One row per parameter.
    pub rows: Vec<SensitivityRow>,
}

/// Runs the analysis over `samples` (uniformly sampled at `T`), skipping the first
/// `warm_up` samples in the statistics while the observers settle.
pub fn sensitivity(
    samples: &[Sample],
    params: ModalParams,
    period_s: f64,
    gain: &GainDesign,
    errors: &[f64],
    warm_up: usize,
) -> Result<SensitivityTable, ObserverError> {
    let run = |p: ModalParams| -> Result<Vec<f64>, ObserverError> {
        let set = ObserverSet::design(p, period_s, gain)?;
        let mut obs = TcpObserver::new(set, samples.first().map_or(0.0, |s| s.u));
        Ok(samples.iter().map(|s| obs.step(s).y).collect())
    };
    let used = samples.len().saturating_sub(warm_up);
    let has_reference = used > 1 && samples[warm_up..].iter().all(|s| s.y.is_some());
    let reference = run(params)?;
    let error_std = |estimate: &[f64]| -> Option<f64> {
        has_reference.then(|| {
            std_dev(
                samples[warm_up..]
                    .iter()
                    .zip(&estimate[warm_up..])
                    .map(|(s, y)| y - s.y.unwrap_or(0.0)),
            )
        })
    };
    let baseline = error_std(&reference);
    let mut rows = Vec::with_capacity(4);
    for parameter in Parameter::ALL {
        let mut ratio = Vec::with_capacity(errors.len());
        let mut shift_m = Vec::with_capacity(errors.len());
        for &e in errors {
            let estimate = match parameter.scaled(&params, e) {
                Some(p) => Some(run(p)?),
                None => None,
            };
            ratio.push(
                estimate
                    .as_ref()
                    .and_then(|est| Some(baseline? / error_std(est)?)),
            );
            shift_m.push(estimate.as_ref().filter(|_| used > 1).map(|est| {
                std_dev(
                    est[warm_up..]
                        .iter()
                        .zip(&reference[warm_up..])
                        .map(|(a, b)| a - b),
                )
            }));
        }
        rows.push(SensitivityRow {
            parameter,
            ratio,
            shift_m,
        });
    }
    Ok(SensitivityTable {
        errors: errors.to_vec(),
        baseline_error_m: baseline,
        samples: used,
        rows,
    })
}

impl SensitivityTable {
    /// The table as text, one row per parameter (ratios, or shifts in µm without a
    /// reference).
    pub fn to_text(&self) -> String {
        let mut out = String::from("param");
        for e in &self.errors {
            out += &format!(" {:>+7.0}%", e * 100.0);
        }
        out.push('\n');
        for row in &self.rows {
            out += &format!("{:<5}", row.parameter.name());
            let cells = if self.baseline_error_m.is_some() {
                &row.ratio
            } else {
                &row.shift_m
            };
            for c in cells {
                match c {
                    Some(v) if self.baseline_error_m.is_some() => out += &format!(" {v:>8.3}"),
                    Some(v) => out += &format!(" {:>8.3}", v * 1e6),
                    None => out += "        -",
                }
            }
            out.push('\n');
        }
        out
    }
}

fn std_dev(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let (n, sum) = values
        .clone()
        .fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
    let mean = sum / n as f64;
    (values.map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt()
}
