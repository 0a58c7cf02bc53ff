//! Figure 4 and the deflection claim: the equation (3) observer against the weaker
//! equation (1)/(2) one, on `step_impact` (figure 5 runs on the same samples) or on a
//! recording with the TCP reference.

use super::super::{
    Accuracy, Deflection, Figure, Panel, Progress, ReportError, ReportOptions, Section, Source,
    Timing,
};
use super::timing::simulate;
use super::{
    EQ1, EQ3, SCALE, TRUTH, accuracy, describe, figure5, line, params_of, scenario, std_dev,
};
use crate::Sample;
use crate::model::ModalParams;
use crate::observer::{GainDesign, ObserverSet, TcpObserver};
use crate::report::experiments::variants::{TcpOnlyObserver, Variant, VariantNoise};
use crate::sim::scenario::{Segment, TcpForce};
use std::time::Instant;

/// Samples after which the statistics of the step-impact observer start (0.2 s at 10 kHz,
/// as in `tests/numerics/observer_sim.rs`): the observer settles from rest.
pub const STEP_IMPACT_SETTLE_S: f64 = 0.2;

/// The two observers' deflection ratios, equation (3) then equations (1)/(2).
pub(super) fn observer_accuracy(
    rows: &mut Vec<Accuracy>,
    group: &str,
    eq3: &Deflection,
    eq1: &Deflection,
) {
    for (what, d) in [("equation (3)", eq3), ("equations (1)/(2)", eq1)] {
        rows.push(accuracy(
            group,
            format!("std(ŷ − y) / std(u − y), {what}"),
            d.ratio,
            "",
            4,
        ));
    }
}

/// The deflection claim of an observer run: `std(ŷ − y) / std(u − y)` over the samples
/// from `skip` on (`u`, `y` the true slide and TCP positions, or the scale and the TCP
/// reference of a recording).
pub fn deflection_ratio(on: &str, u: &[f64], y: &[f64], y_hat: &[f64], skip: usize) -> Deflection {
    let ey: Vec<f64> = y_hat[skip..]
        .iter()
        .zip(&y[skip..])
        .map(|(a, b)| a - b)
        .collect();
    let d: Vec<f64> = u[skip..]
        .iter()
        .zip(&y[skip..])
        .map(|(a, b)| a - b)
        .collect();
    let (e, s) = (std_dev(&ey), std_dev(&d));
    Deflection {
        on: on.into(),
        ratio: e / s,
        scale_error_m: s,
        estimate_error_m: e,
        samples: ey.len(),
    }
}

/// Runs the equation (3) and equation (1)/(2) observers over `samples`, returning their TCP
/// position estimates and the seconds the equation (3) observer took.
pub(super) fn observe(
    samples: &[Sample],
    p: ModalParams,
    period: f64,
) -> Result<(Vec<f64>, Vec<f64>, f64), ReportError> {
    let u0 = samples.first().map_or(0.0, |s| s.u);
    let mut eq3 = TcpObserver::new(ObserverSet::design(p, period, &GainDesign::default())?, u0);
    let start = Instant::now();
    let y3: Vec<f64> = samples.iter().map(|s| eq3.step(s).y).collect();
    let seconds = start.elapsed().as_secs_f64();
    let mut eq1 = TcpOnlyObserver::new(
        Variant::AccelerometerCorrection,
        p,
        period,
        VariantNoise::default(),
        u0,
    )?;
    let y1: Vec<f64> = samples.iter().map(|s| eq1.step(s).y).collect();
    Ok((y3, y1, seconds))
}

/// Figure 4 (step then impact), figure 5 (sensitivity) and the deflection claim, on the
/// `step_impact` scenario.
pub fn step_impact(
    opts: &ReportOptions,
    progress: &mut dyn Progress,
) -> Result<Section, ReportError> {
    let s = scenario("step_impact", opts);
    let period = s.sample_period_s;
    let mut section = Section::new("step_impact", Source::Simulated);
    progress.stage(
        "step_impact: figures 4 and 5",
        (s.duration_s / period) as u64,
    );
    let records = simulate(&s, progress, &mut section.timing)?;
    let p = params_of(&records[0])?;
    let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    let (y3, y1, seconds) = observe(&samples, p, period)?;
    section.timing.push(Timing {
        stage: "observer, equation (3), one pass".into(),
        samples: samples.len() as u64,
        seconds,
    });
    let u: Vec<f64> = records.iter().map(|r| r.truth.u).collect();
    let y: Vec<f64> = records.iter().map(|r| r.truth.y).collect();
    let skip = (STEP_IMPACT_SETTLE_S / period).round() as usize;
    let claim = deflection_ratio("step_impact", &u, &y, &y3, skip);
    let claim1 = deflection_ratio("step_impact", &u, &y, &y1, skip);
    observer_accuracy(
        &mut section.accuracy,
        "observer (step_impact)",
        &claim,
        &claim1,
    );
    section.accuracy.push(accuracy(
        "observer (step_impact)",
        "std(u − y), the scale's deflection error",
        claim.scale_error_m * 1e6,
        "µm",
        3,
    ));
    section.claims.deflection = Some(claim);

    // Figure 4: two windows, the step and the impact.
    let (step_t, impact_t) = (0.2, 1.2);
    let target = s
        .setpoint
        .segments
        .iter()
        .find_map(|seg| match seg {
            Segment::Step { to_m } => Some(*to_m),
            _ => None,
        })
        .unwrap_or(s.setpoint.start_m);
    let window = |from: f64, to: f64, v: &[f64], scale: f64, offset: f64| -> Vec<(f64, f64)> {
        records
            .iter()
            .zip(v)
            .filter(|(r, _)| (from..to).contains(&r.truth.t))
            .map(|(r, x)| (r.truth.t, (x - offset) * scale))
            .collect()
    };
    let scale_u: Vec<f64> = samples.iter().map(|s| s.u).collect();
    let panel = |title: String, from: f64, to: f64, scale: f64, offset: f64, unit: &str| Panel {
        title,
        x_label: "time [s]".into(),
        y_label: unit.into(),
        log_x: false,
        log_y: false,
        y_range: None,
        series: vec![
            line(
                "TCP position y (simulated truth)",
                TRUTH,
                window(from, to, &y, scale, offset),
            ),
            line("scale u", SCALE, window(from, to, &scale_u, scale, offset)),
            line(
                "observer, equation (3)",
                EQ3,
                window(from, to, &y3, scale, offset),
            ),
            line(
                "observer, equations (1)/(2)",
                EQ1,
                window(from, to, &y1, scale, offset),
            ),
        ],
    };
    section.figures.push(Figure {
        file: "figure4_step_impact.svg".into(),
        title: "Figure 4: position step, then an impact on the TCP (simulated)".into(),
        caption: format!(
            "`step_impact` (simulated 40 Hz test bed, seed {}): a {:.0} mm position step at {step_t} s, \
             a {:.0} N impact on the TCP at {impact_t} s. True TCP position, scale, the equation (3) \
             observer and the weaker equation (1)/(2) observer (accelerometer as a correction only). \
             Over the run after {STEP_IMPACT_SETTLE_S} s, std(ŷ − y) / std(u − y) = {:.4} for \
             equation (3), {:.4} for equations (1)/(2).",
            s.seed,
            (target - s.setpoint.start_m) * 1e3,
            s.tcp_forces
                .iter()
                .find_map(|f| match f {
                    TcpForce::Impact { peak_n, .. } => Some(*peak_n),
                    _ => None,
                })
                .unwrap_or(0.0),
            section.claims.deflection.as_ref().map_or(f64::NAN, |c| c.ratio),
            claim1.ratio,
        ),
        panels: vec![
            panel(
                format!("(a) the {:.0} mm step at {step_t} s", (target - s.setpoint.start_m) * 1e3),
                step_t - 0.02,
                step_t + 0.3,
                1e3,
                0.0,
                "position [mm]",
            ),
            panel(
                format!("(b) the impact at {impact_t} s, around the set-point {:.0} mm", target * 1e3),
                impact_t - 0.02,
                impact_t + 0.2,
                1e6,
                target,
                "position − set-point [µm]",
            ),
        ],
    });

    // Figure 5, on the same samples.
    let table = figure5::stage(
        &mut section,
        &samples,
        p,
        period,
        2000,
        "figure5_sensitivity.svg",
        "`step_impact` (simulated)",
    )?;
    figure5::accuracy_rows(&mut section, &table, "figure 5 (step_impact)");
    progress.done();
    Ok(section)
}

/// Figure 4 and the deflection claim on a recording with the TCP reference `y`, from the
/// two observers' estimates `y3` (equation (3)) and `y1` (equations (1)/(2)) with
/// `params`. Returns the samples skipped before the statistics.
pub(super) fn on_recording(
    section: &mut Section,
    name: &str,
    stem: &str,
    samples: &[Sample],
    params: &ModalParams,
    y3: &[f64],
    y1: &[f64],
) -> usize {
    let u: Vec<f64> = samples.iter().map(|s| s.u).collect();
    let y: Vec<f64> = samples.iter().map(|s| s.y.unwrap_or(0.0)).collect();
    let skip = (samples.len() / 10).min(2000);
    let claim = deflection_ratio(name, &u, &y, y3, skip);
    let claim1 = deflection_ratio(name, &u, &y, y1, skip);
    let t: Vec<f64> = samples.iter().map(|s| s.t).collect();
    let pts = |v: &[f64], scale: f64, minus: Option<&[f64]>| -> Vec<(f64, f64)> {
        t.iter()
            .enumerate()
            .map(|(i, &t)| (t, (v[i] - minus.map_or(0.0, |m| m[i])) * scale))
            .collect()
    };
    // Deflection as the scale sees it: u − y (reference) against u − ŷ (estimates).
    let defl = |est: &[f64]| -> Vec<(f64, f64)> {
        t.iter()
            .enumerate()
            .map(|(i, &t)| (t, (u[i] - est[i]) * 1e6))
            .collect()
    };
    section.figures.push(Figure {
        file: format!("{stem}_figure4.svg"),
        title: format!("Figure 4 on `{name}`: TCP position, scale and observers"),
        caption: format!(
            "The recording's TCP reference y, its scale u, the equation (3) observer and the \
             equation (1)/(2) observer, with {}. After {skip} samples, std(ŷ − y) / std(u − y) \
             = {:.4} (equation (3)), {:.4} (equations (1)/(2)).",
            describe(params),
            claim.ratio,
            claim1.ratio
        ),
        panels: vec![
            Panel {
                title: "(a) positions".into(),
                x_label: "time [s]".into(),
                y_label: "position [mm]".into(),
                log_x: false,
                log_y: false,
                y_range: None,
                series: vec![
                    line("TCP reference y", TRUTH, pts(&y, 1e3, None)),
                    line("scale u", SCALE, pts(&u, 1e3, None)),
                    line("observer, equation (3)", EQ3, pts(y3, 1e3, None)),
                    line("observer, equations (1)/(2)", EQ1, pts(y1, 1e3, None)),
                ],
            },
            Panel {
                title: "(b) deflection between slide and TCP".into(),
                x_label: "time [s]".into(),
                y_label: "deflection [µm]".into(),
                log_x: false,
                log_y: false,
                y_range: None,
                series: vec![
                    line("u − y (reference)", TRUTH, defl(&y)),
                    line("u − ŷ, equation (3)", EQ3, defl(y3)),
                    line("u − ŷ, equations (1)/(2)", EQ1, defl(y1)),
                ],
            },
        ],
    });
    observer_accuracy(&mut section.accuracy, "observer", &claim, &claim1);
    section.claims.deflection = Some(claim);
    skip
}
