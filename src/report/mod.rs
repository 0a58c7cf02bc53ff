//! `flexid report`: the paper's figures and claims, reproduced on the simulated axis (or
//! on a user's recording) and described as SVG charts and a markdown report.
//!
//! Four layers, none of which does IO:
//! - [`experiments`]: the paper's experiments that are not the observer itself (table 1
//!   on the simulated axis, the weaker observer variants).
//! - [`compute`]: runs the built-in scenarios (or analyses a recording) by calling the
//!   library (`sim`, `observer`, `ident`, `pipeline`, [`experiments`]) and returns a
//!   [`Section`]: the claims, the accuracy and timing figures and the figures as data
//!   ([`Figure`]: panels of decimated series, with axis labels and units); one file per
//!   experiment.
//! - [`plot`]: draws a [`Figure`] into an SVG string with `plotters`. No numerics.
//! - [`markdown`]: writes `REPORT.md` from a [`Report`]. No numerics.
//!
//! The command line (`flexid report`) reads recordings, shows progress and writes the
//! files that [`Report::files`] returns.
//!
//! ```
//! use flexid::report::{NoProgress, ReportOptions, compute};
//! let opts = ReportOptions { quick: true, ..ReportOptions::default() };
//! let section = compute::step_impact(&opts, &mut NoProgress).unwrap();
//! let claim = section.claims.deflection.unwrap();
//! assert!(claim.ratio > 0.0 && claim.ratio < 0.3);
//! ```

pub mod compute;
pub mod experiments;
pub mod markdown;
pub mod plot;

use experiments::table1::Mode;

/// The paper's three numbers.
pub mod paper {
    /// Deflection error with the estimated TCP position fed back: 70 % less.
    pub const DEFLECTION_LESS_PCT: f64 = 70.0;
    /// Damping of the closed velocity loop with the estimated TCP acceleration fed back:
    /// +40 %.
    pub const DAMPING_RISE_PCT: f64 = 40.0;
    /// Stiffness against disturbances: about three-fold.
    pub const STIFFNESS_FACTOR: f64 = 3.0;
    /// How close to three-fold counts as "about three-fold" (relative).
    pub const STIFFNESS_TOLERANCE: f64 = 0.10;
}

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// Shortened long scenarios (`traverse` 10 s instead of 20 s, `sweep` 8.5 s instead of
    /// 21 s); the step-impact and table-1 experiments are the same as in a full report.
    pub quick: bool,
    /// Noise seed of every simulated scenario.
    pub seed: u64,
    /// The machine the report ran on, in words (the timing table's context).
    pub machine: String,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self {
            quick: false,
            seed: 1,
            machine: "unknown machine".into(),
        }
    }
}

/// Told what runs, so that a long report can show its progress. Stages are announced with
/// the number of samples they will process; `advance` counts them.
pub trait Progress {
    /// A stage starts.
    fn stage(&mut self, name: &str, samples: u64);
    /// `samples` more were processed in the current stage.
    fn advance(&mut self, samples: u64);
    /// The current stage is done.
    fn done(&mut self);
}

/// Progress that goes nowhere.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&mut self, _: &str, _: u64) {}
    fn advance(&mut self, _: u64) {}
    fn done(&mut self) {}
}

/// The whole report: one section for the built-in scenarios or one per recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// What was asked.
    pub options: ReportOptions,
    /// The sections, in order.
    pub sections: Vec<Section>,
}

/// Where a section's data came from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// The built-in scenarios on the simulated axis.
    Simulated,
    /// A recording in the exchange format.
    Recording {
        /// Its name (the file name).
        name: String,
        /// Samples in it.
        samples: usize,
        /// Its sample period [s].
        period_s: f64,
        /// Whether it has the TCP reference `y` on every sample.
        has_y: bool,
        /// Where the observer's and the identifiers' parameters came from.
        params_source: String,
    },
}

/// The analysis of one data source.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Heading.
    pub title: String,
    /// The data.
    pub source: Source,
    /// The paper's three numbers as far as this source can give them.
    pub claims: Claims,
    /// The figures drawn.
    pub figures: Vec<Figure>,
    /// The figures not drawn, and why.
    pub skipped: Vec<Skipped>,
    /// Accuracy figures.
    pub accuracy: Vec<Accuracy>,
    /// Wall-clock time of each stage.
    pub timing: Vec<Timing>,
}

impl Section {
    pub(crate) fn new(title: impl Into<String>, source: Source) -> Self {
        Self {
            title: title.into(),
            source,
            claims: Claims::default(),
            figures: vec![],
            skipped: vec![],
            accuracy: vec![],
            timing: vec![],
        }
    }

    /// Appends everything of `other` (its figures, claims it has, accuracy, timing).
    pub fn merge(&mut self, other: Section) {
        self.figures.extend(other.figures);
        self.skipped.extend(other.skipped);
        self.accuracy.extend(other.accuracy);
        self.timing.extend(other.timing);
        let c = other.claims;
        self.claims.deflection = self.claims.deflection.take().or(c.deflection);
        self.claims.damping = self.claims.damping.take().or(c.damping);
        self.claims.stiffness = self.claims.stiffness.take().or(c.stiffness);
        self.claims.unavailable.extend(c.unavailable);
    }
}

/// A figure that was not drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// Which figure.
    pub figure: String,
    /// Why not.
    pub reason: String,
}

/// The paper's three numbers, as measured here (absent where the data cannot give them).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Claims {
    /// 70 % less deflection error.
    pub deflection: Option<Deflection>,
    /// +40 % damping.
    pub damping: Option<Damping>,
    /// About three-fold stiffness.
    pub stiffness: Option<Stiffness>,
    /// `(claim, reason)` for each claim this source cannot measure.
    pub unavailable: Vec<(String, String)>,
}

/// The deflection claim: `std(ŷ − y) / std(u − y)`, the error of the estimated TCP position
/// against that of the scale.
#[derive(Debug, Clone, PartialEq)]
pub struct Deflection {
    /// Scenario or recording.
    pub on: String,
    /// `std(ŷ − y) / std(u − y)`.
    pub ratio: f64,
    /// `std(u − y)` [m].
    pub scale_error_m: f64,
    /// `std(ŷ − y)` [m].
    pub estimate_error_m: f64,
    /// Samples in the statistics.
    pub samples: usize,
}

impl Deflection {
    /// How much less error than the scale [%].
    pub fn less_pct(&self) -> f64 {
        100.0 * (1.0 - self.ratio)
    }

    /// Whether the paper's 70 % is reached.
    pub fn meets(&self) -> bool {
        self.less_pct() >= paper::DEFLECTION_LESS_PCT
    }
}

/// The damping claim: the closed velocity loop's flexible mode with and without the
/// estimated TCP acceleration fed back.
#[derive(Debug, Clone, PartialEq)]
pub struct Damping {
    /// Acceleration gain `Ka` [kg].
    pub ka_kg: f64,
    /// Without an acceleration loop.
    pub none: Mode,
    /// With the estimated TCP acceleration.
    pub estimated: Mode,
    /// With the raw accelerometer at the same gain.
    pub raw: Mode,
    /// The closed form without an acceleration loop.
    pub ideal_none: Option<Mode>,
    /// The closed form with an ideal TCP acceleration.
    pub ideal_estimated: Option<Mode>,
}

impl Damping {
    /// Rise of the damping ratio with the estimated TCP acceleration [%].
    pub fn rise_pct(&self) -> f64 {
        100.0 * (self.estimated.damping / self.none.damping - 1.0)
    }

    /// Whether the paper's +40 % is reached.
    pub fn meets(&self) -> bool {
        self.rise_pct() >= paper::DAMPING_RISE_PCT
    }
}

/// The stiffness claim: the slide's amplitude under a slow TCP force, without the
/// acceleration loop over with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stiffness {
    /// Acceleration gain `Ka` [kg].
    pub ka_kg: f64,
    /// Frequency of the TCP force [Hz].
    pub frequency_hz: f64,
    /// Stiffness without the acceleration loop [N/m].
    pub base_n_per_m: f64,
    /// Rise with the estimated TCP acceleration.
    pub estimated: f64,
    /// Rise with the raw accelerometer.
    pub raw: f64,
    /// Rise with the spring acceleration `C x̂` alone.
    pub spring_only: f64,
    /// `1 + Ka/(M1+M2)`.
    pub predicted: f64,
    /// `(frequency [Hz], estimated, raw)` at higher frequencies.
    pub higher: Vec<(f64, f64, f64)>,
}

impl Stiffness {
    /// Whether the rise is within [`paper::STIFFNESS_TOLERANCE`] of three-fold.
    pub fn meets(&self) -> bool {
        (self.estimated / paper::STIFFNESS_FACTOR - 1.0).abs() <= paper::STIFFNESS_TOLERANCE
    }
}

/// One accuracy figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Accuracy {
    /// Group (e.g. `observer`, `EKF`).
    pub group: String,
    /// What is measured.
    pub what: String,
    /// The value.
    pub value: f64,
    /// Its unit (`%`, `µm`, ...; empty for a plain ratio).
    pub unit: String,
    /// Decimals to show.
    pub decimals: usize,
}

/// Wall-clock time of one stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// The stage.
    pub stage: String,
    /// Samples it processed (0 where that means nothing).
    pub samples: u64,
    /// Seconds.
    pub seconds: f64,
}

/// A figure as data: one SVG file of stacked panels.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File name (`figure4_step_impact.svg`).
    pub file: String,
    /// Title (above the panels, and in the report).
    pub title: String,
    /// What it shows (markdown).
    pub caption: String,
    /// The panels, top to bottom.
    pub panels: Vec<Panel>,
}

/// One chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Title of the panel.
    pub title: String,
    /// Horizontal axis label, with its unit.
    pub x_label: String,
    /// Vertical axis label, with its unit.
    pub y_label: String,
    /// Logarithmic axes.
    pub log_x: bool,
    /// Logarithmic vertical axis.
    pub log_y: bool,
    /// The vertical range to show (absent: the data's); what lies outside is drawn at
    /// the edge.
    pub y_range: Option<(f64, f64)>,
    /// The data.
    pub series: Vec<Series>,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A solid line.
    Line,
    /// A dashed line.
    Dashed,
    /// Markers only.
    Markers,
    /// A line with markers.
    LineMarkers,
    /// A shaded band between `points` (lower) and `upper`.
    Band,
}

/// One series of a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Palette index (the same quantity keeps its colour across panels).
    pub color: usize,
    /// How it is drawn.
    pub kind: Kind,
    /// `(x, y)` points (the lower edge for a band).
    pub points: Vec<(f64, f64)>,
    /// The upper edge of a band, one per point; empty otherwise.
    pub upper: Vec<f64>,
}

impl Series {
    /// A series of `kind`.
    pub fn new(
        label: impl Into<String>,
        color: usize,
        kind: Kind,
        points: Vec<(f64, f64)>,
    ) -> Self {
        Self {
            label: label.into(),
            color,
            kind,
            points,
            upper: vec![],
        }
    }

    /// A band between `lower` and `upper` at the same abscissae.
    pub fn band(
        label: impl Into<String>,
        color: usize,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
    ) -> Self {
        Self {
            label: label.into(),
            color,
            kind: Kind::Band,
            points: x.iter().copied().zip(lower.iter().copied()).collect(),
            upper: upper.to_vec(),
        }
    }
}

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A scenario was not valid.
    #[error(transparent)]
    Scenario(#[from] crate::sim::ScenarioError),
    /// No observer could be designed.
    #[error(transparent)]
    Observer(#[from] crate::observer::ObserverError),
    /// A closed-loop experiment failed.
    #[error(transparent)]
    Experiment(#[from] experiments::table1::ExperimentError),
    /// The modal analysis failed.
    #[error(transparent)]
    Modal(#[from] crate::ident::modal::ModalError),
    /// The pipeline refused the samples.
    #[error(transparent)]
    Rejected(#[from] crate::pipeline::Rejection),
    /// The pipeline could not be set up.
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    /// A figure could not be drawn.
    #[error("drawing {file}: {detail}")]
    Plot {
        /// The figure's file.
        file: String,
        /// What went wrong.
        detail: String,
    },
    /// The data cannot give a report.
    #[error("{0}")]
    Data(String),
}

impl Report {
    /// Every file of the report: the figures as SVG and `REPORT.md`, as `(name, content)`.
    pub fn files(&self) -> Result<Vec<(String, String)>, ReportError> {
        let mut out = vec![];
        for section in &self.sections {
            for fig in &section.figures {
                out.push((fig.file.clone(), plot::svg(fig)?));
            }
        }
        out.push(("REPORT.md".into(), markdown::report(self)));
        Ok(out)
    }
}

/// At most `max` points of `points` (in order): where there are more, each of `max / 2`
/// buckets keeps its lowest and highest point, so that peaks and noise bands survive.
pub fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max || max < 4 {
        return points.to_vec();
    }
    let buckets = max / 2;
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in points.chunks(size) {
        let lo = chunk
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.1.total_cmp(&b.1.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let hi = chunk
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let (a, b) = (lo.min(hi), lo.max(hi));
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}
