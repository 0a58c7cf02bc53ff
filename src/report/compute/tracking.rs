//! Tracking: the pipeline (observer + EKF + RLS + retuner + drift tracker) along the
//! `traverse`, the resonance map, and the tracking figure a recording shares.

use super::super::{
    Figure, Kind, Panel, Progress, ReportError, ReportOptions, Section, Series, Source, Timing,
};
use super::timing::{self, simulate};
use super::{EKF, MAX_POINTS, RLS, TRUTH, accuracy, line, scenario, std_dev};
use crate::Sample;
use crate::model::ModalParams;
use crate::pipeline::{AxisConfig, AxisPipeline};
use crate::sim::Record;
use std::f64::consts::TAU;
use std::time::Instant;

/// Estimates every 10 ms of a pipeline run: time, slide position, EKF and RLS estimates,
/// and the TCP estimate.
pub(super) struct Track {
    t: Vec<f64>,
    u: Vec<f64>,
    pub(super) ekf: Vec<crate::ident::Estimate>,
    pub(super) rls: Vec<crate::ident::Estimate>,
    y_hat: Vec<f64>,
}

pub(super) fn run_pipeline(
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
    timing::record(
        timing,
        "pipeline: observer + EKF + RLS + retuner + drift tracker",
        samples.len() as u64,
        start,
    );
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

pub(super) fn tracking_figure(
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
