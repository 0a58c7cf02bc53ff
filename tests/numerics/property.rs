//! Numerical safety of the identifiers and the pipeline over long seeded runs: random
//! simulated scenarios, no excitation, stuck sensors, a sign-flipped accelerometer and
//! extreme-but-finite inputs.
//!
//! Properties, checked at every sample (covariances every `COV_EVERY` samples):
//! - the covariances of the EKF (8x8) and of both RLS regressions (5x5, 3x3) are
//!   symmetric, `|P_ij - P_ji| <= SYM_TOL * sqrt(P_ii P_jj)`, and positive definite: every
//!   diagonal element is finite and positive, and the Cholesky factorisation of the
//!   correlation matrix `D^-1/2 P D^-1/2` (`D = diag P`) has every pivot above
//!   `PIVOT_TOL` (a correlation matrix's pivots lie in (0, 1]; scaling first keeps the
//!   test independent of the states' units, 1e-18 m² next to 1 rad²);
//! - every figure of an estimate is finite (parameters, standard deviations, NIS,
//!   excitation);
//! - after the fault, good data bring the estimates back near the truth (tolerances at
//!   each test).

use flexid::Sample;
use flexid::ident::ekf::{Ekf, EkfConfig};
use flexid::ident::rls::{Rls, RlsConfig};
use flexid::ident::{Estimate, Identifier, Status};
use flexid::model::ModalParams;
use flexid::pipeline::{AxisConfig, AxisPipeline, HealthIssue};
use flexid::sim::{Record, Scenario, Simulator, builtin};
use nalgebra::SMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const PERIOD: f64 = 1e-4;
/// Relative asymmetry allowed.
const SYM_TOL: f64 = 1e-12;
/// Smallest Cholesky pivot of the correlation matrix.
const PIVOT_TOL: f64 = 1e-15;
/// Samples between two covariance checks.
const COV_EVERY: usize = 20;

/// Checks that `p` is symmetric positive definite; returns the smallest pivot.
fn check_spd<const N: usize>(p: &SMatrix<f64, N, N>) -> Result<f64, String> {
    for i in 0..N {
        let d = p[(i, i)];
        if !(d.is_finite() && d > 0.0) {
            return Err(format!("diagonal {i} is {d:e}"));
        }
    }
    let mut c = SMatrix::<f64, N, N>::zeros();
    for i in 0..N {
        for j in 0..N {
            let scale = (p[(i, i)] * p[(j, j)]).sqrt();
            if !p[(i, j)].is_finite() {
                return Err(format!("P[{i},{j}] is {}", p[(i, j)]));
            }
            let asym = (p[(i, j)] - p[(j, i)]).abs();
            if asym > SYM_TOL * scale {
                return Err(format!("asymmetric at [{i},{j}]: {asym:e} of {scale:e}"));
            }
            c[(i, j)] = p[(i, j)] / scale;
        }
    }
    // Cholesky of the correlation matrix.
    let mut l = SMatrix::<f64, N, N>::zeros();
    let mut min_pivot = f64::INFINITY;
    for j in 0..N {
        let d = c[(j, j)] - (0..j).map(|k| l[(j, k)] * l[(j, k)]).sum::<f64>();
        if !(d > PIVOT_TOL) {
            return Err(format!(
                "not positive definite: Cholesky pivot {j} is {d:e}"
            ));
        }
        min_pivot = min_pivot.min(d);
        l[(j, j)] = d.sqrt();
        for i in j + 1..N {
            let s = c[(i, j)] - (0..j).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>();
            l[(i, j)] = s / l[(j, j)];
        }
    }
    Ok(min_pivot)
}

/// Every figure of an estimate is finite (and the standard deviations not negative).
fn check_estimate(e: &Estimate) -> Result<(), String> {
    let p = e.params;
    let values = [
        ("t", e.t),
        ("wn", p.wn()),
        ("xi", p.xi()),
        ("m1", p.m1()),
        ("mu", p.mu()),
        ("std.wn", e.std.wn_rad_s),
        ("std.xi", e.std.xi),
        ("std.m1", e.std.m1_kg),
        ("std.mu", e.std.mu),
        ("nis", e.figures.nis),
        ("excitation", e.figures.excitation),
    ];
    for (name, v) in values {
        if !v.is_finite() {
            return Err(format!("{name} is {v}"));
        }
        if name.starts_with("std") && v < 0.0 {
            return Err(format!("{name} is {v}"));
        }
    }
    Ok(())
}

/// Relative errors `[wn, xi, M1, mu]` against a record's truth.
fn rel_errors(e: &Estimate, r: &Record) -> [f64; 4] {
    let t = r.truth;
    [
        e.params.wn() / t.wn_rad_s - 1.0,
        e.params.xi() / t.xi - 1.0,
        e.params.m1() / t.m1_kg - 1.0,
        e.params.mu() / t.mu - 1.0,
    ]
}

fn fmt_err(e: [f64; 4]) -> String {
    format!(
        "wn {:+.2} %, xi {:+.1} %, M1 {:+.2} %, mu {:+.2} %",
        100.0 * e[0],
        100.0 * e[1],
        100.0 * e[2],
        100.0 * e[3]
    )
}

/// An EKF and an RLS fed the same samples, checked as they go.
struct Pair {
    ekf: Ekf,
    rls: Rls,
    fed: usize,
    min_pivot: [f64; 3],
    ekf_resets_seen: u64,
    diverged_seen: bool,
}

impl Pair {
    fn new(initial: ModalParams) -> Self {
        Self {
            ekf: Ekf::new(EkfConfig::new(initial)),
            rls: Rls::new(RlsConfig::new(initial), PERIOD),
            fed: 0,
            min_pivot: [f64::INFINITY; 3],
            ekf_resets_seen: 0,
            diverged_seen: false,
        }
    }

    fn feed(&mut self, s: &Sample, what: &str) {
        self.ekf.update(s);
        self.rls.update(s);
        self.fed += 1;
        let at =
            |k: &str, m: String| format!("{what}: sample {} (t = {}): {k}: {m}", self.fed, s.t);
        let e = self.ekf.estimate();
        check_estimate(&e).unwrap_or_else(|m| panic!("{}", at("EKF estimate", m)));
        check_estimate(&self.rls.estimate())
            .unwrap_or_else(|m| panic!("{}", at("RLS estimate", m)));
        self.ekf_resets_seen = e.figures.resets;
        self.diverged_seen |= e.status == Status::Diverged;
        if self.fed.is_multiple_of(COV_EVERY) {
            let (pf, pm) = self.rls.covariances();
            let pivots = [
                check_spd(&self.ekf.covariance()),
                check_spd(&pf),
                check_spd(&pm),
            ];
            for (i, (p, name)) in pivots
                .into_iter()
                .zip(["EKF P", "RLS force P", "RLS mode P"])
                .enumerate()
            {
                let p = p.unwrap_or_else(|m| panic!("{}", at(name, m)));
                self.min_pivot[i] = self.min_pivot[i].min(p);
            }
        }
    }
}

fn run(s: &Scenario) -> Vec<Record> {
    Simulator::new(s).unwrap().collect()
}

fn scenario(name: &str, duration_s: f64, seed: u64) -> Scenario {
    Scenario {
        duration_s,
        seed,
        ..builtin::by_name(name).unwrap()
    }
}

/// The truth of a record, each parameter scaled by `f`.
fn guess(r: &Record, f: [f64; 4]) -> ModalParams {
    let t = r.truth;
    ModalParams::new(t.wn_rad_s * f[0], t.xi * f[1], t.m1_kg * f[2], t.mu * f[3]).unwrap()
}

#[test]
fn identifiers_stay_finite_and_spd_and_within_their_sigma_or_say_so_over_random_runs() {
    let mut rng = ChaCha8Rng::seed_from_u64(20240611);
    let names = [
        "parked_prbs",
        "sweep",
        "traverse",
        "load_change",
        "cutting",
        "step_impact",
    ];
    let (mut trusted, mut covered) = (0usize, 0usize);
    for run_no in 0..24 {
        let name = names[rng.random_range(0..names.len())];
        let mut s = scenario(name, 3.0, rng.random());
        if name == "sweep" {
            // The sweep starts at 0.5 s and would reach 7 Hz only: make it 2.5 s long.
            if let Some(flexid::sim::scenario::Excitation::Sweep { duration_s, .. }) =
                s.excitation.first_mut()
            {
                *duration_s = 2.5;
            }
        }
        s.plant.fn_hz = rng.random_range(25.0..70.0);
        s.plant.xi = rng.random_range(0.02..0.15);
        s.plant.m1_kg = rng.random_range(30.0..120.0);
        s.plant.mu = rng.random_range(0.3..1.5);
        let records = run(&s);
        let f: [f64; 4] = std::array::from_fn(|_| rng.random_range(0.7..1.4));
        let mut pair = Pair::new(guess(&records[0], f));
        let what = format!("run {run_no} ({name}, fn {:.1} Hz)", s.plant.fn_hz);
        for r in &records {
            pair.feed(&r.sample, &what);
        }
        let last = records.last().unwrap();
        let (ekf, rls) = (pair.ekf.estimate(), pair.rls.estimate());
        println!(
            "{what}: EKF {} z {:.1?} ({:?}, {} resets), RLS {} z {:.1?} ({:?}); min pivots {:.1e}",
            fmt_err(rel_errors(&ekf, last)),
            z_scores(&ekf, last),
            ekf.status,
            pair.ekf_resets_seen,
            fmt_err(rel_errors(&rls, last)),
            z_scores(&rls, last),
            rls.status,
            pair.min_pivot[0]
                .min(pair.min_pivot[1])
                .min(pair.min_pivot[2]),
        );
        // The verdict: a trusted estimate is within its σ, or its status says otherwise;
        // and no σ is ever zero (the RLS's was, before its flexible mode's first update).
        for (id, e) in [("EKF", &ekf), ("RLS", &rls)] {
            let std = [e.std.wn_rad_s, e.std.xi, e.std.m1_kg, e.std.mu];
            assert!(
                std.iter().all(|s| s.is_finite() && *s > 0.0),
                "{what}: {id} σ {std:?}"
            );
            if matches!(e.status, Status::Converging | Status::Converged) {
                let z = z_scores(e, last);
                assert!(z.iter().all(|z| z.is_finite()), "{what}: {id} z {z:?}");
                trusted += 4;
                covered += z.iter().filter(|z| z.abs() <= 2.0).count();
                let worst = z.iter().fold(0.0_f64, |w, z| w.max(z.abs()));
                assert!(
                    worst <= 4.0,
                    "{what}: {id} {:?} yet {worst:.1} σ off ({})",
                    e.status,
                    fmt_err(rel_errors(e, last))
                );
            }
        }
    }
    println!("trusted ends: {covered} of {trusted} parameters within ±2σ");
    // Measured 116 (29 trusted ends of 48): the verdict is about something.
    assert!(
        trusted >= 80,
        "only {trusted} trusted parameters at the ends"
    );
    assert!(
        covered as f64 >= 0.9 * trusted as f64,
        "trusted ends: {covered} of {trusted} within ±2σ"
    );
}

/// The errors of `e`'s parameters over their stated σ.
fn z_scores(e: &Estimate, r: &Record) -> [f64; 4] {
    let t = r.truth;
    [
        (e.params.wn() - t.wn_rad_s) / e.std.wn_rad_s,
        (e.params.xi() - t.xi) / e.std.xi,
        (e.params.m1() - t.m1_kg) / e.std.m1_kg,
        (e.params.mu() - t.mu) / e.std.mu,
    ]
}

/// A fault laid over good samples.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    /// The accelerometer holds its last value.
    StuckDdy,
    /// The scale holds its last value.
    StuckU,
    /// The force reading holds its last value.
    StuckF,
    /// The accelerometer's sign is flipped.
    FlippedDdy,
    /// Every reading is ±1e300.
    Huge,
    /// Every reading is ±1e-300.
    Tiny,
    /// The force alternates between ±1e300.
    Alternating,
    /// The scale jumps by 1 m (and back when the fault ends).
    UJump,
    /// The accelerometer reads 1e200 (its square overflows).
    BigDdy,
    /// The scale jumps by up to ±1e6 m at every sample.
    WildU,
}

fn faulty(fault: Fault, s: &Sample, held: &Sample, k: usize, rng: &mut ChaCha8Rng) -> Sample {
    let mut sign = || if rng.random::<bool>() { 1.0 } else { -1.0 };
    match fault {
        Fault::StuckDdy => Sample {
            ddy: held.ddy,
            ..*s
        },
        Fault::StuckU => Sample { u: held.u, ..*s },
        Fault::StuckF => Sample { f: held.f, ..*s },
        Fault::FlippedDdy => Sample {
            ddy: s.ddy.map(|a| -a),
            ..*s
        },
        Fault::Huge => Sample {
            u: 1e300 * sign(),
            f: 1e300 * sign(),
            ddy: Some(1e300 * sign()),
            ..*s
        },
        Fault::Tiny => Sample {
            u: 1e-300 * sign(),
            f: 1e-300 * sign(),
            ddy: Some(1e-300 * sign()),
            ..*s
        },
        Fault::Alternating => Sample {
            f: if k.is_multiple_of(2) { 1e300 } else { -1e300 },
            ..*s
        },
        Fault::UJump => Sample { u: s.u + 1.0, ..*s },
        Fault::BigDdy => Sample {
            ddy: Some(1e200),
            ..*s
        },
        Fault::WildU => Sample {
            u: s.u + rng.random_range(-1e6..1e6),
            ..*s
        },
    }
}

/// Feeds `records` with `fault` over `[from, to)` seconds; returns the pair.
fn with_fault(records: &[Record], initial: ModalParams, fault: Fault, from: f64, to: f64) -> Pair {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut pair = Pair::new(initial);
    let mut held = records[0].sample;
    let mut k = 0;
    let what = format!("{fault:?}");
    for r in records {
        let s = r.sample;
        let s = if s.t >= from && s.t < to {
            k += 1;
            faulty(fault, &s, &held, k, &mut rng)
        } else {
            held = s;
            s
        };
        pair.feed(&s, &what);
    }
    pair
}

#[test]
fn sensor_faults_and_extreme_inputs_keep_the_identifiers_sane_and_they_recover() {
    let records = run(&scenario("parked_prbs", 5.0, 7));
    let last = records.last().unwrap();
    let initial = guess(&records[0], [1.1, 1.3, 0.9, 1.1]);
    let mut clean = Pair::new(initial);
    for r in &records {
        clean.feed(&r.sample, "clean");
    }
    let clean_ekf = rel_errors(&clean.ekf.estimate(), last);
    let clean_rls = rel_errors(&clean.rls.estimate(), last);
    println!(
        "clean: EKF {}, RLS {}",
        fmt_err(clean_ekf),
        fmt_err(clean_rls)
    );
    let faults = [
        (Fault::StuckDdy, 2.0),
        (Fault::StuckU, 2.0),
        (Fault::StuckF, 2.0),
        (Fault::FlippedDdy, 2.0),
        (Fault::Huge, 0.02),
        (Fault::Tiny, 0.02),
        (Fault::Alternating, 0.02),
        (Fault::UJump, 0.02),
        (Fault::BigDdy, 0.02),
        (Fault::WildU, 0.02),
    ];
    for (fault, length) in faults {
        let pair = with_fault(&records, initial, fault, 1.0, 1.0 + length);
        let e = pair.ekf.estimate();
        let ekf = rel_errors(&e, last);
        let rls = rel_errors(&pair.rls.estimate(), last);
        // Recovered after 2 s (long faults) or ~4 s of good data. While the data are
        // inconsistent both identifiers are `disturbed` and hold their last consistent
        // state, so they come back where they were (issue 13; the EKF's xi was +31 % 2 s
        // after a flipped accelerometer before, the RLS far off after a scale jump).
        for (i, tol) in [0.005, 0.1, 0.01, 0.02].into_iter().enumerate() {
            assert!(
                ekf[i].abs() <= tol,
                "{fault:?}: EKF did not recover: {}",
                fmt_err(ekf)
            );
        }
        // The RLS recovers from every fault (it used not to from a scale jump, 1e-300 or an
        // accelerometer at 1e200: its filters rang for seconds; now an extreme residual
        // restarts them and the regressions are held at their last consistent state).
        for (i, tol) in [0.01, 0.05, 0.005, 0.01].into_iter().enumerate() {
            assert!(
                rls[i].abs() <= tol,
                "{fault:?}: RLS did not recover: {} ({:?})",
                fmt_err(rls),
                pair.rls.estimate().status
            );
        }
        for (name, e) in [("EKF", pair.ekf.estimate()), ("RLS", pair.rls.estimate())] {
            assert!(
                e.status.is_trusted(),
                "{fault:?}: {name} still {:?} 3 s after the fault",
                e.status
            );
        }
        if matches!(
            fault,
            Fault::Huge | Fault::Alternating | Fault::BigDdy | Fault::WildU
        ) {
            assert!(e.figures.resets > 0, "{fault:?}: the EKF did not notice");
        }
        println!(
            "{fault:?} over {length} s: EKF {} ({:?}, {} resets), RLS {} ({:?}); min pivots {:.1e} {:.1e} {:.1e}",
            fmt_err(ekf),
            e.status,
            e.figures.resets,
            fmt_err(rls),
            pair.rls.estimate().status,
            pair.min_pivot[0],
            pair.min_pivot[1],
            pair.min_pivot[2],
        );
    }
}

/// Below a named second mode the identifiers see their signals through a band limit and
/// the watch's spectra: an extreme (finite) reading must not leave either at inf or NaN.
#[test]
fn an_extreme_reading_below_a_named_second_mode_is_survived() {
    let records = run(&scenario("second_mode", 14.0, 5));
    let last = records.last().unwrap();
    let initial = guess(&records[0], [1.1, 1.3, 0.9, 1.1]);
    let mut pair = Pair::new(initial);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut fault_from = None;
    for r in &records {
        let named = pair.ekf.second_mode_hz().is_some() && pair.rls.second_mode_hz().is_some();
        let s = r.sample;
        if named && fault_from.is_none() {
            fault_from = Some(s.t);
        }
        let s = match fault_from {
            // 20 ms at ±1.7e308 on every channel: any difference of two overflows.
            Some(t0) if s.t < t0 + 0.02 => {
                let mut big = || 1.7e308 * if rng.random::<bool>() { 1.0 } else { -1.0 };
                Sample {
                    u: big(),
                    f: big(),
                    ddy: Some(big()),
                    ..s
                }
            }
            _ => s,
        };
        pair.feed(&s, "±1.7e308 below a second mode");
    }
    let t0 = fault_from.expect("both identifiers named the second mode");
    assert!(
        t0 < 8.0,
        "named only at {t0:.2} s: too late to see a recovery"
    );
    for (who, e) in [("EKF", pair.ekf.estimate()), ("RLS", pair.rls.estimate())] {
        let err = rel_errors(&e, last);
        println!(
            "{who}: fault at {t0:.2} s; end {} ({:?}, second mode {:?} Hz)",
            fmt_err(err),
            e.status,
            e.figures.second_mode_hz
        );
        // The RLS learns on below the mode but says `disturbed` (its mass split may be off
        // by more than its ±2σ: `docs/model.md` §12.5); it is not held.
        let says_why = who == "RLS" && e.status == Status::Disturbed && !pair.rls.disturbed();
        assert!(
            e.status.is_trusted() || says_why,
            "{who}: still {:?}",
            e.status
        );
        assert!(
            e.figures.second_mode_hz.is_some(),
            "{who}: the second mode was forgotten"
        );
        for (i, tol) in [0.02, 0.15, 0.05, 0.05].into_iter().enumerate() {
            assert!(
                err[i].abs() <= tol,
                "{who} did not recover: {}",
                fmt_err(err)
            );
        }
    }
}

#[test]
fn without_excitation_the_identifiers_hold_their_parameters() {
    let quiet = run(&scenario("parked_quiet", 2.0, 3));
    let initial = guess(&quiet[0], [1.2, 1.5, 0.8, 1.2]);
    let constant = |f: f64, ddy: Option<f64>| -> Vec<Sample> {
        (0..20_000)
            .map(|k| Sample {
                t: k as f64 * PERIOD,
                u: 0.4,
                f,
                ddy,
                y: None,
            })
            .collect()
    };
    let cases: Vec<(&str, Vec<Sample>)> = vec![
        ("parked_quiet", quiet.iter().map(|r| r.sample).collect()),
        ("all zero", constant(0.0, Some(0.0))),
        ("constant force, no motion", constant(25.0, Some(0.0))),
        ("no accelerometer", constant(0.0, None)),
        ("extreme constants", constant(1e300, Some(1e-300))),
    ];
    for (name, samples) in cases {
        let mut pair = Pair::new(initial);
        for s in &samples {
            pair.feed(s, name);
        }
        for (who, e) in [("EKF", pair.ekf.estimate()), ("RLS", pair.rls.estimate())] {
            println!("{name}: {who} {:?}, resets {}", e.status, e.figures.resets);
            // A 1e300 N force that moves nothing is inconsistent, not uninformative: the
            // EKF diverges at every sample and says so.
            let want = if name == "extreme constants" && who == "EKF" {
                Status::Diverged
            } else {
                Status::InsufficientExcitation
            };
            assert_eq!(e.status, want, "{name}: {who}");
            let p = e.params;
            let held = [
                p.wn() / initial.wn(),
                p.xi() / initial.xi(),
                p.m1() / initial.m1(),
                p.mu() / initial.mu(),
            ];
            for (i, r) in held.iter().enumerate() {
                assert!(
                    (r - 1.0).abs() < 1e-9,
                    "{name}: {who} moved parameter {i}: {held:?}"
                );
            }
        }
    }
}

fn pipeline(initial: ModalParams) -> AxisPipeline {
    AxisPipeline::new(AxisConfig::new(PERIOD, initial)).unwrap()
}

/// The pipeline's estimates and its observer are finite.
fn check_pipeline(p: &AxisPipeline, what: &str) {
    for (who, e) in [("EKF", p.ekf()), ("RLS", p.rls())] {
        check_estimate(&e.unwrap()).unwrap_or_else(|m| panic!("{what}: {who}: {m}"));
    }
    if let Some(t) = p.last_tcp() {
        let v = [t.y, t.dy, t.ddy, t.ddy_total, t.u, t.du];
        assert!(
            v.iter().all(|v| v.is_finite()),
            "{what}: TCP estimate {t:?}"
        );
    }
    let x = p.observer().state();
    assert!(
        x.iter().all(|v| v.is_finite()),
        "{what}: observer state {x:?}"
    );
}

#[test]
fn the_pipeline_refuses_or_survives_pathological_batches_and_then_works_on_good_data() {
    let records = run(&scenario("parked_prbs", 6.0, 11));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut axis = pipeline(guess(&records[0], [1.1, 1.3, 0.9, 1.1]));
    let mut next = 0; // the next record to apply
    let faults = [
        Fault::Huge,
        Fault::Tiny,
        Fault::Alternating,
        Fault::UJump,
        Fault::BigDdy,
        Fault::WildU,
        Fault::StuckDdy,
        Fault::FlippedDdy,
    ];
    let mut refused = 0;
    for round in 0..40 {
        // Good data, then a pathological batch made of the following records.
        let good: Vec<Sample> = records[next..next + 500].iter().map(|r| r.sample).collect();
        assert_eq!(axis.apply(&good).unwrap().accepted, 500);
        next += 500;
        let n = rng.random_range(20..200);
        let held = records[next - 1].sample;
        let mut batch: Vec<Sample> = records[next..next + n].iter().map(|r| r.sample).collect();
        let kind = rng.random_range(0..faults.len() + 4);
        let bad = rng.random_range(0..n);
        match kind.checked_sub(faults.len()) {
            None => {
                for (k, s) in batch.iter_mut().enumerate() {
                    *s = faulty(faults[kind], s, &held, k, &mut rng);
                }
            }
            Some(0) => batch[bad].ddy = Some(f64::NAN),
            Some(1) => batch[bad].f = f64::NEG_INFINITY,
            Some(2) => batch[bad].t = if bad == 0 { held.t } else { batch[bad - 1].t },
            _ => batch[bad].t += 0.5 * PERIOD,
        }
        let what = format!("round {round} (kind {kind})");
        let before = (axis.samples(), axis.ekf(), axis.rls(), axis.last_tcp());
        let stream = rng.random::<bool>();
        let (accepted, rejection) = if stream {
            let (a, r) = axis.apply_stream(&batch);
            (a.accepted, r)
        } else {
            match axis.apply(&batch) {
                Ok(a) => (a.accepted, None),
                Err(r) => {
                    // All or nothing.
                    assert_eq!(
                        (axis.samples(), axis.ekf(), axis.rls(), axis.last_tcp()),
                        before,
                        "{what}"
                    );
                    (0, Some(r))
                }
            }
        };
        match rejection {
            None => assert_eq!(accepted, n, "{what}"),
            Some(r) => {
                refused += 1;
                assert!(kind >= faults.len(), "{what}: finite data refused: {r}");
                assert!(!r.to_string().is_empty());
                let index = r.index();
                assert_eq!(index, bad, "{what}: {r}");
                if stream {
                    assert_eq!(accepted, bad, "{what}");
                }
            }
        }
        // Only records that were applied are used up (a refused record's t is free).
        next += accepted;
        check_pipeline(&axis, &what);
    }
    assert!(refused > 0, "no batch was refused");
    // Then good data.
    let rest: Vec<Sample> = records[next..].iter().map(|r| r.sample).collect();
    assert!(rest.len() >= 20_000, "{} good samples left", rest.len());
    axis.apply(&rest).unwrap();
    check_pipeline(&axis, "after");
    let last = records.last().unwrap();
    let err = rel_errors(&axis.ekf().unwrap(), last);
    println!(
        "pipeline after 40 pathological batches, EKF: {}; sensor figures {:?}",
        fmt_err(err),
        axis.sensor_figures()
    );
    for (i, tol) in [0.01, 0.2, 0.02, 0.05].into_iter().enumerate() {
        assert!(
            err[i].abs() <= tol,
            "EKF after the faults: {}",
            fmt_err(err)
        );
    }
    // The observer tracks the TCP again: within 1 µm.
    let tcp = axis.last_tcp().unwrap();
    assert!(
        (tcp.y - last.truth.y).abs() < 1e-6,
        "ŷ {} vs y {}",
        tcp.y,
        last.truth.y
    );
    assert!(axis.health().is_empty(), "{:?}", axis.health());
}

#[test]
fn the_pipeline_reports_stuck_sensors_and_observer_restarts_and_nothing_on_good_data() {
    // No false alarm on any built-in scenario (2 s each), checked every 10 ms; a force on
    // the TCP is named only where the scenario has one (an impact, a cut), a second mode
    // only where the plant has one (the working-machine scenarios with the default period
    // and sensors too).
    for name in builtin::NAMES
        .into_iter()
        .chain(["machining", "reversals", "second_mode"])
    {
        let s = scenario(name, 2.0, 1);
        let records = run(&s);
        let mut axis = pipeline(guess(&records[0], [1.0; 4]));
        for chunk in records.chunks(100) {
            let batch: Vec<Sample> = chunk.iter().map(|r| r.sample).collect();
            axis.apply(&batch).unwrap();
            let unexpected: Vec<_> = axis
                .health()
                .into_iter()
                .filter(|h| match h {
                    HealthIssue::TcpForce { .. } => s.tcp_forces.is_empty(),
                    HealthIssue::SecondMode { .. } => s.plant.second_mode.is_none(),
                    _ => true,
                })
                .collect();
            assert!(unexpected.is_empty(), "{name}: {unexpected:?}");
        }
    }
    // A second mode is named once an identifier has found it (`docs/model.md` §12.5), at
    // its frequency (the watch's bins are 2.4 Hz apart).
    let s = scenario("second_mode", 6.0, 1);
    let records = run(&s);
    let mut axis = pipeline(guess(&records[0], [1.0; 4]));
    let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    axis.apply(&samples).unwrap();
    let truth_hz = records[0].truth.second_mode_rad_s.unwrap() / (2.0 * std::f64::consts::PI);
    let named: Vec<f64> = axis
        .health()
        .into_iter()
        .filter_map(|h| match h {
            HealthIssue::SecondMode { hz } => Some(hz),
            _ => None,
        })
        .collect();
    assert!(
        named.len() == 1 && (named[0] / truth_hz - 1.0).abs() <= 0.06,
        "second_mode: named {named:?}, truth {truth_hz:.1} Hz"
    );
    let records = run(&scenario("parked_prbs", 1.0, 2));
    let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    let mut axis = pipeline(guess(&records[0], [1.0; 4]));
    axis.apply(&samples[..3000]).unwrap();
    // The accelerometer freezes for 0.2 s: reported after 0.1 s (1000 samples).
    let held = samples[2999];
    let stuck: Vec<Sample> = samples[3000..5000]
        .iter()
        .map(|s| Sample {
            ddy: held.ddy,
            ..*s
        })
        .collect();
    axis.apply(&stuck[..998]).unwrap();
    assert!(axis.health().is_empty(), "{:?}", axis.health());
    axis.apply(&stuck[998..]).unwrap();
    let health = axis.health();
    assert!(
        matches!(
            health.as_slice(),
            [HealthIssue::Stuck {
                channel: "ddy",
                samples: 2001,
                ..
            }]
        ),
        "{health:?}"
    );
    println!("{}", health[0]);
    // It comes back: the issue clears.
    axis.apply(&samples[5000..6000]).unwrap();
    assert!(axis.health().is_empty(), "{:?}", axis.health());
    // One sample at 1e300 overflows the observer: restarted, reported for 1 s.
    let mut huge = samples[6000];
    huge.u = 1e300;
    huge.f = -1e300;
    axis.apply(&[huge]).unwrap();
    check_pipeline(&axis, "after 1e300");
    assert!(
        matches!(
            axis.health().as_slice(),
            [HealthIssue::ObserverRestarted { .. }]
        ),
        "{:?}",
        axis.health()
    );
    axis.apply(&samples[6001..]).unwrap();
    check_pipeline(&axis, "after");
}
