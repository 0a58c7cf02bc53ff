//! One table over every identifier behind `ident::Identifier` (issue 12 item 7): each row
//! names the identifier's constructor, the scenario it is run on and the tolerance per
//! parameter; every row runs on the same simulated recordings (the scenario's plant drawn
//! from each of `SEEDS` by `builtin::draw`, simulated once and shared), starts 30 % off the
//! truth, and at the end must be within its tolerances with a sane status and figures.
//!
//! The tolerances are about twice the worst relative error measured over the seeds (the
//! figure is in each row's comment and in the assertion message). The rigid-body RLS
//! (`RigidRls`) estimates a mass and friction, not the modal parameters, and is not an
//! `Identifier`: it is not in the table. Print the measured table with
//! `cargo test --test numerics identifiers:: -- --nocapture`.

use crate::common;

use common::ident::{Recording, off_by_30_percent, recording, rel_errors};
use flexid::ident::ekf::{Ekf, EkfConfig};
use flexid::ident::modal::{ModalConfig, ModalIdentifier};
use flexid::ident::rls::{Rls, RlsConfig};
use flexid::ident::{Identifier, Status};
use flexid::model::PerParam;

/// The plants of the recordings (`builtin::draw` seeds).
const SEEDS: [u64; 4] = [1, 2, 3, 4];

/// The recordings every row of its scenario runs on: the built-in scenario and its length
/// [s] (each the scenario's own).
const RECORDINGS: [(&str, f64); 2] = [("parked_prbs", 10.0), ("sweep", 21.0)];

/// One identifier on one scenario.
struct Row {
    identifier: &'static str,
    make: fn(&Recording) -> Box<dyn Identifier>,
    scenario: &'static str,
    /// Largest relative error accepted at the end, per parameter.
    tolerance: PerParam<f64>,
    /// The worst relative error over `SEEDS` when the tolerance was set.
    measured: PerParam<f64>,
    /// The statuses an estimate on clean data may end in.
    statuses: &'static [Status],
}

fn ekf(r: &Recording) -> Box<dyn Identifier> {
    Box::new(Ekf::new(EkfConfig::new(off_by_30_percent(&r.truth()))))
}

fn rls(r: &Recording) -> Box<dyn Identifier> {
    Box::new(Rls::new(
        RlsConfig::new(off_by_30_percent(&r.truth())),
        r.period_s(),
    ))
}

fn modal(r: &Recording) -> Box<dyn Identifier> {
    // The whole recording in the window, refitted every half of it: the last fit is on
    // all of it.
    let d = r.scenario.duration_s;
    Box::new(ModalIdentifier::new(
        ModalConfig::default(),
        r.period_s(),
        d,
        d / 2.0,
        off_by_30_percent(&r.truth()),
    ))
}

const TRUSTED: &[Status] = &[Status::Converging, Status::Converged];

/// One row: `tolerance` and `measured` (the worst relative error over `SEEDS` when the
/// tolerance was set) as `[wn, xi, M1, mu]` in per cent.
fn row(
    identifier: &'static str,
    make: fn(&Recording) -> Box<dyn Identifier>,
    scenario: &'static str,
    tolerance_pct: [f64; 4],
    measured_pct: [f64; 4],
    statuses: &'static [Status],
) -> Row {
    Row {
        identifier,
        make,
        scenario,
        tolerance: PerParam::from(tolerance_pct).map(|t| t / 100.0),
        measured: PerParam::from(measured_pct).map(|t| t / 100.0),
        statuses,
    }
}

/// The table: tolerance and the worst measured (2026-12-17, seeds 1-4), `[wn, xi, M1, mu]`
/// in per cent. The sweep's excitation ends 0.5 s before the recording does: the EKF then
/// holds its estimate and says `insufficient_excitation`. The RLS is not run on the sweep:
/// with its 0.25 s forgetting a slow sweep excites one frequency at a time, and its held
/// estimate there was 38 % off in `mu` (worst of seeds 1-4), no tolerance worth asserting.
#[rustfmt::skip]
fn table() -> Vec<Row> {
    const HELD: &[Status] = &[Status::InsufficientExcitation];
    const FITTED: &[Status] = &[Status::Converged];
    vec![
        row("EKF", ekf, "parked_prbs", [0.5, 1.0, 0.15, 1.2], [0.230, 0.49, 0.063, 0.587], TRUSTED),
        row("RLS", rls, "parked_prbs", [1.5, 25.0, 0.5, 2.0], [0.872, 14.53, 0.239, 1.036], TRUSTED),
        row("modal", modal, "parked_prbs", [0.1, 10.0, 0.75, 0.4], [0.044, 5.41, 0.377, 0.208], FITTED),
        row("EKF", ekf, "sweep", [1.2, 3.5, 0.8, 12.0], [0.616, 1.83, 0.395, 6.805], HELD),
        row("modal", modal, "sweep", [0.1, 3.5, 0.6, 0.8], [0.048, 1.85, 0.336, 0.407], FITTED),
    ]
}

/// What one row did on one recording.
struct Run {
    seed: u64,
    err: PerParam<f64>,
    status: Status,
}

fn run(row: &Row, seed: u64) -> Run {
    let (_, duration_s) = RECORDINGS
        .iter()
        .find(|(name, _)| *name == row.scenario)
        .expect("the row's scenario is one of the recordings");
    let rec = recording(row.scenario, seed, *duration_s);
    let mut id = (row.make)(&rec);
    for r in &rec.records {
        id.update(&r.sample);
    }
    let e = id.estimate();
    let context = format!("{} on {} seed {seed}", row.identifier, row.scenario);
    // Sane: every sample used, the time of the last, finite figures and deviations.
    // Every sample used (the RLS counts from the second: its filters step between two).
    let n = rec.records.len() as u64;
    assert!(
        (n - 1..=n).contains(&e.samples),
        "{context}: {} samples used of {n}",
        e.samples
    );
    assert_eq!(e.t, rec.records.last().unwrap().sample.t, "{context}: t");
    let std = [e.std.wn_rad_s, e.std.xi, e.std.m1_kg, e.std.mu];
    assert!(
        std.iter().all(|s| s.is_finite() && *s > 0.0),
        "{context}: standard deviations {std:?}"
    );
    assert!(
        e.figures.nis.is_finite() && e.figures.excitation.is_finite(),
        "{context}: figures {:?}",
        e.figures
    );
    assert_eq!(e.figures.resets, 0, "{context}: resets on clean data");
    Run {
        seed,
        err: rel_errors(&e, &rec.truth()),
        status: e.status,
    }
}

#[test]
fn every_identifier_recovers_the_drawn_plants_within_its_tolerances() {
    let rows = table();
    let mut failures = Vec::new();
    for row in &rows {
        let runs: Vec<Run> = SEEDS.iter().map(|&s| run(row, s)).collect();
        let worst = PerParam::<f64> {
            wn: runs.iter().map(|r| r.err.wn.abs()).fold(0.0, f64::max),
            xi: runs.iter().map(|r| r.err.xi.abs()).fold(0.0, f64::max),
            m1: runs.iter().map(|r| r.err.m1.abs()).fold(0.0, f64::max),
            mu: runs.iter().map(|r| r.err.mu.abs()).fold(0.0, f64::max),
        };
        println!(
            "{:5} {:12} worst over seeds {SEEDS:?}: wn {:.3} %, xi {:.2} %, M1 {:.3} %, mu {:.3} %; statuses {:?}",
            row.identifier,
            row.scenario,
            100.0 * worst.wn,
            100.0 * worst.xi,
            100.0 * worst.m1,
            100.0 * worst.mu,
            runs.iter().map(|r| r.status.as_str()).collect::<Vec<_>>()
        );
        for r in &runs {
            let context = format!("{} on {} seed {}", row.identifier, row.scenario, r.seed);
            if !row.statuses.contains(&r.status) {
                failures.push(format!(
                    "{context}: status {} not in {:?}",
                    r.status.as_str(),
                    row.statuses
                ));
            }
            let limits = row
                .tolerance
                .named()
                .into_iter()
                .zip(row.measured.to_array());
            for ((name, err), (_, tol), measured) in r
                .err
                .named()
                .into_iter()
                .zip(limits)
                .map(|(e, (t, m))| (e, t, m))
            {
                if err.abs() > tol {
                    failures.push(format!(
                        "{context}: {name} off by {:+.3} %, tolerance {:.3} % (measured worst over the seeds when set: {:.3} %)",
                        100.0 * err,
                        100.0 * tol,
                        100.0 * measured
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
