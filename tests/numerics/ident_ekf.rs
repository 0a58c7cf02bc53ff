//! The extended Kalman filter against simulation truth (default sensor noise, seeded).

use flexid::Sample;
use flexid::ident::ekf::{Ekf, EkfConfig};
use flexid::ident::{Estimate, Identifier, Status};
use flexid::model::ModalParams;
use flexid::sim::{Record, Scenario, Simulator, builtin};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common;
use common::ident::seeds;

fn run(s: &Scenario) -> Vec<Record> {
    Simulator::new(s).unwrap().collect()
}

/// Initial guesses 30 % off the truth of the first sample.
fn off_by_30_percent(r: &Record) -> ModalParams {
    let t = r.truth;
    ModalParams::new(t.wn_rad_s * 1.3, t.xi * 1.3, t.m1_kg * 0.7, t.mu * 1.3).unwrap()
}

/// Relative errors `[wn, xi, M1, mu]` of an estimate against the truth of a record.
fn rel_errors(e: &Estimate, r: &Record) -> [f64; 4] {
    let t = r.truth;
    [
        e.params.wn() / t.wn_rad_s - 1.0,
        e.params.xi() / t.xi - 1.0,
        e.params.m1() / t.m1_kg - 1.0,
        e.params.mu() / t.mu - 1.0,
    ]
}

fn feed(ekf: &mut Ekf, records: &[Record]) -> Estimate {
    for r in records {
        ekf.update(&r.sample);
    }
    ekf.estimate()
}

/// One run's end: the relative errors, the errors over the stated σ and the status.
struct End {
    err: [f64; 4],
    z: [f64; 4],
    /// The errors over the estimation part of the σ (`figures.tracking_std` taken out).
    z_est: [f64; 4],
    status: Status,
}

/// `parked_prbs` drawn with seed `seed` (plant, excitation level, noise), cut to
/// `duration_s`, `sensors` applied to the scenario and the EKF alike; the EKF from 30 % off.
fn parked_end(seed: u64, duration_s: f64, sensors: Option<(f64, f64)>) -> End {
    let mut s = builtin::draw("parked_prbs", seed).unwrap();
    s.duration_s = duration_s;
    let mut cfg_noise = None;
    if let Some((acc, force)) = sensors {
        s.sensors.acc_noise_m_s2 = acc;
        s.sensors.force_noise_n = force;
        cfg_noise = Some((acc, force));
    }
    let records = run(&s);
    let mut cfg = EkfConfig::new(off_by_30_percent(&records[0]));
    if let Some((acc, force)) = cfg_noise {
        cfg.noise.acc_noise_m_s2 = acc;
        cfg.noise.force_noise_n = force;
    }
    let mut ekf = Ekf::new(cfg);
    let e = feed(&mut ekf, &records);
    let last = records.last().unwrap();
    let err = rel_errors(&e, last);
    let t = last.truth;
    let z = [
        (e.params.wn() - t.wn_rad_s) / e.std.wn_rad_s,
        (e.params.xi() - t.xi) / e.std.xi,
        (e.params.m1() - t.m1_kg) / e.std.m1_kg,
        (e.params.mu() - t.mu) / e.std.mu,
    ];
    let (sd, td) = (&e.std, &e.figures.tracking_std);
    let est = |s: f64, t: f64| (s * s - t * t).max(0.0).sqrt();
    let z_est = [
        (e.params.wn() - t.wn_rad_s) / est(sd.wn_rad_s, td.wn_rad_s),
        (e.params.xi() - t.xi) / est(sd.xi, td.xi),
        (e.params.m1() - t.m1_kg) / est(sd.m1_kg, td.m1_kg),
        (e.params.mu() - t.mu) / est(sd.mu, td.mu),
    ];
    End {
        err,
        z,
        z_est,
        status: e.status,
    }
}

/// Every seed's end, on both cores.
fn parked_sweep(duration_s: f64, sensors: Option<(f64, f64)>) -> Vec<End> {
    let all: Vec<u64> = (0..seeds()).collect();
    let half = all.len().div_ceil(2);
    std::thread::scope(|sc| {
        let parts: Vec<_> = all
            .chunks(half.max(1))
            .map(|c| {
                sc.spawn(move || {
                    c.iter()
                        .map(|&k| parked_end(k, duration_s, sensors))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        parts.into_iter().flat_map(|h| h.join().unwrap()).collect()
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty(), "FLEXID_SEEDS must be at least 1");
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

const PARAMS: [&str; 4] = ["wn", "xi", "M1", "mu"];

/// Median and worst |error| per parameter, printed.
fn summary(what: &str, ends: &[End]) -> [[f64; 2]; 4] {
    std::array::from_fn(|i| {
        let abs: Vec<f64> = ends.iter().map(|e| e.err[i].abs()).collect();
        let worst = abs.iter().copied().fold(0.0, f64::max);
        let m = median(abs);
        println!(
            "{what} {}: median |error| {:.3} %, worst {:.3} % over {} seeds",
            PARAMS[i],
            100.0 * m,
            100.0 * worst,
            ends.len()
        );
        [m, worst]
    })
}

#[test]
fn parked_prbs_from_30_percent_off_converges_within_the_floors_in_3_s_over_seeds() {
    let ends = parked_sweep(3.0, None);
    let s = summary("EKF parked_prbs at 3 s", &ends);
    // Measured over 20 seeds (random plants, 25-60 Hz, 30-80 kg, mu 0.3-1.0), median and
    // worst |error| in %: wn 0.138 0.510, xi 0.796 3.38, M1 0.052 0.126, mu 0.147 1.14.
    // The floors are about twice those; the 0.3 % on wn once claimed here was one seed's.
    let floors = [
        [0.003, 0.01],
        [0.016, 0.07],
        [0.001, 0.0025],
        [0.003, 0.023],
    ];
    for i in 0..4 {
        for (j, what) in ["median", "worst"].into_iter().enumerate() {
            assert!(
                s[i][j] <= floors[i][j],
                "{} {what} |error| {:.3} % above {:.3} %",
                PARAMS[i],
                100.0 * s[i][j],
                100.0 * floors[i][j]
            );
        }
    }
    let converged = ends
        .iter()
        .filter(|e| e.status == Status::Converged)
        .count();
    println!("converged at 3 s in {converged} of {} seeds", ends.len());
}

#[test]
fn xi_is_not_biased_by_the_discretisation_over_seeds() {
    // Quiet sensors and a long run: what is left is the filter's own bias. Forward Euler
    // with held inputs is off by some 20 % here (docs/model.md §7.2).
    let ends = parked_sweep(10.0, Some((0.01, 0.1)));
    let s = summary("EKF quiet sensors over 10 s", &ends);
    let mean = ends.iter().map(|e| e.err[1]).sum::<f64>() / ends.len() as f64;
    println!("xi mean signed error {:+.3} %", 100.0 * mean);
    // Measured over 20 seeds: mean +0.035 %, worst 0.80 % (the mean's standard error over
    // 8 seeds is about 0.1 %). An Euler filter's 20 % would fail both.
    assert!(mean.abs() <= 0.0025, "xi biased by {:+.3} %", 100.0 * mean);
    assert!(s[1][1] <= 0.015, "xi worst {:.3} %", 100.0 * s[1][1]);
}

#[test]
fn reported_standard_deviations_are_honest_over_seeds() {
    let ends = parked_sweep(3.0, None);
    for i in 0..4 {
        let inside = ends.iter().filter(|e| e.z[i].abs() <= 2.0).count();
        let mz = median(ends.iter().map(|e| e.z[i].abs()).collect());
        println!(
            "{}: truth within ±2σ in {inside}/{} runs, median |error|/σ {mz:.2}",
            PARAMS[i],
            ends.len()
        );
        // Not too narrow: ±2σ covers the truth in at least 90 % of the seeds, with one
        // miss of slack under 20 seeds (where one miss is more than 5 %: a calibrated σ
        // leaves all of 8 seeds inside only two times in three).
        let slack = usize::from(ends.len() < 20);
        let misses = ends.len() - inside;
        assert!(
            misses <= ends.len() / 10 + slack,
            "{}: ±2σ covers {inside} of {}",
            PARAMS[i],
            ends.len()
        );
        // Not wider than today (measured over 20 seeds at 3 s: median |error|/σ wn 0.31,
        // xi 0.35, M1 0.05, mu 0.25, where a calibrated σ gives 0.67). At 3 s the σ of M1
        // and mu is mostly the tracking allowance: the estimates were still moving a
        // second before (`docs/model.md` §13.1); at 10 s it is calibrated
        // (`production::on_the_parked_axis_the_ekf_s_sigma_is_calibrated_both_ways`).
        // Before the estimation part took the force the innovations show, M1 0.06 and mu
        // 0.08 at 3 s.
        let wide = [0.15, 0.15, 0.025, 0.12][i];
        assert!(
            (wide..=1.3).contains(&mz),
            "{}: median |error|/σ {mz:.2} outside [{wide}, 1.3]",
            PARAMS[i]
        );
        // The estimation part alone, the tracking allowance taken out (issue 17: for
        // constant parameters calibrated like the whole where it drifts). Measured at 3 s,
        // median |error|/σ_estimation over 20 seeds wn 0.33, xi 0.52, M1 0.47, mu 0.41
        // (over 8: 0.17, 0.61, 0.35, 0.27; 0.67 calibrated). M1 and mu asserted in
        // [0.2, 1.3] (the old whole σ of M1: 0.05); wn and xi, whose estimation part is
        // still some twice too wide (`docs/model.md` §13.1), not wider than today.
        let mze = median(ends.iter().map(|e| e.z_est[i].abs()).collect());
        println!("{}: median |error|/σ_estimation {mze:.2}", PARAMS[i]);
        let low = [0.1, 0.2, 0.2, 0.2][i];
        assert!(
            (low..=1.3).contains(&mze),
            "{}: median |error|/σ_estimation {mze:.2} outside [{low}, 1.3]",
            PARAMS[i]
        );
    }
}

#[test]
fn traverse_tracks_the_moving_resonance() {
    let s = builtin::by_name("traverse").unwrap();
    let records = run(&s);
    let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
    let (mut sum, mut n) = (0.0, 0);
    for r in &records {
        ekf.update(&r.sample);
        if r.truth.t >= 1.0 {
            sum += (ekf.estimate().params.wn() / r.truth.wn_rad_s - 1.0).powi(2);
            n += 1;
        }
    }
    let rms = (sum / n as f64).sqrt();
    println!(
        "EKF traverse: RMS relative wn error after 1 s {:.3} %",
        100.0 * rms
    );
    assert!(rms <= 0.02);
}

#[test]
fn load_change_mu_recovers_within_a_second() {
    let records = run(&builtin::by_name("load_change").unwrap());
    let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
    let mut back_at = None;
    for r in &records {
        ekf.update(&r.sample);
        if r.truth.t >= 5.0 && back_at.is_none() {
            let err = ekf.estimate().params.mu() / r.truth.mu - 1.0;
            if err.abs() <= 0.05 {
                back_at = Some(r.truth.t - 5.0);
            }
        }
    }
    let back = back_at.expect("mu never came back");
    println!("EKF load_change: mu within 5 % of the new truth {back:.3} s after the step");
    assert!(back < 1.0);
}

#[test]
fn without_excitation_the_estimate_is_held_and_says_so() {
    // PRBS for 3 s, then the excitation stops and the axis sits still for 10 s.
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.duration_s = 13.0;
    if let flexid::sim::scenario::Excitation::Prbs { duration_s, .. } = &mut s.excitation[0] {
        *duration_s = Some(3.0);
    }
    let records = run(&s);
    let (excited, quiet) = records.split_at(30_000);
    let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
    let good = feed(&mut ekf, excited);
    let mut statuses = vec![];
    for r in quiet {
        ekf.update(&r.sample);
        statuses.push(ekf.estimate().status);
    }
    let e = ekf.estimate();
    let held = statuses[statuses.len() / 10..]
        .iter()
        .all(|s| *s == Status::InsufficientExcitation);
    println!(
        "EKF after 10 s without excitation: {:?}, wn moved {:+.4} %, mu {:+.4} %, excitation {:.2} (threshold {})",
        e.status,
        100.0 * (e.params.wn() / good.params.wn() - 1.0),
        100.0 * (e.params.mu() / good.params.mu() - 1.0),
        e.figures.excitation,
        e.figures.excitation_threshold
    );
    assert!(held);
    assert!((e.params.wn() / good.params.wn() - 1.0).abs() < 0.005);
    assert!((e.params.mu() / good.params.mu() - 1.0).abs() < 0.02);
    assert!((e.params.m1() / good.params.m1() - 1.0).abs() < 0.01);
}

fn assert_spd(ekf: &Ekf, context: &str) {
    let p = ekf.covariance();
    assert!(
        p.iter().all(|v| v.is_finite()),
        "{context}: non-finite covariance"
    );
    assert!(
        (p - p.transpose()).amax() <= 1e-12 * p.amax(),
        "{context}: asymmetric"
    );
    assert!(p.cholesky().is_some(), "{context}: not positive definite");
}

#[test]
fn covariance_stays_spd_and_state_finite_on_hostile_input() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut ekf = Ekf::new(EkfConfig::new(p));
    let mut t = 0.0;
    for k in 0..200_000 {
        t += 1e-4;
        let phase = k / 20_000;
        let sample = match phase % 5 {
            // Plain noise.
            0 => Sample {
                t,
                u: rng.random_range(-1e-6..1e-6),
                f: rng.random_range(-50.0..50.0),
                ddy: Some(rng.random_range(-1.0..1.0)),
                y: None,
            },
            // A stuck sensor and no excitation.
            1 => Sample {
                t,
                u: 0.1,
                f: 0.0,
                ddy: Some(0.0),
                y: None,
            },
            // Extreme but finite values.
            2 => Sample {
                t,
                u: rng.random_range(-1e3..1e3),
                f: rng.random_range(-1e12..1e12),
                ddy: Some(rng.random_range(-1e9..1e9)),
                y: None,
            },
            // Non-finite values, to be ignored.
            3 => Sample {
                t,
                u: f64::NAN,
                f: f64::INFINITY,
                ddy: Some(f64::NAN),
                y: None,
            },
            // A missing accelerometer.
            _ => Sample {
                t,
                u: rng.random_range(-1e-6..1e-6),
                f: rng.random_range(-50.0..50.0),
                ddy: None,
                y: None,
            },
        };
        ekf.update(&sample);
        let e = ekf.estimate();
        assert!(
            e.params.wn().is_finite() && e.std.wn_rad_s.is_finite(),
            "k={k}"
        );
        if k % 5000 == 4999 {
            assert_spd(&ekf, &format!("k={k}"));
        }
    }
    assert!(
        ekf.estimate().figures.resets > 0,
        "the extreme phase must have forced a reset"
    );
}

#[test]
fn a_flipped_accelerometer_is_detected_as_divergence_and_recovered_from() {
    // A short impact must not reset the filter (its innovations are gated); a sensor that
    // stays inconsistent for 0.2 s must.
    let records = run(&builtin::by_name("parked_prbs").unwrap());
    let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
    let mut saw_diverged = false;
    for (k, r) in records.iter().enumerate() {
        let mut s = r.sample;
        if (30_000..32_000).contains(&k) {
            s.ddy = s.ddy.map(|a| -50.0 * a);
        }
        ekf.update(&s);
        saw_diverged |= ekf.estimate().status == Status::Diverged;
    }
    let e = ekf.estimate();
    let err = rel_errors(&e, records.last().unwrap());
    println!(
        "after a 0.2 s flipped, amplified accelerometer: {} resets, wn {:+.3} % at the end",
        e.figures.resets,
        100.0 * err[0]
    );
    assert!(saw_diverged && e.figures.resets >= 1);
    assert!(err[0].abs() < 0.01 && e.status != Status::Diverged);
}

#[test]
fn an_impact_on_the_tcp_does_not_wreck_the_estimate() {
    // The step alone identifies the axis; the impact one second later (a force the model
    // does not have) must not undo it.
    let s = builtin::by_name("step_impact").unwrap();
    let records = run(&s);
    let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
    let before = feed(&mut ekf, &records[..11_900]);
    let after = feed(&mut ekf, &records[11_900..]);
    let t = records.last().unwrap().truth;
    println!(
        "step_impact: M1 {:.2} kg before the impact, {:.2} after (true {}); mu {:.3} / {:.3} ({}); {} resets",
        before.params.m1(),
        after.params.m1(),
        t.m1_kg,
        before.params.mu(),
        after.params.mu(),
        t.mu,
        after.figures.resets
    );
    assert_eq!(after.figures.resets, 0);
    // Issue 17: the shift across the impact bounded (it was M1 +8 %, mu -15 %: the ringing
    // after the impact was learnt from). Measured now: no shift (the outlier makes the
    // filter `disturbed`; the free decay after it does not excite it enough to learn again).
    let shift = |a: f64, b: f64| (b / a - 1.0).abs();
    assert!(shift(before.params.m1(), after.params.m1()) < 0.02);
    assert!(shift(before.params.mu(), after.params.mu()) < 0.03);
    assert!((after.params.wn() / t.wn_rad_s - 1.0).abs() < 0.03);
}

/// An impact on the TCP of a parked axis under PRBS, over seeds: within 0.5 s of it the
/// filter says `disturbed`; across it the masses move by less than 2 % (`M1`) and 3 %
/// (`mu`); and it learns again afterwards, ending trusted within the parked floors. Measured
/// over the 5 seeds: `disturbed` on the impact's first sample, shifts at most 0.14 % (`M1`) and
/// 0.75 % (`mu`), all five end `converged`.
#[test]
fn across_an_impact_the_parameters_hold_and_learning_resumes() {
    for seed in 0..5u64 {
        let mut s = Scenario {
            duration_s: 8.0,
            seed: 300 + seed,
            ..builtin::by_name("parked_prbs").unwrap()
        };
        s.tcp_forces = vec![flexid::sim::scenario::TcpForce::Impact {
            t_s: 4.0,
            peak_n: 300.0,
            duration_s: 2e-3,
        }];
        let records = run(&s);
        let at = records.iter().position(|r| r.truth.t >= 4.0).unwrap();
        let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
        let before = feed(&mut ekf, &records[..at]);
        let mut said = None;
        let mut worst = [0.0f64; 2];
        for r in &records[at..at + 5000] {
            ekf.update(&r.sample);
            let e = ekf.estimate();
            if said.is_none() && e.status == Status::Disturbed {
                said = Some(r.truth.t - 4.0);
            }
            worst[0] = worst[0].max((e.params.m1() / before.params.m1() - 1.0).abs());
            worst[1] = worst[1].max((e.params.mu() / before.params.mu() - 1.0).abs());
        }
        let end = feed(&mut ekf, &records[at + 5000..]);
        let err = rel_errors(&end, records.last().unwrap());
        println!(
            "seed {seed}: disturbed {said:?} s after the impact; largest shift in the 0.5 s after: M1 {:.2} %, mu {:.2} %; end {:?} err {:.3?} %",
            100.0 * worst[0],
            100.0 * worst[1],
            end.status,
            err.map(|e| 100.0 * e)
        );
        assert!(
            said.is_some_and(|dt| dt < 0.5),
            "seed {seed}: said {said:?}"
        );
        assert!(
            worst[0] < 0.02 && worst[1] < 0.03,
            "seed {seed}: shift {worst:?}"
        );
        assert!(
            end.status.is_trusted(),
            "seed {seed}: ends {:?}",
            end.status
        );
        for (i, floor) in [0.003, 0.05, 0.01, 0.02].iter().enumerate() {
            assert!(err[i].abs() <= *floor, "seed {seed}: end error {err:?}");
        }
    }
}

/// Issue 15: the EKF says `converged` on a parked PRBS (it never did: its σ was the random
/// walk's, 4-10 times the scatter). Over 8 seeds of 10 s from 30 % off, the end status is
/// `converged` in at least 6, and every `converged` estimate has the truth within ±2σ in
/// all four parameters.
#[test]
fn a_parked_prbs_ends_converged_and_right() {
    let seeds = 8;
    let mut converged = 0;
    for seed in 0..seeds {
        let s = Scenario {
            duration_s: 10.0,
            seed: 200 + seed,
            ..builtin::by_name("parked_prbs").unwrap()
        };
        let records = run(&s);
        let mut ekf = Ekf::new(EkfConfig::new(off_by_30_percent(&records[0])));
        let e = feed(&mut ekf, &records);
        let t = records.last().unwrap().truth;
        let z = [
            (e.params.wn() - t.wn_rad_s) / e.std.wn_rad_s,
            (e.params.xi() - t.xi) / e.std.xi,
            (e.params.m1() - t.m1_kg) / e.std.m1_kg,
            (e.params.mu() - t.mu) / e.std.mu,
        ];
        println!("seed {seed}: {:?}, z {z:.2?}", e.status);
        if e.status == Status::Converged {
            converged += 1;
            assert!(
                z.iter().all(|z| z.abs() <= 2.0),
                "seed {seed}: converged but z {z:?}"
            );
        }
    }
    assert!(
        converged >= 6,
        "converged at the end of {converged} of {seeds} runs"
    );
}

/// A start that went wrong and was then held: found by the property test's random runs (a
/// stiff, heavily damped plant with mu 1.47, the guess 28 % off in wn). Within 60 ms of the
/// start the EKF jumped to M1 +177 %, xi +64 %; the innovations then said `disturbed`, the
/// parameters were held, and a held wrong model never explains the data: `disturbed` with
/// the mean NIS at 10 for the rest of the run. Disturbed for longer than
/// `disturbed_reset_s` (5 s) with no force on the TCP and the slide not stopped or
/// reversing, the filter now resets to its newest settled memory (here none: the guess)
/// and says `diverged`; then it learns (measured: within 1.2 % in every parameter 1 s
/// later).
#[test]
fn a_wrong_model_held_as_disturbed_is_reset_and_learnt_again() {
    let mut s = Scenario {
        duration_s: 6.0,
        seed: 7041744224088777267,
        ..builtin::by_name("parked_prbs").unwrap()
    };
    s.plant.fn_hz = 59.07818835356694;
    s.plant.xi = 0.07815247807166431;
    s.plant.m1_kg = 69.89275208711345;
    s.plant.mu = 1.4651938490807688;
    let records = run(&s);
    let t = records[0].truth;
    let f = [
        1.2793279429387714,
        0.8817526995570126,
        1.0493552450168786,
        1.1634201890805393,
    ];
    let guess =
        ModalParams::new(t.wn_rad_s * f[0], t.xi * f[1], t.m1_kg * f[2], t.mu * f[3]).unwrap();
    let mut ekf = Ekf::new(EkfConfig::new(guess));
    let (mut disturbed_at, mut diverged_at) = (None, None);
    for r in &records {
        ekf.update(&r.sample);
        let e = ekf.estimate();
        match e.status {
            Status::Disturbed => {
                disturbed_at.get_or_insert(r.truth.t);
            }
            Status::Diverged => {
                diverged_at.get_or_insert(r.truth.t);
            }
            _ => {}
        }
    }
    let e = ekf.estimate();
    let err = rel_errors(&e, records.last().unwrap());
    println!(
        "disturbed at {disturbed_at:?} s, reset at {diverged_at:?} s; end {:?}, errors {:.2?} %",
        e.status,
        err.map(|x| 100.0 * x)
    );
    let (d, r) = (
        disturbed_at.expect("disturbed"),
        diverged_at.expect("a reset"),
    );
    assert!(
        (5.0..5.5).contains(&(r - d)),
        "reset {r} s after disturbed at {d} s"
    );
    assert!(matches!(e.status, Status::Converging | Status::Converged));
    for (i, bound) in [0.01, 0.05, 0.01, 0.03].into_iter().enumerate() {
        assert!(
            err[i].abs() <= bound,
            "parameter {i}: {:+.2} %",
            100.0 * err[i]
        );
    }
}

/// The force's noise is in the regressor of `1/M1` (`docs/model.md` §7.7): 10 N of it
/// under `parked_prbs`'s PRBS made `M1` 2 % high at 3.7σ, `converged`. Over seeds, 5 s
/// from 30 % off, 10 N of force noise: told as 0 (no correction: the old filter), the
/// median `M1` error is over 1.3 %; stated, `M1` is within 1 % and its ±2σ; read off the
/// recording (an upper bound, half corrected), within its ±2σ.
#[test]
fn a_noisy_force_does_not_make_the_slide_mass_confidently_wrong_over_seeds() {
    let ends: Vec<[(f64, f64); 3]> = (0..seeds())
        .map(|seed| {
            let mut s = builtin::draw("parked_prbs", seed).unwrap();
            s.duration_s = 5.0;
            s.sensors.force_noise_n = 10.0;
            let records = run(&s);
            let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
            let read = flexid::sensors::measure(&samples).force_noise_n.unwrap();
            let last = records.last().unwrap();
            [(0.0, false), (10.0, false), (read, true)].map(|(noise, is_read)| {
                let mut cfg = EkfConfig::new(off_by_30_percent(&records[0]));
                cfg.noise.force_noise_n = noise;
                cfg.force_noise_read = is_read;
                let e = feed(&mut Ekf::new(cfg), &records);
                let err = e.params.m1() / last.truth.m1_kg - 1.0;
                (err, (e.params.m1() - last.truth.m1_kg) / e.std.m1_kg)
            })
        })
        .collect();
    for (seed, e) in ends.iter().enumerate() {
        println!(
            "seed {seed}: M1 error / z told 0 {:+.2} % / {:+.1}, stated {:+.2} % / {:+.1}, read {:+.2} % / {:+.1}",
            100.0 * e[0].0,
            e[0].1,
            100.0 * e[1].0,
            e[1].1,
            100.0 * e[2].0,
            e[2].1
        );
    }
    let uncorrected = median(ends.iter().map(|e| e[0].0).collect());
    assert!(
        uncorrected > 0.013,
        "median M1 error uncorrected {uncorrected}"
    );
    for (seed, e) in ends.iter().enumerate() {
        assert!(
            e[1].0.abs() < 0.01,
            "seed {seed} stated: M1 error {}",
            e[1].0
        );
        assert!(e[1].1.abs() <= 2.0, "seed {seed} stated: z {}", e[1].1);
        assert!(e[2].1.abs() <= 2.0, "seed {seed} read: z {}", e[2].1);
    }
}

/// What the recording says of the force's shape inside the interval (`docs/model.md` §7.2):
/// at 1 kHz the EKF's innovations are most consistent with the drive's true current loop
/// (`slow_drive`: 0.2 ms), less with the force linear between samples, less again with a
/// loop far faster than the period (the next reading held, 0.05 ms). Over 8 draws the mean
/// NIS over the second half was 1.10-1.23 with the true loop, 1.13-1.28 linear, 1.18-1.40
/// at 0.05 ms, on every draw in that order; the damping ends within 2.4 % with the true
/// loop, up to 14 % off with the others. The NIS does not pin the loop down: over a grid
/// of 0.05-1.5 periods its minimum lay at 0.5 ms on 19 of 20 draws (a trial, not kept:
/// the RLS, given that loop as stated, covered `M1` and `mu` in 78 % of its trusted
/// looks). Left unstated, the EKF states the shape's cost in its σ instead (`lead.rs`).
/// `FLEXID_SEEDS=8 cargo test --release --test numerics ident_ekf::the_force_s_shape -- --nocapture`
#[test]
fn the_force_s_shape_inside_the_interval_shows_in_the_innovations_at_1_khz() {
    for seed in 0..seeds() {
        let s = builtin::draw("slow_drive", seed).unwrap();
        let records = run(&s);
        let guess = off_by_30_percent(&records[0]);
        let truth = records.last().unwrap().truth;
        let tau = s.drive.current_loop_time_constant_s;
        let mut line = format!("seed {seed}:");
        let mut nis = vec![];
        for loop_s in [Some(tau), None, Some(0.25 * tau)] {
            let mut cfg = EkfConfig::new(guess);
            cfg.noise.acc_noise_m_s2 = s.sensors.acc_noise_m_s2;
            cfg.noise.scale_resolution_m = s.sensors.scale_resolution_m;
            cfg.noise.force_noise_n = s.sensors.force_noise_n;
            cfg.noise.acc_bandwidth_hz = s.sensors.acc_bandwidth_hz;
            cfg.current_loop_time_constant_s = loop_s;
            let mut ekf = Ekf::new(cfg);
            let (mut sum, mut n) = (0.0, 0);
            for (k, r) in records.iter().enumerate() {
                ekf.update(&r.sample);
                if 2 * k > records.len() && k % 10 == 0 {
                    sum += ekf.estimate().figures.nis;
                    n += 1;
                }
            }
            let e = ekf.estimate();
            let mean = sum / n as f64;
            line += &format!(
                " | loop {loop_s:?}: NIS {mean:.3}, xi {:+.2} %",
                100.0 * (e.params.xi() / truth.xi - 1.0)
            );
            nis.push(mean);
        }
        println!("{line}");
        assert!(nis[0] < nis[1] && nis[1] < nis[2], "{line}");
    }
}

/// The accelerometer's one noise drives the TCP's motion (its input) and the row that
/// compares it with the spring (`docs/model.md` §13.1, `src/ident/ekf/acc_noise.rs`); with
/// the correlation followed, `Pe` is the error's covariance. One parked draw, 16 noise
/// seeds, 10 s: over the second half, the actual mean squared error of the deflection and
/// of its rate against `Pe`'s (measured 0.86-0.99 on draws 0-2), and the RMS of `wn`'s and
/// `xi`'s end errors against `√Pe` (measured 0.83 and 0.68 on draw 0; 0.40 and 0.37 with the
/// two noises taken as independent, as `P` takes them).
#[test]
fn the_estimate_s_error_covariance_follows_the_accelerometer_s_noise() {
    const RUNS: u64 = 16;
    let draw = |noise_seed: u64| {
        let mut s = builtin::draw("parked_prbs", 0).unwrap();
        s.seed = 1000 + noise_seed;
        s.duration_s = 10.0;
        s
    };
    let ends: Vec<[f64; 6]> = (0..RUNS)
        .map(|k| {
            let s = draw(k);
            let records = run(&s);
            let mut cfg = EkfConfig::new(off_by_30_percent(&records[0]));
            cfg.current_loop_time_constant_s =
                Some(s.drive.current_loop_time_constant_s).filter(|&t| t > 0.0);
            let mut ekf = Ekf::new(cfg);
            let (mut actual, mut stated) = ([0.0; 2], [0.0; 2]);
            for (i, r) in records.iter().enumerate() {
                ekf.update(&r.sample);
                if i < records.len() / 2 {
                    continue;
                }
                let (t, m, pe) = (r.truth, ekf.motion_state(), ekf.error_covariance());
                actual[0] += ((m[0] - m[1]) - (t.u - t.y)).powi(2);
                actual[1] += ((m[2] - m[3]) - (t.du - t.dy)).powi(2);
                stated[0] += pe[(0, 0)] + pe[(1, 1)] - 2.0 * pe[(0, 1)];
                stated[1] += pe[(2, 2)] + pe[(3, 3)] - 2.0 * pe[(2, 3)];
            }
            let (e, pe, t) = (
                ekf.estimate(),
                ekf.error_covariance(),
                records.last().unwrap().truth,
            );
            [
                actual[0] / stated[0],
                actual[1] / stated[1],
                (e.params.wn() / t.wn_rad_s).ln(),
                (e.params.xi() / t.xi).ln(),
                pe[(4, 4)],
                pe[(5, 5)],
            ]
        })
        .collect();
    let mean = |i: usize| ends.iter().map(|e| e[i]).sum::<f64>() / RUNS as f64;
    for (i, what) in [(0, "deflection"), (1, "deflection rate")] {
        let ratio = mean(i);
        println!("{what}: actual mean squared error / Pe's {ratio:.2}");
        assert!((0.75..=1.3).contains(&ratio), "{what}: {ratio:.2}");
    }
    for (i, what) in [(2, "wn"), (3, "xi")] {
        let rms = mean(i + 2).sqrt();
        let err = (ends.iter().map(|e| e[i] * e[i]).sum::<f64>() / RUNS as f64).sqrt();
        let ratio = err / rms;
        println!(
            "{what}: RMS end error {:.3} %, √Pe {:.3} %: {ratio:.2}",
            100.0 * err,
            100.0 * rms
        );
        assert!(
            (0.55..=1.3).contains(&ratio),
            "{what}: RMS error / √Pe {ratio:.2}"
        );
    }
}
