//! `flexid report`, driven as a user would: a shortened report of the built-in scenarios,
//! its figures, and its claims against independent figures for the same seed (the
//! deflection ratio recomputed here, the closed form of the velocity loop, the rigid-body
//! stiffness, the paper's floors) with the verdict column agreeing; the verdict column on
//! claims that fail; and a report on a recording without the TCP reference.

use flexid::Sample;
use flexid::model::ModalParams;
use flexid::observer::{GainDesign, ObserverSet, TcpObserver};
use flexid::report::experiments::table1::{
    AccelerationSource, LoopSetup, autoregressive_poles, ideal_velocity_loop_mode, nearest_mode,
    velocity_loop_response,
};
use flexid::sim::scenario::Excitation;
use flexid::sim::{Simulator, builtin};
use std::path::{Path, PathBuf};
use std::process::Command;

const SEED: u64 = 7;

fn flexid() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flexid"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("flexid-report-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The first number after `marker` in `line`.
fn number_after(line: &str, marker: &str) -> f64 {
    let at = line
        .find(marker)
        .unwrap_or_else(|| panic!("no {marker:?} in {line}"))
        + marker.len();
    let text: String = line[at..]
        .chars()
        .take_while(|c| c.is_ascii_digit() || matches!(c, '.' | '+' | '-'))
        .collect();
    text.parse()
        .unwrap_or_else(|_| panic!("{text:?} after {marker:?} in {line}"))
}

/// The line of the claims table that starts with `start`.
fn row<'a>(md: &'a str, start: &str) -> &'a str {
    md.lines()
        .find(|l| l.starts_with(start))
        .unwrap_or_else(|| panic!("no row {start:?} in\n{md}"))
}

/// The figure files REPORT.md links.
fn linked_figures(md: &str) -> Vec<String> {
    md.lines()
        .filter(|l| l.starts_with("!["))
        .map(|l| l[l.find("](").unwrap() + 2..l.len() - 1].to_string())
        .collect()
}

/// Checks an SVG file the way a viewer would need it: a document with drawn data. Returns
/// the most points of any polyline.
fn check_svg(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(text.starts_with("<svg"), "{}", path.display());
    assert!(text.trim_end().ends_with("</svg>"), "{}", path.display());
    assert!(text.contains("<text"), "{}: no labels", path.display());
    text.split("<polyline")
        .skip(1)
        .map(|p| {
            let attr = &p[p.find("points=\"").expect("points") + 8..];
            attr[..attr.find('"').unwrap()].split_whitespace().count()
        })
        .max()
        .unwrap_or(0)
}

#[test]
fn a_quick_report_draws_every_figure_and_its_claims_hold_against_independent_figures() {
    let dir = temp_dir("quick");
    let started = std::time::Instant::now();
    let out = flexid()
        .args(["report", "--quick", "--seed", &SEED.to_string(), "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    println!("quick report in {:.2} s", started.elapsed().as_secs_f64());
    // Progress is told on stderr, stage by stage.
    for stage in ["step_impact", "table 1", "traverse", "sweep"] {
        assert!(stderr.contains(stage), "no progress for {stage}: {stderr}");
    }
    let md = std::fs::read_to_string(dir.join("REPORT.md")).unwrap();
    let figures = linked_figures(&md);
    assert_eq!(
        figures,
        [
            "figure4_step_impact.svg",
            "figure5_sensitivity.svg",
            "figure7_8_velocity_loop.svg",
            "tracking_traverse.svg",
            "modal_sweep.svg"
        ]
    );
    for f in &figures {
        let points = check_svg(&dir.join(f));
        // Figure 5 has 11 errors per parameter; every other figure draws long traces.
        let least = if f.starts_with("figure5") { 11 } else { 200 };
        assert!(points >= least, "{f}: longest line has {points} points");
    }
    assert!(
        md.contains("**Simulated.**"),
        "the report says what is simulated"
    );
    assert!(md.contains(&format!("seed {SEED}")));

    // Deflection: the equation (3) observer on step_impact, statistics after 0.2 s.
    let mut s = builtin::by_name("step_impact").unwrap();
    s.seed = SEED;
    let records: Vec<_> = Simulator::new(&s).unwrap().collect();
    let t = records[0].truth;
    let p = ModalParams::new(t.wn_rad_s, t.xi, t.m1_kg, t.mu).unwrap();
    let mut obs = TcpObserver::new(
        ObserverSet::design(p, s.sample_period_s, &GainDesign::default()).unwrap(),
        s.setpoint.start_m,
    );
    let (mut ey, mut d) = (vec![], vec![]);
    for r in &records {
        let e = obs.step(&r.sample);
        if r.truth.t >= 0.2 {
            ey.push(e.y - r.truth.y);
            d.push(r.truth.u - r.truth.y);
        }
    }
    let std = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let ratio = std(&ey) / std(&d);
    let line = row(&md, "| deflection error");
    println!("{line}");
    assert!(
        (number_after(line, "= ") - ratio).abs() <= 5e-5,
        "the report's ratio against {ratio}: {line}"
    );
    assert!((number_after(line, "**") - 100.0 * (1.0 - ratio)).abs() <= 0.05 + 1e-9);
    // The claim, against the paper's floor: 70 % less error than the scale.
    assert!(
        ratio <= 0.3,
        "deflection error only {:.1} % less than the scale (ratio {ratio:.4}; paper: 70 %)",
        100.0 * (1.0 - ratio)
    );
    assert!(line.ends_with("| yes |"), "the verdict disagrees: {line}");

    // Damping: the closed velocity loop's flexible pole without and with the estimated TCP
    // acceleration, against the closed form (continuous plant, PI loop, ideal TCP
    // acceleration) and the paper's +40 %.
    let mut setup = LoopSetup::test_bed(2.0);
    setup.scenario.seed = SEED;
    let ideal = |src| ideal_velocity_loop_mode(&setup, src).unwrap();
    let (ideal_none, ideal_ka) = (
        ideal(AccelerationSource::None),
        ideal(AccelerationSource::Estimated),
    );
    let line = row(&md, "| damping of the closed velocity loop");
    println!("{line}");
    let rise = number_after(line, "**");
    let measured = |after: &str| {
        let at = line
            .find(after)
            .unwrap_or_else(|| panic!("no {after:?} in {line}"))
            + after.len();
        let rest = &line[at..];
        (number_after(rest, ""), number_after(rest, " at "))
    };
    let none = measured("**: ");
    let est = measured("→ ");
    let raw = measured("raw accelerometer ");
    for (what, (d, f), cf, f_bound) in [
        ("no acceleration loop", none, ideal_none, 0.05),
        ("estimated TCP acceleration", est, ideal_ka, 0.05),
        // The raw accelerometer lags (its bandwidth): 8-9 % high in frequency.
        ("raw accelerometer", raw, ideal_ka, 0.15),
    ] {
        assert!(
            (d / cf.damping - 1.0).abs() <= 0.10,
            "{what}: damping {d} against the closed form's {:.4}",
            cf.damping
        );
        assert!(
            (f / cf.frequency_hz - 1.0).abs() <= f_bound,
            "{what}: {f} Hz against the closed form's {:.2} Hz",
            cf.frequency_hz
        );
    }
    // (The dampings are shown to 4 decimals, the rise to 1.)
    assert!(
        (rise - 100.0 * (est.0 / none.0 - 1.0)).abs() <= 0.25,
        "the rise {rise} is not that of the dampings shown: {line}"
    );
    assert!(
        rise >= 40.0,
        "damping rises by {rise:+.1} % (paper: +40 %; closed form {:+.1} %)",
        100.0 * (ideal_ka.damping / ideal_none.damping - 1.0)
    );
    assert!(line.ends_with("| yes |"), "the verdict disagrees: {line}");

    // Stiffness against a 2 Hz, 100 N TCP force: the rigid-body figure 1 + Ka/(M1+M2) from
    // the axis's masses (three-fold at Ka = 2 (M1+M2)), within the paper's "about".
    let plant = &builtin::by_name("step_impact").unwrap().plant;
    let predicted = 1.0 + setup.ka_kg / (plant.m1_kg * (1.0 + plant.mu));
    assert!((predicted - 3.0).abs() < 1e-12);
    let line = row(&md, "| stiffness against a 2 Hz TCP force");
    println!("{line}");
    let (k_est, k_raw) = (
        number_after(line, "**"),
        number_after(line, "raw accelerometer "),
    );
    assert!((number_after(line, "(M1+M2) = ") - predicted).abs() <= 5e-4);
    for (what, k) in [
        ("estimated TCP acceleration", k_est),
        ("raw accelerometer", k_raw),
    ] {
        assert!(
            (k / predicted - 1.0).abs() <= 0.1,
            "{what}: stiffness {k}x against the predicted {predicted}x"
        );
    }
    let spring = number_after(line, "C x̂ alone ");
    assert!(spring < 1.0, "C x̂ alone: {spring}x (a weaker axis)");
    assert!(
        line.contains("| yes (within 10 % of 3x) |"),
        "the verdict disagrees: {line}"
    );

    // Figures 7/8 are the damping experiment itself: the AR(4) fit of their trace over the
    // same window, its pole nearest the closed form's, gives the report's figure.
    let records =
        velocity_loop_response(&setup, AccelerationSource::Estimated, 300.0, 0.5, 0.7).unwrap();
    let window: Vec<f64> = records
        .iter()
        .filter(|r| (0.503..0.65).contains(&r.truth.t))
        .map(|r| r.truth.u - r.truth.y)
        .collect();
    let from_trace = nearest_mode(autoregressive_poles(&window, 4, 1e-4), ideal_ka).unwrap();
    assert!(
        (from_trace.damping - est.0).abs() <= 5e-5
            && (from_trace.frequency_hz - est.1).abs() <= 0.05,
        "{from_trace:?} vs the report's {est:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_without_y_skips_the_figures_that_need_the_tcp_reference() {
    let dir = temp_dir("input");
    // A shortened sweep (8 s through 5-120 Hz), written without the y column.
    let mut s = builtin::by_name("sweep").unwrap();
    s.duration_s = 8.5;
    for e in &mut s.excitation {
        if let Excitation::Sweep { duration_s, .. } = e {
            *duration_s = 8.0;
        }
    }
    let mut csv = String::from("t,u,f,ddy\n");
    for r in Simulator::new(&s).unwrap() {
        let Sample { t, u, f, ddy, .. } = r.sample;
        csv += &format!("{t},{u},{f},{}\n", ddy.unwrap());
    }
    let input = dir.join("axis.csv");
    std::fs::write(&input, csv).unwrap();
    let out_dir = dir.join("out");
    let out = flexid()
        .args(["report", "--input"])
        .arg(&input)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(out_dir.join("REPORT.md")).unwrap();
    let skipped_for_y = |figure: &str| {
        md.lines().any(|l| {
            l.starts_with(&format!("- **{figure}"))
                && l.contains("skipped: the recording has no TCP reference column `y`")
        })
    };
    assert!(skipped_for_y("Figure 4"), "{md}");
    assert!(skipped_for_y("Figure 5"), "{md}");
    assert!(md.contains("- **Figures 7/8 (closed velocity loop)** skipped"));
    assert!(
        row(&md, "| deflection error").contains("not measured"),
        "{md}"
    );
    assert!(
        !md.contains("**Simulated.**"),
        "a recording is not simulated"
    );
    let figures = linked_figures(&md);
    assert_eq!(figures, ["axis_tracking.svg", "axis_modal.svg"]);
    for f in &figures {
        // The modal figure: the measured responses over the ~150 coherent bins.
        assert!(check_svg(&out_dir.join(f)) >= 100, "{f}");
    }
    assert!(!out_dir.join("axis_figure4.svg").exists());
    // The modal fit of the recording found the simulated axis (fn 34.23 Hz at mid-travel).
    let modal = md
        .lines()
        .find(|l| l.contains("the pipeline") && l.contains("started from fn"))
        .unwrap();
    let fn_hz = number_after(modal, "started from fn ");
    assert!((fn_hz / 34.23 - 1.0).abs() < 0.01, "{modal}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A report whose claims all fail: the verdict column must say so, row by row.
#[test]
fn the_verdict_column_says_no_for_claims_that_fail() {
    use flexid::report::experiments::table1::Mode;
    use flexid::report::{
        Claims, Damping, Deflection, Report, ReportOptions, Section, Source, Stiffness, markdown,
    };
    let mode = |damping, frequency_hz| Mode {
        frequency_hz,
        damping,
    };
    let claims = |ratio: f64, damped: f64, stiffer: f64| Claims {
        deflection: Some(Deflection {
            on: "step_impact".into(),
            ratio,
            scale_error_m: 1e-6,
            estimate_error_m: ratio * 1e-6,
            samples: 1000,
        }),
        damping: Some(Damping {
            ka_kg: 160.0,
            none: mode(0.2, 50.0),
            estimated: mode(0.2 * damped, 80.0),
            raw: mode(0.2 * damped, 90.0),
            ideal_none: None,
            ideal_estimated: None,
        }),
        stiffness: Some(Stiffness {
            ka_kg: 160.0,
            frequency_hz: 2.0,
            base_n_per_m: 1e6,
            estimated: stiffer,
            raw: stiffer,
            spring_only: 0.7,
            predicted: 3.0,
            higher: vec![],
        }),
        unavailable: vec![],
    };
    let md = |c: Claims| {
        markdown::report(&Report {
            options: ReportOptions::default(),
            sections: vec![Section {
                title: "claims".into(),
                source: Source::Simulated,
                claims: c,
                figures: vec![],
                skipped: vec![],
                accuracy: vec![],
                timing: vec![],
            }],
        })
    };
    // Just short of each claim: 69 % less error, +39 % damping, 2.69x (10.3 % short of 3x).
    let failing = md(claims(0.31, 1.39, 2.69));
    assert!(row(&failing, "| deflection error").ends_with("| **no** |"));
    assert!(row(&failing, "| damping of the closed velocity loop").ends_with("| **no** |"));
    assert!(
        row(&failing, "| stiffness against a 2 Hz TCP force")
            .ends_with("| **no** (within 10 % of 3x) |")
    );
    // Just past each: the same rows say yes.
    let meeting = md(claims(0.29, 1.41, 2.71));
    assert!(row(&meeting, "| deflection error").ends_with("| yes |"));
    assert!(row(&meeting, "| damping of the closed velocity loop").ends_with("| yes |"));
    assert!(
        row(&meeting, "| stiffness against a 2 Hz TCP force")
            .ends_with("| yes (within 10 % of 3x) |")
    );
}
