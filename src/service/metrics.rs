//! `GET /metrics`: the service's counters in the Prometheus text format (version 0.0.4).
//!
//! Counters and histograms are atomics updated on the ingestion path (no lock); per-axis
//! figures that the pipeline already counts (swaps, alarms, resets, queue depth) are read
//! when scraped.

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

/// Upper bounds of the per-sample step-time histogram [s].
pub const STEP_BUCKETS_S: [f64; 10] = [
    2.5e-7, 5e-7, 1e-6, 2e-6, 4e-6, 8e-6, 1.6e-5, 3.2e-5, 6.4e-5, 1.28e-4,
];

/// Why requests (and, for the first [`SAMPLE_REASONS`] of them, samples) were turned away:
/// the `reason` label, in the order of [`Reason`].
pub const REJECT_REASONS: [&str; 8] = [
    "malformed",
    "non_finite",
    "time_not_increasing",
    "period_mismatch",
    "time_out_of_range",
    "busy",
    "limit",
    "unauthorized",
];

/// How many of [`REJECT_REASONS`] (the first ones) are about the samples themselves, the
/// `reason` labels of `flexid_samples_rejected_total`; the others turn a request away
/// before its samples are read.
pub const SAMPLE_REASONS: usize = 5;

/// Why samples or requests were turned away: the `reason` label of
/// `flexid_samples_rejected_total` (the data reasons) and
/// `flexid_requests_rejected_total` (all of them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// A body or record that does not parse.
    Malformed = 0,
    /// A value is NaN or infinite.
    NonFinite = 1,
    /// Time does not increase.
    TimeNotIncreasing = 2,
    /// The time step is not a whole number of periods, or the batch was recorded at
    /// another period.
    PeriodMismatch = 3,
    /// A time too large to resolve the period.
    TimeOutOfRange = 4,
    /// The axis's queue is full (a request).
    Busy = 5,
    /// A limit of the service (a request).
    Limit = 6,
    /// No or a wrong token (a request).
    Unauthorized = 7,
}

impl Reason {
    /// The label.
    pub fn as_str(self) -> &'static str {
        REJECT_REASONS[self as usize]
    }

    /// Whether the reason is about samples (counted in `flexid_samples_rejected_total`).
    pub fn counts_samples(self) -> bool {
        (self as usize) < SAMPLE_REASONS
    }
}

impl From<&crate::pipeline::Rejection> for Reason {
    fn from(r: &crate::pipeline::Rejection) -> Self {
        use crate::pipeline::Rejection;
        match r {
            Rejection::NonFinite { .. } => Reason::NonFinite,
            Rejection::TimeNotIncreasing { .. } => Reason::TimeNotIncreasing,
            Rejection::PeriodMismatch { .. } | Rejection::ForeignPeriod { .. } => {
                Reason::PeriodMismatch
            }
            Rejection::TimeOutOfRange { .. } => Reason::TimeOutOfRange,
        }
    }
}

/// A histogram of the time one sample takes through the pipeline.
#[derive(Debug, Default)]
pub struct StepHistogram {
    buckets: [AtomicU64; STEP_BUCKETS_S.len()],
    count: AtomicU64,
    /// Sum in nanoseconds.
    sum_ns: AtomicU64,
}

impl StepHistogram {
    /// Records a batch of `n` samples that took `seconds` altogether (each sample counted
    /// at the batch's mean).
    pub fn observe_batch(&self, n: usize, seconds: f64) {
        if n == 0 {
            return;
        }
        let each = seconds / n as f64;
        if let Some(i) = STEP_BUCKETS_S.iter().position(|&b| each <= b) {
            self.buckets[i].fetch_add(n as u64, Ordering::Relaxed);
        }
        self.count.fetch_add(n as u64, Ordering::Relaxed);
        self.sum_ns
            .fetch_add((seconds * 1e9) as u64, Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let mut cumulative = 0;
        for (b, bound) in self.buckets.iter().zip(STEP_BUCKETS_S) {
            cumulative += b.load(Ordering::Relaxed);
            let _ = writeln!(
                out,
                "{name}_bucket{{{labels},le=\"{bound:e}\"}} {cumulative}"
            );
        }
        let count = self.count.load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {count}");
        let sum = self.sum_ns.load(Ordering::Relaxed) as f64 * 1e-9;
        let _ = writeln!(out, "{name}_sum{{{labels}}} {sum:e}");
        let _ = writeln!(out, "{name}_count{{{labels}}} {count}");
    }
}

/// Counters of one axis.
#[derive(Debug, Default)]
pub struct AxisMetrics {
    /// Samples applied.
    pub accepted: AtomicU64,
    /// Per-sample pipeline time.
    pub step: StepHistogram,
}

/// Counters of the whole service.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Samples turned away, by the data reasons (the first [`SAMPLE_REASONS`]).
    pub samples_rejected: [AtomicU64; SAMPLE_REASONS],
    /// Requests (and WebSocket frames) turned away, by reason.
    pub requests_rejected: [AtomicU64; REJECT_REASONS.len()],
}

impl Metrics {
    /// Counts one request turned away under `reason`, its samples unread.
    pub fn reject_request(&self, reason: Reason) {
        self.requests_rejected[reason as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// Counts `n` samples turned away under a data `reason`, and the one request (or
    /// WebSocket frame) they came in.
    pub fn reject_samples(&self, reason: Reason, n: u64) {
        debug_assert!(reason.counts_samples(), "{reason:?} is about requests");
        if let Some(c) = self.samples_rejected.get(reason as usize) {
            c.fetch_add(n, Ordering::Relaxed);
        }
        self.reject_request(reason);
    }
}

/// What is scraped of one axis, besides its [`AxisMetrics`].
#[derive(Debug, Clone, Copy, Default)]
pub struct AxisGauges {
    /// Requests applying or waiting on this axis.
    pub queue_depth: usize,
    /// Observer swaps.
    pub swaps: u64,
    /// Observer swaps wanted but refused.
    pub swaps_refused: u64,
    /// Drift alarms raised.
    pub alarms: u64,
    /// EKF resets after divergence.
    pub ekf_resets: u64,
    /// Samples in the pipeline (since its start or restore).
    pub samples: u64,
}

/// A per-axis figure read when scraped: name, type, help, getter.
type Gauge = (
    &'static str,
    &'static str,
    &'static str,
    fn(&AxisGauges) -> f64,
);

/// Escapes a label value (`\`, `"`, newline).
pub fn label(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Renders everything. `axes` are `(id, counters, gauges)`.
pub fn render(m: &Metrics, axes: &[(String, &AxisMetrics, AxisGauges)]) -> String {
    let mut out = String::new();
    let header = |out: &mut String, name: &str, kind: &str, help: &str| {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
    };
    header(
        &mut out,
        "flexid_samples_accepted_total",
        "counter",
        "Samples applied to an axis.",
    );
    for (id, a, _) in axes {
        let _ = writeln!(
            out,
            "flexid_samples_accepted_total{{axis=\"{}\"}} {}",
            label(id),
            a.accepted.load(Ordering::Relaxed)
        );
    }
    header(
        &mut out,
        "flexid_samples_rejected_total",
        "counter",
        "Samples turned away, by what was wrong with them (a batch refused counts all its \
         samples, a stream the one bad record); requests are counted in \
         flexid_requests_rejected_total.",
    );
    for (reason, n) in REJECT_REASONS.iter().zip(&m.samples_rejected) {
        let _ = writeln!(
            out,
            "flexid_samples_rejected_total{{reason=\"{reason}\"}} {}",
            n.load(Ordering::Relaxed)
        );
    }
    header(
        &mut out,
        "flexid_requests_rejected_total",
        "counter",
        "Requests (and WebSocket frames) turned away, by reason: one per request, whatever \
         its samples; busy, limit and unauthorized turn a request away before its samples \
         are read.",
    );
    for (reason, n) in REJECT_REASONS.iter().zip(&m.requests_rejected) {
        let _ = writeln!(
            out,
            "flexid_requests_rejected_total{{reason=\"{reason}\"}} {}",
            n.load(Ordering::Relaxed)
        );
    }
    header(
        &mut out,
        "flexid_step_seconds",
        "histogram",
        "Pipeline time per sample (observer, identifiers, retuner, tracker), by axis.",
    );
    for (id, a, _) in axes {
        a.step.render(
            &mut out,
            "flexid_step_seconds",
            &format!("axis=\"{}\"", label(id)),
        );
    }
    let gauges: [Gauge; 6] = [
        (
            "flexid_queue_depth",
            "gauge",
            "Ingestion requests applying or waiting, by axis.",
            |g| g.queue_depth as f64,
        ),
        (
            "flexid_observer_swaps_total",
            "counter",
            "Observer matrix swaps, by axis.",
            |g| g.swaps as f64,
        ),
        (
            "flexid_observer_swaps_refused_total",
            "counter",
            "Observer swaps wanted but refused (estimate not trusted, design failed, worse in the shadow run), by axis.",
            |g| g.swaps_refused as f64,
        ),
        (
            "flexid_alarms_total",
            "counter",
            "Drift alarms raised, by axis.",
            |g| g.alarms as f64,
        ),
        (
            "flexid_ekf_resets_total",
            "counter",
            "EKF divergences detected and reset, by axis.",
            |g| g.ekf_resets as f64,
        ),
        (
            "flexid_axis_samples",
            "gauge",
            "Samples through the axis's pipeline since it started or was restored.",
            |g| g.samples as f64,
        ),
    ];
    for (name, kind, help, get) in gauges {
        header(&mut out, name, kind, help);
        for (id, _, g) in axes {
            let _ = writeln!(out, "{name}{{axis=\"{}\"}} {}", label(id), get(g));
        }
    }
    header(&mut out, "flexid_axes", "gauge", "Axes served.");
    let _ = writeln!(out, "flexid_axes {}", axes.len());
    out
}

/// Renders a worker's figures (`flexid serve --nats`).
pub fn render_cluster(f: &super::cluster::Figures) -> String {
    let mut out = String::new();
    let header = |out: &mut String, name: &str, kind: &str, help: &str| {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
    };
    let worker = label(&f.worker);
    header(
        &mut out,
        "flexid_cluster_owned_axes",
        "gauge",
        "Axes this worker holds the lease of (applies the samples of).",
    );
    let _ = writeln!(
        out,
        "flexid_cluster_owned_axes{{worker=\"{worker}\"}} {}",
        f.owned.len()
    );
    let counters = [
        (
            "flexid_cluster_messages_applied_total",
            "Messages of flexid.samples.* whose samples were applied (then acknowledged).",
            f.applied,
        ),
        (
            "flexid_cluster_messages_unknown_axis_total",
            "Messages for an axis this worker does not have (logged, acknowledged, not applied).",
            f.unknown_axis,
        ),
        (
            "flexid_cluster_messages_duplicate_total",
            "Messages delivered again that the axis already held (acknowledged, not applied again).",
            f.duplicates,
        ),
        (
            "flexid_cluster_delivery_gaps_total",
            "Deliveries with a message missing before them (lost on the way): not applied, the subject read again from the last message applied.",
            f.gaps,
        ),
        (
            "flexid_cluster_params_published_total",
            "Parameter documents published on flexid.params.*.",
            f.params_published,
        ),
        (
            "flexid_cluster_leases_acquired_total",
            "Axis leases taken (free, lapsed, or this worker's own from before a restart).",
            f.leases_acquired,
        ),
        (
            "flexid_cluster_takeovers_total",
            "Axis leases taken over from another worker whose lease had lapsed.",
            f.takeovers,
        ),
        (
            "flexid_cluster_leases_lost_total",
            "Axis leases lost to another worker while held (a renewal refused).",
            f.leases_lost,
        ),
        (
            "flexid_cluster_snapshots_shared_total",
            "Axis snapshots written into the cluster's snapshots bucket.",
            f.snapshots_shared,
        ),
        (
            "flexid_cluster_messages_purged_total",
            "Messages taken out of the samples stream: covered by an axis's snapshot in the cluster, or of an axis deleted.",
            f.messages_purged,
        ),
        (
            "flexid_cluster_snapshots_unreadable_total",
            "Cluster snapshots that could not be read at a takeover: the axis replayed its subject from its creation instead, as far as the stream still holds it (what earlier snapshots covered is purged).",
            f.snapshots_unreadable,
        ),
    ];
    for (name, help, v) in counters {
        header(&mut out, name, "counter", help);
        let _ = writeln!(out, "{name}{{worker=\"{worker}\"}} {v}");
    }
    header(
        &mut out,
        "flexid_cluster_messages_refused_total",
        "counter",
        "Messages refused (terminated, never delivered again), by the wire code of the reason.",
    );
    for (reason, n) in &f.refused {
        let _ = writeln!(
            out,
            "flexid_cluster_messages_refused_total{{worker=\"{worker}\",reason=\"{reason}\"}} {n}"
        );
    }
    header(
        &mut out,
        "flexid_cluster_consumer_pending",
        "gauge",
        "The consumers' lag: messages of the owned axes in the stream not yet delivered to this worker (as the last deliveries said).",
    );
    let _ = writeln!(
        out,
        "flexid_cluster_consumer_pending{{worker=\"{worker}\"}} {}",
        f.pending
    );
    header(
        &mut out,
        "flexid_cluster_axis_pending",
        "gauge",
        "By owned axis, its consumer's lag: messages of its subject not yet delivered (as the last delivery said).",
    );
    for (id, n) in &f.lag {
        let _ = writeln!(
            out,
            "flexid_cluster_axis_pending{{axis=\"{}\"}} {n}",
            label(id)
        );
    }
    header(
        &mut out,
        "flexid_cluster_axis_stream_seq",
        "gauge",
        "The stream sequence of the last message applied to the axis.",
    );
    for (id, seq) in &f.axes {
        let _ = writeln!(
            out,
            "flexid_cluster_axis_stream_seq{{axis=\"{}\"}} {seq}",
            label(id)
        );
    }
    out
}
