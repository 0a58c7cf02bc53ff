//! The `disturbed` status (issue 13): a force on the TCP that the model does not explain is
//! recognised within 0.5 s and the estimate is not trusted; the RLS holds its last
//! consistent value, the EKF learns on from the slide's equation alone, which that force
//! does not enter (`docs/model.md` §7.4), its σ saying how well; clean recordings never
//! raise it.

use flexid::ident::ekf::{Ekf, EkfConfig};
use flexid::ident::rls::{Rls, RlsConfig};
use flexid::ident::{Identifier, Status};
use flexid::model::ModalParams;
use flexid::sim::scenario::TcpForce;
use flexid::sim::{Record, Scenario, Simulator, builtin};

use crate::common;
use common::ident::seeds;

fn run(s: &Scenario) -> Vec<Record> {
    Simulator::new(s).unwrap().collect()
}

fn truth(r: &Record) -> ModalParams {
    let t = r.truth;
    ModalParams::new(t.wn_rad_s, t.xi, t.m1_kg, t.mu).unwrap()
}

#[test]
fn a_cutting_force_makes_both_identifiers_disturbed_within_half_a_second_and_neither_wrong() {
    // `cutting`: 150 N mean + 80 N at 120 Hz on the TCP from 1 s to 11 s while feeding.
    for seed in 1..=seeds() {
        let s = Scenario {
            seed,
            duration_s: 4.0,
            ..builtin::by_name("cutting").unwrap()
        };
        let records = run(&s);
        let start = truth(&records[0]);
        let mut ekf = Ekf::new(EkfConfig::new(start));
        let mut rls = Rls::new(RlsConfig::new(start), s.sample_period_s);
        let mut rls_before = None;
        let (mut ekf_flagged, mut rls_flagged) = (None::<f64>, None::<f64>);
        let mut rls_held = None;
        let mut rls_constant = true;
        let mut ekf_under_force = true;
        let mut ekf_untrusted_after = true;
        let mut rls_untrusted_after = true;
        for r in &records {
            ekf.update(&r.sample);
            rls.update(&r.sample);
            let t = r.sample.t;
            let (e, q) = (ekf.estimate(), rls.estimate());
            if t < 1.0 {
                rls_before = Some(q.params);
                continue;
            }
            if ekf_flagged.is_none() && e.status == Status::Disturbed {
                ekf_flagged = Some(t);
            }
            if rls_flagged.is_none() && q.status == Status::Disturbed {
                rls_flagged = Some(t);
            }
            if t > 1.5 {
                ekf_untrusted_after &= !e.status.is_trusted();
                rls_untrusted_after &= !q.status.is_trusted();
                ekf_under_force &= e.figures.tcp_force;
                rls_constant &= *rls_held.get_or_insert(q.params) == q.params;
            }
        }
        let (te, tr) = (
            ekf_flagged.unwrap_or(f64::NAN),
            rls_flagged.unwrap_or(f64::NAN),
        );
        println!(
            "seed {seed}: disturbed after {:.3} s (EKF), {:.3} s (RLS)",
            te - 1.0,
            tr - 1.0
        );
        assert!(te - 1.0 <= 0.5, "seed {seed}: EKF flagged at {te}");
        assert!(tr - 1.0 <= 0.5, "seed {seed}: RLS flagged at {tr}");
        assert!(
            ekf_untrusted_after,
            "seed {seed}: EKF trusted while cutting"
        );
        assert!(
            rls_untrusted_after,
            "seed {seed}: RLS trusted while cutting"
        );
        // The RLS: held at the last consistent value (the state remembered 0.1-0.2 s before
        // the cut, so within 2 % of the last estimate before it), constant while it lasts.
        assert!(rls_constant, "seed {seed}: RLS estimate moved while held");
        let rel = |a: f64, b: f64| (a / b - 1.0).abs();
        let (before, now) = (rls_before.unwrap(), rls.estimate().params);
        assert!(
            rel(now.wn(), before.wn()) < 0.02 && rel(now.m1(), before.m1()) < 0.02,
            "seed {seed}: RLS held far from its pre-cut value: {before:?} -> {now:?}"
        );
        // The EKF: the force seen as on the TCP throughout, and what it learnt meanwhile
        // within ±2σ of the truth (the slide's equation gives M1 well: within 1 %).
        assert!(ekf_under_force, "seed {seed}: EKF lost the TCP force");
        let (e, truth) = (ekf.estimate(), truth(records.last().unwrap()));
        let z = [
            (e.params.wn() - truth.wn()) / e.std.wn_rad_s,
            (e.params.xi() - truth.xi()) / e.std.xi,
            (e.params.m1() - truth.m1()) / e.std.m1_kg,
            (e.params.mu() - truth.mu()) / e.std.mu,
        ];
        println!(
            "seed {seed}: EKF at the end M1 {:+.2} %, wn {:+.2} %, z {z:+.2?}",
            100.0 * (e.params.m1() / truth.m1() - 1.0),
            100.0 * (e.params.wn() / truth.wn() - 1.0)
        );
        assert!(
            z.iter().all(|z| z.abs() <= 2.0),
            "seed {seed}: EKF beyond 2σ under the cut: z {z:?}"
        );
        assert!(
            rel(e.params.m1(), truth.m1()) < 0.01,
            "seed {seed}: EKF M1 {} against {}",
            e.params.m1(),
            truth.m1()
        );
    }
}

#[test]
fn clean_recordings_never_raise_disturbed() {
    for name in ["parked_prbs", "traverse", "sweep", "load_change", "ageing"] {
        for seed in 1..=seeds() {
            let s = Scenario {
                seed,
                ..builtin::by_name(name).unwrap()
            };
            let records = run(&s);
            let start = truth(&records[0]);
            let mut ekf = Ekf::new(EkfConfig::new(start));
            let mut rls = Rls::new(RlsConfig::new(start), s.sample_period_s);
            let (mut max_nis, mut max_ratio) = (0.0f64, 0.0f64);
            for r in &records {
                ekf.update(&r.sample);
                rls.update(&r.sample);
                let (e, q) = (ekf.estimate(), rls.estimate());
                max_nis = max_nis.max(e.figures.nis);
                max_ratio = max_ratio.max(rls.residual_ratio());
                assert_ne!(
                    e.status,
                    Status::Disturbed,
                    "{name} seed {seed}: EKF at {}",
                    r.sample.t
                );
                assert_ne!(
                    q.status,
                    Status::Disturbed,
                    "{name} seed {seed}: RLS at {}",
                    r.sample.t
                );
            }
            println!(
                "{name} seed {seed}: max EKF NIS {max_nis:.2}, max RLS residual ratio {max_ratio:.2}"
            );
        }
    }
}

/// Issue 13: streamed `machining` into an axis, every observer swapped in is within 3 % of
/// the true `wn` and 5 % of the true `M1` at its time, and the swaps refused are counted.
/// While cutting nothing is swapped in (the estimates are `disturbed`, or the EKF and the
/// RLS disagree, or not yet trusted for 0.5 s): the observer stays on the last good model.
/// Measured: no swap at all (the cut begins before the identifiers have settled), some 1117
/// refusals as untrusted. The same axis parked (`parked_prbs`) is retuned: the gate is not
/// a blanket refusal.
#[test]
fn on_a_machining_axis_every_swapped_in_observer_is_close_to_the_truth() {
    use flexid::pipeline::{AxisConfig, AxisPipeline};
    for seed in 1..=seeds() {
        let s = Scenario {
            seed,
            ..builtin::by_name("machining").unwrap()
        };
        let records = run(&s);
        let t0 = truth(&records[0]);
        let start =
            ModalParams::new(t0.wn() * 1.1, t0.xi() * 1.3, t0.m1() * 0.9, t0.mu() * 1.1).unwrap();
        let mut axis = AxisPipeline::new(AxisConfig::new(s.sample_period_s, start)).unwrap();
        let mut truth_at = Vec::with_capacity(records.len());
        // The health names the force on the TCP while the cut lasts (1-11 s, full from
        // 1.5 s to 10.5 s), and not before it.
        let (mut named_in_cut, mut batches_in_cut, mut named_before) = (0, 0, false);
        for chunk in records.chunks(4096) {
            let batch: Vec<_> = chunk.iter().map(|r| r.sample).collect();
            axis.apply(&batch).unwrap();
            truth_at.extend(chunk.iter().map(|r| (r.sample.t, truth(r))));
            let t = batch.last().unwrap().t;
            let named = axis
                .health()
                .iter()
                .any(|h| matches!(h, flexid::pipeline::HealthIssue::TcpForce { .. }));
            if t < 0.9 {
                named_before |= named;
            } else if (2.0..10.5).contains(&t) {
                batches_in_cut += 1;
                named_in_cut += usize::from(named);
            }
        }
        assert!(
            !named_before,
            "seed {seed}: a TCP force named before the cut"
        );
        assert!(
            named_in_cut * 10 >= batches_in_cut * 9,
            "seed {seed}: the TCP force named after {named_in_cut} of {batches_in_cut} batches in the cut"
        );
        let log = axis.swap_log();
        let refused = axis.retuner().refused();
        let mut worst: (f64, f64) = (0.0, 0.0);
        for swap in &log {
            let i = truth_at.partition_point(|(t, _)| *t < swap.t);
            let tr = truth_at[i.min(truth_at.len() - 1)].1;
            let (dw, dm) = (
                (swap.params.wn() / tr.wn() - 1.0).abs(),
                (swap.params.m1() / tr.m1() - 1.0).abs(),
            );
            worst = (worst.0.max(dw), worst.1.max(dm));
            assert!(
                dw <= 0.03 && dm <= 0.05,
                "seed {seed}: swap at {:.3} s to wn {:+.2} %, M1 {:+.2} % off the truth",
                swap.t,
                100.0 * (swap.params.wn() / tr.wn() - 1.0),
                100.0 * (swap.params.m1() / tr.m1() - 1.0)
            );
        }
        println!(
            "machining seed {seed}: {} swaps ({} from 1 s), worst wn {:.2} %, M1 {:.2} %; refused {refused:?}",
            log.len(),
            log.iter().filter(|s| s.t >= 1.0).count(),
            100.0 * worst.0,
            100.0 * worst.1
        );
        assert!(
            refused.untrusted > 0,
            "seed {seed}: the cut asked for no swap?"
        );
        // Parked, from the same guess: swapped in, and the last swap close to the truth.
        let parked = Scenario {
            seed,
            ..builtin::by_name("parked_prbs").unwrap()
        };
        let records = run(&parked);
        let tr = truth(&records[0]);
        let start =
            ModalParams::new(tr.wn() * 1.1, tr.xi() * 1.3, tr.m1() * 0.9, tr.mu() * 1.1).unwrap();
        let mut axis = AxisPipeline::new(AxisConfig::new(parked.sample_period_s, start)).unwrap();
        let batch: Vec<_> = records.iter().map(|r| r.sample).collect();
        axis.apply(&batch).unwrap();
        let last = axis
            .swap_log()
            .last()
            .copied()
            .expect("no swap on the parked axis");
        assert!(
            (last.params.wn() / tr.wn() - 1.0).abs() < 0.01
                && (last.params.m1() / tr.m1() - 1.0).abs() < 0.02,
            "seed {seed}: parked, last swap to {:?} (truth {tr:?})",
            last.params
        );
    }
}

/// Below a second mode (`docs/model.md` §12.5) the EKF's consistency tests judge each
/// innovation against the band-limited noise; a cut that begins after the mode is named is
/// still seen: `disturbed` through every look of the cut, from 0.3 s after it begins, on
/// every seed (measured: 240 of 240 looks on seeds 0-5), and back once it ends.
#[test]
fn a_cut_after_a_second_mode_was_named_is_still_disturbed() {
    for seed in 0..6 {
        let mut s = builtin::draw("second_mode", seed).unwrap();
        let cut = builtin::draw("machining", seed).unwrap();
        s.tcp_forces = cut
            .tcp_forces
            .iter()
            .map(|f| match *f {
                TcpForce::Machining {
                    ramp_s,
                    mean_n,
                    tooth_hz,
                    harmonics_n,
                    broadband_rms_n,
                    broadband_hz,
                    ..
                } => TcpForce::Machining {
                    start_s: 6.0,
                    duration_s: 3.0,
                    ramp_s,
                    mean_n,
                    tooth_hz,
                    harmonics_n,
                    broadband_rms_n,
                    broadband_hz,
                },
                other => other,
            })
            .collect();
        s.duration_s = 10.0;
        let records = run(&s);
        let t = truth(&records[0]);
        let start =
            ModalParams::new(t.wn() * 1.3, t.xi() * 1.3, t.m1() * 0.7, t.mu() * 1.3).unwrap();
        let mut ekf = Ekf::new(EkfConfig::new(start));
        let (mut named_before_cut, mut looks, mut disturbed) = (false, 0, 0);
        for (k, r) in records.iter().enumerate() {
            ekf.update(&r.sample);
            if k % 100 != 0 {
                continue;
            }
            let e = ekf.estimate();
            let t = r.truth.t;
            if t < 6.0 && e.figures.second_mode_hz.is_some() {
                named_before_cut = true;
            }
            if t > 6.3 && t < 8.7 {
                looks += 1;
                disturbed += u32::from(e.status == Status::Disturbed);
            }
        }
        assert!(
            named_before_cut,
            "seed {seed}: no second mode named before the cut"
        );
        assert_eq!(
            disturbed, looks,
            "seed {seed}: disturbed in {disturbed} of {looks} looks of the cut"
        );
        let end = ekf.estimate();
        assert!(
            !end.figures.tcp_force,
            "seed {seed}: still under a TCP force after the cut"
        );
    }
}
