//! Recursive least squares against simulation truth, closed forms and real data.

use flexid::Sample;
use flexid::ident::rls::{RigidConfig, RigidRls, Rls, RlsConfig, RlsCore};
use flexid::ident::{Identifier, Status};
use flexid::model::ModalParams;
use flexid::sim::{Record, Scenario, Simulator, builtin};
use nalgebra::SVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common;
use common::ident::seeds;

fn run(s: &Scenario) -> Vec<Record> {
    Simulator::new(s).unwrap().collect()
}

fn off_by_30_percent(r: &Record) -> ModalParams {
    let t = r.truth;
    ModalParams::new(t.wn_rad_s * 1.3, t.xi * 1.3, t.m1_kg * 0.7, t.mu * 1.3).unwrap()
}

#[test]
fn rls_recovers_theta_exactly_from_noise_free_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let truth = SVector::from([2.5, -40.0, 1e3]);
    let mut core = RlsCore::new(
        SVector::from([1.0, 1.0, 1.0]),
        SVector::from([1.0, 10.0, 100.0]),
        0.999,
    );
    for _ in 0..20_000 {
        let phi = SVector::from([
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ]);
        core.update(&phi, phi.dot(&truth));
    }
    let err = (core.theta() - truth).component_div(&truth).amax();
    assert!(err < 1e-9, "relative error {err:e}");
}

/// Median and worst of `v`.
fn median_worst(mut v: Vec<f64>) -> [f64; 2] {
    assert!(!v.is_empty(), "FLEXID_SEEDS must be at least 1");
    v.sort_by(f64::total_cmp);
    [v[v.len() / 2], v[v.len() - 1]]
}

#[test]
fn parked_prbs_from_30_percent_off_converges_within_the_floors_in_3_s_over_seeds() {
    let mut errors: [Vec<f64>; 4] = Default::default();
    for seed in 0..seeds() {
        let mut s = builtin::draw("parked_prbs", seed).unwrap();
        s.duration_s = 3.0;
        let records = run(&s);
        let mut rls = Rls::new(
            RlsConfig::new(off_by_30_percent(&records[0])),
            s.sample_period_s,
        );
        for r in &records {
            rls.update(&r.sample);
        }
        let e = rls.estimate();
        let t = records.last().unwrap().truth;
        let err = [
            e.params.wn() / t.wn_rad_s - 1.0,
            e.params.xi() / t.xi - 1.0,
            e.params.m1() / t.m1_kg - 1.0,
            e.params.mu() / t.mu - 1.0,
        ];
        for (v, e) in errors.iter_mut().zip(err) {
            v.push(e.abs());
        }
    }
    // Measured over 20 draws, median / worst |error| in %: wn 0.13 / 0.79, xi 2.8 / 12.8,
    // M1 0.08 / 0.54, mu 0.31 / 1.44; the floors on the worst the old single-seed ones or
    // twice the worst, whichever is tighter (the one default seed's wn +0.31 % was the
    // figure quoted before).
    let floors = [0.01, 0.15, 0.011, 0.029];
    for (i, (v, floor)) in errors.into_iter().zip(floors).enumerate() {
        let [median, worst] = median_worst(v);
        println!(
            "RLS parked_prbs at 3 s, parameter {i}: median {:.3} %, worst {:.3} % over {} seeds",
            100.0 * median,
            100.0 * worst,
            seeds()
        );
        assert!(
            worst <= floor,
            "parameter {i}: worst {:.3} %",
            100.0 * worst
        );
    }
}

#[test]
fn traverse_tracks_the_moving_resonance_over_seeds() {
    let mut rms_all = vec![];
    for seed in 0..seeds() {
        let s = builtin::draw("traverse", seed).unwrap();
        let records = run(&s);
        let mut rls = Rls::new(
            RlsConfig::new(off_by_30_percent(&records[0])),
            s.sample_period_s,
        );
        let (mut sum, mut n) = (0.0, 0);
        for r in &records {
            rls.update(&r.sample);
            if r.truth.t >= 1.0 {
                sum += (rls.estimate().params.wn() / r.truth.wn_rad_s - 1.0).powi(2);
                n += 1;
            }
        }
        rms_all.push((sum / n as f64).sqrt());
    }
    let [median, worst] = median_worst(rms_all);
    println!(
        "RLS traverse: RMS relative wn error after 1 s, median {:.3} %, worst {:.3} % over {} seeds",
        100.0 * median,
        100.0 * worst,
        seeds()
    );
    // Measured over 20 draws: median 1.68 %, worst 2.06 % (one seed's 1.65 % quoted
    // before).
    assert!(worst <= 0.03, "worst {:.3} %", 100.0 * worst);
}

#[test]
fn without_excitation_rls_freezes_reports_it_and_stays_bounded() {
    // PRBS for 3 s, then the excitation stops and the axis sits still for 10 s.
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.duration_s = 13.0;
    if let flexid::sim::scenario::Excitation::Prbs { duration_s, .. } = &mut s.excitation[0] {
        *duration_s = Some(3.0);
    }
    let records = run(&s);
    let mut rls = Rls::new(
        RlsConfig::new(off_by_30_percent(&records[0])),
        s.sample_period_s,
    );
    let (excited, quiet) = records.split_at(30_000);
    for r in excited {
        rls.update(&r.sample);
    }
    let good = rls.estimate();
    let (p_force, p_mode) = rls.covariances();
    let mut statuses = vec![];
    for r in quiet {
        rls.update(&r.sample);
        statuses.push(rls.estimate().status);
    }
    let e = rls.estimate();
    let (q_force, q_mode) = rls.covariances();
    println!(
        "RLS after 10 s without excitation: {:?}, excitation {:.2} (threshold {}), wn moved {:+.4} %, mu {:+.4} %, covariance trace {:.3e} -> {:.3e}",
        e.status,
        e.figures.excitation,
        e.figures.excitation_threshold,
        100.0 * (e.params.wn() / good.params.wn() - 1.0),
        100.0 * (e.params.mu() / good.params.mu() - 1.0),
        p_mode.trace(),
        q_mode.trace()
    );
    // After the excitation has died out of the averaging window, the gate is closed.
    assert!(
        statuses[10_000..]
            .iter()
            .all(|s| *s == Status::InsufficientExcitation)
    );
    assert!((e.params.wn() / good.params.wn() - 1.0).abs() < 0.01);
    assert!((e.params.mu() / good.params.mu() - 1.0).abs() < 0.02);
    for (before, after) in [
        (p_force.trace(), q_force.trace()),
        (p_mode.trace(), q_mode.trace()),
    ] {
        assert!(
            after <= 10.0 * before,
            "covariance wound up: {before:e} -> {after:e}"
        );
    }
}

#[test]
fn covariance_stays_bounded_and_spd_on_hostile_input() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let mut rls = Rls::new(RlsConfig::new(p), 1e-4);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut t = 0.0;
    for k in 0..200_000 {
        t += 1e-4;
        let s = match (k / 20_000) % 4 {
            0 => Sample {
                t,
                u: rng.random_range(-1e-5..1e-5),
                f: rng.random_range(-100.0..100.0),
                ddy: Some(rng.random_range(-5.0..5.0)),
                y: None,
            },
            1 => Sample {
                t,
                u: 0.2,
                f: 3.0,
                ddy: Some(0.0),
                y: None,
            },
            2 => Sample {
                t,
                u: rng.random_range(-1e2..1e2),
                f: rng.random_range(-1e12..1e12),
                ddy: Some(rng.random_range(-1e8..1e8)),
                y: None,
            },
            _ => Sample {
                t,
                u: f64::NAN,
                f: 1.0,
                ddy: Some(f64::INFINITY),
                y: None,
            },
        };
        rls.update(&s);
        if k % 10_000 == 9_999 {
            let (a, b) = rls.covariances();
            for (name, trace, ok) in [
                ("force", a.trace(), a.cholesky().is_some()),
                ("mode", b.trace(), b.cholesky().is_some()),
            ] {
                assert!(
                    trace.is_finite() && trace <= 1e3 && ok,
                    "k={k}: {name} covariance trace {trace}"
                );
            }
            let e = rls.estimate();
            assert!(e.params.wn().is_finite() && e.std.wn_rad_s.is_finite());
        }
    }
}

/// The EMPS recordings (real data, `tests/data/emps/README.md`): `t_s,qm_m,qg_m,vir_V` and,
/// in the validation set, the force pulses `pulses_N`; motor force 35.15 N/V times `vir`.
fn emps(file: &str) -> Vec<(Sample, f64)> {
    let path = format!("{}/tests/data/emps/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            let s = Sample {
                t: v[0],
                u: v[1],
                f: 35.15 * v[3],
                ddy: None,
                y: None,
            };
            (s, v.get(4).copied().unwrap_or(0.0))
        })
        .collect()
}

fn emps_fit(records: &[(Sample, f64)]) -> RigidRls {
    let mut rigid = RigidRls::new(RigidConfig::default(), 1e-3);
    for (s, _) in records {
        rigid.update(s);
    }
    rigid
}

#[test]
fn real_emps_axis_rigid_fit_reproduces_the_published_values() {
    let rigid = emps_fit(&emps("emps_estimation.csv"));
    let (e, c) = (rigid.estimate(), rigid.check());
    println!(
        "EMPS (real data): M = {:.2} kg (published 95.11), Fv = {:.1} N s/m (203.5), Fc = {:.2} N (20.39), offset = {:.2} N (-3.16); check {c:?}",
        e.mt_kg, e.fv_n_s_per_m, e.fc_n, e.offset_n
    );
    // Measured: M -0.19 %, Fv -3.5 %, Fc +3.6 %, offset -3.16 N; the published values are
    // IDIM-LS's on a 100 Hz Butterworth, forward and backward (the RLS filters causally,
    // at 20 Hz).
    assert!((e.mt_kg / 95.1089 - 1.0).abs() < 0.01, "M {:.2}", e.mt_kg);
    assert!(
        (e.fv_n_s_per_m / 203.5034 - 1.0).abs() < 0.06,
        "Fv {:.1}",
        e.fv_n_s_per_m
    );
    assert!((e.fc_n / 20.3935 - 1.0).abs() < 0.06, "Fc {:.2}", e.fc_n);
    assert!(
        (e.offset_n + 3.1648).abs() < 0.3,
        "offset {:.2}",
        e.offset_n
    );
    // A rigid axis as far as the data show: one mass in both bands, the force explained
    // (measured: 94.59 kg below 5 Hz, residual 3.5 %).
    assert!(c.consistent(), "{c:?}");
    // Within its σ of the published mass.
    assert!(
        (e.mt_kg - 95.1089).abs() <= 2.0 * e.std[0],
        "M {:.2} ± {:.2}",
        e.mt_kg,
        e.std[0]
    );
}

/// The validation recording: the same axis with force pulses applied to the load, which
/// (the authors note) excited a flexibility the rigid model does not have. Fitted on its
/// own, it gives the estimation set's parameters: the model is the axis's, not the
/// recording's. Adding `pulses_N` to the motor force (either sign) leaves more of the force
/// unexplained (residual 5.8-6.1 % against 3.6 %): the drive's loop answers the pulses and
/// `vir` holds them already, so they are not added.
#[test]
fn real_emps_validation_recording_gives_the_estimation_fit() {
    let est = emps_fit(&emps("emps_estimation.csv")).estimate();
    let rigid = emps_fit(&emps("emps_validation_pulses.csv"));
    let (val, c) = (rigid.estimate(), rigid.check());
    println!(
        "EMPS validation recording: M = {:.2} kg (estimation set {:.2}), Fv = {:.1} ({:.1}), Fc = {:.2} ({:.2}), offset {:.2} ({:.2}); check {c:?}",
        val.mt_kg,
        est.mt_kg,
        val.fv_n_s_per_m,
        est.fv_n_s_per_m,
        val.fc_n,
        est.fc_n,
        val.offset_n,
        est.offset_n
    );
    // Measured: M 93.82 against 94.93 kg (-1.2 %; IDIM-LS on the two: 94.06 and 95.11),
    // Fv +4.4 %, Fc +1.5 %, residual 3.6 %.
    let rel = |a: f64, b: f64| (a / b - 1.0).abs();
    assert!(rel(val.mt_kg, est.mt_kg) < 0.02, "M {:.2}", val.mt_kg);
    assert!(rel(val.mt_kg, 95.1089) < 0.02, "M {:.2}", val.mt_kg);
    assert!(rel(val.fv_n_s_per_m, est.fv_n_s_per_m) < 0.08);
    assert!(rel(val.fc_n, est.fc_n) < 0.06);
    assert!((val.offset_n - est.offset_n).abs() < 0.5);
    assert!(c.consistent(), "{c:?}");
}

/// Stuck after travel (`reversals`' last 2.7 s: 80 N break-away against a 40 N PRBS), the
/// accelerometer's regressor flickers about its gate while the flexible mode learns on;
/// before, the RLS claimed trust in the brief moments every gate was open, with `xi` up
/// to 60 % low against a σ of 45 % (seed 18: 21 of 59 trusted looks in the run's last
/// quarter outside ±2σ). After such a lapse trust waits for the forgetting's memory of
/// excitation; while the slide travels the estimate stays trusted.
#[test]
fn after_a_lapse_while_stuck_trust_waits_for_a_memory_of_excitation() {
    let mut s = builtin::draw("reversals", 18).unwrap();
    s.duration_s = s.duration_s.min(10.0);
    let records = run(&s);
    let mut cfg = RlsConfig::new(off_by_30_percent(&records[0]));
    cfg.noise.scale_resolution_m = s.sensors.scale_resolution_m;
    cfg.noise.acc_noise_m_s2 = s.sensors.acc_noise_m_s2;
    cfg.noise.force_noise_n = s.sensors.force_noise_n;
    cfg.noise.acc_bandwidth_hz = s.sensors.acc_bandwidth_hz;
    let memory = cfg.forgetting_time_s;
    let mut rls = Rls::new(cfg, s.sample_period_s);
    let (mut trusted_travelling, mut trusted_tail, mut missed) = (0, 0, 0);
    let mut last_lapse = f64::NEG_INFINITY;
    let mut last_fast = f64::NEG_INFINITY;
    let mut trusted_stopped = 0;
    for r in &records {
        rls.update(&r.sample);
        let (t, e) = (r.truth, rls.estimate());
        if t.du.abs() > 0.02 {
            last_fast = t.t;
        }
        // A lapse: some regressor under its gate, the slide stopped after travel.
        if e.figures.excitation < e.figures.excitation_threshold && t.t - last_fast > 0.1 {
            last_lapse = t.t;
        }
        if !e.status.is_trusted() {
            continue;
        }
        if t.du.abs() > 0.02 {
            trusted_travelling += 1;
        }
        if t.t > 0.75 * s.duration_s {
            trusted_tail += 1;
            missed += usize::from((e.params.xi() - t.xi).abs() > 2.0 * e.std.xi);
            // Trusted while stopped after travel only a memory after the last lapse.
            if t.t - last_fast > 0.1 {
                trusted_stopped += 1;
                assert!(
                    t.t - last_lapse >= memory - 1e-3,
                    "t {:.3}: trusted {:.3} s after a lapse",
                    t.t,
                    t.t - last_lapse
                );
            }
        }
    }
    assert!(
        trusted_travelling > 1000,
        "{trusted_travelling} trusted samples while travelling"
    );
    eprintln!(
        "trusted: travelling {trusted_travelling}, tail {trusted_tail} ({missed} missed), stopped {trusted_stopped}"
    );
    assert!(
        missed * 10 <= trusted_tail,
        "xi outside ±2σ in {missed} of {trusted_tail} trusted samples of the last quarter"
    );
}

/// The rigid fit on a flexible axis (no accelerometer given): its mass is right within its
/// ±2σ, or its check says the rigid model does not hold — over 20 random draws each of the
/// parked axis under a PRBS (the flexible mode excited: a rigid fit 4-10 % heavy), a
/// traverse, reversals and a load change. Where the fit is good the check is quiet.
#[test]
fn the_rigid_fit_is_right_within_its_sigma_or_says_the_axis_is_not_rigid() {
    println!("| scenario | seed | fn Hz | Mt error % | z | low band kg | residual % | holds |");
    let mut parked_flagged = 0;
    for name in [
        "parked_prbs",
        "traverse",
        "reversals",
        "load_change",
        "parked_vertical",
    ] {
        let (mut flagged, mut worst_trusted) = (0, 0.0_f64);
        // `parked_vertical`: the parked draws with a constant 800 N on the force (an axis
        // carrying its weight, or a biased sensor): flagged as often.
        let (scenario, offset) = match name {
            "parked_vertical" => ("parked_prbs", 800.0),
            other => (other, 0.0),
        };
        for seed in 0..20 {
            let mut s = builtin::draw(scenario, seed).unwrap();
            s.duration_s = s.duration_s.min(10.0);
            let records = run(&s);
            let mut rigid = RigidRls::new(RigidConfig::default(), s.sample_period_s);
            for r in &records {
                rigid.update(&Sample {
                    ddy: None,
                    f: r.sample.f + offset,
                    ..r.sample
                });
            }
            let (e, c) = (rigid.estimate(), rigid.check());
            let t = records.last().unwrap().truth;
            let mt = t.m1_kg * (1.0 + t.mu);
            let z = (e.mt_kg - mt) / e.std[0];
            println!(
                "| {name} | {seed} | {:.1} | {:+.2} | {z:+.1} | {:.2} | {:.1} | {} |",
                t.wn_rad_s / (2.0 * std::f64::consts::PI),
                100.0 * (e.mt_kg / mt - 1.0),
                c.mt_kg,
                100.0 * c.residual.unwrap_or(f64::NAN),
                c.consistent()
            );
            if c.consistent() {
                worst_trusted = worst_trusted.max(z.abs());
                assert!(
                    z.abs() <= 2.0,
                    "{name} seed {seed}: Mt {:.2} kg against {mt:.2}, {z:+.1} σ, and the check holds ({c:?})",
                    e.mt_kg
                );
            } else {
                flagged += 1;
            }
        }
        println!(
            "{name}: {flagged} of 20 flagged, worst |z| where the check holds {worst_trusted:.1}"
        );
        // Measured: parked 17 of 20 flagged, with 800 N on the force as many, the traverses
        // and reversals none (their fits are 0.3-3.8 % heavy and covered), load_change 13.
        if name == "parked_prbs" {
            parked_flagged = flagged;
        }
        match name {
            "traverse" | "reversals" => assert_eq!(flagged, 0, "{name}: false alarms"),
            "parked_prbs" => assert!(flagged >= 10, "parked: {flagged} flagged"),
            "parked_vertical" => assert_eq!(
                flagged, parked_flagged,
                "a constant force changes what is flagged"
            ),
            _ => {}
        }
    }
}

/// Before its flexible mode has learnt anything (a recording whose accelerometer never
/// rises over its gate), the RLS states the prior's σ, not the zero of an empty residual:
/// found by the property test's random runs (`step_impact`, wn reported 36 % off with σ 0).
#[test]
fn before_any_update_the_sigma_is_the_prior_s_not_zero() {
    let guess = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let mut rls = Rls::new(RlsConfig::new(guess), 1e-4);
    let quiet = builtin::by_name("parked_quiet").unwrap();
    for r in run(&Scenario {
        duration_s: 0.5,
        ..quiet
    }) {
        rls.update(&r.sample);
    }
    let e = rls.estimate();
    let rel = [
        e.std.wn_rad_s / e.params.wn(),
        e.std.xi / e.params.xi(),
        e.std.m1_kg / e.params.m1(),
        e.std.mu / e.params.mu(),
    ];
    println!("{:?}: relative σ {rel:.3?}", e.status);
    assert_eq!(e.status, Status::InsufficientExcitation);
    // The regressions start with a relative uncertainty of about 1 on each coefficient.
    for (i, r) in rel.iter().enumerate() {
        assert!(r.is_finite() && *r >= 0.2, "parameter {i}: relative σ {r}");
    }
}

/// Issue 15: `converged` asks, as the EKF's does of its NIS, that the residuals be
/// consistent. A weak periodic force on the TCP (1.6 N at 120 Hz from 4 s, on the parked
/// PRBS axis) lifts the flexible mode's residual ratio to 3-4.6, under the 12 at which
/// the RLS becomes `disturbed`: before the check it said `converged` on 21 of those looks
/// (of 183), now on none; the ratio is printed, and the case is asserted to occur.
#[test]
fn converged_needs_consistent_residuals() {
    use flexid::sim::scenario::TcpForce;
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.tcp_forces = vec![TcpForce::Cutting {
        start_s: 4.0,
        duration_s: 6.0,
        mean_n: 0.0,
        amplitude_n: 1.6,
        frequency_hz: 120.0,
    }];
    let records: Vec<Record> = Simulator::new(&s).unwrap().collect();
    let guess = common::ident::off_by_30_percent(&records[0].truth);
    let mut rls = Rls::new(RlsConfig::new(guess), s.sample_period_s);
    let threshold = RlsConfig::new(guess).disturbed_ratio_below;
    let (mut high, mut converged_high, mut highest) = (0, 0, 0.0f64);
    for (k, r) in records.iter().enumerate() {
        rls.update(&r.sample);
        if k % 100 == 0 && r.truth.t > 2.0 {
            let e = rls.estimate();
            highest = highest.max(e.figures.nis);
            if e.figures.nis >= threshold {
                high += 1;
                converged_high += usize::from(e.status == Status::Converged);
            }
        }
    }
    println!(
        "residual ratio up to {highest:.1}; {high} looks at or above {threshold}, {converged_high} of them converged"
    );
    assert!(
        high >= 50,
        "the weak force should lift the ratio: {high} looks"
    );
    assert_eq!(converged_high, 0);
}

/// At 1 kHz (`docs/model.md` §8.1): the corner kept at a twelfth of the sample rate, and
/// the force filtered as the current loop gives it, the RLS's damping and masses are right
/// over draws of `slow_drive` (0.2 ms current loop, 300 Hz accelerometer) with quiet
/// sensors, where their σ is small and any bias shows. The force taken as linear between
/// samples is printed beside it and must be worse (what the figure of the loop buys), and
/// so must the damping with the corner at three times the resonance, as it was (150-250
/// Hz here). Measured over 20 draws (session 17): with the loop `M1` -0.23…+0.14 %, `mu`
/// -0.54…+0.49 %, `xi` mean +0.3 %, every |z| ≤ 1.5; linear `mu` up to +5.1 %; the old
/// corner's `xi` mean +2.3 %, |z| up to 9.
/// `FLEXID_SEEDS=20 cargo test --release --test numerics ident_rls::at_1_khz -- --nocapture`
#[test]
fn at_1_khz_the_rls_s_damping_and_masses_are_right_given_the_current_loop() {
    let n = seeds();
    let (mut worst_m1, mut worst_mu, mut worst_z, mut xi_sum) = (0.0f64, 0.0f64, 0.0f64, 0.0);
    let mut worst_mu_linear = 0.0f64;
    let (mut old_xi_sum, mut old_worst_z) = (0.0, 0.0f64);
    for seed in 0..n {
        let mut s = builtin::draw("slow_drive", seed).unwrap();
        s.sensors.acc_noise_m_s2 = 0.02;
        s.sensors.force_noise_n = 0.3;
        s.sensors.scale_resolution_m = 1e-9;
        s.sensors.acc_bias_m_s2 = 0.0;
        let records = run(&s);
        let truth = records.last().unwrap().truth;
        let guess = off_by_30_percent(&records[0]);
        let mut cfg = RlsConfig::new(guess);
        cfg.noise.acc_noise_m_s2 = 0.02;
        cfg.noise.force_noise_n = 0.3;
        cfg.noise.scale_resolution_m = 1e-9;
        cfg.noise.acc_bandwidth_hz = s.sensors.acc_bandwidth_hz;
        let mut linear = Rls::new(cfg.clone(), s.sample_period_s);
        cfg.current_loop_time_constant_s = Some(s.drive.current_loop_time_constant_s);
        let old_corner = RlsConfig {
            svf_corner_hz: Some(3.0 * guess.resonance_rad_s() / (2.0 * std::f64::consts::PI)),
            ..cfg.clone()
        };
        let mut old = Rls::new(old_corner, s.sample_period_s);
        // The same samples stamped from an epoch (1.7e9 s: the stamps' rounding is some
        // 2e-4 of the period, which must not take the force's shape away).
        let mut epoch = Rls::new(cfg.clone(), s.sample_period_s);
        let mut rls = Rls::new(cfg, s.sample_period_s);
        for r in &records {
            rls.update(&r.sample);
            linear.update(&r.sample);
            old.update(&r.sample);
            epoch.update(&Sample {
                t: r.sample.t + 1.7e9,
                ..r.sample
            });
        }
        let m1_epoch = epoch.estimate().params.m1();
        assert!(
            (m1_epoch / rls.estimate().params.m1() - 1.0).abs() < 5e-4,
            "seed {seed}: M1 {m1_epoch} from an epoch, {} from zero",
            rls.estimate().params.m1()
        );
        let o = old.estimate();
        old_xi_sum += 100.0 * (o.params.xi() / truth.xi - 1.0);
        old_worst_z = old_worst_z.max(((o.params.xi() - truth.xi) / o.std.xi).abs());
        let (e, l) = (rls.estimate(), linear.estimate());
        let p = e.params;
        let err = |v: f64, t: f64| 100.0 * (v / t - 1.0);
        let z = (p.xi() - truth.xi) / e.std.xi;
        println!(
            "seed {seed}: {:?} wn {:+.2} % xi {:+.2} % (z {z:+.1}) M1 {:+.2} % mu {:+.2} %; force linear: M1 {:+.2} % mu {:+.2} %",
            e.status,
            err(p.wn(), truth.wn_rad_s),
            err(p.xi(), truth.xi),
            err(p.m1(), truth.m1_kg),
            err(p.mu(), truth.mu),
            err(l.params.m1(), truth.m1_kg),
            err(l.params.mu(), truth.mu),
        );
        assert_eq!(e.status, Status::Converged, "seed {seed}");
        worst_m1 = worst_m1.max(err(p.m1(), truth.m1_kg).abs());
        worst_mu = worst_mu.max(err(p.mu(), truth.mu).abs());
        worst_mu_linear = worst_mu_linear.max(err(l.params.mu(), truth.mu).abs());
        worst_z = worst_z.max(z.abs());
        xi_sum += err(p.xi(), truth.xi);
    }
    let xi_mean = xi_sum / n as f64;
    let old_xi_mean = old_xi_sum / n as f64;
    println!(
        "worst M1 {worst_m1:.2} %, mu {worst_mu:.2} % (linear {worst_mu_linear:.2} %), xi |z| {worst_z:.1}, xi mean {xi_mean:+.2} % (old corner {old_xi_mean:+.2} %, |z| up to {old_worst_z:.1})"
    );
    // Twice the worst measured over 20 draws, and the damping within 2.5σ (1.5 measured).
    assert!(worst_m1 <= 0.5, "M1 {worst_m1:.2} %");
    assert!(worst_mu <= 1.0, "mu {worst_mu:.2} %");
    assert!(worst_z <= 2.5, "xi |z| {worst_z:.1}");
    assert!(xi_mean.abs() <= 1.0, "xi mean {xi_mean:+.2} %");
    assert!(
        worst_mu_linear > 2.0 * worst_mu,
        "linear mu {worst_mu_linear:.2} %"
    );
    assert!(
        old_xi_mean >= 1.0 && old_worst_z > 2.5,
        "old corner: xi mean {old_xi_mean:+.2} %, |z| {old_worst_z:.1}"
    );
}
