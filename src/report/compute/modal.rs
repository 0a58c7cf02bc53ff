//! Modal analysis: Welch responses and the two-mass fit of the `sweep` (and of a
//! recording), and their figure.

use super::super::{
    Figure, Kind, Panel, Progress, ReportError, ReportOptions, Section, Series, Source,
};
use super::timing::{self, simulate};
use super::{FIT, SCALE, TRUTH, accuracy, params_of, scenario};
use crate::Sample;
use crate::ident::modal::{Frf, ModalConfig, ModalFit, analyse};
use crate::model::ModalParams;
use crate::sim::scenario::Excitation;
use std::f64::consts::TAU;
use std::time::Instant;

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
    let (frf, fit) = analyse(&samples, period, &ModalConfig::default())?;
    timing::record(
        &mut section.timing,
        "Welch responses + two-mass fit",
        samples.len() as u64,
        start,
    );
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

pub(super) fn modal_figure(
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
