//! The innovation monitor: the mean NIS of each row into and out of `disturbed` and of the
//! TCP-force state (`docs/model.md` §7.6, §12.4).

use super::{Ekf, MU, sq};
use crate::ident::calm_for;

impl Ekf {
    /// The parameters back to the older remembered consistent state (the newer one may
    /// already hold the first samples of what the innovations now show).
    fn back_to_consistent(&mut self) {
        if let Some(good) = self.older_good.or(self.last_good) {
            self.restore_parameters(&good, 1.0);
            self.last_good = Some(good);
            self.older_good = None;
        }
    }

    /// Follows the mean NIS into and out of the `disturbed` state: in, the parameters go
    /// back to the older remembered consistent state (the newer one may already hold the
    /// disturbance's first samples) and are held; out after `disturbed_clear_s` of
    /// consistent innovations.
    pub(super) fn watch_disturbance(&mut self, dt: f64) {
        let p = self.cfg.policy;
        // An innovation beyond the outlier gate is a force the model does not have (an
        // impact on the TCP): the structure rings after it with motion states the filter
        // did not predict, and learning from the ringing would explain it with the
        // parameters. It counts as a disturbance at once.
        let outlier = std::mem::take(&mut self.outlier);
        if !self.disturbed {
            if self.nis > p.disturbed_nis_above || outlier {
                self.disturbed = true;
                self.calm_s = 0.0;
                self.back_to_consistent();
            }
        } else {
            let calm = self.nis < p.disturbed_nis_below && !outlier;
            // Through a stop or a reversal the friction can hold the innovations
            // inconsistent for as long as the slide sticks, whatever the model: that time
            // does not count against it.
            if !self.slide_slow() {
                self.disturbed_s += dt;
            }
            if calm_for(&mut self.calm_s, calm, dt, p.disturbed_clear_s) {
                self.disturbed = false;
            }
        }
        if !self.disturbed {
            self.disturbed_s = 0.0;
        }
    }

    /// Disturbed for longer than `disturbed_reset_s`: the held model is what the
    /// innovations contradict. Under a force on the TCP too: that force does not enter the
    /// slide's equation (§12.4), whose innovations are then all the mean NIS holds.
    pub(super) fn held_too_long(&self) -> bool {
        self.disturbed && self.disturbed_s > self.cfg.policy.disturbed_reset_s
    }

    /// Follows the two channels' mean NIS into and out of the TCP-force state: in when the
    /// accelerometer's innovations are inconsistent (or beyond the outlier gate) while the
    /// scale's are not, the parameters going back to the older remembered consistent state
    /// (as for a disturbance); out after `disturbed_clear_s` of a consistent accelerometer.
    pub(super) fn watch_tcp_force(&mut self, dt: f64, scale_outlier: bool) {
        let p = self.cfg.policy;
        let acc_outlier = std::mem::take(&mut self.acc_outlier);
        if self.disturbed {
            return;
        }
        if !self.tcp_force {
            let scale_ok = self.nis_scale < p.disturbed_nis_above && !scale_outlier;
            let after_gap = self.since_gap_s < self.cfg.nis_window_s;
            // Through a stop or a reversal the slide's friction misleads both rows: that is
            // not a force on the TCP (the combined NIS decides whether it is a disturbance).
            let slide_slow = self.slide_slow();
            if scale_ok
                && !after_gap
                && !slide_slow
                && (self.nis_acc > p.disturbed_nis_above || acc_outlier)
            {
                self.tcp_force = true;
                self.tcp_calm_s = 0.0;
                // The accelerometer's outlier is explained: not a disturbance of the slide.
                self.outlier = false;
                self.nis = self.nis_scale;
                self.back_to_consistent();
                self.ratio_var = self.error_var(MU);
            }
            return;
        }
        let walk = self.cfg.random_walk_per_sqrt_s.to_array()[MU - 4];
        self.ratio_var += sq(walk) * dt;
        let calm = self.nis_acc < p.disturbed_nis_below && !acc_outlier;
        if calm_for(&mut self.tcp_calm_s, calm, dt, p.disturbed_clear_s) {
            self.tcp_force = false;
        }
    }

    /// Whether a force on the TCP keeps the accelerometer out of the parameters' update.
    pub fn tcp_force(&self) -> bool {
        self.tcp_force
    }

    /// A second mode above the first, once named [Hz] (`docs/model.md` §12.5).
    pub fn second_mode_hz(&self) -> Option<f64> {
        self.watch.named_hz()
    }

    /// Stuck after travel or through a reversal: where the slide's friction misleads both
    /// rows of the innovations.
    fn slide_slow(&self) -> bool {
        self.reversing() || self.disturbance.is_some_and(|d| d.stuck)
    }

    /// Whether the slide is slowing through a stop or a reversal (parameters held).
    pub(super) fn reversing(&self) -> bool {
        self.disturbance.is_some_and(|d| d.slowed_s.is_some())
    }

    /// Whether the innovations hold what the model does not explain (parameters held).
    pub fn disturbed(&self) -> bool {
        self.disturbed
    }
}
