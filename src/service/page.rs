//! The live page at `/`: static assets compiled into the binary (no CDN, nothing fetched at
//! run time). The page itself is open; everything it shows comes from `/v1`, which needs
//! the token when the service has one (the page asks for it). Its backfill is
//! `GET /v1/axes/{id}/history`: every identifier's estimate and the simulated truth once
//! per second of sample time ([`ParamHistory`], kept here), so that a page opened on a
//! running axis draws all of them from before it opened.

use super::AppState;
use super::wire::{EstimateWire, Params, Std};
use crate::ident::Estimate;
use crate::pipeline::AxisPipeline;
use crate::sim::Truth;
use axum::Router;
use axum::extract::Path;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::Arc;

/// `(name, content type, bytes)` of every asset.
const ASSETS: [(&str, &str, &[u8]); 4] = [
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../assets/app.js"),
    ),
    (
        "app.css",
        "text/css; charset=utf-8",
        include_bytes!("../../assets/app.css"),
    ),
    (
        "uPlot.iife.min.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../../assets/vendor/uplot/uPlot.iife.min.js"),
    ),
    (
        "uPlot.min.css",
        "text/css; charset=utf-8",
        include_bytes!("../../assets/vendor/uplot/uPlot.min.css"),
    ),
];

const INDEX: &str = include_str!("../../assets/index.html");

/// Paths served without the token (they hold no data).
pub fn is_open(path: &str) -> bool {
    path == "/" || path.starts_with("/assets/")
}

/// The page's routes.
pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", axum::routing::get(index))
        .route("/assets/{name}", axum::routing::get(asset))
}

/// An identifier's estimate in the page's history: status, parameters, standard deviations
/// (the fields of [`EstimateWire`] the charts draw, under the same names).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HistoryEstimate {
    /// The status word, as everywhere (`converging`, …).
    pub status: &'static str,
    /// The parameters.
    #[serde(flatten)]
    pub params: Params,
    /// Their standard deviations.
    pub std: Std,
}

impl From<&Estimate> for HistoryEstimate {
    fn from(e: &Estimate) -> Self {
        let w = EstimateWire::from(e);
        Self {
            status: w.status,
            params: w.params,
            std: w.std,
        }
    }
}

/// One point of the page's history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HistoryPoint {
    /// Time of the last sample [s].
    pub t: f64,
    /// Slide position there [m].
    pub u_m: f64,
    /// The EKF's estimate, when it runs.
    pub ekf: Option<HistoryEstimate>,
    /// The RLS's estimate, when it runs.
    pub rls: Option<HistoryEstimate>,
    /// The simulator's truth on a simulated axis (never a measurement).
    pub truth: Option<Params>,
}

/// The page's history of an axis: a point after each applied chunk that ends at least
/// [`ParamHistory::EVERY_S`] of sample time after the last point, the newest
/// [`ParamHistory::LEN`] kept (30 min at one a second, some 0.4 MB).
#[derive(Debug, Default)]
pub struct ParamHistory {
    points: VecDeque<HistoryPoint>,
}

impl ParamHistory {
    /// Points kept.
    pub const LEN: usize = 1800;
    /// Least sample time between two points [s].
    pub const EVERY_S: f64 = 1.0;

    /// Records where `p` stands (with `truth`, the truth at its last sample, on a
    /// simulated axis), if due.
    pub fn record(&mut self, p: &AxisPipeline, truth: Option<&Truth>) {
        let Some(s) = p.last_sample() else { return };
        if self
            .points
            .back()
            // Within a part in 1e9: sample times k T carry rounding.
            .is_some_and(|last| s.t < last.t + Self::EVERY_S * (1.0 - 1e-9))
        {
            return;
        }
        if self.points.len() == Self::LEN {
            self.points.pop_front();
        }
        self.points.push_back(HistoryPoint {
            t: s.t,
            u_m: s.u,
            ekf: p.ekf().as_ref().map(HistoryEstimate::from),
            rls: p.rls().as_ref().map(HistoryEstimate::from),
            truth: truth.map(|t| crate::service::wire::TruthWire::from(t).params),
        });
    }

    /// Forgets the points after `t` (all of them for `None`): the axis went back there.
    pub fn rewind(&mut self, t: Option<f64>) {
        let t = t.unwrap_or(f64::NEG_INFINITY);
        self.points.retain(|h| h.t <= t);
    }

    /// The points, oldest first.
    pub fn points(&self) -> impl DoubleEndedIterator<Item = &HistoryPoint> {
        self.points.iter()
    }
}

/// `GET /v1/axes/{id}/history`.
#[derive(Debug, Clone, Serialize)]
pub struct HistoryDoc {
    /// Axis id.
    pub axis: String,
    /// Least sample time between two points [s].
    pub every_s: f64,
    /// The points with `t > since`, the newest `limit`, oldest first.
    pub points: Vec<HistoryPoint>,
}

async fn index() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        INDEX,
    )
        .into_response()
}

async fn asset(Path(name): Path<String>) -> Response {
    match ASSETS.iter().find(|(n, _, _)| *n == name) {
        Some((_, ct, bytes)) => ([(header::CONTENT_TYPE, *ct)], *bytes).into_response(),
        None => super::error::ApiError::not_found(format!("no asset '{name}'")).into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModalParams;
    use crate::pipeline::AxisConfig;
    use crate::sample::Sample;

    /// A slow EKF-only axis (fn 0.5 Hz at 20 Hz), so that half an hour of it is cheap.
    fn slow_axis() -> AxisPipeline {
        let initial = ModalParams::new(std::f64::consts::PI, 0.05, 50.0, 0.6).unwrap();
        let mut cfg = AxisConfig::new(0.05, initial);
        cfg.rls = false;
        AxisPipeline::new(cfg).unwrap()
    }

    fn chunk(from: u64, n: u64) -> Vec<Sample> {
        (from..from + n)
            .map(|k| Sample {
                t: k as f64 * 0.05,
                u: 1e-3 * (k as f64 * 0.3).sin(),
                f: (k as f64 * 0.7).sin(),
                ddy: Some(0.0),
                y: None,
            })
            .collect()
    }

    #[test]
    fn a_point_a_second_of_samples_the_newest_kept_and_rewound_with_the_axis() {
        let mut p = slow_axis();
        let mut h = ParamHistory::default();
        h.record(&p, None);
        assert_eq!(h.points().count(), 0, "no sample, no point");
        let truth = Truth {
            t: 0.0,
            wn_rad_s: std::f64::consts::PI,
            xi: 0.05,
            m1_kg: 50.0,
            mu: 0.6,
            second_mode_rad_s: None,
            u: 0.0,
            du: 0.0,
            y: 0.0,
            dy: 0.0,
            ddy: 0.0,
            tcp_force_n: 0.0,
            motor_force_n: 0.0,
        };
        // Chunks of 0.25 s for 1900 s: a point every 4th chunk, the newest 1800 kept.
        let mut k = 0;
        for i in 0..7600 {
            let (a, r) = p.apply_stream(&chunk(k, 5));
            assert!(r.is_none() && a.accepted == 5);
            k += 5;
            h.record(&p, (i % 8 == 0).then_some(&truth));
        }
        let points: Vec<_> = h.points().copied().collect();
        assert_eq!(points.len(), ParamHistory::LEN);
        for w in points.windows(2) {
            assert!(
                (w[1].t - w[0].t - 1.0).abs() < 1e-9,
                "{} -> {}",
                w[0].t,
                w[1].t
            );
        }
        let last = points.last().unwrap();
        assert!((last.t - 1899.2).abs() < 1e-9, "{}", last.t);
        assert!(last.ekf.is_some() && last.rls.is_none());
        // The truth was given with every 8th chunk: every other point has it.
        for (j, x) in points.iter().enumerate() {
            assert_eq!(x.truth.is_some(), j % 2 == 0, "point {j} at {}", x.t);
        }
        assert_eq!(points[0].truth.unwrap().m1_kg, 50.0);
        h.rewind(Some(1500.0));
        assert!(h.points().all(|x| x.t <= 1500.0));
        assert_eq!(h.points().count(), ParamHistory::LEN - 400);
        h.rewind(None);
        assert_eq!(h.points().count(), 0);
    }
}
