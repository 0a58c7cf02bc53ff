//! The report on a recording in the exchange format: the same analyses as far as its
//! columns allow, the closed-loop experiments always skipped.

use super::super::{Progress, ReportError, Section, Skipped, Source, Timing};
use super::tracking::{run_pipeline, tracking_figure};
use super::{accuracy, describe, figure4, figure5, modal, timing};
use crate::Sample;
use crate::ident::modal::{ModalConfig, analyse};
use crate::model::ModalParams;
use std::time::Instant;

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
    let modal = analyse(samples, period_s, &ModalConfig::default());
    timing::record(
        &mut timing,
        "Welch responses + two-mass fit",
        samples.len() as u64,
        start,
    );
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
    let (y3, y1, seconds) = figure4::observe(samples, params, period_s).map_err(|e| {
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
        let skip = figure4::on_recording(&mut section, name, &stem, samples, &params, &y3, &y1);
        figure5::stage(
            &mut section,
            samples,
            params,
            period_s,
            skip,
            &format!("{stem}_figure5.svg"),
            &format!("`{name}`"),
        )?;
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
            section.figures.push(modal::modal_figure(
                &format!("{stem}_modal.svg"),
                &format!(
                    "`{name}`: Welch responses ({} segments of {} samples) and the two-mass fit \
                     over the coherent bins ({:.1}–{:.1} Hz, {} bins, RMS relative error {:.4}).",
                    frf.segments,
                    frf.segment_len,
                    fit.band_hz.0,
                    fit.band_hz.1,
                    fit.bins,
                    fit.fit_error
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
