//! The timing table: every stage that processes samples records its wall-clock time here.

use super::super::{Progress, ReportError, Timing};
use crate::sim::{Record, Scenario, Simulator};
use std::time::Instant;

/// Records the stage `stage` over `samples` samples (0 where that means nothing), begun
/// at `start`.
pub(super) fn record(
    timing: &mut Vec<Timing>,
    stage: impl Into<String>,
    samples: u64,
    start: Instant,
) {
    timing.push(Timing {
        stage: stage.into(),
        samples,
        seconds: start.elapsed().as_secs_f64(),
    });
}

/// Runs the scenario `s` to its end (its progress told every 10 000 samples) and records
/// the time it took.
pub(super) fn simulate(
    s: &Scenario,
    progress: &mut dyn Progress,
    timing: &mut Vec<Timing>,
) -> Result<Vec<Record>, ReportError> {
    let start = Instant::now();
    let mut sim = Simulator::new(s)?;
    let n = sim.len();
    let mut out = Vec::with_capacity(n as usize);
    while sim.position() < n {
        out.push(sim.step());
        if sim.position() % 10_000 == 0 {
            progress.advance(10_000);
        }
    }
    progress.advance(n % 10_000);
    record(
        timing,
        format!("simulate `{}` ({} s)", s.name, s.duration_s),
        n,
        start,
    );
    Ok(out)
}
