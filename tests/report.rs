//! `flexid report`, driven as a user would: a shortened report of the built-in scenarios,
//! its figures and its numbers against the library's for the same seed, and a report on a
//! recording without the TCP reference.

use flexid::Sample;
use flexid::model::ModalParams;
use flexid::observer::{GainDesign, ObserverSet, TcpObserver};
use flexid::report::experiments::table1::velocity_loop_response;
use flexid::report::experiments::table1::{
    AccelerationSource, LoopSetup, autoregressive_poles, compliance, velocity_loop_mode,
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
fn a_quick_report_draws_every_figure_and_its_numbers_are_the_librarys() {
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
        "ratio {ratio}"
    );
    assert!((number_after(line, "**") - 100.0 * (1.0 - ratio)).abs() <= 0.05 + 1e-9);
    assert_eq!(line.ends_with("| yes |"), ratio <= 0.3, "{line}");

    // Damping: the closed velocity loop's mode without and with the estimated TCP acceleration.
    let mut setup = LoopSetup::test_bed(2.0);
    setup.scenario.seed = SEED;
    let mode = |src| velocity_loop_mode(&setup, src, 300.0).unwrap();
    let (none, est, raw) = (
        mode(AccelerationSource::None),
        mode(AccelerationSource::Estimated),
        mode(AccelerationSource::Accelerometer),
    );
    let rise = 100.0 * (est.damping / none.damping - 1.0);
    let line = row(&md, "| damping of the closed velocity loop");
    println!("{line}");
    assert!(
        (number_after(line, "**") - rise).abs() <= 0.05 + 1e-9,
        "rise {rise}"
    );
    assert!((number_after(line, "**: ") - none.damping).abs() <= 5e-5);
    assert!((number_after(line, "→ ") - est.damping).abs() <= 5e-5);
    assert!((number_after(line, "raw accelerometer ") - raw.damping).abs() <= 5e-5);
    assert_eq!(line.ends_with("| yes |"), rise >= 40.0, "{line}");

    // Stiffness against a 2 Hz, 100 N TCP force.
    let c = |src| compliance(&setup, src, 100.0, 2.0).unwrap();
    let base = c(AccelerationSource::None);
    let (k_est, k_raw) = (
        base / c(AccelerationSource::Estimated),
        base / c(AccelerationSource::Accelerometer),
    );
    let line = row(&md, "| stiffness against a 2 Hz TCP force");
    println!("{line}");
    assert!((number_after(line, "**") - k_est).abs() <= 5e-4, "{k_est}");
    assert!((number_after(line, "(M1+M2) = ") - setup.stiffness_factor()).abs() <= 5e-4);
    assert!((number_after(line, "raw accelerometer ") - k_raw).abs() <= 5e-4);
    assert_eq!(
        line.contains("| yes (within 10 % of 3x) |"),
        (k_est / 3.0 - 1.0).abs() <= 0.1,
        "{line}"
    );

    // Figures 7/8 are the damping experiment itself: the AR(4) fit of their trace over the
    // same window gives the same mode.
    let records =
        velocity_loop_response(&setup, AccelerationSource::Estimated, 300.0, 0.5, 0.7).unwrap();
    let window: Vec<f64> = records
        .iter()
        .filter(|r| (0.503..0.65).contains(&r.truth.t))
        .map(|r| r.truth.u - r.truth.y)
        .collect();
    let from_trace = autoregressive_poles(&window, 4, 1e-4)
        .into_iter()
        .filter(|m| m.frequency_hz < 500.0)
        .max_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz))
        .unwrap();
    assert!(
        (from_trace.damping - est.damping).abs() < 1e-9,
        "{from_trace:?} vs {est:?}"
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
