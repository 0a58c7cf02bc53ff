//! The observer on the simulated axis: TCP position and acceleration against simulation
//! truth, the paper's weaker variants, hot swap, figure 5, and the closed loop (table 1 is
//! in `tests/numerics/table1.rs`).

use flexid::Sample;
use flexid::model::ModalParams;
use flexid::observer::sensitivity::{DEFAULT_ERRORS, Parameter, sensitivity};
use flexid::observer::{GainDesign, ObserverFeedback, ObserverSet, ObserverSlot, TcpObserver};
use flexid::report::experiments::variants::{TcpOnlyObserver, Variant, VariantNoise};
use flexid::sim::scenario::TcpForce;
use flexid::sim::{Record, Scenario, Simulator, builtin};
use std::sync::Arc;

const T: f64 = 1e-4;

use crate::common;
use common::ident::seeds;

fn run(s: &Scenario) -> Vec<Record> {
    Simulator::new(s).unwrap().collect()
}

fn true_params(r: &Record) -> ModalParams {
    let t = r.truth;
    ModalParams::new(t.wn_rad_s, t.xi, t.m1_kg, t.mu).unwrap()
}

fn std(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn observer(p: ModalParams, u0: f64) -> TcpObserver {
    TcpObserver::new(
        ObserverSet::design(p, T, &GainDesign::default()).unwrap(),
        u0,
    )
}

/// Errors of the TCP position and acceleration estimates (`C x̂`), and the deflection
/// `u - y`, after the first 0.2 s; then the error of the acceleration with the residual.
fn errors(records: &[Record], obs: &mut TcpObserver) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut ey, mut ea, mut d, mut et) = (vec![], vec![], vec![], vec![]);
    for r in records {
        let e = obs.step(&r.sample);
        if r.truth.t >= 0.2 {
            ey.push(e.y - r.truth.y);
            ea.push(e.ddy - r.truth.ddy);
            d.push(r.truth.u - r.truth.y);
            et.push(e.ddy_total - r.truth.ddy);
        }
    }
    (ey, ea, d, et)
}

#[test]
fn step_impact_deflection_error_falls_by_more_than_70_percent() {
    let s = builtin::by_name("step_impact").unwrap();
    let records = run(&s);
    let mut obs = observer(true_params(&records[0]), s.setpoint.start_m);
    let (ey, ea, d, et) = errors(&records, &mut obs);
    let ratio = std(&ey) / std(&d);
    let acc = std(&ea) / s.sensors.acc_noise_m_s2;
    let total = std(&et) / s.sensors.acc_noise_m_s2;
    println!(
        "step_impact: std(ŷ-y) = {:.3e} m, std(u-y) = {:.3e} m, ratio {ratio:.3} \
         ({:.0} % less); std(ŷ''-y'') = {acc:.2} accelerometer sigma (impact force unknown), \
         {total:.2} with the residual",
        std(&ey),
        std(&d),
        100.0 * (1.0 - ratio)
    );
    assert!(ratio <= 0.3, "ratio {ratio}");
    // The TCP acceleration through the impact (measured 1.87 accelerometer σ, 1.71 with
    // the low-passed residual): the unknown force costs about twice the sensor's noise,
    // and the residual takes some of it back.
    assert!(
        (1.5..=2.3).contains(&acc),
        "C x̂'' error {acc:.2} σ (1.87 measured)"
    );
    assert!(
        total < acc && total >= 1.3,
        "with the residual {total:.2} σ (1.71 measured), without {acc:.2}"
    );
}

/// Issue 17: the two headline figures above over `FLEXID_SEEDS` random draws of the plant
/// (`builtin::draw`: 25-60 Hz, 30-80 kg, mu 0.3-1.0, xi 0.02-0.08, forces and noise), the
/// observer designed on each draw's true parameters: `step_impact`'s deflection error
/// against the scale's (`std(ŷ - y) / std(u - y)`, 0.165 on the built-in one) and
/// `parked_prbs`'s TCP acceleration error in accelerometer σ (0.211); median and worst
/// printed. Over 20 draws: the deflection ratio median 0.256, worst 0.406 — "70 % less"
/// holds for the median plant, not for a light headstock (`mu` 0.31-0.42: 0.30-0.41; the
/// unknown impact moves a light TCP more); the acceleration median 0.187, worst 0.270 σ.
/// Asserted: the median ratio at most 0.3, every draw at most 0.5, the acceleration at most
/// 0.5 σ on every draw.
#[test]
fn the_observer_s_figures_hold_over_random_plants() {
    let (mut ratios, mut accs) = (vec![], vec![]);
    for seed in 0..seeds() {
        let s = builtin::draw("step_impact", seed).unwrap();
        let records = run(&s);
        let mut obs = observer(true_params(&records[0]), s.setpoint.start_m);
        let (ey, _, d, _) = errors(&records, &mut obs);
        ratios.push(std(&ey) / std(&d));
        let s = builtin::draw("parked_prbs", seed).unwrap();
        let records = run(&Scenario {
            duration_s: 3.0,
            ..s.clone()
        });
        let mut obs = observer(true_params(&records[0]), s.setpoint.start_m);
        let (_, ea, _, _) = errors(&records, &mut obs);
        accs.push(std(&ea) / s.sensors.acc_noise_m_s2);
        println!(
            "seed {seed} ({:.1} Hz, xi {:.3}, M1 {:.0} kg, mu {:.2}): step_impact ratio {:.3}, parked_prbs acceleration {:.3} σ",
            records[0].truth.wn_rad_s / std::f64::consts::TAU,
            records[0].truth.xi,
            records[0].truth.m1_kg,
            records[0].truth.mu,
            ratios.last().unwrap(),
            accs.last().unwrap()
        );
    }
    let summary = |v: &[f64]| {
        let mut a = v.to_vec();
        a.sort_by(f64::total_cmp);
        (a[a.len() / 2], a[a.len() - 1])
    };
    let ((rm, rw), (am, aw)) = (summary(&ratios), summary(&accs));
    println!(
        "over {} draws: step_impact ratio median {rm:.3}, worst {rw:.3}; parked_prbs acceleration median {am:.3}, worst {aw:.3} σ",
        ratios.len()
    );
    assert!(
        rm <= 0.3,
        "step_impact ratio median {rm} (0.256 measured over 20)"
    );
    assert!(
        rw <= 0.5,
        "step_impact ratio worst {rw} (0.406 measured over 20)"
    );
    assert!(aw <= 0.5, "parked_prbs acceleration worst {aw}");
}

#[test]
fn tcp_acceleration_estimate_is_quieter_than_the_accelerometer() {
    let s = builtin::by_name("parked_prbs").unwrap();
    let records = run(&s);
    let mut obs = observer(true_params(&records[0]), s.setpoint.start_m);
    let (_, ea, _, et) = errors(&records, &mut obs);
    let ratio = std(&ea) / s.sensors.acc_noise_m_s2;
    let total = std(&et) / s.sensors.acc_noise_m_s2;
    let raw: Vec<f64> = records
        .iter()
        .map(|r| r.sample.ddy.unwrap() - r.truth.ddy)
        .collect();
    println!(
        "parked_prbs: std(ŷ''-y'') = {:.4} m/s², {ratio:.3} of the accelerometer noise (raw {:.3}); {total:.3} with the residual",
        std(&ea),
        std(&raw) / s.sensors.acc_noise_m_s2
    );
    assert!(ratio <= 0.5, "ratio {ratio}");
    assert!(total <= 0.5, "with the residual {total}");
}

/// The lag (in samples, 0..=max) that best aligns `estimate` with `truth`.
fn best_lag(estimate: &[f64], truth: &[f64], max: usize) -> usize {
    (0..=max)
        .min_by(|&a, &b| {
            let err = |k: usize| -> f64 {
                truth[..truth.len() - k]
                    .iter()
                    .zip(&estimate[k..])
                    .map(|(t, e)| (e - t).powi(2))
                    .sum()
            };
            err(a).total_cmp(&err(b))
        })
        .unwrap()
}

/// A constant 100 N force on the TCP from 0.5 s on, the parked axis held by the
/// controller, no excitation: 3 s.
fn static_tcp_force() -> Scenario {
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.excitation.clear();
    s.duration_s = 3.0;
    s.tcp_forces = vec![TcpForce::Step {
        t_s: 0.5,
        force_n: 100.0,
    }];
    s
}

#[test]
fn equation_3_sees_static_deflection_and_reacts_without_the_delay_of_equation_1() {
    let s = static_tcp_force();
    let records = run(&s);
    let p = true_params(&records[0]);
    let mut eq3 = observer(p, s.setpoint.start_m);
    let mut eq1 = TcpOnlyObserver::new(
        Variant::AccelerometerCorrection,
        p,
        T,
        VariantNoise::default(),
        s.setpoint.start_m,
    )
    .unwrap();
    let tail = records.len() - 5000;
    let (mut d3, mut d1, mut d) = (vec![], vec![], vec![]);
    for r in &records {
        let (a, b) = (eq3.step(&r.sample), eq1.step(&r.sample));
        d3.push(r.sample.u - a.y);
        d1.push(r.sample.u - b.y);
        d.push(r.truth.u - r.truth.y);
    }
    let seen = |est: &[f64]| mean(&est[tail..]) / mean(&d[tail..]);
    println!(
        "static deflection {:.2} µm: equation (3) sees {:.0} %, equation (1)/(2) {:.0} %",
        mean(&d[tail..]) * 1e6,
        100.0 * seen(&d3),
        100.0 * seen(&d1)
    );
    assert!(seen(&d3) > 0.5, "equation (3) sees {}", seen(&d3));
    assert!(
        seen(&d1).abs() < 0.05,
        "equation (1)/(2) sees {}",
        seen(&d1)
    );

    // The impact: equation (1)/(2) learns of the unknown force only through its
    // correction, so it lags and errs more.
    let s = builtin::by_name("step_impact").unwrap();
    let records = run(&s);
    let p = true_params(&records[0]);
    let mut eq3 = observer(p, s.setpoint.start_m);
    let mut eq1 = TcpOnlyObserver::new(
        Variant::AccelerometerCorrection,
        p,
        T,
        VariantNoise::default(),
        s.setpoint.start_m,
    )
    .unwrap();
    let (mut y3, mut y1, mut y) = (vec![], vec![], vec![]);
    for r in records.iter() {
        let (a, b) = (eq3.step(&r.sample), eq1.step(&r.sample));
        if (1.2..1.3).contains(&r.truth.t) {
            y3.push(r.truth.u - a.y);
            y1.push(r.truth.u - b.y);
            y.push(r.truth.u - r.truth.y);
        }
    }
    let (lag3, lag1) = (best_lag(&y3, &y, 100), best_lag(&y1, &y, 100));
    let e3: Vec<f64> = y3.iter().zip(&y).map(|(a, b)| a - b).collect();
    let e1: Vec<f64> = y1.iter().zip(&y).map(|(a, b)| a - b).collect();
    println!(
        "after the impact: deflection estimate lags by {lag3} samples (equation 3) and \
         {lag1} samples (equation 1/2); error std {:.3e} vs {:.3e} m",
        std(&e3),
        std(&e1)
    );
    // Measured 10 and 25 samples (1 and 2.5 ms).
    assert!(
        (5..=15).contains(&lag3),
        "equation (3) lags {lag3} samples (10 measured)"
    );
    assert!(
        (18..=35).contains(&lag1) && lag1 >= 2 * lag3,
        "equation (1)/(2) lags {lag1} samples (25 measured), equation (3) {lag3}"
    );
    assert!(std(&e1) > 2.0 * std(&e3));
}

#[test]
fn classical_equation_7_needs_the_tcp_encoder_and_misses_the_impact_acceleration() {
    let s = builtin::by_name("step_impact").unwrap();
    let records = run(&s);
    let p = true_params(&records[0]);
    let mut eq7 = TcpOnlyObserver::new(
        Variant::Classical,
        p,
        T,
        VariantNoise::default(),
        s.setpoint.start_m,
    )
    .unwrap();
    let mut eq3 = observer(p, s.setpoint.start_m);
    // During the impact, the estimated acceleration of equation (7) lacks P/M2.
    let (mut a7, mut a3, mut a) = (vec![], vec![], vec![]);
    for r in &records {
        let (x7, x3) = (eq7.step(&r.sample), eq3.step(&r.sample));
        if (1.2..1.202).contains(&r.truth.t) {
            a7.push(x7.ddy);
            a3.push(x3.ddy);
            a.push(r.truth.ddy);
        }
    }
    let peak = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    println!(
        "impact: peak TCP acceleration {:.2} m/s², equation (7) estimate {:.2}, equation (3) {:.2}",
        peak(&a),
        peak(&a7),
        peak(&a3)
    );
    assert!(peak(&a7) < 0.5 * peak(&a));
    // Without the encoder it has nothing to correct with: it drifts with the scale only.
    let mut blind = TcpOnlyObserver::new(
        Variant::Classical,
        p,
        T,
        VariantNoise::default(),
        s.setpoint.start_m,
    )
    .unwrap();
    let e = blind.step(&Sample {
        y: None,
        ..records[0].sample
    });
    assert_eq!(e.innovation[0], 0.0);
}

#[test]
fn swapping_in_the_same_matrices_changes_no_estimate() {
    let s = Scenario {
        duration_s: 1.0,
        ..builtin::by_name("parked_prbs").unwrap()
    };
    let records = run(&s);
    let p = true_params(&records[0]);
    let set = ObserverSet::design(p, T, &GainDesign::default()).unwrap();
    let mut plain = TcpObserver::new(set.clone(), s.setpoint.start_m);
    let slot = ObserverSlot::new(set);
    let mut swapped = TcpObserver::with_slot(slot.clone(), s.setpoint.start_m);
    for (k, r) in records.iter().enumerate() {
        if k % 1000 == 500 {
            slot.publish(ObserverSet::design(p, T, &GainDesign::default()).unwrap());
        }
        let (a, b) = (plain.step(&r.sample), swapped.step(&r.sample));
        assert_eq!(
            (a.y.to_bits(), a.ddy.to_bits(), a.ddy_total.to_bits()),
            (b.y.to_bits(), b.ddy.to_bits(), b.ddy_total.to_bits()),
            "sample {k}"
        );
    }
    assert_eq!(swapped.swaps(), 10);
    assert_eq!(swapped.set().version, 11);
}

#[test]
fn swapping_across_a_10_percent_change_of_wn_leaves_no_transient() {
    let s = builtin::by_name("parked_prbs").unwrap();
    let records = run(&s);
    let p = true_params(&records[0]);
    let before = ModalParams::new(p.wn() * 0.95, p.xi(), p.m1(), p.mu()).unwrap();
    let after = ModalParams::new(p.wn() * 1.05, p.xi(), p.m1(), p.mu()).unwrap();
    let slot = ObserverSlot::new(ObserverSet::design(before, T, &GainDesign::default()).unwrap());
    let mut obs = TcpObserver::with_slot(slot.clone(), s.setpoint.start_m);
    // An observer that had the new matrices all along: its error is the normal error.
    let mut reference = observer(after, s.setpoint.start_m);
    let swap_k = 50_000;
    let (mut transient, mut normal, mut before_swap) = (0.0f64, 0.0f64, 0.0f64);
    for (k, r) in records.iter().enumerate() {
        if k == swap_k {
            slot.publish(ObserverSet::design(after, T, &GainDesign::default()).unwrap());
        }
        let (e, e_ref) = (obs.step(&r.sample), reference.step(&r.sample));
        let window = swap_k..swap_k + 1000;
        if window.contains(&k) {
            transient = transient.max((e.y - r.truth.y).abs());
            normal = normal.max((e_ref.y - r.truth.y).abs());
        }
        if (swap_k - 10_000..swap_k).contains(&k) {
            before_swap = before_swap.max((e.y - r.truth.y).abs());
        }
    }
    println!(
        "swap wn ×1.105: max |ŷ-y| over 0.1 s after {transient:.3e} m; normal error \
         (new matrices all along) {normal:.3e} m; before the swap {before_swap:.3e} m"
    );
    assert_eq!(obs.swaps(), 1);
    assert!(
        transient <= normal.max(before_swap),
        "transient {transient:e}"
    );
}

#[test]
fn sets_published_from_another_thread_are_picked_up_at_sample_boundaries() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let slot = ObserverSlot::new(ObserverSet::design(p, T, &GainDesign::default()).unwrap());
    let mut obs = TcpObserver::with_slot(slot.clone(), 0.0);
    let publisher = {
        let slot = Arc::clone(&slot);
        std::thread::spawn(move || {
            for i in 1..=20 {
                let q = ModalParams::from_fn_hz(40.0 + i as f64, 0.05, 50.0, 0.6).unwrap();
                slot.publish(ObserverSet::design(q, T, &GainDesign::default()).unwrap());
            }
        })
    };
    let mut versions = vec![];
    let sample = Sample {
        t: 0.0,
        u: 0.0,
        f: 0.0,
        ddy: Some(0.0),
        y: None,
    };
    while versions.last() != Some(&21) {
        let e = obs.step(&sample);
        assert!((e.version as usize) >= versions.last().copied().unwrap_or(1) as usize);
        versions.push(e.version);
        if versions.len() > 50_000_000 {
            panic!("never saw the last version");
        }
        if publisher.is_finished() && slot.version() == 21 {
            let e = obs.step(&sample);
            versions.push(e.version);
        }
    }
    publisher.join().unwrap();
    assert_eq!(obs.set().params.fn_hz().round(), 60.0);
    assert!(obs.swaps() >= 1 && obs.swaps() <= 20);
}

#[test]
fn figure_5_the_estimate_is_far_more_sensitive_to_wn_than_to_the_masses() {
    let s = builtin::by_name("step_impact").unwrap();
    let records = run(&s);
    let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    let p = true_params(&records[0]);
    let table = sensitivity(
        &samples,
        p,
        T,
        &GainDesign::default(),
        &DEFAULT_ERRORS,
        2000,
    )
    .unwrap();
    println!(
        "figure 5 on step_impact (ratio of error std, 1 = no loss):\n{}",
        table.to_text()
    );
    let row = |q: Parameter| table.rows.iter().find(|r| r.parameter == q).unwrap();
    let at = |q: Parameter, e: f64| {
        let i = DEFAULT_ERRORS.iter().position(|&x| x == e).unwrap();
        row(q).ratio[i].unwrap()
    };
    for e in DEFAULT_ERRORS {
        // Mass errors cost much less than the same wn error (1.5 times the ratio from 20 %
        // to 30 %; at ±50 % still less).
        let margin = if (0.2..=0.3).contains(&e.abs()) {
            1.5
        } else {
            1.0
        };
        for m in [Parameter::M1, Parameter::M2] {
            let (rm, rw) = (at(m, e), at(Parameter::Wn, e));
            assert!(rm > margin * rw, "{m:?} at {e}: {rm} vs wn {rw}");
        }
    }
    for m in [Parameter::M1, Parameter::M2] {
        assert!(
            at(m, -0.1) > 0.5 && at(m, 0.1) > 0.5,
            "{m:?} stays high at ±10 %"
        );
    }
    assert!(at(Parameter::Wn, -0.2) < 0.3, "wn falls fast");
    // Without the TCP reference the table says how far the estimate moves instead.
    let blind: Vec<Sample> = samples.iter().map(|s| Sample { y: None, ..*s }).collect();
    let t2 = sensitivity(&blind, p, T, &GainDesign::default(), &DEFAULT_ERRORS, 2000).unwrap();
    assert!(t2.baseline_error_m.is_none());
    assert!(t2.rows[0].shift_m.iter().all(|v| v.unwrap() > 0.0));
}

#[test]
fn estimated_tcp_position_feedback_cuts_the_tcp_error_after_the_impact() {
    let s = builtin::by_name("step_impact").unwrap();
    let p = true_params(
        &run(&Scenario {
            duration_s: 1e-3,
            ..s.clone()
        })[0],
    );
    let tcp_error = |use_observer: bool| {
        let mut fb = ObserverFeedback::new(observer(p, s.setpoint.start_m), use_observer, false);
        let mut sim = Simulator::new(&s).unwrap();
        let mut e = vec![];
        while sim.position() < sim.len() {
            let r = if use_observer {
                sim.step_with(&mut fb)
            } else {
                sim.step()
            };
            // Include the observer's cost too: it must have run on every sample.
            if (1.2..1.7).contains(&r.truth.t) {
                e.push(r.truth.y - 0.101);
            }
        }
        (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
    };
    let (scale, estimated) = (tcp_error(false), tcp_error(true));
    println!(
        "TCP error rms over 0.5 s after the impact: scale feedback {scale:.3e} m, estimated TCP feedback {estimated:.3e} m"
    );
    assert!(estimated < scale);
}

#[test]
fn the_tcp_acceleration_with_the_residual_follows_a_tcp_force_step() {
    // Parked, 100 N on the TCP from 0.5 s: once settled the true TCP acceleration is zero;
    // the spring acceleration C x̂ is not (it reads the deflection P causes), C x̂ plus the
    // low-passed accelerometer residual is.
    let mut s = builtin::by_name("step_impact").unwrap();
    s.setpoint.segments.clear();
    s.tcp_forces = vec![TcpForce::Step {
        t_s: 0.5,
        force_n: 100.0,
    }];
    s.duration_s = 1.5;
    let records = run(&s);
    let p = true_params(&records[0]);
    let mut obs = observer(p, s.setpoint.start_m);
    let (mut total, mut spring) = (vec![], vec![]);
    for r in &records {
        let e = obs.step(&r.sample);
        if r.truth.t >= 1.0 {
            total.push(e.ddy_total - r.truth.ddy);
            spring.push(e.ddy - r.truth.ddy);
        }
    }
    let (et, es) = (mean(&total), mean(&spring));
    println!(
        "TCP force step 100 N (P/M2 = {:.2} m/s²): mean TCP acceleration error, C x̂ + residual {et:.4}, C x̂ alone {es:.4} m/s²",
        100.0 / p.m2()
    );
    assert!(es.abs() > 0.3 * 100.0 / p.m2());
    assert!(et.abs() < 0.01 * es.abs(), "{et} vs {es}");
}

/// BENCHMARKS.md's table of the unmodelled slide force `σd` (`SensorNoise::
/// unmodelled_force_n`, 2 N by default), reproduced: for each `σd`, the observer's
/// deflection error after `step_impact`'s impact (ratio to the deflection), its TCP
/// acceleration error on `parked_prbs` (in accelerometer σ), the share of a 100 N static
/// TCP force's deflection it sees, and figure 5's ratios at -50 / -20 / +20 % for `wn`,
/// `M1`, `M2`. The trade it shows is asserted: a larger `σd` trusts the force model less —
/// a worse impact ratio, a quieter acceleration, less static deflection seen, and less
/// sensitivity to the masses. `cargo test --release --test numerics observer_sim::the_unmodelled_slide_force --
/// --nocapture` prints the table.
#[test]
fn the_unmodelled_slide_force_trades_the_impact_against_robustness() {
    let impact = run(&builtin::by_name("step_impact").unwrap());
    let parked = run(&builtin::by_name("parked_prbs").unwrap());
    let step = run(&static_tcp_force());
    let impact_samples: Vec<Sample> = impact.iter().map(|r| r.sample).collect();
    println!(
        "| σd [N] | step_impact ratio | parked_prbs acc. | static seen | wn ratios | M1 ratios | M2 ratios |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut rows = vec![];
    for sigma_d in [0.0, 1.0, 2.0, 5.0, 20.0] {
        let design = GainDesign::Kalman(flexid::sensors::SensorNoise {
            unmodelled_force_n: sigma_d,
            ..Default::default()
        });
        let make = |records: &[Record]| {
            TcpObserver::new(
                ObserverSet::design(true_params(&records[0]), T, &design).unwrap(),
                records[0].truth.u,
            )
        };
        let (ey, _, d, _) = errors(&impact, &mut make(&impact));
        let ratio = std(&ey) / std(&d);
        let (_, ea, _, _) = errors(&parked, &mut make(&parked));
        let acc = std(&ea) / 0.1;
        let mut obs = make(&step);
        let (mut seen_est, mut seen_true) = (vec![], vec![]);
        for (k, r) in step.iter().enumerate() {
            let e = obs.step(&r.sample);
            if k >= step.len() - 5000 {
                seen_est.push(r.sample.u - e.y);
                seen_true.push(r.truth.u - r.truth.y);
            }
        }
        let seen = mean(&seen_est) / mean(&seen_true);
        let table = sensitivity(
            &impact_samples,
            true_params(&impact[0]),
            T,
            &design,
            &DEFAULT_ERRORS,
            2000,
        )
        .unwrap();
        let at = |q: Parameter, e: f64| {
            let i = DEFAULT_ERRORS.iter().position(|&x| x == e).unwrap();
            table.rows.iter().find(|r| r.parameter == q).unwrap().ratio[i].unwrap()
        };
        let three = |q| [at(q, -0.5), at(q, -0.2), at(q, 0.2)];
        let (wn, m1, m2) = (
            three(Parameter::Wn),
            three(Parameter::M1),
            three(Parameter::M2),
        );
        let f = |v: [f64; 3]| format!("{:.2} / {:.2} / {:.2}", v[0], v[1], v[2]);
        println!(
            "| {sigma_d} | {ratio:.3} | {acc:.3} | {:.0} % | {} | {} | {} |",
            100.0 * seen,
            f(wn),
            f(m1),
            f(m2)
        );
        rows.push((ratio, acc, seen, m1[1], m2[1]));
    }
    for w in rows.windows(2) {
        let (a, b) = (w[0], w[1]);
        assert!(b.0 > a.0, "the impact ratio grows with σd: {a:?} -> {b:?}");
        assert!(b.2 < a.2, "less static deflection seen: {a:?} -> {b:?}");
        assert!(b.3 > a.3 && b.4 > a.4, "masses matter less: {a:?} -> {b:?}");
    }
    let (first, last) = (rows[0], rows[rows.len() - 1]);
    assert!(
        last.1 < first.1,
        "a quieter acceleration: {first:?} -> {last:?}"
    );
}
