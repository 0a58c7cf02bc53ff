//! Figure 5: the sensitivity of the TCP estimate to parameter errors, one stage for every
//! source that has the TCP reference (`step_impact`, a recording with `y`).

use super::super::{Figure, Kind, Panel, ReportError, Section, Series, Timing};
use super::{EQ1, EQ3, FIT, RAW, accuracy};
use crate::Sample;
use crate::model::ModalParams;
use crate::observer::GainDesign;
use crate::observer::sensitivity::{DEFAULT_ERRORS, SensitivityTable, sensitivity};
use std::time::Instant;

/// The figure-5 stage: the sensitivity table of `samples` with the correct parameters `p`
/// (statistics after `skip` samples), its timing and the figure `file` (described as
/// computed `on` something) added to `section`. Returns the table.
pub(super) fn stage(
    section: &mut Section,
    samples: &[Sample],
    p: ModalParams,
    period_s: f64,
    skip: usize,
    file: &str,
    on: &str,
) -> Result<SensitivityTable, ReportError> {
    let start = Instant::now();
    let table = sensitivity(
        samples,
        p,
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
    section.figures.push(figure(&table, file, on));
    Ok(table)
}

/// The table's ratios at ±20 % as accuracy rows of `group`.
pub(super) fn accuracy_rows(section: &mut Section, table: &SensitivityTable, group: &str) {
    for row in &table.rows {
        for (e, r) in table.errors.iter().zip(&row.ratio) {
            if let Some(r) = r
                && [-0.2, 0.2].contains(e)
            {
                section.accuracy.push(accuracy(
                    group,
                    format!("ratio for {} {:+.0} %", row.parameter.name(), e * 100.0),
                    *r,
                    "",
                    3,
                ));
            }
        }
    }
}

fn figure(table: &SensitivityTable, file: &str, on: &str) -> Figure {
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
