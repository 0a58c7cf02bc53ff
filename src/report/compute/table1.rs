//! Table 1 and figures 7/8 on the simulated test bed: acceleration feedback into the
//! velocity loop (the experiments of [`crate::report::experiments::table1`]).

use super::super::{
    Damping, Figure, Panel, Progress, ReportError, ReportOptions, Section, Source, Stiffness,
};
use super::{EQ3, RAW, SCALE, accuracy, line, timing};
use crate::report::experiments::table1::{
    AccelerationSource, LoopSetup, command_noise, compliance, ideal_velocity_loop_mode,
    velocity_loop_mode, velocity_loop_response,
};
use crate::sim::Record;
use std::time::Instant;

/// The impact of the figure 7/8 experiment: time [s] and peak force [N], as
/// [`velocity_loop_mode`] uses them.
pub const VELOCITY_LOOP_IMPACT: (f64, f64) = (0.5, 300.0);

/// `Ka / (M1 + M2)` of the table-1 experiments (three-fold stiffness predicted).
pub const KA_OVER_TOTAL_MASS: f64 = 2.0;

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
             fit of u − y, its pole nearest the closed form's flexible pole): {:.3} at {:.1} Hz, {:.3} at {:.1} Hz, {:.3} at {:.1} Hz. The raw \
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
    timing::record(
        &mut section.timing,
        "table 1 and figures 7/8: 17 simulated closed-loop runs",
        0,
        start,
    );
    progress.done();
    Ok(section)
}
