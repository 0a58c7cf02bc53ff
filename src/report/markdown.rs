//! Writes `REPORT.md` from a [`Report`]: the claims table, the figures with their
//! captions (and those skipped, with the reason), the accuracy and timing tables.

use super::{Report, Section, Source, paper};
use std::fmt::Write;

/// Text for a table cell (a `|` would end it).
fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "**no**" }
}

/// The claims table's rows for one section.
fn claims_rows(out: &mut String, s: &Section) {
    let c = &s.claims;
    if let Some(d) = &c.deflection {
        let _ = writeln!(
            out,
            "| deflection error, estimated TCP position against the scale (`{}`) | {:.0} % less | **{:.1} % less**: std(ŷ − y) / std(u − y) = {:.4} | {} |",
            d.on,
            paper::DEFLECTION_LESS_PCT,
            d.less_pct(),
            d.ratio,
            yes(d.meets())
        );
    }
    if let Some(d) = &c.damping {
        let ideal = match (d.ideal_none, d.ideal_estimated) {
            (Some(a), Some(b)) => format!("; closed form {:.3} → {:.3}", a.damping, b.damping),
            _ => String::new(),
        };
        let _ = writeln!(
            out,
            "| damping of the closed velocity loop, estimated TCP acceleration fed back (Ka = {:.0} kg, simulated test bed) | +{:.0} % | **{:+.1} %**: {:.4} at {:.1} Hz → {:.4} at {:.1} Hz (raw accelerometer {:.4} at {:.1} Hz{ideal}) | {} |",
            d.ka_kg,
            paper::DAMPING_RISE_PCT,
            d.rise_pct(),
            d.none.damping,
            d.none.frequency_hz,
            d.estimated.damping,
            d.estimated.frequency_hz,
            d.raw.damping,
            d.raw.frequency_hz,
            yes(d.meets())
        );
    }
    if let Some(k) = &c.stiffness {
        let _ = writeln!(
            out,
            "| stiffness against a {} Hz TCP force, estimated TCP acceleration fed back (Ka = {:.0} kg, simulated test bed) | about {:.0}x | **{:.3}x** (predicted 1 + Ka/(M1+M2) = {:.3}x; raw accelerometer {:.3}x; C x̂ alone {:.3}x) | {} (within {:.0} % of {:.0}x) |",
            k.frequency_hz,
            k.ka_kg,
            paper::STIFFNESS_FACTOR,
            k.estimated,
            k.predicted,
            k.raw,
            k.spring_only,
            if k.meets() { "yes" } else { "**no**" },
            100.0 * paper::STIFFNESS_TOLERANCE,
            paper::STIFFNESS_FACTOR
        );
    }
    for (claim, reason) in &c.unavailable {
        let _ = writeln!(out, "| {claim} | | not measured: {reason} | – |");
    }
}

/// `REPORT.md`.
pub fn report(r: &Report) -> String {
    let mut out = String::new();
    let o = &r.options;
    let _ = writeln!(out, "# flexid report\n");
    let simulated = r.sections.iter().any(|s| s.source == Source::Simulated);
    let _ = writeln!(
        out,
        "Written by `flexid report`{}. It makes the case of *Improvement of the Performance in \
         Machine Tools by Means of State Space Control Strategies* (figures 4, 5, 7, 8 and its \
         three numbers) about flexid itself.\n",
        if o.quick {
            " with `--quick` (shortened `traverse` and `sweep`)"
        } else {
            ""
        }
    );
    if simulated {
        let _ = writeln!(
            out,
            "**Simulated.** The built-in scenarios run on flexid's simulated axis: the two-mass \
             plant, its sensors (noise seeded with seed {}) and the cascade controller are all \
             simulated, not measured on a machine; the paper's numbers come from a real test bed. \
             The same seed gives the same numbers, bit for bit.\n",
            o.seed
        );
    }
    let _ = writeln!(out, "Machine: {}.\n", o.machine);

    let _ = writeln!(out, "## The paper's claims\n");
    let _ = writeln!(
        out,
        "| claim | paper | flexid | meets the paper? |\n|---|---|---|---|"
    );
    for s in &r.sections {
        claims_rows(&mut out, s);
    }
    let _ = writeln!(out);

    for s in &r.sections {
        let _ = writeln!(out, "## {}\n", s.title);
        if let Source::Recording {
            name,
            samples,
            period_s,
            has_y,
            params_source,
        } = &s.source
        {
            let _ = writeln!(
                out,
                "A recording in the exchange format: `{name}`, {samples} samples at T = {:.2} µs, \
                 {}. The observer and the identifiers start from the parameters of {params_source}.\n",
                period_s * 1e6,
                if *has_y {
                    "with the TCP reference `y`"
                } else {
                    "without the TCP reference `y`"
                }
            );
        }
        for f in &s.figures {
            let _ = writeln!(
                out,
                "### {}\n\n![{}]({})\n\n{}\n",
                f.title, f.title, f.file, f.caption
            );
        }
        if !s.skipped.is_empty() {
            let _ = writeln!(out, "### Skipped figures\n");
            for k in &s.skipped {
                let _ = writeln!(out, "- **{}** skipped: {}.", k.figure, k.reason);
            }
            let _ = writeln!(out);
        }
        if !s.accuracy.is_empty() {
            let _ = writeln!(
                out,
                "### Accuracy\n\n| group | figure | value |\n|---|---|---|"
            );
            for a in &s.accuracy {
                let unit = if a.unit.is_empty() {
                    String::new()
                } else {
                    format!(" {}", a.unit)
                };
                let _ = writeln!(
                    out,
                    "| {} | {} | {:.*}{unit} |",
                    cell(&a.group),
                    cell(&a.what),
                    a.decimals,
                    a.value
                );
            }
            let _ = writeln!(out);
        }
        if !s.timing.is_empty() {
            let _ = writeln!(
                out,
                "### Timing\n\nWall-clock time of each stage in this run, on {}.\n\n| stage | samples | time | per sample |\n|---|---|---|---|",
                o.machine
            );
            let mut total = 0.0;
            for t in &s.timing {
                total += t.seconds;
                let per = if t.samples > 0 {
                    format!("{:.0} ns", 1e9 * t.seconds / t.samples as f64)
                } else {
                    "–".into()
                };
                let samples = if t.samples > 0 {
                    t.samples.to_string()
                } else {
                    "–".into()
                };
                let _ = writeln!(
                    out,
                    "| {} | {samples} | {:.3} s | {per} |",
                    t.stage, t.seconds
                );
            }
            let _ = writeln!(out, "| **total** | | **{total:.3} s** | |\n");
        }
    }
    out
}
