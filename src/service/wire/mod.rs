//! The bodies of `/v1`: the requests, and the responses one type per shape, each built from the domain types
//! (`From<&Domain>` where one value makes it). HTTP answers, WebSocket answers and SSE events
//! all use these; `api/openapi.yaml` documents them field by field and `tests/service/service.rs`
//! holds real answers to that document. Field names carry their units (`wn_rad_s`, `y_m`).
//!
//! No IO and no locking here: the routes lock an axis's pipeline and hand it over.
//!
//! Some 460 lines: the response types of the reads (parameters, estimates, observer, drift,
//! events, axis summary) and their `From` impls, kept together so that they read against
//! one part of `api/openapi.yaml`; the requests are in `requests.rs`, the analysis answers
//! in `analysis.rs`, the health entries every axis answer carries in `health.rs`.

mod analysis;
mod health;
mod requests;

pub use analysis::*;
pub use health::*;
pub use requests::*;

use crate::ident::{Estimate, Figures, ParamStd};
use crate::model::ModalParams;
use crate::observer::TcpEstimate;
use crate::pipeline::{Applied, AxisPipeline};
use crate::sim::Truth;
use serde::Serialize;

/// `GET /healthz`.
#[derive(Debug, Clone, Serialize)]
pub struct Liveness {
    /// Always `ok`.
    pub status: &'static str,
}

/// Modal parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Params {
    /// Natural frequency [rad/s].
    pub wn_rad_s: f64,
    /// Natural frequency [Hz].
    pub fn_hz: f64,
    /// Damping ratio.
    pub xi: f64,
    /// Slide mass [kg].
    pub m1_kg: f64,
    /// Mass ratio `M2/M1`.
    pub mu: f64,
}

impl From<&ModalParams> for Params {
    fn from(p: &ModalParams) -> Self {
        Self {
            wn_rad_s: p.wn(),
            fn_hz: p.fn_hz(),
            xi: p.xi(),
            m1_kg: p.m1(),
            mu: p.mu(),
        }
    }
}

/// Standard deviations of the parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Std {
    /// [rad/s]
    pub wn_rad_s: f64,
    /// [-]
    pub xi: f64,
    /// [kg]
    pub m1_kg: f64,
    /// [-]
    pub mu: f64,
}

impl From<&ParamStd> for Std {
    fn from(s: &ParamStd) -> Self {
        Self {
            wn_rad_s: s.wn_rad_s,
            xi: s.xi,
            m1_kg: s.m1_kg,
            mu: s.mu,
        }
    }
}

/// The figures behind an identifier's status.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FiguresWire {
    /// Mean normalised innovation squared (1 when consistent).
    pub nis: f64,
    /// Excitation measure.
    pub excitation: f64,
    /// The threshold below which the excitation is insufficient.
    pub excitation_threshold: f64,
    /// Resets after a divergence.
    pub resets: u64,
    /// A force on the TCP keeps the accelerometer out of the parameters' update.
    pub tcp_force: bool,
    /// A second mode above the first [Hz]; the identifier learns below it.
    pub second_mode_hz: Option<f64>,
    /// The part of `std` that allows for a parameter that moves; the rest is the
    /// estimation part.
    pub tracking_std: Std,
}

impl From<&Figures> for FiguresWire {
    fn from(f: &Figures) -> Self {
        Self {
            nis: f.nis,
            excitation: f.excitation,
            excitation_threshold: f.excitation_threshold,
            resets: f.resets,
            tcp_force: f.tcp_force,
            second_mode_hz: f.second_mode_hz,
            tracking_std: Std::from(&f.tracking_std),
        }
    }
}

/// An identifier's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimateWire {
    /// `converging`, `converged`, `insufficient_excitation` or `diverged`.
    pub status: &'static str,
    /// The parameters.
    #[serde(flatten)]
    pub params: Params,
    /// Headstock mass `mu M1` [kg].
    pub m2_kg: f64,
    /// Their standard deviations.
    pub std: Std,
    /// The figures behind the status.
    pub figures: FiguresWire,
}

impl From<&Estimate> for EstimateWire {
    fn from(e: &Estimate) -> Self {
        Self {
            status: e.status.as_str(),
            params: Params::from(&e.params),
            m2_kg: e.params.m2(),
            std: Std::from(&e.std),
            figures: FiguresWire::from(&e.figures),
        }
    }
}

/// The observer's parameters in the parameters document.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ObserverParams {
    /// The parameters its matrices were built from.
    #[serde(flatten)]
    pub params: Params,
    /// The matrices' version.
    pub version: u64,
    /// Swaps so far.
    pub swaps: u64,
    /// Swaps wanted but refused, by reason.
    pub refused: RefusedWire,
}

/// Swaps the retuner refused, by reason (`crate::pipeline::Refusals`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RefusedWire {
    /// All refusals.
    pub total: u64,
    /// The estimate was not trusted (disturbed, diverged, insufficient excitation, the
    /// identifiers disagreeing, or not yet trusted for the settling time).
    pub untrusted: u64,
    /// No stabilising gain for the estimated parameters.
    pub design_failed: u64,
    /// The candidate predicted the last window worse than the running set.
    pub worse_in_shadow: u64,
}

impl From<&crate::pipeline::Refusals> for RefusedWire {
    fn from(r: &crate::pipeline::Refusals) -> Self {
        Self {
            total: r.total(),
            untrusted: r.untrusted,
            design_failed: r.design_failed,
            worse_in_shadow: r.worse_in_shadow,
        }
    }
}

/// The truth of a simulated axis at its last sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthWire {
    /// The true parameters there.
    #[serde(flatten)]
    pub params: Params,
    /// Time [s].
    pub t: f64,
}

impl From<&Truth> for TruthWire {
    fn from(t: &Truth) -> Self {
        Self {
            params: Params {
                wn_rad_s: t.wn_rad_s,
                fn_hz: t.wn_rad_s / (2.0 * std::f64::consts::PI),
                xi: t.xi,
                m1_kg: t.m1_kg,
                mu: t.mu,
            },
            t: t.t,
        }
    }
}

/// `GET /v1/axes/{id}` and each entry of `GET /v1/axes`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxisSummary {
    /// Axis id.
    pub id: String,
    /// Sample period [s].
    pub sample_period_s: f64,
    /// Samples applied so far.
    pub samples: u64,
    /// The identifier the observer follows (`ekf`, `rls`).
    pub active: Option<&'static str>,
    /// Its status.
    pub status: Option<&'static str>,
    /// The identifiers that run.
    pub identifiers: Vec<&'static str>,
    /// Whether a simulation streams (or streamed) into it.
    pub simulated: bool,
    /// What looks wrong with its data.
    pub health: Vec<HealthEntry>,
    /// The sensor figures the identifiers use, and where each came from.
    pub sensors: SensorsDoc,
}

/// The sensor figures of an axis in use: each `stated` (with the axis), `read` (off its
/// first second of samples, `docs/model.md` §1.5) or `default` (not stated, not yet read).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorsDoc {
    /// The accelerometer's noise [m/s²].
    pub acc_noise_m_s2: f64,
    /// Where it came from.
    pub acc_noise_source: &'static str,
    /// The linear scale's resolution [m].
    pub scale_resolution_m: f64,
    /// Where it came from.
    pub scale_resolution_source: &'static str,
    /// The motor force's noise [N].
    pub force_noise_n: f64,
    /// Where it came from.
    pub force_noise_source: &'static str,
    /// The accelerometer's bandwidth [Hz], if given.
    pub acc_bandwidth_hz: Option<f64>,
}

impl SensorsDoc {
    fn new(p: &AxisPipeline) -> Self {
        let f = p.sensor_figures();
        Self {
            acc_noise_m_s2: f.noise.acc_noise_m_s2,
            acc_noise_source: f.acc_noise.as_str(),
            scale_resolution_m: f.noise.scale_resolution_m,
            scale_resolution_source: f.scale_resolution.as_str(),
            force_noise_n: f.noise.force_noise_n,
            force_noise_source: f.force_noise.as_str(),
            acc_bandwidth_hz: f.noise.acc_bandwidth_hz,
        }
    }
}

impl AxisSummary {
    /// The summary of axis `id`.
    pub fn new(id: &str, p: &AxisPipeline, simulated: bool) -> Self {
        let status = match p.active() {
            Some(crate::pipeline::Active::Ekf) => p.ekf().map(|e| e.status.as_str()),
            Some(crate::pipeline::Active::Rls) => p.rls().map(|e| e.status.as_str()),
            None => None,
        };
        let identifiers = [
            p.config().ekf.then_some("ekf"),
            p.config().rls.then_some("rls"),
        ]
        .into_iter()
        .flatten()
        .collect();
        Self {
            id: id.to_string(),
            sample_period_s: p.config().sample_period_s,
            samples: p.samples(),
            active: p.active().map(|a| a.as_str()),
            status,
            identifiers,
            simulated,
            health: health(p),
            sensors: SensorsDoc::new(p),
        }
    }
}

/// `GET /v1/axes`.
#[derive(Debug, Clone, Serialize)]
pub struct AxisList {
    /// Every axis, in id order.
    pub axes: Vec<AxisSummary>,
}

/// `GET /v1/axes/{id}/parameters` (and the SSE `parameters` event).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParametersDoc {
    /// Axis id.
    pub axis: String,
    /// Samples applied so far.
    pub samples: u64,
    /// Time of the last sample [s].
    pub t: Option<f64>,
    /// The identifier the observer follows.
    pub active: Option<&'static str>,
    /// The EKF's estimate, when it runs.
    pub ekf: Option<EstimateWire>,
    /// The RLS's estimate, when it runs.
    pub rls: Option<EstimateWire>,
    /// The observer's parameters.
    pub observer: ObserverParams,
    /// The truth of a simulated axis.
    pub truth: Option<TruthWire>,
    /// The last slide position [m].
    pub u_m: Option<f64>,
    /// What looks wrong with the data.
    pub health: Vec<HealthEntry>,
}

impl ParametersDoc {
    /// The document of axis `id`.
    pub fn new(id: &str, p: &AxisPipeline, truth: Option<&Truth>) -> Self {
        let obs = p.observer();
        let set = obs.set();
        Self {
            axis: id.to_string(),
            samples: p.samples(),
            t: p.last_t(),
            active: p.active().map(|a| a.as_str()),
            ekf: p.ekf().as_ref().map(EstimateWire::from),
            rls: p.rls().as_ref().map(EstimateWire::from),
            observer: ObserverParams {
                params: Params::from(&set.params),
                version: set.version,
                swaps: obs.swaps(),
                refused: RefusedWire::from(&p.retuner().refused()),
            },
            truth: truth.map(TruthWire::from),
            u_m: p.last_sample().map(|s| s.u),
            health: health(p),
        }
    }
}

/// The observer's TCP estimate at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tcp {
    /// Time [s].
    pub t: f64,
    /// TCP position [m].
    pub y_m: f64,
    /// TCP velocity [m/s].
    pub dy_m_s: f64,
    /// TCP acceleration with the external force [m/s²].
    pub ddy_m_s2: f64,
    /// TCP acceleration from the spring alone (second row of `C x̂`) [m/s²].
    pub ddy_spring_m_s2: f64,
    /// Slide position [m].
    pub u_m: f64,
    /// Slide velocity [m/s].
    pub du_m_s: f64,
    /// Version of the matrices that produced it.
    pub version: u64,
}

impl From<&TcpEstimate> for Tcp {
    fn from(e: &TcpEstimate) -> Self {
        Self {
            t: e.t,
            y_m: e.y,
            dy_m_s: e.dy,
            ddy_m_s2: e.ddy_total,
            ddy_spring_m_s2: e.ddy,
            u_m: e.u,
            du_m_s: e.du,
            version: e.version,
        }
    }
}

/// A point of the estimates' history: the estimate and what was measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TcpPoint {
    /// The estimate.
    #[serde(flatten)]
    pub tcp: Tcp,
    /// The scale's reading [m].
    pub u_measured_m: f64,
    /// The TCP reference, when the stream carries it [m].
    pub y_reference_m: Option<f64>,
}

impl From<&crate::pipeline::HistoryPoint> for TcpPoint {
    fn from(h: &crate::pipeline::HistoryPoint) -> Self {
        Self {
            tcp: Tcp::from(&h.tcp),
            u_measured_m: h.sample.u,
            y_reference_m: h.sample.y,
        }
    }
}

/// `GET /v1/axes/{id}/estimates`.
#[derive(Debug, Clone, Serialize)]
pub struct EstimatesDoc {
    /// Axis id.
    pub axis: String,
    /// The latest estimate.
    pub latest: Option<Tcp>,
    /// The decimated recent history, oldest first.
    pub history: Vec<TcpPoint>,
}

impl EstimatesDoc {
    /// The estimates of axis `id`, the history paged by `page`.
    pub fn new(id: &str, p: &AxisPipeline, page: &Page) -> Self {
        Self {
            axis: id.to_string(),
            latest: p.last_tcp().as_ref().map(Tcp::from),
            history: page.newest(p.history(), |h| h.tcp.t, TcpPoint::from),
        }
    }
}

/// Which entries of a history a read returns: `?since=T&limit=N`, the entries with
/// `t > since`, the newest `limit` of them, oldest first (newest last).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Page {
    /// Only entries after this time [s].
    pub since: Option<f64>,
    /// The most entries.
    pub limit: usize,
}

impl Page {
    /// `limit` when none is given.
    pub const DEFAULT_LIMIT: usize = 1000;
    /// The largest `limit` accepted.
    pub const MAX_LIMIT: usize = 10_000;

    /// Selects from `items` (oldest first) by the time `t` of each, converting the chosen.
    pub fn newest<I, T, W>(&self, items: I, t: impl Fn(&T) -> f64, wire: impl Fn(T) -> W) -> Vec<W>
    where
        I: DoubleEndedIterator<Item = T>,
    {
        let since = self.since.unwrap_or(f64::NEG_INFINITY);
        let mut chosen: Vec<W> = items
            .rev()
            .take_while(|x| t(x) > since)
            .take(self.limit)
            .map(wire)
            .collect();
        chosen.reverse();
        chosen
    }
}

impl Default for Page {
    fn default() -> Self {
        Self {
            since: None,
            limit: Self::DEFAULT_LIMIT,
        }
    }
}

/// The answer to an ingestion request (`POST /v1/axes/{id}/samples`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ingested {
    /// Records applied by this request.
    pub accepted: usize,
    /// Records applied to the axis so far.
    pub samples: u64,
    /// Samples of the axis's last committed snapshot: what survives a crash.
    pub snapshot_samples: u64,
    /// Gaps bridged by prediction.
    pub gaps_bridged: u64,
    /// Restarts of the estimators after a long gap.
    pub restarts: u64,
    /// Observer swaps during this request.
    pub swaps: u64,
}

impl Ingested {
    /// What `applied` did, with the axis's counts after it.
    pub fn new(applied: &Applied, samples: u64, snapshot_samples: u64) -> Self {
        Self {
            accepted: applied.accepted,
            samples,
            snapshot_samples,
            gaps_bridged: applied.gaps_bridged,
            restarts: applied.restarts,
            swaps: applied.swaps,
        }
    }
}

/// The answer to a WebSocket frame.
#[derive(Debug, Clone, Serialize)]
pub struct FrameAnswer {
    /// Records of this frame applied.
    pub accepted: usize,
    /// Records applied to the axis so far.
    pub samples: u64,
    /// The latest TCP estimate.
    pub latest: Option<Tcp>,
    /// The EKF's estimate, when it runs.
    pub ekf: Option<EstimateWire>,
}

#[cfg(test)]
mod tests;
