//! The report's numbers and figures, computed by calling the library: the simulated
//! scenarios ([`simulated`]) or a recording ([`recording`]). No IO.

use super::{
    Accuracy, Damping, Deflection, Figure, Kind, Panel, Progress, ReportError, ReportOptions,
    Section, Series, Skipped, Source, Stiffness, Timing, decimate,
};
use crate::Sample;
use crate::ident::modal::{Frf, ModalConfig, ModalFit, fit_two_mass, welch_frf};
use crate::model::ModalParams;
use crate::observer::sensitivity::{DEFAULT_ERRORS, SensitivityTable, sensitivity};
use crate::observer::table1::{
    AccelerationSource, LoopSetup, command_noise, compliance, ideal_velocity_loop_mode,
    velocity_loop_mode, velocity_loop_response,
};
use crate::observer::variants::{TcpOnlyObserver, Variant, VariantNoise};
use crate::observer::{GainDesign, ObserverSet, TcpObserver};
use crate::pipeline::{AxisConfig, AxisPipeline};
use crate::sim::scenario::{Excitation, TcpForce};
use crate::sim::{Record, Scenario, Simulator, builtin};
use std::f64::consts::TAU;
use std::time::Instant;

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

/// Samples after which the statistics of the step-impact observer start (0.2 s at 10 kHz,
/// as in `tests/observer_sim.rs`): the observer settles from rest.
pub const STEP_IMPACT_SETTLE_S: f64 = 0.2;

/// The impact of the figure 7/8 experiment: time [s] and peak force [N], as
/// [`velocity_loop_mode`] uses them.
pub const VELOCITY_LOOP_IMPACT: (f64, f64) = (0.5, 300.0);

/// `Ka / (M1 + M2)` of the table-1 experiments (three-fold stiffness predicted).
pub const KA_OVER_TOTAL_MASS: f64 = 2.0;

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

fn simulate(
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
    timing.push(Timing {
        stage: format!("simulate `{}` ({} s)", s.name, s.duration_s),
        samples: n,
        seconds: start.elapsed().as_secs_f64(),
    });
    Ok(out)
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

/// The two observers' deflection ratios, equation (3) then equations (1)/(2).
fn observer_accuracy(rows: &mut Vec<Accuracy>, group: &str, eq3: &Deflection, eq1: &Deflection) {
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
fn observe(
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
            crate::sim::scenario::Segment::Step { to_m } => Some(*to_m),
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

    // Figure 5.
    let start = Instant::now();
    let table = sensitivity(
        &samples,
        p,
        period,
        &GainDesign::default(),
        &DEFAULT_ERRORS,
        2000,
    )?;
    section.timing.push(Timing {
        stage: format!("figure 5: {} observer runs", 1 + 4 * DEFAULT_ERRORS.len()),
        samples: (samples.len() * (1 + 4 * DEFAULT_ERRORS.len())) as u64,
        seconds: start.elapsed().as_secs_f64(),
    });
    section.figures.push(figure_5(
        &table,
        "figure5_sensitivity.svg",
        "`step_impact` (simulated)",
    ));
    for row in &table.rows {
        for (e, r) in table.errors.iter().zip(&row.ratio) {
            if let Some(r) = r
                && [-0.2, 0.2].contains(e)
            {
                section.accuracy.push(accuracy(
                    "figure 5 (step_impact)",
                    format!("ratio for {} {:+.0} %", row.parameter.name(), e * 100.0),
                    *r,
                    "",
                    3,
                ));
            }
        }
    }
    progress.done();
    Ok(section)
}

fn figure_5(table: &SensitivityTable, file: &str, on: &str) -> Figure {
    let series = table
        .rows
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let mut points: Vec<(f64, f64)> = table
                .errors
                .iter()
                .zip(&row.ratio)
                .filter_map(|(e, r)| r.map(|r| (e * 100.0, r)))
                .collect();
            points.push((0.0, 1.0));
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            let name = match row.parameter.name() {
                "wn" => "wn (natural frequency)",
                "xi" => "xi (damping ratio)",
                "m1" => "M1 (slide mass)",
                _ => "M2 (headstock mass)",
            };
            Series::new(name, [EQ3, RAW, EQ1, FIT][i % 4], Kind::LineMarkers, points)
        })
        .collect();
    Figure {
        file: file.into(),
        title: "Figure 5: sensitivity of the TCP estimate to parameter errors".into(),
        caption: format!(
            "{on}: the equation (3) observer run with one parameter scaled by 1 + e (an error in \
             M1 keeps M2, one in M2 keeps M1 and wn); ratio = std(ŷ − y | correct) / \
             std(ŷ − y | scaled), 1 = no loss. {} samples after a warm-up of 2000.",
            table.samples
        ),
        panels: vec![Panel {
            title: "ratio of the TCP estimate's error, correct over wrong parameters".into(),
            x_label: "identification error e [%]".into(),
            y_label: "sensitivity ratio [-]".into(),
            log_x: false,
            log_y: false,
            // Room above the curves for the legend.
            y_range: Some((0.0, 1.45)),
            series,
        }],
    }
}

/// Table 1 on the simulated test bed: the stiffness and damping claims, the force-command
/// noise, and figures 7/8.
pub fn table_1(opts: &ReportOptions, progress: &mut dyn Progress) -> Result<Section, ReportError> {
    let mut section = Section::new("table 1", Source::Simulated);
    let mut setup = LoopSetup::test_bed(KA_OVER_TOTAL_MASS);
    setup.scenario.seed = opts.seed;
    let start = Instant::now();
    use AccelerationSource as A;
    progress.stage("table 1: closed loops, figures 7/8", 12);
    let amplitude = 100.0;
    let c = |src, f| compliance(&setup, src, amplitude, f);
    let base = c(A::None, 2.0)?;
    let (est, raw, spring) = (
        c(A::Estimated, 2.0)?,
        c(A::Accelerometer, 2.0)?,
        c(A::EstimatedSpringOnly, 2.0)?,
    );
    progress.advance(4);
    let mut higher = vec![];
    for f in [5.0, 10.0] {
        let b = c(A::None, f)?;
        higher.push((f, b / c(A::Estimated, f)?, b / c(A::Accelerometer, f)?));
        progress.advance(1);
    }
    section.claims.stiffness = Some(Stiffness {
        ka_kg: setup.ka_kg,
        frequency_hz: 2.0,
        base_n_per_m: amplitude / base,
        estimated: base / est,
        raw: base / raw,
        spring_only: base / spring,
        predicted: setup.stiffness_factor(),
        higher,
    });
    let (impact_s, peak_n) = VELOCITY_LOOP_IMPACT;
    let mode = |src| velocity_loop_mode(&setup, src, peak_n);
    section.claims.damping = Some(Damping {
        ka_kg: setup.ka_kg,
        none: mode(A::None)?,
        estimated: mode(A::Estimated)?,
        raw: mode(A::Accelerometer)?,
        ideal_none: ideal_velocity_loop_mode(&setup, A::None),
        ideal_estimated: ideal_velocity_loop_mode(&setup, A::Estimated),
    });
    progress.advance(3);
    for src in [A::Estimated, A::Accelerometer] {
        section.accuracy.push(accuracy(
            "table 1 (simulated test bed)",
            format!(
                "force-command noise, parked, Ka = {:.0} kg, {}",
                setup.ka_kg,
                src.label()
            ),
            command_noise(&setup, src)?,
            "N",
            2,
        ));
    }
    progress.advance(2);

    // Figures 7/8: the time responses behind the damping figures.
    let sources = [
        (A::None, "no acceleration loop", SCALE),
        (A::Estimated, "estimated TCP acceleration", EQ3),
        (A::Accelerometer, "raw accelerometer", RAW),
    ];
    let (from, to) = (impact_s - 0.01, impact_s + 0.15);
    let (mut deflection, mut command) = (vec![], vec![]);
    for (src, label, color) in sources {
        let records = velocity_loop_response(&setup, src, peak_n, impact_s, to)?;
        let kept: Vec<&Record> = records.iter().filter(|r| r.truth.t >= from).collect();
        let u0 = kept.first().map_or(0.0, |r| r.truth.u - r.truth.y);
        deflection.push(line(
            label,
            color,
            kept.iter()
                .map(|r| (r.truth.t, (r.truth.u - r.truth.y - u0) * 1e6))
                .collect(),
        ));
        command.push(line(
            label,
            color,
            kept.iter().map(|r| (r.truth.t, r.command_n)).collect(),
        ));
        progress.advance(1);
    }
    let d = section.claims.damping.clone().expect("set above");
    section.figures.push(Figure {
        file: "figure7_8_velocity_loop.svg".into(),
        title: "Figures 7/8: closed velocity loop after a TCP impact (simulated)".into(),
        caption: format!(
            "The simulated 40 Hz test bed parked with the position loop open, a {peak_n:.0} N impact \
             on the TCP at {impact_s} s. Without acceleration feedback, and with Ka = {:.0} kg = \
             {KA_OVER_TOTAL_MASS} (M1 + M2) times the estimated TCP acceleration or the raw \
             accelerometer (velocity gain raised by {:.2} in both). Damping of the ringing (AR(4) \
             fit of u − y): {:.3} at {:.1} Hz, {:.3} at {:.1} Hz, {:.3} at {:.1} Hz. The raw \
             accelerometer puts its noise into the force command.",
            setup.ka_kg,
            setup.stiffness_factor(),
            d.none.damping,
            d.none.frequency_hz,
            d.estimated.damping,
            d.estimated.frequency_hz,
            d.raw.damping,
            d.raw.frequency_hz,
        ),
        panels: vec![
            Panel {
                title: "(a) deflection between slide and TCP, u − y".into(),
                x_label: "time [s]".into(),
                y_label: "u − y, change [µm]".into(),
                log_x: false,
                log_y: false,
        y_range: None,
                series: deflection,
            },
            Panel {
                title: "(b) force command".into(),
                x_label: "time [s]".into(),
                y_label: "force command [N]".into(),
                log_x: false,
                log_y: false,
        y_range: None,
                series: command,
            },
        ],
    });
    section.timing.push(Timing {
        stage: "table 1 and figures 7/8: 17 simulated closed-loop runs".into(),
        samples: 0,
        seconds: start.elapsed().as_secs_f64(),
    });
    progress.done();
    Ok(section)
}

/// Estimates every 10 ms of a pipeline run: time, slide position, EKF and RLS estimates,
/// and the TCP estimate.
struct Track {
    t: Vec<f64>,
    u: Vec<f64>,
    ekf: Vec<crate::ident::Estimate>,
    rls: Vec<crate::ident::Estimate>,
    y_hat: Vec<f64>,
}

fn run_pipeline(
    samples: &[Sample],
    period: f64,
    initial: ModalParams,
    progress: &mut dyn Progress,
    timing: &mut Vec<Timing>,
) -> Result<(AxisPipeline, Track), ReportError> {
    let mut pipe = AxisPipeline::new(AxisConfig::new(period, initial))?;
    let mut track = Track {
        t: vec![],
        u: vec![],
        ekf: vec![],
        rls: vec![],
        y_hat: vec![],
    };
    let start = Instant::now();
    for chunk in samples.chunks(100) {
        pipe.apply(chunk)?;
        let last = chunk[chunk.len() - 1];
        if let (Some(e), Some(r), Some(tcp)) = (pipe.ekf(), pipe.rls(), pipe.last_tcp()) {
            track.t.push(last.t);
            track.u.push(last.u);
            track.ekf.push(e);
            track.rls.push(r);
            track.y_hat.push(tcp.y);
        }
        progress.advance(chunk.len() as u64);
    }
    timing.push(Timing {
        stage: "pipeline: observer + EKF + RLS + retuner + drift tracker".into(),
        samples: samples.len() as u64,
        seconds: start.elapsed().as_secs_f64(),
    });
    Ok((pipe, track))
}

/// Tracking of `wn` along the `traverse` and the resonance map.
pub fn traverse(opts: &ReportOptions, progress: &mut dyn Progress) -> Result<Section, ReportError> {
    let mut s = scenario("traverse", opts);
    if opts.quick {
        s.duration_s = 10.0;
    }
    let period = s.sample_period_s;
    let mut section = Section::new("traverse", Source::Simulated);
    let n = (s.duration_s / period).round() as u64;
    progress.stage("traverse: tracking and the resonance map", 2 * n);
    let records = simulate(&s, progress, &mut section.timing)?;
    let t0 = records[0].truth;
    // The estimators start 30 % off the truth, as in the tests.
    let initial = ModalParams::new(t0.wn_rad_s * 1.3, t0.xi * 1.3, t0.m1_kg * 0.7, t0.mu * 1.3)
        .map_err(|e| ReportError::Data(e.to_string()))?;
    let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    let (pipe, track) = run_pipeline(&samples, period, initial, progress, &mut section.timing)?;
    // Truth at the tracked instants (every 100th sample, the last of each chunk).
    let truth: Vec<&Record> = records.chunks(100).map(|c| &c[c.len() - 1]).collect();
    let after = |t: f64| t >= 1.0;
    let rms = |est: &[crate::ident::Estimate]| {
        let e: Vec<f64> = est
            .iter()
            .zip(&truth)
            .filter(|(_, r)| after(r.truth.t))
            .map(|(e, r)| (e.params.wn() / r.truth.wn_rad_s - 1.0).powi(2))
            .collect();
        100.0 * (e.iter().sum::<f64>() / e.len() as f64).sqrt()
    };
    let (rms_ekf, rms_rls) = (rms(&track.ekf), rms(&track.rls));
    let group = "identification (traverse)";
    section.accuracy.push(accuracy(
        group,
        "EKF: RMS relative wn error after the first second",
        rms_ekf,
        "%",
        3,
    ));
    section.accuracy.push(accuracy(
        group,
        "RLS: RMS relative wn error after the first second",
        rms_rls,
        "%",
        3,
    ));
    let inside = track
        .ekf
        .iter()
        .zip(&truth)
        .filter(|(e, r)| {
            after(r.truth.t) && (e.params.wn() - r.truth.wn_rad_s).abs() <= 2.0 * e.std.wn_rad_s
        })
        .count();
    let counted = truth.iter().filter(|r| after(r.truth.t)).count();
    section.accuracy.push(accuracy(
        group,
        "EKF: share of instants with the true wn within ±2 std",
        100.0 * inside as f64 / counted.max(1) as f64,
        "%",
        1,
    ));
    // The observer the pipeline keeps tuned, sampled every 100th sample.
    let (mut ey, mut d) = (vec![], vec![]);
    for (yh, r) in track.y_hat.iter().zip(&truth) {
        if after(r.truth.t) {
            ey.push(yh - r.truth.y);
            d.push(r.truth.u - r.truth.y);
        }
    }
    section.accuracy.push(accuracy(
        group,
        "retuned observer: std(ŷ − y) / std(u − y) after 1 s (every 100th sample)",
        std_dev(&ey) / std_dev(&d),
        "",
        3,
    ));
    // The simulator's profile: true wn against the slide position.
    let mut profile: Vec<(f64, f64)> = records
        .iter()
        .step_by(50)
        .map(|r| (r.truth.u, r.truth.wn_rad_s))
        .collect();
    profile.sort_by(|a, b| a.0.total_cmp(&b.0));
    let profile_at = |u: f64| {
        let i = profile.partition_point(|p| p.0 < u).min(profile.len() - 1);
        profile[i].1
    };
    let mut worst: f64 = 0.0;
    let mut bins = 0;
    for bin in pipe.tracker().map().filter(|b| b.wn.count > 0) {
        worst = worst.max((bin.wn.mean / profile_at(bin.position_m) - 1.0).abs());
        bins += 1;
    }
    section.accuracy.push(accuracy(
        group,
        "resonance map: bins visited (20 mm)",
        bins as f64,
        "",
        0,
    ));
    section.accuracy.push(accuracy(
        group,
        "resonance map: worst |wn_map / wn_profile − 1|",
        100.0 * worst,
        "%",
        3,
    ));
    section.accuracy.push(accuracy(
        group,
        "drift tracker: axis-change alarms (fed by the pipeline from the first sample, the EKF converging from 30 % off)",
        pipe.tracker().alarms().len() as f64,
        "",
        0,
    ));
    let truth_series = line(
        "true fn (simulated)",
        TRUTH,
        truth
            .iter()
            .map(|r| (r.truth.t, r.truth.wn_rad_s / TAU))
            .collect(),
    );
    let profile_line = line(
        "simulator's profile (true fn)",
        TRUTH,
        profile.iter().map(|&(u, w)| (u * 1e3, w / TAU)).collect(),
    );
    section.figures.push(tracking_figure(
        "tracking_traverse.svg",
        &format!(
            "`traverse` (simulated, seed {}, {} s): the slide crosses its 0.8 m travel at 0.1 m/s \
             under a 40 N PRBS, fn falls from 45 to 27 Hz and back. The estimators start 30 % off \
             the truth; the pipeline (observer + EKF + RLS + retuner + drift tracker) is read every \
             10 ms. The map's bins are 20 mm wide.",
            s.seed, s.duration_s
        ),
        &track,
        &pipe,
        Some(truth_series),
        Some(profile_line),
    ));
    progress.done();
    Ok(section)
}

/// The vertical range of the line series from `after_t` on, padded by 10 % (so that an
/// estimator's start from far off does not squash the tracking).
fn settled_range(series: &[Series], after_t: f64) -> Option<(f64, f64)> {
    let (lo, hi) = series
        .iter()
        .filter(|s| s.kind == Kind::Line)
        .flat_map(|s| s.points.iter())
        .filter(|p| p.0 >= after_t && p.1.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
    (hi > lo).then_some((lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo)))
}

fn tracking_figure(
    file: &str,
    caption: &str,
    track: &Track,
    pipe: &AxisPipeline,
    truth: Option<Series>,
    profile: Option<Series>,
) -> Figure {
    let hz = |e: &crate::ident::Estimate| e.params.wn() / TAU;
    let lo: Vec<f64> = track
        .ekf
        .iter()
        .map(|e| (e.params.wn() - 2.0 * e.std.wn_rad_s) / TAU)
        .collect();
    let hi: Vec<f64> = track
        .ekf
        .iter()
        .map(|e| (e.params.wn() + 2.0 * e.std.wn_rad_s) / TAU)
        .collect();
    // Decimate the band by stride (it is smooth) to the same budget as the lines.
    let stride = track.t.len().div_ceil(MAX_POINTS).max(1);
    let pick = |v: &[f64]| -> Vec<f64> { v.iter().step_by(stride).copied().collect() };
    let mut over_time = vec![Series::band(
        "EKF ±2 std",
        EKF,
        &pick(&track.t),
        &pick(&lo),
        &pick(&hi),
    )];
    over_time.extend(truth);
    over_time.push(line(
        "EKF",
        EKF,
        track
            .t
            .iter()
            .zip(&track.ekf)
            .map(|(&t, e)| (t, hz(e)))
            .collect(),
    ));
    over_time.push(line(
        "RLS",
        RLS,
        track
            .t
            .iter()
            .zip(&track.rls)
            .map(|(&t, e)| (t, hz(e)))
            .collect(),
    ));
    let map: Vec<(f64, f64)> = pipe
        .tracker()
        .map()
        .filter(|b| b.wn.count > 0)
        .map(|b| (b.position_m * 1e3, b.wn.mean / TAU))
        .collect();
    let settled = settled_range(&over_time, 0.5);
    // Without the simulator's profile the map shares the frequency scale of panel (a).
    let map_range = if profile.is_none() { settled } else { None };
    let mut along = vec![];
    along.extend(profile);
    along.push(Series::new(
        "learned map (EKF, mean per bin)",
        EKF,
        Kind::Markers,
        map,
    ));
    Figure {
        file: file.into(),
        title: "Tracking: the natural frequency over time and along the travel".into(),
        caption: caption.into(),
        panels: vec![
            Panel {
                title: "(a) fn = wn/2π over time".into(),
                x_label: "time [s]".into(),
                y_label: "fn [Hz]".into(),
                log_x: false,
                log_y: false,
                y_range: settled,
                series: over_time,
            },
            Panel {
                title: "(b) resonance map against the slide position".into(),
                x_label: "slide position u [mm]".into(),
                y_label: "fn [Hz]".into(),
                log_x: false,
                log_y: false,
                y_range: map_range,
                series: along,
            },
        ],
    }
}

/// Welch responses and the two-mass fit of `sweep`.
pub fn sweep(opts: &ReportOptions, progress: &mut dyn Progress) -> Result<Section, ReportError> {
    let mut s = scenario("sweep", opts);
    if opts.quick {
        s.duration_s = 8.5;
        for e in &mut s.excitation {
            if let Excitation::Sweep { duration_s, .. } = e {
                *duration_s = 8.0;
            }
        }
    }
    let period = s.sample_period_s;
    let mut section = Section::new("sweep", Source::Simulated);
    progress.stage(
        "sweep: modal analysis",
        (s.duration_s / period).round() as u64,
    );
    let records = simulate(&s, progress, &mut section.timing)?;
    let samples: Vec<Sample> = records.iter().map(|r| r.sample).collect();
    let truth = params_of(&records[0])?;
    let start = Instant::now();
    let frf = welch_frf(&samples, period, 16_384)?;
    let fit = fit_two_mass(&frf, &ModalConfig::default(), 1.0 / period)?;
    section.timing.push(Timing {
        stage: "Welch responses + two-mass fit".into(),
        samples: samples.len() as u64,
        seconds: start.elapsed().as_secs_f64(),
    });
    let group = "modal analysis (sweep)";
    for (name, got, want) in [
        ("wn", fit.params.wn(), truth.wn()),
        ("xi", fit.params.xi(), truth.xi()),
        ("M1", fit.params.m1(), truth.m1()),
        ("mu", fit.params.mu(), truth.mu()),
    ] {
        section.accuracy.push(accuracy(
            group,
            format!("{name}: fitted / true − 1"),
            100.0 * (got / want - 1.0),
            "%",
            3,
        ));
    }
    section.accuracy.push(accuracy(
        group,
        "RMS relative error of the fitted responses",
        fit.fit_error,
        "",
        4,
    ));
    section.figures.push(modal_figure(
        "modal_sweep.svg",
        &format!(
            "`sweep` (simulated, seed {}, {} s): the axis parked mid-travel under a 100 N \
             logarithmic sine sweep. Welch responses ({} segments of 16 384 samples), the two-mass \
             fit over the coherent bins ({:.1}–{:.1} Hz, {} bins; the measured responses are drawn over that band) and the simulator's true model.",
            s.seed, s.duration_s, frf.segments, fit.band_hz.0, fit.band_hz.1, fit.bins
        ),
        &frf,
        &fit,
        Some(truth),
    ));
    progress.done();
    Ok(section)
}

fn modal_figure(
    file: &str,
    caption: &str,
    frf: &Frf,
    fit: &ModalFit,
    truth: Option<ModalParams>,
) -> Figure {
    // The measured responses over the fitted (coherent) band; the models a little beyond.
    let (band_lo, band_hi) = fit.band_hz;
    let (f_lo, f_hi) = (band_lo / 1.5, band_hi * 1.3);
    let measured = |h: &[nalgebra::Complex<f64>]| -> Vec<(f64, f64)> {
        frf.freq_hz
            .iter()
            .zip(h)
            .filter(|(f, _)| (band_lo..=band_hi).contains(*f))
            .map(|(&f, h)| (f, h.norm()))
            .collect()
    };
    let grid: Vec<f64> = (0..=400)
        .map(|i| f_lo * (f_hi / f_lo).powf(i as f64 / 400.0))
        .collect();
    let model = |p: &ModalParams, ddy: bool| -> Vec<(f64, f64)> {
        grid.iter()
            .map(|&f| {
                let w = TAU * f;
                (
                    f,
                    if ddy {
                        p.ddy_over_f(w).norm()
                    } else {
                        p.u_over_f(w).norm()
                    },
                )
            })
            .collect()
    };
    let panel = |ddy: bool| {
        let mut series = vec![Series::new(
            "measured (Welch, fitted band)",
            SCALE,
            Kind::Line,
            measured(if ddy { &frf.ddy_over_f } else { &frf.u_over_f }),
        )];
        if let Some(t) = &truth {
            series.push(Series::new(
                "true model (simulated)",
                TRUTH,
                Kind::Line,
                model(t, ddy),
            ));
        }
        series.push(Series::new(
            format!(
                "fitted: fn {:.2} Hz, xi {:.4}, M1 {:.2} kg, mu {:.4}",
                fit.params.fn_hz(),
                fit.params.xi(),
                fit.params.m1(),
                fit.params.mu()
            ),
            FIT,
            Kind::Dashed,
            model(&fit.params, ddy),
        ));
        Panel {
            title: if ddy {
                "(b) TCP accelerance |Y''/F|".into()
            } else {
                "(a) slide receptance |U/F|".into()
            },
            x_label: "frequency [Hz]".into(),
            y_label: if ddy {
                "|Y''/F| [(m/s²)/N]".into()
            } else {
                "|U/F| [m/N]".into()
            },
            log_x: true,
            log_y: true,
            y_range: None,
            series,
        }
    };
    Figure {
        file: file.into(),
        title: "Modal analysis: measured frequency responses and the fitted two-mass model".into(),
        caption: caption.into(),
        panels: vec![panel(false), panel(true)],
    }
}

/// The same analysis on a recording in the exchange format: the observer and identifiers
/// with `initial` parameters (absent: those of a modal fit of the recording). Figures that
/// need the TCP reference `y` are skipped when the recording lacks it; the closed-loop
/// experiments of table 1 need the simulated axis and are always skipped.
pub fn recording(
    name: &str,
    samples: &[Sample],
    period_s: f64,
    initial: Option<ModalParams>,
    progress: &mut dyn Progress,
) -> Result<Section, ReportError> {
    if samples.len() < 1000 {
        return Err(ReportError::Data(format!(
            "{} samples, a report needs at least 1000",
            samples.len()
        )));
    }
    if samples.iter().any(|s| s.ddy.is_none()) {
        return Err(ReportError::Data(
            "the report needs the accelerometer (ddy) on every sample".into(),
        ));
    }
    let has_y = samples.iter().all(|s| s.y.is_some());
    let stem: String = name
        .rsplit('/')
        .next()
        .unwrap_or(name)
        .trim_end_matches(".csv")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut timing = vec![];
    progress.stage(&format!("{name}: analysis"), 2 * samples.len() as u64);

    // Modal analysis first: it gives the parameters when none are given.
    let start = Instant::now();
    let seg = 1usize << ((1.6 / period_s).max(256.0).log2().round() as u32);
    let seg = seg.min(samples.len().next_power_of_two() / 2).max(16);
    let modal = welch_frf(samples, period_s, seg).and_then(|frf| {
        fit_two_mass(&frf, &ModalConfig::default(), 1.0 / period_s).map(|fit| (frf, fit))
    });
    timing.push(Timing {
        stage: "Welch responses + two-mass fit".into(),
        samples: samples.len() as u64,
        seconds: start.elapsed().as_secs_f64(),
    });
    let (params, params_source) = match (initial, &modal) {
        (Some(p), _) => (p, "given on the command line".to_string()),
        // A fit without a flexible mode (no excitation near the resonance) is no start.
        (None, Ok((_, fit))) if (1e-3..=100.0).contains(&fit.params.mu()) => {
            (fit.params, "the modal fit of the recording".to_string())
        }
        (None, Ok((_, fit))) => {
            return Err(ReportError::Data(format!(
                "no parameters for the observer: the modal fit found no flexible mode (mu = {:.3e}; was the resonance excited?); give --init-wn-hz, --init-xi, --init-m1, --init-mu",
                fit.params.mu()
            )));
        }
        (None, Err(e)) => {
            return Err(ReportError::Data(format!(
                "no parameters for the observer: the modal fit failed ({e}); give --init-wn-hz, --init-xi, --init-m1, --init-mu"
            )));
        }
    };
    let mut section = Section::new(
        format!("Recording `{name}`"),
        Source::Recording {
            name: name.into(),
            samples: samples.len(),
            period_s,
            has_y,
            params_source,
        },
    );
    section.timing = timing;
    let no_y = "the recording has no TCP reference column `y` (a TCP encoder), which it needs";
    let (y3, y1, seconds) = observe(samples, params, period_s).map_err(|e| {
        ReportError::Data(format!(
            "no observer for {} at T = {period_s} s: {e}",
            describe(&params)
        ))
    })?;
    section.timing.push(Timing {
        stage: "observer, equation (3), one pass".into(),
        samples: samples.len() as u64,
        seconds,
    });
    progress.advance(samples.len() as u64);
    if has_y {
        let u: Vec<f64> = samples.iter().map(|s| s.u).collect();
        let y: Vec<f64> = samples.iter().map(|s| s.y.unwrap_or(0.0)).collect();
        let skip = (samples.len() / 10).min(2000);
        let claim = deflection_ratio(name, &u, &y, &y3, skip);
        let claim1 = deflection_ratio(name, &u, &y, &y1, skip);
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
                describe(&params),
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
                        line("observer, equation (3)", EQ3, pts(&y3, 1e3, None)),
                        line("observer, equations (1)/(2)", EQ1, pts(&y1, 1e3, None)),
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
                        line("u − ŷ, equation (3)", EQ3, defl(&y3)),
                        line("u − ŷ, equations (1)/(2)", EQ1, defl(&y1)),
                    ],
                },
            ],
        });
        observer_accuracy(&mut section.accuracy, "observer", &claim, &claim1);
        section.claims.deflection = Some(claim);
        let start = Instant::now();
        let table = sensitivity(
            samples,
            params,
            period_s,
            &GainDesign::default(),
            &DEFAULT_ERRORS,
            skip,
        )?;
        section.timing.push(Timing {
            stage: format!("figure 5: {} observer runs", 1 + 4 * DEFAULT_ERRORS.len()),
            samples: (samples.len() * (1 + 4 * DEFAULT_ERRORS.len())) as u64,
            seconds: start.elapsed().as_secs_f64(),
        });
        section.figures.push(figure_5(
            &table,
            &format!("{stem}_figure5.svg"),
            &format!("`{name}`"),
        ));
    } else {
        for figure in [
            "Figure 4 (TCP position against the observers)",
            "Figure 5 (sensitivity)",
        ] {
            section.skipped.push(Skipped {
                figure: figure.into(),
                reason: no_y.into(),
            });
        }
        section
            .claims
            .unavailable
            .push(("deflection error".into(), no_y.into()));
    }
    let closed_loop = "a closed-loop experiment (the velocity loop re-run with and without acceleration feedback): it needs the simulated axis, not a recording";
    section.skipped.push(Skipped {
        figure: "Figures 7/8 (closed velocity loop)".into(),
        reason: closed_loop.into(),
    });
    section.claims.unavailable.push((
        "damping of the closed velocity loop".into(),
        closed_loop.into(),
    ));
    section
        .claims
        .unavailable
        .push(("stiffness against a TCP force".into(), closed_loop.into()));

    let (pipe, track) = run_pipeline(samples, period_s, params, progress, &mut section.timing)?;
    if let (Some(e), Some(r)) = (track.ekf.last(), track.rls.last()) {
        for (who, est) in [("EKF", e), ("RLS", r)] {
            let p = est.params;
            section.accuracy.push(accuracy(
                "identification (end of recording)",
                format!("{who}: fn [Hz] ({})", est.status.as_str()),
                p.fn_hz(),
                "Hz",
                3,
            ));
            section.accuracy.push(accuracy(
                "identification (end of recording)",
                format!("{who}: xi"),
                p.xi(),
                "",
                4,
            ));
            section.accuracy.push(accuracy(
                "identification (end of recording)",
                format!("{who}: M1"),
                p.m1(),
                "kg",
                2,
            ));
            section.accuracy.push(accuracy(
                "identification (end of recording)",
                format!("{who}: mu"),
                p.mu(),
                "",
                4,
            ));
        }
    }
    section.figures.push(tracking_figure(
        &format!("{stem}_tracking.svg"),
        &format!(
            "`{name}`: the pipeline (observer + EKF + RLS + retuner + drift tracker) started from {}, \
             read every 100 samples. A recording has no truth to draw.",
            describe(&params)
        ),
        &track,
        &pipe,
        None,
        None,
    ));
    match &modal {
        Ok((frf, fit)) => {
            section.figures.push(modal_figure(
                &format!("{stem}_modal.svg"),
                &format!(
                    "`{name}`: Welch responses ({} segments of {seg} samples) and the two-mass fit \
                     over the coherent bins ({:.1}–{:.1} Hz, {} bins, RMS relative error {:.4}).",
                    frf.segments, fit.band_hz.0, fit.band_hz.1, fit.bins, fit.fit_error
                ),
                frf,
                fit,
                None,
            ));
        }
        Err(e) => section.skipped.push(Skipped {
            figure: "Modal analysis".into(),
            reason: format!("the modal fit failed: {e}"),
        }),
    }
    progress.done();
    Ok(section)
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
