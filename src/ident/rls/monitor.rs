//! The two-mass RLS's fast residual monitor (`docs/model.md` §12): the flexible mode's
//! a-priori residual over its noise floor, `disturbed` in and out, and the remembered
//! consistent states it goes back to.

use super::{Rls, Snapshot, sq};

impl Rls {
    /// What a memory of a good state keeps.
    pub(super) fn snapshot(&self) -> Snapshot {
        let (force, mode, long) = (self.force, self.mode, self.long);
        (force, mode, self.last_valid, long, self.eiv, self.force_eiv)
    }

    /// Back to a remembered good state.
    fn restore(&mut self, good: Snapshot) {
        let (force, mode, last_valid, long, eiv, force_eiv) = good;
        (self.force, self.mode, self.last_valid) = (force, mode, last_valid);
        (self.long, self.eiv, self.force_eiv) = (long, eiv, force_eiv);
    }

    /// Follows the fast residual monitor into and out of the `disturbed` state: in, both
    /// regressions go back to the older remembered consistent state and stop learning;
    /// out after `disturbed_clear_s` under `disturbed_ratio_below`.
    pub(super) fn watch_disturbance(&mut self) {
        let cfg = &self.cfg;
        if !self.disturbed {
            if self.residual_ratio > cfg.disturbed_ratio_above {
                self.disturbed = true;
                self.calm_s = 0.0;
                if let Some(good) = self.older_good.or(self.last_good) {
                    self.restore(good);
                    self.tracking.restart_regression();
                    self.last_good = Some(good);
                    self.older_good = None;
                }
            }
        } else {
            let calm = self.residual_ratio < cfg.disturbed_ratio_below;
            if crate::ident::calm_for(&mut self.calm_s, calm, self.period, cfg.disturbed_clear_s) {
                self.disturbed = false;
                if self.last_good.is_none() {
                    // It learnt on through the disturbance (nothing consistent to hold):
                    // not trusted before every gate has been open for the forgetting's
                    // memory of clean data.
                    self.regained_s = Some(0.0);
                }
            }
        }
    }

    /// Whether the accelerometer holds what the model does not explain (learning held).
    pub fn disturbed(&self) -> bool {
        self.disturbed
    }

    /// The flexible mode's squared a-priori residual over what the sensor noise alone would
    /// give through the filter at the current parameters, averaged over the last 20 ms: about
    /// 1 when the model explains the accelerometer, far above when a force or a dynamic the
    /// model lacks drives it (the fast monitor behind `disturbed`).
    pub fn residual_ratio(&self) -> f64 {
        self.residual_ratio
    }

    /// What the sensor noise alone puts into the flexible mode's residual through the
    /// filter, at the current parameters (regressor noise neglected in cross terms).
    pub(super) fn mode_noise_variance(&self) -> f64 {
        let th = self.mode.theta();
        (sq(self.mode_floor[1]) + sq(th[0] * self.floor[2]) + sq(th[1] * self.mode_floor[0]))
            .max(f64::MIN_POSITIVE)
    }
}
