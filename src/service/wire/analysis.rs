//! The analysis documents: the observer, drift, sensitivity, events, simulation.

use super::{Params, Std};
use crate::ident::drift::{Alarm, DriftRates, MapBin};
use crate::model::ModalParams;
use crate::observer::sensitivity::SensitivityTable;
use crate::pipeline::{AxisPipeline, Event};
use serde::Serialize;

/// A swap as the swap log and the `swap` event show it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Swap {
    /// When the estimate that asked for it was made [s].
    pub t: f64,
    /// The version published.
    pub version: u64,
    /// The parameters of the new matrices.
    pub parameters: Params,
}

impl From<&crate::pipeline::SwapRecord> for Swap {
    fn from(s: &crate::pipeline::SwapRecord) -> Self {
        Self {
            t: s.t,
            version: s.version,
            parameters: Params::from(&s.params),
        }
    }
}

/// A pole of the observer (z-plane).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pole {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
    /// Modulus.
    pub abs: f64,
}

/// A matrix, row-major.
pub type Rows = Vec<Vec<f64>>;

fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Rows {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

/// `GET /v1/axes/{id}/observer`.
#[allow(non_snake_case)] // the matrices' names in the paper
#[derive(Debug, Clone, Serialize)]
pub struct ObserverDoc {
    /// Axis id.
    pub axis: String,
    /// The matrices' version.
    pub version: u64,
    /// Swaps so far.
    pub swaps: u64,
    /// Sample period [s].
    pub sample_period_s: f64,
    /// The parameters the matrices were built from.
    pub parameters: Params,
    /// State transition.
    pub G: Rows,
    /// Input matrix.
    pub H: Rows,
    /// Output matrix.
    pub C: Rows,
    /// Observer gain.
    pub K_I: Rows,
    /// Process noise covariance.
    pub Q: Rows,
    /// Measurement noise covariance.
    pub R: Rows,
    /// Eigenvalues of `G - K_I C`.
    pub poles: Vec<Pole>,
    /// The latest swaps (at most 200), newest first.
    pub swap_log: Vec<Swap>,
}

impl ObserverDoc {
    /// The observer of axis `id`.
    pub fn new(id: &str, p: &AxisPipeline) -> Self {
        let set = p.observer().set();
        Self {
            axis: id.to_string(),
            version: set.version,
            swaps: p.observer().swaps(),
            sample_period_s: set.period_s,
            parameters: Params::from(&set.params),
            G: rows(&set.G),
            H: rows(&set.H),
            C: rows(&set.C),
            K_I: rows(&set.K),
            Q: rows(&set.Q),
            R: rows(&set.R),
            poles: set
                .poles
                .iter()
                .map(|z| Pole {
                    re: z.re,
                    im: z.im,
                    abs: z.norm(),
                })
                .collect(),
            swap_log: p
                .swap_log()
                .iter()
                .rev()
                .take(200)
                .map(Swap::from)
                .collect(),
        }
    }
}

/// An event of an axis (the `events` of the drift document, the data of an SSE event).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventWire {
    /// The observer's matrices were swapped.
    Swap(Swap),
    /// The drift tracker raised an alarm.
    Alarm {
        /// When [s].
        t: f64,
        /// `wn` or `mu`.
        parameter: &'static str,
        /// The statistic.
        z: f64,
    },
    /// A gap in the stream.
    Gap {
        /// Time of the sample after the gap [s].
        t: f64,
        /// Missing samples.
        missing: u64,
        /// Whether the estimators restarted.
        restarted: bool,
    },
}

impl EventWire {
    /// The SSE event name.
    pub fn name(&self) -> &'static str {
        match self {
            EventWire::Swap(_) => "swap",
            EventWire::Alarm { .. } => "alarm",
            EventWire::Gap { .. } => "gap",
        }
    }
}

impl From<&Event> for EventWire {
    fn from(e: &Event) -> Self {
        match e {
            Event::Swap(s) => EventWire::Swap(Swap::from(s)),
            Event::Alarm(a) => EventWire::Alarm {
                t: a.t,
                parameter: a.parameter,
                z: a.z,
            },
            &Event::Gap {
                t,
                missing,
                restarted,
            } => EventWire::Gap {
                t,
                missing,
                restarted,
            },
        }
    }
}

/// Relative drift rates [1/s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rates {
    /// `d ln wn / dt` [1/s].
    pub wn_per_s: f64,
    /// `d ln xi / dt` [1/s].
    pub xi_per_s: f64,
    /// `d ln mu / dt` [1/s].
    pub mu_per_s: f64,
}

impl From<&DriftRates> for Rates {
    fn from(r: &DriftRates) -> Self {
        Self {
            wn_per_s: r.wn_per_s,
            xi_per_s: r.xi_per_s,
            mu_per_s: r.mu_per_s,
        }
    }
}

/// An axis-change alarm of the drift document.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlarmWire {
    /// When [s].
    pub t: f64,
    /// Always `axis_change`.
    pub kind: &'static str,
    /// `wn` or `mu`.
    pub parameter: &'static str,
    /// Slide position [m].
    pub position_m: f64,
    /// The reference value.
    pub expected: f64,
    /// The recent value.
    pub observed: f64,
    /// The statistic.
    pub z: f64,
}

impl From<&Alarm> for AlarmWire {
    fn from(a: &Alarm) -> Self {
        Self {
            t: a.t,
            kind: "axis_change",
            parameter: a.parameter,
            position_m: a.position_m,
            expected: a.expected,
            observed: a.observed,
            z: a.z,
        }
    }
}

/// A bin of the resonance-versus-position map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapEntry {
    /// Centre of the bin [m].
    pub position_m: f64,
    /// Estimates taken there.
    pub count: u32,
    /// Mean `wn` [rad/s].
    pub wn_rad_s: f64,
    /// Mean natural frequency [Hz].
    pub fn_hz: f64,
    /// Standard deviation of `wn` (own and spread) [rad/s].
    pub wn_std_rad_s: f64,
    /// Mean damping ratio.
    pub xi: f64,
    /// Its standard deviation.
    pub xi_std: f64,
}

impl From<&MapBin> for MapEntry {
    fn from(b: &MapBin) -> Self {
        Self {
            position_m: b.position_m,
            count: b.wn.count,
            wn_rad_s: b.wn.mean,
            fn_hz: b.wn.mean / (2.0 * std::f64::consts::PI),
            wn_std_rad_s: (b.wn.own_var + b.wn.spread * b.wn.spread).sqrt(),
            xi: b.xi.mean,
            xi_std: (b.xi.own_var + b.xi.spread * b.xi.spread).sqrt(),
        }
    }
}

/// A point of the drift history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriftPoint {
    /// Time [s].
    pub t: f64,
    /// Slide position [m].
    pub position_m: f64,
    /// The estimate's status.
    pub status: &'static str,
    /// The estimate.
    #[serde(flatten)]
    pub params: Params,
    /// Its standard deviations.
    pub std: Std,
}

impl From<&crate::ident::drift::HistoryPoint> for DriftPoint {
    fn from(h: &crate::ident::drift::HistoryPoint) -> Self {
        Self {
            t: h.t,
            position_m: h.position_m,
            status: h.estimate.status.as_str(),
            params: Params::from(&h.estimate.params),
            std: Std::from(&h.estimate.std),
        }
    }
}

/// `GET /v1/axes/{id}/drift`.
#[derive(Debug, Clone, Serialize)]
pub struct DriftDoc {
    /// Axis id.
    pub axis: String,
    /// Drift rates over the recent window.
    pub rates: Rates,
    /// Axis-change alarms.
    pub alarms: Vec<AlarmWire>,
    /// The resonance-versus-position map.
    pub map: Vec<MapEntry>,
    /// Every 10th history point (the newest always), paged: oldest first, newest last.
    pub history: Vec<DriftPoint>,
    /// The latest events (at most 100), newest first.
    pub events: Vec<EventWire>,
}

impl DriftDoc {
    /// The drift of axis `id`, the history paged by `page`.
    pub fn new(id: &str, p: &AxisPipeline, page: &super::Page) -> Self {
        let tr = p.tracker();
        Self {
            axis: id.to_string(),
            rates: Rates::from(&tr.rates()),
            alarms: tr.alarms().iter().map(AlarmWire::from).collect(),
            map: tr.map().map(MapEntry::from).collect(),
            history: {
                // Every 10th point counted from the newest, in time order.
                let mut tenth: Vec<_> = tr.history().rev().step_by(10).collect();
                tenth.reverse();
                page.newest(tenth.into_iter(), |h| h.t, DriftPoint::from)
            },
            events: p.events().rev().take(100).map(EventWire::from).collect(),
        }
    }
}

/// A row of the sensitivity table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensitivityRowWire {
    /// `wn`, `xi`, `m1` or `m2`.
    pub parameter: &'static str,
    /// One value per error (`null` where it cannot be computed).
    pub values: Vec<Option<f64>>,
}

/// `GET /v1/axes/{id}/sensitivity`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensitivityDoc {
    /// Axis id.
    pub axis: String,
    /// `ratio` (with the TCP reference) or `shift_m`.
    pub kind: &'static str,
    /// What the values are.
    pub description: &'static str,
    /// Samples used.
    pub samples: usize,
    /// The relative errors (columns).
    pub errors: Vec<f64>,
    /// `std(ŷ - y)` with the identified parameters [m], with the TCP reference.
    pub baseline_error_m: Option<f64>,
    /// The identified parameters.
    pub parameters: Params,
    /// One row per parameter.
    pub rows: Vec<SensitivityRowWire>,
}

impl SensitivityDoc {
    /// The table of axis `id`, computed around `params`.
    pub fn new(id: &str, params: &ModalParams, table: &SensitivityTable) -> Self {
        let with_reference = table.baseline_error_m.is_some();
        Self {
            axis: id.to_string(),
            kind: if with_reference { "ratio" } else { "shift_m" },
            description: if with_reference {
                "std(TCP error, identified parameters) / std(TCP error, parameter scaled by 1 + error): 1 = no loss, smaller is worse"
            } else {
                "no TCP reference in the stream: std of how far the TCP estimate moves [m] when the parameter is scaled by 1 + error"
            },
            samples: table.samples,
            errors: table.errors.clone(),
            baseline_error_m: table.baseline_error_m,
            parameters: Params::from(params),
            rows: table
                .rows
                .iter()
                .map(|r| SensitivityRowWire {
                    parameter: r.parameter.name(),
                    values: if with_reference {
                        r.ratio.clone()
                    } else {
                        r.shift_m.clone()
                    },
                })
                .collect(),
        }
    }
}

/// The answer to `POST /v1/axes/{id}/simulate`.
#[derive(Debug, Clone, Serialize)]
pub struct SimulationStarted {
    /// Axis id.
    pub axis: String,
    /// The scenario.
    pub scenario: String,
    /// Simulated seconds per real second.
    pub speed: f64,
    /// Samples it will stream (`null`: until stopped).
    pub samples: Option<u64>,
    /// Whether it goes on past the scenario's end.
    #[serde(rename = "loop")]
    pub looped: bool,
}
