//! What the EKF reports: the standard deviations of its parameters (the estimation part
//! `Pe`, the tracking lag, `docs/model.md` §13.1, and the force's unknown shape inside the
//! interval, `lead.rs`) and its status (§13.2).

use super::{Ekf, FIRST_INTERVALS, WN, XI, XI_MAX, acc_noise, matching, sq};
use crate::ident::lag::lead_matters;
use crate::ident::{Estimate, Figures, ParamStd, Status};
use crate::model::ModalParams;

impl Ekf {
    /// Whether the period is long against the resonance (`ident::lag::lead_matters`), judged
    /// as the lead force's gate is: the initial guess's resonance and the shortest of the
    /// first intervals (the last interval until there are enough).
    fn long_period(&self) -> bool {
        let period = if self.first_intervals >= FIRST_INTERVALS {
            self.shortest_first_dt
        } else {
            self.dt
        };
        lead_matters(self.cfg.initial.resonance_rad_s(), period)
    }

    /// The estimate's error variance of state `i`: `Pe` with the unmodelled slide force
    /// the innovations show instead of the stated one (`matching.rs`), at least
    /// [`matching::FLOOR`] of the stated (or [`matching::LONG_PERIOD_FLOOR`] where the
    /// period is long against the resonance). Below a second mode the innovations' variance
    /// is not what the filter predicts (its NIS about 0.1, `docs/model.md` §12.5), so the
    /// stated force stands.
    ///
    /// The matched variance counts [`matching::BIAS_FACTOR`] times: a real unmodelled force
    /// also biases the joint filter's `mu` and `M1` by about twice the σ it drives.
    pub(super) fn error_var(&self, i: usize) -> f64 {
        let stated = sq(self.cfg.noise.unmodelled_force_n);
        let shift = if self.band.is_some() {
            0.0
        } else {
            let share = if self.long_period() {
                matching::LONG_PERIOD_FLOOR
            } else {
                matching::FLOOR
            };
            let matched = matching::BIAS_FACTOR * self.force_match.shown();
            matched.max(stated * sq(share)) - stated
        };
        // `wn` and `xi`: their `Pe` is the accelerometer's noise, which also biases them
        // (`acc_noise.rs`).
        let pe = if i == WN || i == XI {
            acc_noise::BIAS_FACTOR * self.Pe[(i, i)]
        } else {
            self.Pe[(i, i)]
        };
        (pe + shift * self.Pd[(i, i)]).max(1e-30)
    }

    /// The filter's memory for each parameter [s]: `P / q`, its variance over the random
    /// walk's rate (0 where it does not walk).
    pub(super) fn memory_s(&self) -> [f64; 4] {
        let walk = self.cfg.random_walk_per_sqrt_s.to_array();
        std::array::from_fn(|i| {
            if walk[i] > 0.0 {
                self.P[(4 + i, 4 + i)] / sq(walk[i])
            } else {
                0.0
            }
        })
    }

    /// The relative standard deviations reported: the estimate's error if the axis holds
    /// still (`Pe`), and the lag behind a parameter that moves ([`crate::ident::trend::TrackingLag`]:
    /// the filter's memory for it and the parameter's rate, from the slide's travel or the
    /// estimate's trend, accumulated while it is held).
    /// With them, the relative tracking lag alone (the part that allows for a parameter
    /// that moves).
    pub(super) fn rel_std(&self) -> ([f64; 4], [f64; 4]) {
        // Under a TCP force `mu wn²` and `mu xi wn` are known and how `mu` shares them is
        // not: `mu` is no better known than when the force began, `wn` and `xi` (each
        // `∓ δmu / 2` when the two products hold) half as well.
        let ratio = if self.tcp_force {
            let r = self.ratio_var.sqrt();
            [0.5 * r, 0.5 * r, 0.0, r]
        } else {
            [0.0; 4]
        };
        let lag = self.tracking.allowance(self.trend.rate(), self.memory_s());
        // The force's shape inside the interval, where the loop is not stated (`lead.rs`).
        let shape = self.lead.allowance(&self.x);
        let mut rel: [f64; 4] = std::array::from_fn(|i| {
            self.error_var(4 + i)
                .sqrt()
                .max(ratio[i])
                .hypot(lag[i])
                .hypot(shape[i])
        });
        rel[2] = rel[2].hypot(self.m1_correction().1);
        (rel, lag)
    }

    /// The correction of `M1` for the force's noise and the relative σ it adds (`eiv.rs`):
    /// the regressor's noise variance is half the force's per sample (the mean of two
    /// samples); through the accelerometer's lag `a = exp(-T/τ)`, `(1 - a)/2` (the mean of
    /// two samples of a first-order low-passed white noise); below a second mode, what the
    /// band limit lets through of it.
    pub(super) fn m1_correction(&self) -> (f64, f64) {
        let share = match (self.band.is_some(), self.cfg.noise.acc_bandwidth_hz) {
            (true, _) => self.band_var,
            (false, Some(hz)) => {
                let a = (-self.dt * 2.0 * std::f64::consts::PI * hz).exp();
                0.5 * (1.0 - a)
            }
            (false, None) => 0.5,
        };
        self.force_moments.correction(
            sq(self.cfg.noise.force_noise_n) * share,
            self.cfg.force_noise_read,
        )
    }

    /// Whether a second mode is in the band: named or found once (`SecondModeWatch`), or
    /// filtered out below (the band limit).
    fn beside_second_mode(&self) -> bool {
        self.band.is_some()
            || self.watch.named_hz().is_some()
            || self.watch.candidate_hz().is_some()
    }

    /// Whether every relative σ is within `factor` times its `converged` threshold and the
    /// innovations are consistent (with `factor` 1, the `converged` status but for the
    /// excitation and the disturbance).
    /// `rel`: the relative σ, [`Self::rel_std`].
    pub(super) fn within_converged(&self, rel: &[f64; 4], factor: f64) -> bool {
        (0..4).all(|i| rel[i] <= factor * self.cfg.converged_rel_std.to_array()[i])
            && self.nis < self.cfg.policy.remember_nis_below
    }

    /// The filter's own parameters, before the slide mass's correction for the force's
    /// noise: what a filter started again from this one starts from (it would otherwise
    /// correct twice while it learns the attenuation back).
    pub fn own_params(&self) -> ModalParams {
        let (wn, xi, m1, mu) = self.params();
        ModalParams::new(wn, xi.min(XI_MAX), m1, mu).unwrap_or(self.cfg.initial)
    }

    /// The estimate: parameters, their σ (`Pe` and the tracking lag) and the status.
    pub(super) fn report(&self) -> Estimate {
        let (wn, xi, m1, mu) = self.params();
        let m1 = m1 * (1.0 - self.m1_correction().0);
        let params = ModalParams::new(wn, xi.min(XI_MAX), m1, mu).unwrap_or(self.cfg.initial);
        let (rel, lag) = self.rel_std();
        let excitation = self.excitation_power.sqrt() / self.acc_noise_in_band();
        // A reset is reported for a while.
        let hold = (self.cfg.policy.reset_reported_s / self.dt) as u64;
        let status = if self.since_reset < hold {
            Status::Diverged
        } else if self.disturbed || self.tcp_force {
            Status::Disturbed
        } else if excitation < self.cfg.excitation_threshold {
            Status::InsufficientExcitation
        } else if self.within_converged(&rel, 1.0) && !self.beside_second_mode() {
            // Every σ under its threshold and the innovations consistent. Below a second
            // mode their variance is not what the filter predicts (NIS about 0.1,
            // `docs/model.md` §12.5), so they cannot say so: `converging` there (it said
            // `converged` in 10 of 5020 looks over 20 `second_mode` seeds, `wn` within
            // ±2σ in 4 of them, `mu` in 2).
            Status::Converged
        } else {
            Status::Converging
        };
        Estimate {
            t: self.t,
            samples: self.samples,
            status,
            params,
            std: ParamStd {
                wn_rad_s: wn * rel[0],
                xi: xi * rel[1],
                m1_kg: m1 * rel[2],
                mu: mu * rel[3],
            },
            figures: Figures {
                nis: self.nis,
                excitation,
                excitation_threshold: self.cfg.excitation_threshold,
                resets: self.resets,
                tcp_force: self.tcp_force,
                second_mode_hz: self.watch.named_hz(),
                tracking_std: ParamStd {
                    wn_rad_s: wn * lag[0],
                    xi: xi * lag[1],
                    m1_kg: m1 * lag[2],
                    mu: mu * lag[3],
                },
            },
        }
    }
}
