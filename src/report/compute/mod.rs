//! The report's numbers and figures, computed by calling the library: the simulated
//! scenarios ([`simulated`]) or a recording ([`recording`]). No IO.
//!
//! One file per experiment: [`step_impact`] (figure 4 and the deflection claim, in
//! `figure4`), figure 5 (`figure5`, the one stage every source with the TCP reference
//! runs), [`table_1`] (the stiffness and damping claims, figures 7/8), [`traverse`]
//! (tracking, in `tracking`), [`sweep`] (`modal`), [`recording`], and the timing table
//! every stage writes into (`timing`).

use super::Progress;
use super::{Accuracy, Kind, ReportError, ReportOptions, Section, Series, Source, decimate};
use crate::model::ModalParams;
use crate::sim::{Record, Scenario, builtin};

mod figure4;
mod figure5;
mod modal;
mod recording;
mod table1;
mod timing;
mod tracking;

pub use figure4::{STEP_IMPACT_SETTLE_S, deflection_ratio, step_impact};
pub use modal::sweep;
pub use recording::recording;
pub use table1::{KA_OVER_TOTAL_MASS, VELOCITY_LOOP_IMPACT, table_1};
pub use tracking::traverse;

/// Points kept per plotted series.
const MAX_POINTS: usize = 1500;

// Palette indices (see `plot`): the same quantity keeps its colour everywhere.
const TRUTH: usize = 0;
const SCALE: usize = 1;
const EQ3: usize = 2;
const EQ1: usize = 3;
const RAW: usize = 4;
const FIT: usize = 5;
const EKF: usize = EQ3;
const RLS: usize = EQ1;

/// The built-in scenarios: figure 4, 5 (`step_impact`), table 1 and figures 7/8, tracking
/// (`traverse`) and modal analysis (`sweep`).
pub fn simulated(
    opts: &ReportOptions,
    progress: &mut dyn Progress,
) -> Result<Section, ReportError> {
    let mut section = Section::new("Simulated axis (built-in scenarios)", Source::Simulated);
    section.merge(step_impact(opts, progress)?);
    section.merge(table_1(opts, progress)?);
    section.merge(traverse(opts, progress)?);
    section.merge(sweep(opts, progress)?);
    Ok(section)
}

fn scenario(name: &str, opts: &ReportOptions) -> Scenario {
    let mut s = builtin::by_name(name).expect("built-in scenario");
    s.seed = opts.seed;
    s
}

fn params_of(r: &Record) -> Result<ModalParams, ReportError> {
    let t = r.truth;
    ModalParams::new(t.wn_rad_s, t.xi, t.m1_kg, t.mu)
        .map_err(|e| ReportError::Data(format!("simulated truth: {e}")))
}
fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

fn line(label: &str, color: usize, points: Vec<(f64, f64)>) -> Series {
    Series::new(label, color, Kind::Line, decimate(&points, MAX_POINTS))
}

fn accuracy(
    group: &str,
    what: impl Into<String>,
    value: f64,
    unit: &str,
    decimals: usize,
) -> Accuracy {
    Accuracy {
        group: group.into(),
        what: what.into(),
        value,
        unit: unit.into(),
        decimals,
    }
}

fn describe(p: &ModalParams) -> String {
    format!(
        "fn {:.2} Hz, xi {:.4}, M1 {:.2} kg, mu {:.4}",
        p.fn_hz(),
        p.xi(),
        p.m1(),
        p.mu()
    )
}
