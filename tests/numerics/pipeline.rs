//! The per-axis pipeline: validation, all-or-nothing batches, streams, gaps.

use flexid::Sample;
use flexid::model::ModalParams;
use flexid::pipeline::{AxisConfig, AxisPipeline, Event, Rejection, Warm};
use flexid::sim::{Scenario, Simulator, builtin};

fn samples(name: &str, duration: f64) -> Vec<Sample> {
    let s = Scenario {
        duration_s: duration,
        ..builtin::by_name(name).unwrap()
    };
    Simulator::new(&s).unwrap().map(|r| r.sample).collect()
}

fn pipeline() -> AxisPipeline {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 45.0, 0.7).unwrap();
    AxisPipeline::new(AxisConfig::new(1e-4, p)).unwrap()
}

#[test]
fn a_bad_batch_changes_nothing_and_names_the_record() {
    let good = samples("parked_prbs", 0.2);
    let mut axis = pipeline();
    axis.apply(&good[..1000]).unwrap();
    let before = (axis.samples(), axis.ekf().unwrap().params, axis.last_tcp());
    let mut bad = good[1000..1100].to_vec();
    bad[42].f = f64::NAN;
    assert_eq!(
        axis.apply(&bad).unwrap_err(),
        Rejection::NonFinite {
            index: 42,
            field: "f"
        }
    );
    let mut bad = good[1000..1100].to_vec();
    bad[7].t = bad[6].t;
    assert!(matches!(
        axis.apply(&bad).unwrap_err(),
        Rejection::TimeNotIncreasing { index: 7, .. }
    ));
    let mut bad = good[1000..1100].to_vec();
    bad[3].t += 0.5e-4;
    assert!(matches!(
        axis.apply(&bad).unwrap_err(),
        Rejection::PeriodMismatch { index: 3, .. }
    ));
    // A time a double cannot resolve the period at (finite, but no sample could follow).
    let mut bad = good[1000..1100].to_vec();
    bad[5].t = 1e300;
    let r = axis.apply(&bad).unwrap_err();
    assert!(
        matches!(r, Rejection::TimeOutOfRange { index: 5, .. }),
        "{r}"
    );
    assert_eq!((r.index(), r.code()), (5, "time_out_of_range"));
    // A batch that starts before the last applied sample.
    assert!(matches!(
        axis.apply(&good[900..950]).unwrap_err(),
        Rejection::TimeNotIncreasing { index: 0, .. }
    ));
    assert_eq!(
        (axis.samples(), axis.ekf().unwrap().params, axis.last_tcp()),
        before
    );
    assert_eq!(
        axis.apply(&good[1000..]).unwrap().accepted,
        good.len() - 1000
    );
}

#[test]
fn a_stream_stops_at_the_first_bad_record_and_says_how_many_it_applied() {
    let good = samples("parked_prbs", 0.1);
    let mut axis = pipeline();
    let mut stream = good.clone();
    stream[500].u = f64::INFINITY;
    let (applied, rejection) = axis.apply_stream(&stream);
    assert_eq!(applied.accepted, 500);
    assert_eq!(
        rejection,
        Some(Rejection::NonFinite {
            index: 500,
            field: "u"
        })
    );
    assert_eq!(axis.samples(), 500);
}

#[test]
fn short_gaps_are_bridged_and_long_ones_restart_the_estimators() {
    let good = samples("parked_prbs", 1.0);
    let mut axis = pipeline();
    let mut with_gaps: Vec<Sample> = good[..3000].to_vec();
    with_gaps.extend_from_slice(&good[3010..6000]); // 10 missing: bridged
    with_gaps.extend_from_slice(&good[7000..]); // 1000 missing: restart
    let applied = axis.apply(&with_gaps).unwrap();
    assert_eq!((applied.gaps_bridged, applied.restarts), (1, 1));
    let gaps: Vec<_> = axis
        .events()
        .filter_map(|e| match e {
            Event::Gap {
                missing, restarted, ..
            } => Some((*missing, *restarted)),
            _ => None,
        })
        .collect();
    assert_eq!(gaps, vec![(10, false), (1000, true)]);
    let tcp = axis.last_tcp().unwrap();
    assert!(
        (tcp.y - builtin::PARK_M).abs() < 1e-4,
        "estimate still sane: {}",
        tcp.y
    );
}

#[test]
fn traverse_through_the_pipeline_tracks_and_swaps() {
    let s = builtin::by_name("traverse").unwrap();
    let records: Vec<_> = Simulator::new(&s).unwrap().collect();
    let t0 = records[0].truth;
    let init =
        ModalParams::new(t0.wn_rad_s * 1.3, t0.xi * 1.3, t0.m1_kg * 0.7, t0.mu * 1.3).unwrap();
    let mut axis = AxisPipeline::new(AxisConfig::new(1e-4, init)).unwrap();
    let (mut sum, mut n) = (0.0, 0);
    for chunk in records.chunks(1000) {
        let batch: Vec<Sample> = chunk.iter().map(|r| r.sample).collect();
        axis.apply(&batch).unwrap();
        let last = chunk.last().unwrap().truth;
        if last.t >= 1.0 {
            sum += (axis.ekf().unwrap().params.wn() / last.wn_rad_s - 1.0).powi(2);
            n += 1;
        }
    }
    let rms = (sum / n as f64).sqrt();
    println!(
        "pipeline traverse: RMS wn error {:.3} %, {} swaps",
        100.0 * rms,
        axis.observer().swaps()
    );
    assert!(rms < 0.02);
    assert!(axis.observer().swaps() > 5);
    assert_eq!(axis.samples(), records.len() as u64);
}

#[test]
fn converging_from_the_generic_guess_raises_no_alarm() {
    // The service's default initial guess (50 Hz, 100 kg, mu 0.5) is far from the simulated
    // machine (45 Hz, 50 kg, mu 0.6): the convergence must not read as an axis change.
    let mut p = AxisPipeline::new(AxisConfig::new(
        1e-4,
        flexid::service::api::default_initial(),
    ))
    .unwrap();
    p.apply(&samples("traverse", 10.0)).unwrap();
    let alarms: Vec<_> = p
        .events()
        .filter(|e| matches!(e, Event::Alarm(_)))
        .collect();
    assert!(alarms.is_empty(), "{alarms:?}");
    assert_eq!(p.tracker().alarms().len(), 0);
}

#[test]
fn a_recording_at_another_period_is_refused_naming_both_periods() {
    // 1 kHz (every tenth sample of a 10 kHz run) posted to a 10 kHz axis.
    let good = samples("parked_prbs", 0.2);
    let slow: Vec<Sample> = good.iter().step_by(10).copied().collect();
    let mut axis = pipeline();
    let r = axis.apply(&slow).unwrap_err();
    assert!(
        matches!(r, Rejection::ForeignPeriod { index: 0, step, period }
            if (step / 1e-3 - 1.0).abs() < 1e-9 && period == 1e-4),
        "{r:?}"
    );
    assert_eq!(r.code(), "period_mismatch");
    assert_eq!(
        r.to_string(),
        "record 0: time steps of 1e-3 s: the recording's period, not the axis's 1e-4 s"
    );
    assert_eq!(axis.samples(), 0);
    // A stream is refused the same way, before any record is applied.
    let (applied, rejection) = axis.apply_stream(&slow);
    assert_eq!(applied.accepted, 0);
    assert!(matches!(rejection, Some(Rejection::ForeignPeriod { .. })));
    // After samples at the axis's period, too.
    axis.apply(&good[..100]).unwrap();
    let later: Vec<Sample> = good[100..].iter().step_by(3).copied().collect();
    assert!(matches!(
        axis.apply(&later).unwrap_err(),
        Rejection::ForeignPeriod { .. }
    ));
    // Eight steps of 2, then steps of 1: refused (a dropout of every other sample looks
    // like the recording's period); seven of them among steps of 1 are a gap, bridged.
    let mut gappy: Vec<Sample> = good[100..118].iter().step_by(2).copied().collect();
    gappy.extend_from_slice(&good[118..500]);
    assert!(matches!(
        axis.apply(&gappy).unwrap_err(),
        Rejection::ForeignPeriod { .. }
    ));
    let mut gappy: Vec<Sample> = good[100..114].iter().step_by(2).copied().collect();
    gappy.extend_from_slice(&good[114..500]);
    let applied = axis.apply(&gappy).unwrap();
    assert_eq!((applied.accepted, applied.gaps_bridged), (gappy.len(), 7));
    // Too few records to tell: bridged as gaps.
    let short: Vec<Sample> = good[500..580].iter().step_by(10).copied().collect();
    assert_eq!(short.len(), 8);
    assert_eq!(axis.apply(&short).unwrap().gaps_bridged, 7);
    // The other way: 10 kHz posted to a 1 kHz axis, steps of a tenth of its period.
    let mut slow_axis = AxisPipeline::new(AxisConfig::new(
        1e-3,
        flexid::service::api::default_initial(),
    ))
    .unwrap();
    let r = slow_axis.apply(&good[..100]).unwrap_err();
    assert_eq!(
        r.to_string(),
        "record 0: time steps of 1e-4 s: the recording's period, not the axis's 1e-3 s"
    );
    assert_eq!(r.code(), "period_mismatch");
    let (applied, rejection) = slow_axis.apply_stream(&good[..100]);
    assert_eq!(applied.accepted, 0);
    assert!(matches!(rejection, Some(Rejection::ForeignPeriod { .. })));
    assert_eq!(slow_axis.samples(), 0);
}

/// The accelerometer's bandwidth set on the axis reaches its identifiers: on `slow_drive`
/// (a 300 Hz sensor at 1 kHz) the pipeline's EKF, told the bandwidth, finds the damping
/// closer than the same pipeline blind (measured on the default seed, 8 s: +3.5 % against
/// -47.7 %).
#[test]
fn the_axis_s_accelerometer_bandwidth_reaches_its_identifiers() {
    let s = Scenario {
        duration_s: 8.0,
        ..builtin::by_name("slow_drive").unwrap()
    };
    let records: Vec<_> = Simulator::new(&s).unwrap().collect();
    let batch: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    let t = records.last().unwrap().truth;
    let guess = ModalParams::new(t.wn_rad_s * 1.1, t.xi * 1.3, t.m1_kg * 0.9, t.mu * 1.1).unwrap();
    let xi_error = |bandwidth: Option<f64>| {
        let mut cfg = AxisConfig::new(1e-3, guess);
        cfg.acc_bandwidth_hz = bandwidth;
        let mut p = AxisPipeline::new(cfg).unwrap();
        p.apply(&batch).unwrap();
        p.ekf().unwrap().params.xi() / t.xi - 1.0
    };
    let (given, blind) = (xi_error(Some(300.0)), xi_error(None));
    println!(
        "slow_drive xi: {:+.2} % given the bandwidth, {:+.2} % blind",
        100.0 * given,
        100.0 * blind
    );
    assert!(given.abs() < 0.10, "xi {given:+.4} with the bandwidth");
    assert!(
        given.abs() < blind.abs(),
        "given {given:+.4}, blind {blind:+.4}"
    );
    let mut bad = AxisConfig::new(1e-3, guess);
    bad.acc_bandwidth_hz = Some(0.0);
    assert!(AxisPipeline::new(bad).is_err());
}

/// The drive's current loop set on an axis reaches its EKF (`docs/model.md` §7.2) and its
/// RLS (§8.1).
#[test]
fn the_axis_s_current_loop_reaches_its_identifiers() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 45.0, 0.7).unwrap();
    let mut cfg = AxisConfig::new(1e-3, p);
    assert_eq!(cfg.ekf_config(p).current_loop_time_constant_s, None);
    assert_eq!(cfg.rls_config(p).current_loop_time_constant_s, None);
    cfg.current_loop_time_constant_s = Some(2e-4);
    assert_eq!(cfg.ekf_config(p).current_loop_time_constant_s, Some(2e-4));
    assert_eq!(cfg.rls_config(p).current_loop_time_constant_s, Some(2e-4));
    cfg.current_loop_time_constant_s = Some(-1.0);
    assert!(cfg.validate().is_err());
}

/// Issue 16, a review finding: a resumed EKF starts from its snapshot's σ, but when the
/// stream comes back after a gap longer than a bridge that σ no longer holds (the axis may
/// have moved or been loaded meanwhile): the EKF restarts with the wide restart prior, as
/// after any such gap; within a bridge it keeps the snapshot's.
#[test]
fn a_resume_after_a_long_gap_restarts_with_the_wide_prior() {
    let good = samples("parked_prbs", 0.1);
    let p = ModalParams::from_fn_hz(40.0, 0.05, 45.0, 0.7).unwrap();
    let tight = [0.004, 0.04, 0.004, 0.008];
    for (gap, restarted) in [(1u64, false), (500, true)] {
        let mut axis = pipeline();
        let wide = axis.config().restart_rel_std.to_array();
        axis.resume(
            10_000,
            good[0].t - gap as f64 * 1e-4,
            &Warm {
                ekf: Some((p, tight.into())),
            },
        );
        let applied = axis.apply(&good[..1]).unwrap();
        assert_eq!(applied.restarts, restarted as u64, "gap {gap}");
        let e = axis.ekf().unwrap();
        let rel = e.std.wn_rad_s / e.params.wn();
        let want = if restarted { wide[0] } else { tight[0] };
        assert!(
            (rel / want - 1.0).abs() < 0.05,
            "gap {gap}: wn prior {rel}, want {want}"
        );
    }
}

/// A parked axis whose accelerometer is 1.5 times noisier and whose scale is 40 times
/// coarser than the defaults.
fn unlike_the_defaults(duration: f64) -> Vec<Sample> {
    let mut s = builtin::by_name("parked_prbs").unwrap();
    s.duration_s = duration;
    s.sensors.acc_noise_m_s2 = 0.15;
    s.sensors.scale_resolution_m = 2e-7;
    Simulator::new(&s).unwrap().map(|r| r.sample).collect()
}

/// Not stated, the accelerometer's noise, the scale's step and the force's noise are read
/// off the first second (`docs/model.md` §1.5), and the identifiers start again on it with them: from
/// then on they are, bit for bit, what they are on an axis given those figures.
#[test]
fn unstated_sensor_figures_are_read_off_the_first_second_and_the_identifiers_start_again() {
    let samples = unlike_the_defaults(3.0);
    let p = ModalParams::from_fn_hz(40.0, 0.06, 40.0, 0.7).unwrap();
    let mut axis = AxisPipeline::new(AxisConfig::new(1e-4, p)).unwrap();
    axis.apply(&samples[..9_999]).unwrap();
    let before = axis.sensor_figures();
    assert_eq!(before.acc_noise.as_str(), "default");
    assert_eq!(before.noise.acc_noise_m_s2, 0.1);
    axis.apply(&samples[9_999..]).unwrap();
    let f = axis.sensor_figures();
    assert_eq!(
        (
            f.acc_noise.as_str(),
            f.scale_resolution.as_str(),
            f.force_noise.as_str()
        ),
        ("read", "read", "read")
    );
    let force = f.noise.force_noise_n;
    assert!((1.0..1.3).contains(&force), "read {force} N, truth 1");
    let acc = f.noise.acc_noise_m_s2;
    let q = f.noise.scale_resolution_m;
    assert!(
        (acc / 0.15 - 1.0).abs() < 0.05,
        "read {acc} m/s², truth 0.15"
    );
    assert!((q / 2e-7 - 1.0).abs() < 1e-3, "read {q} m, truth 2e-7");

    // Given those two (the force's noise still read off the first second: a figure read
    // is an upper bound, which the EKF takes as one, §7.7).
    let mut cfg = AxisConfig::new(1e-4, p);
    cfg.sensors.acc_noise_m_s2 = Some(acc);
    cfg.sensors.scale_resolution_m = Some(q);
    let mut stated = AxisPipeline::new(cfg).unwrap();
    stated.apply(&samples).unwrap();
    let g = stated.sensor_figures();
    assert_eq!(
        (g.acc_noise.as_str(), g.scale_resolution.as_str()),
        ("stated", "stated")
    );
    assert_eq!(axis.ekf().unwrap(), stated.ekf().unwrap());
    assert_eq!(axis.rls().unwrap(), stated.rls().unwrap());
    // With the figures read the EKF learns the plant (fn 34.23 Hz, xi 0.05, M1 50 kg, mu
    // 0.6 at mid-travel) within its ±2σ; on the defaults (the accelerometer taken for
    // quieter than it is) it said `disturbed` and held the guess (measured).
    let e = axis.ekf().unwrap();
    assert!(e.status.is_trusted(), "{e:?}");
    let truth = ModalParams::from_fn_hz(34.23, 0.05, 50.0, 0.6).unwrap();
    let std = [e.std.wn_rad_s, e.std.xi, e.std.m1_kg, e.std.mu];
    let got = e.params.per_param().to_array();
    let want = truth.per_param().to_array();
    for k in 0..4 {
        assert!(
            (got[k] - want[k]).abs() <= 2.0 * std[k] + 1e-3 * want[k],
            "parameter {k}: {} against {} ± 2 × {}",
            got[k],
            want[k],
            std[k]
        );
    }
    let mut cfg = AxisConfig::new(1e-4, p);
    cfg.read_sensors_after_s = 0.0;
    let mut defaults = AxisPipeline::new(cfg).unwrap();
    defaults.apply(&samples).unwrap();
    assert_eq!(defaults.sensor_figures().acc_noise.as_str(), "default");
    println!(
        "EKF after 3 s: read {:?} {:?}; defaults {:?} {:?}",
        axis.ekf().unwrap().status,
        axis.ekf().unwrap().params,
        defaults.ekf().unwrap().status,
        defaults.ekf().unwrap().params
    );
}

#[test]
fn unphysical_stated_sensor_figures_are_refused_by_name() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 45.0, 0.7).unwrap();
    for (field, bad) in [("acc_noise_m_s2", 0.0), ("scale_resolution_m", -1e-9)] {
        let mut cfg = AxisConfig::new(1e-4, p);
        match field {
            "acc_noise_m_s2" => cfg.sensors.acc_noise_m_s2 = Some(bad),
            _ => cfg.sensors.scale_resolution_m = Some(bad),
        }
        let err = AxisPipeline::new(cfg).unwrap_err().to_string();
        assert!(err.contains(field), "{field}: {err}");
    }
    let mut cfg = AxisConfig::new(1e-4, p);
    cfg.sensors.force_noise_n = Some(f64::NAN);
    let err = AxisPipeline::new(cfg).unwrap_err().to_string();
    assert!(err.contains("force_noise_n"), "{err}");
}

/// Dropped samples (2 % at random, two 40 ms gaps: `dropouts`) bridge gaps all the time:
/// the figures are still read after a second of the samples the identifiers saw, and the
/// identifiers start again on exactly those. A 40 ms gap is too long to bridge and
/// restarts them from their estimate, one learnt before the read on the default figures:
/// from there on they are an axis given the figures to a few parts in a million
/// (measured), not bit for bit.
#[test]
fn the_figures_are_read_across_bridged_gaps_and_the_replay_is_exact() {
    let s = Scenario {
        duration_s: 3.0,
        ..builtin::by_name("dropouts").unwrap()
    };
    let samples: Vec<Sample> = Simulator::new(&s).unwrap().map(|r| r.sample).collect();
    let p = ModalParams::from_fn_hz(40.0, 0.06, 40.0, 0.7).unwrap();
    let mut axis = AxisPipeline::new(AxisConfig::new(s.sample_period_s, p)).unwrap();
    let applied = axis.apply(&samples).unwrap();
    assert!(applied.gaps_bridged > 10, "{applied:?}");
    let f = axis.sensor_figures();
    assert_eq!(
        (f.acc_noise.as_str(), f.scale_resolution.as_str()),
        ("read", "read")
    );
    let acc = f.noise.acc_noise_m_s2;
    assert!(
        (acc / s.sensors.acc_noise_m_s2 - 1.0).abs() < 0.05,
        "read {acc}"
    );
    let mut cfg = AxisConfig::new(s.sample_period_s, p);
    cfg.sensors.acc_noise_m_s2 = Some(acc);
    cfg.sensors.scale_resolution_m = Some(f.noise.scale_resolution_m);
    let mut stated = AxisPipeline::new(cfg).unwrap();
    stated.apply(&samples).unwrap();
    assert!(applied.restarts > 0, "{applied:?}");
    for (a, b) in [
        (axis.ekf().unwrap(), stated.ekf().unwrap()),
        (axis.rls().unwrap(), stated.rls().unwrap()),
    ] {
        assert_eq!(a.status, b.status);
        let (x, y) = (
            a.params.per_param().to_array(),
            b.params.per_param().to_array(),
        );
        for k in 0..4 {
            assert!((x[k] / y[k] - 1.0).abs() < 1e-4, "{a:?}\n{b:?}");
        }
    }
}

/// An axis faster than 20 kHz is set up (the figures read off its first 20 000 samples).
#[test]
fn a_fast_axis_reads_its_figures_sooner() {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 45.0, 0.7).unwrap();
    let cfg = AxisConfig::new(1e-5, p);
    assert_eq!(cfg.read_sensors_after(), Some(20_000));
    assert!(AxisPipeline::new(cfg).is_ok());
}
