//! The flexible mode's second, longer memory (`RlsConfig::long_memory_s`, `docs/model.md`
//! §8.4): its regression, trend and moments, its lag behind the short memory, and when its
//! `wn` and `xi` are reported instead of the short memory's.

use super::least_squares::RlsCore;
use super::report::Stated;
use super::{Eiv, Rls, logs};
use crate::ident::ParamStd;
use crate::ident::trend::{TREND_STEP_S, Trend};
use crate::model::ModalParams;

/// The flexible mode's regression with the longer memory, its own trend (its lag) and its
/// own moments (the correction of its estimate, `eiv.rs`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Long {
    pub(super) mode: RlsCore<3>,
    pub(super) trend: Trend,
    pub(super) eiv: Eiv<3>,
    pub(super) memory_s: f64,
    /// The logarithm of its `wn` and `xi` over the short memory's, averaged over its
    /// memory (a point where its trend takes one): what it lags behind the short one.
    pub(super) gap: [f64; 2],
}

impl Long {
    /// A long memory of `memory_s` started from the short memory's regression `mode`, with
    /// nothing learnt of its own yet.
    pub(super) fn from_short(mode: RlsCore<3>, period: f64, memory_s: f64) -> Self {
        Self {
            mode: mode.with_forgetting((-period / memory_s).exp()),
            trend: Trend::default(),
            eiv: Eiv::new(memory_s),
            memory_s,
            gap: [0.0; 2],
        }
    }

    /// `short` with the `wn` and `xi` of the long memory's regression (none while its
    /// stiffness is not positive).
    pub(super) fn params(&self, short: &ModalParams, rls: &Rls) -> Option<ModalParams> {
        let m = rls.corrected(self.mode.theta(), &self.eiv).0;
        if !(m[0] > 0.0) || self.mode.updates() == 0 {
            return None;
        }
        let wn = m[0].sqrt();
        ModalParams::new(
            wn,
            (m[1] / (2.0 * wn)).clamp(1e-4, 0.99),
            short.m1(),
            short.mu(),
        )
        .ok()
    }

    /// A point of its trend at time `t` (its parameters `p`), and of its lag behind the
    /// short memory's `short`.
    pub(super) fn follow(&mut self, t: f64, p: &ModalParams, short: &ModalParams) {
        self.trend.follow(t, logs(p));
        let w = (TREND_STEP_S / self.memory_s).min(1.0);
        let now = [(p.wn() / short.wn()).ln(), (p.xi() / short.xi()).ln()];
        for (g, d) in self.gap.iter_mut().zip(now) {
            *g += w * (d - *g);
        }
    }
}

/// The long memory's `wn` and `xi` where both agree with the short memory's within its ±2σ
/// and state the smaller σ; else the short memory's. `M1` and `mu` are the short memory's.
/// The two estimates share data, so agreeing says little of the long one's error: its σ
/// adds, in quadrature, `lag_ratio` times their difference `gap` (relative, averaged over
/// the long memory), `T_long / (T_long - T_short)`: behind a drifting parameter each
/// memory lags by its time constant times the rate, so the long one's lag is that multiple
/// of the difference. That part is tracking allowance. Before (session 13-20) the σ was
/// the larger of the long one's and the difference of the moment: the short memory's
/// scatter made that a noise, too wide where the parameters hold still (`dropouts` RLS
/// `wn` median end |error|/σ 0.22 over 20 seeds) and too narrow half the time under
/// `ageing` (`wn` within ±2σ in 87 % of its converged looks over 8 draws, 89 % now).
pub(super) fn prefer_long(
    (ps, (ss, ts)): (ModalParams, Stated),
    (pl, (sl, tl)): (ModalParams, Stated),
    lag_ratio: f64,
    gap: [f64; 2],
) -> (ModalParams, Stated) {
    let agrees = |vs: f64, s_s: f64, vl: f64, s_l: f64| (vl - vs).abs() <= 2.0 * s_s && s_l <= s_s;
    if !(agrees(ps.wn(), ss.wn_rad_s, pl.wn(), sl.wn_rad_s)
        && agrees(ps.xi(), ss.xi, pl.xi(), sl.xi))
    {
        return (ps, (ss, ts));
    }
    let (dwn, dxi) = (
        lag_ratio * gap[0].abs() * pl.wn(),
        lag_ratio * gap[1].abs() * pl.xi(),
    );
    let std = ParamStd {
        wn_rad_s: sl.wn_rad_s.hypot(dwn),
        xi: sl.xi.hypot(dxi),
        ..ss
    };
    let tracking = ParamStd {
        wn_rad_s: tl.wn_rad_s.hypot(dwn),
        xi: tl.xi.hypot(dxi),
        ..ts
    };
    (pl, (std, tracking))
}

impl Rls {
    /// The long memory started again from the short one, with nothing learnt before this
    /// (after a restart of the filters, a named second mode): it is reported only once it
    /// holds a memory's worth of new data.
    pub(super) fn reseed_long(&mut self) {
        if let Some(long) = &mut self.long {
            *long = Long::from_short(self.mode, self.period, long.memory_s);
        }
        self.clean_s = 0.0;
    }
}
