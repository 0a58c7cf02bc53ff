//! What the two-mass RLS reports: parameters, σ (statistics, the forgetting's lag, the
//! floor of a travelled slide, the long memory where it holds: `docs/model.md` §8.4) and
//! status.

use super::long::prefer_long;
use super::{Eiv, Rls, RlsCore, sq};
use crate::ident::{Estimate, Figures, ParamStd, Status};
use crate::model::ModalParams;

/// The σ and its tracking part, [`Rls::stated`].
pub(super) type Stated = (ParamStd, ParamStd);

impl Rls {
    /// The σ stated for parameters `p` from regressions `force` and `mode` (`mode`'s
    /// estimate corrected with the moments `eiv`): their statistics, widened by the
    /// correction, with a third of the correction itself for the sensor figure it rests on;
    /// the relative lag behind a moving parameter `lag`; and, once the slide has
    /// travelled, the floor `min_rel_std`. With it, the part that allows for a parameter
    /// that moves (`lag`, or the floor where it sets the σ: what a travelling slide adds).
    fn stated(
        &self,
        p: &ModalParams,
        force: &RlsCore<5>,
        (mode, eiv): (&RlsCore<3>, &Eiv<3>),
        lag: [f64; 4],
    ) -> (ParamStd, ParamStd) {
        let sf = force.std(self.correlation);
        let sm = mode.std(self.correlation);
        let (wn, m1, m2) = (p.wn(), p.m1(), p.m2());
        let raw = mode.theta();
        let widen = self.corrected(raw, eiv).1;
        let wn_raw = if raw[0] > 0.0 { raw[0].sqrt() } else { wn };
        let xi_raw = raw[1] / (2.0 * wn_raw);
        let std_wn = (widen * sm[0] / (2.0 * wn)).hypot((wn - wn_raw) / 3.0);
        let std_xi = (widen * (sq(sm[1] / (2.0 * wn)) + sq(p.xi() * std_wn / wn)).sqrt())
            .hypot((p.xi() - xi_raw) / 3.0);
        // The masses' σ widened by their correction, with a third of the correction itself;
        // or, where the noise is too much of the regressors for one, with the attenuation it
        // leaves (a scale step near the slide's motion: `M1` 2.4 % low at 76σ).
        let (raw_f, widen_f) = (force.theta(), self.force_corrected(force.theta()).1);
        let share = self.split_noise_share();
        // Where the current loop is not stated, half of what the lead force makes of the
        // masses against the linear one: the force's shape inside the interval is known to
        // lie between them and the reading held before it (`docs/model.md` §8.1).
        // The two masses move together with the shape (their ratio by the difference of
        // their logarithms' shifts): `mu`'s allowance is half its own shift.
        let shape = force.shadow().map_or([0.0; 3], |s| {
            let ln_mu = |m: &nalgebra::SVector<f64, 5>| (m[1] / m[0]).abs().ln();
            let d_mu = 0.5 * (ln_mu(&s) - ln_mu(&raw_f)).abs();
            [
                0.5 * (s[0] - raw_f[0]).abs(),
                0.5 * (s[1] - raw_f[1]).abs(),
                if d_mu.is_finite() { d_mu } else { 0.0 },
            ]
        });
        // The noise's share `s` of the masses' least excited direction attenuates the
        // estimate there by `1 - s`: what it leaves out is up to `s/(1 - s)` of it, of
        // the order of the larger mass (their difference, where the two accelerations
        // nearly coincide below the mode; `docs/model.md` §8.7).
        let split = share / (1.0 - share.min(0.95)) * m1.max(m2);
        let std_m1 = (widen_f * sf[0]).hypot((m1 - raw_f[0]) / 3.0).hypot(split);
        let std_m2 = (widen_f * sf[1]).hypot((m2 - raw_f[1]) / 3.0).hypot(split);
        let std_mu = p.mu() * (sq(std_m2 / m2) + sq(std_m1 / m1)).sqrt().hypot(shape[2]);
        let std_m1 = std_m1.hypot(shape[0]);
        // The forgetting's lag behind a moving parameter added to the statistical σ
        // (relative, on the logarithm).
        let with_lag = |value: f64, std: f64, i: usize| std.hypot(value * lag[i]);
        let (std_wn, std_xi) = (with_lag(wn, std_wn, 0), with_lag(p.xi(), std_xi, 1));
        let (std_m1, std_mu) = (with_lag(m1, std_m1, 2), with_lag(p.mu(), std_mu, 3));
        // The floor is for what a travelling axis adds; parked, the statistics hold.
        let floor = if self.travel.moved {
            self.cfg.min_rel_std.to_array()
        } else {
            [0.0; 4]
        };
        let values = [wn, p.xi(), m1, p.mu()];
        let stated = [std_wn, std_xi, std_m1, std_mu];
        let std: [f64; 4] = std::array::from_fn(|i| stated[i].max(floor[i] * values[i]));
        let tracking: [f64; 4] = std::array::from_fn(|i| {
            if floor[i] * values[i] > stated[i] {
                std[i]
            } else {
                values[i] * lag[i]
            }
        });
        (ParamStd::from_array(std), ParamStd::from_array(tracking))
    }

    /// The accelerometer's noise share of the masses' least excited direction where no
    /// correction was made for it (`eiv.rs`, §8.7); 0 below a named second mode, whose
    /// band limit reshapes the regressors.
    fn split_noise_share(&self) -> f64 {
        if self.band.is_some() {
            0.0
        } else {
            self.force_eiv.unfixed_share()
        }
    }

    /// The short memory's lag allowance: the larger of the tracking lag (on a travelling
    /// slide, from the map and the velocity) and the memory times the estimate's own trend.
    /// The second alone had the truth of `wn` at the end of `traverse` within ±2σ in 18 of 20
    /// draws (median |error|/σ 1.44), the first alone let `xi`'s trusted coverage there fall
    /// from 95 to 92 % (its noise, which the one-second trend follows, is no map).
    fn lag_allowance(&self, memory: f64) -> [f64; 4] {
        let rate = self.trend.rate();
        let by_map = self.tracking.allowance(rate, [memory; 4]);
        std::array::from_fn(|i| by_map[i].max((rate[i] * memory).abs()))
    }

    /// The estimate; `mode_watch`: its status says `disturbed` beside a second mode seen
    /// by the watch (named, or found once and not yet confirmed).
    pub(super) fn estimate_with(&self, mode_watch: bool) -> Estimate {
        let memory = self.cfg.forgetting_time_s;
        let short = (
            self.last_valid,
            self.stated(
                &self.last_valid,
                &self.force,
                (&self.mode, &self.eiv),
                self.lag_allowance(memory),
            ),
        );
        // The long memory on a slide that has not travelled (a travelling slide moves the
        // resonance with it, back and forth at reversals, faster than the trend tells), once
        // every gate has been open for its memory.
        let long = self
            .long
            .filter(|l| !self.travel.moved && self.clean_s >= l.memory_s);
        let (p, (std, tracking_std)) =
            match long.and_then(|l| Some((l, l.params(&self.last_valid, self)?))) {
                Some((long, pl)) => {
                    let sl = self.stated(
                        &pl,
                        &self.force,
                        (&long.mode, &long.eiv),
                        long.trend.rate().map(|r| (r * long.memory_s).abs()),
                    );
                    let ratio = long.memory_s / (long.memory_s - memory).max(f64::MIN_POSITIVE);
                    prefer_long(short, (pl, sl), ratio.max(0.5), long.gap)
                }
                None => short,
            };
        let (wn, m1) = (p.wn(), p.m1());
        let (std_wn, std_xi, std_m1, std_mu) = (std.wn_rad_s, std.xi, std.m1_kg, std.mu);
        let exc = self.excitations();
        let threshold = self.cfg.excitation_threshold;
        let min_exc = exc.iter().copied().fold(f64::INFINITY, f64::min);
        let rel = [std_wn / wn, std_xi / p.xi(), std_m1 / m1, std_mu / p.mu()];
        // Below a named second mode the force balance sees the mass above the TCP as heavy
        // as it is near the first resonance, `1/(1 - (f1/f2)²)` times its static weight
        // (`docs/model.md` §12.5); how much of the TCP's mass that is, the data do not tell.
        // The split of the masses (and with it `wn`) can be off by up to
        // `(f1/f2)² / (1 - (f1/f2)²)` of `mu`: where the stated ±2σ of `mu` does not hold
        // that, the estimate is not to be trusted (learning goes on).
        let seen = self.watch.named_hz().or(self.watch.candidate_hz());
        let beside_mode = mode_watch
            && seen.is_some_and(|f2| {
                let r2 = sq(p.resonance_rad_s() / (2.0 * std::f64::consts::PI * f2));
                r2 >= 1.0 || 2.0 * std_mu < r2 / (1.0 - r2) * p.mu()
            });
        // The watch's own check does not wait for the regained excitation (§12.5).
        let relapsed = mode_watch && self.regained_s.is_some();
        // The masses' split drowned in the accelerometer's noise (no correction made for
        // it, §8.7): below the mode, nothing tells the two masses apart yet.
        let split_unseen = self.split_noise_share() > 0.5;
        let status = if self.disturbed || beside_mode {
            Status::Disturbed
        } else if min_exc < threshold || relapsed || split_unseen {
            Status::InsufficientExcitation
        } else if self.mode.updates() > 0
            && (0..4).all(|i| rel[i] <= self.cfg.converged_rel_std.to_array()[i])
            // And the residuals consistent, as the EKF's innovations must be (its NIS):
            // the flexible mode's residual over its noise floor under the level at which a
            // disturbance is over.
            && self.residual_ratio < self.cfg.disturbed_ratio_below
        {
            Status::Converged
        } else {
            Status::Converging
        };
        Estimate {
            t: self.t,
            samples: self.samples,
            status,
            params: p,
            std,
            figures: Figures {
                nis: self.residual_ratio,
                excitation: min_exc,
                excitation_threshold: threshold,
                tcp_force: false,
                resets: self.restarts,
                second_mode_hz: self.watch.named_hz(),
                tracking_std,
            },
        }
    }
}
