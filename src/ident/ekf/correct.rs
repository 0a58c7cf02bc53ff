//! The correction: each measurement applied as a scalar update in Joseph form
//! (`docs/model.md` §7.5) — the scale, then the accelerometer as a measurement of the
//! spring's acceleration (watched, not applied, under a TCP force).

use super::covariance::{joseph_three, times_row};
use super::{ACC_ROW, DU, DY, Ekf, Held, U, WN, XI, XI_MAX, Y, sq};
use crate::sample::Sample;

impl Ekf {
    /// The scale's and the accelerometer's corrections of this sample, the `held`
    /// parameters not corrected; `alpha` is the monitor's smoothing. Returns the sample's
    /// NIS (the worse of the two rows, the scale's alone under a TCP force) and whether
    /// the scale's innovation was an outlier.
    pub(super) fn measure(&mut self, s: &Sample, hold: Held, alpha: f64) -> (f64, bool) {
        let noise = self.cfg.noise;
        self.force_match.age(self.dt);
        // Scale.
        let mut h = [0.0; 8];
        h[U] = 1.0;
        let e = (s.u - self.origin) - self.x[U];
        let r_scale = sq(noise.scale_resolution_m) / 12.0;
        let clip = sq(self.cfg.outlier_gate_sigma);
        let mut nis = self.correct(&h, &[U], e, r_scale, hold, false).min(clip);
        self.nis_scale += alpha * (nis - self.nis_scale);
        let scale_outlier = self.outlier;
        // Accelerometer, as a measurement of the spring acceleration.
        if let Some(a) = s.ddy {
            let (wn, xi, _, _) = self.params();
            let x = &self.x;
            let (d, v) = (x[U] - x[Y], x[DU] - x[DY]);
            let predicted = wn * wn * d + 2.0 * xi * wn * v;
            let mut h = [0.0; 8];
            h[U] = wn * wn;
            h[Y] = -wn * wn;
            h[DU] = 2.0 * xi * wn;
            h[DY] = -2.0 * xi * wn;
            h[WN] = 2.0 * wn * wn * d + 2.0 * xi * wn * v;
            h[XI] = 2.0 * xi * wn * v;
            let (e, r) = (a - predicted, sq(noise.acc_noise_m_s2));
            let nis_acc = if self.tcp_force {
                // Watched, not applied: under a TCP force it is not the spring's.
                let ph = times_row(&self.P, &h, &ACC_ROW);
                let s = ACC_ROW.iter().map(|&j| h[j] * ph[j]).sum::<f64>() + r * self.band_var;
                self.acc_outlier = e * e > clip * s;
                (e * e / s).min(clip)
            } else {
                let before = std::mem::take(&mut self.outlier);
                let nis = self.correct(&h, &ACC_ROW, e, r, hold, true).min(clip);
                self.acc_outlier = self.outlier;
                self.outlier |= before;
                nis
            };
            self.nis_acc += alpha * (nis_acc - self.nis_acc);
            if !self.tcp_force {
                // The worse of the two measurements counts.
                nis = nis.max(nis_acc);
            }
        }
        (nis, scale_outlier)
    }

    /// One scalar measurement `z = h x + ...` with row `h` (nonzero at `nz`), innovation
    /// `e`, variance `r`, in Joseph form. The `held` parameters are not corrected, none of
    /// them for an innovation beyond the outlier gate. Returns `e²/S`.
    ///
    /// The gain takes the sensor's variance `r`; the innovation is judged (the outlier gate,
    /// the returned NIS) against `r` times `band_var` — below a second mode the band limit
    /// leaves that share of the sensor's white noise in each sample, while its spectrum in
    /// the band, which sets the gain, is unchanged (`docs/model.md` §12.5).
    pub(super) fn correct(
        &mut self,
        h: &[f64; 8],
        nz: &[usize],
        e: f64,
        r: f64,
        held: Held,
        acc: bool,
    ) -> f64 {
        let ph = times_row(&self.P, h, nz); // P hᵀ
        let hph = nz.iter().map(|&j| h[j] * ph[j]).sum::<f64>();
        let s = hph + r;
        if !(s > 0.0) {
            return 0.0;
        }
        let judged = hph + r * self.band_var;
        let mut k = ph.map(|v| v / s);
        let gate = self.cfg.outlier_gate_sigma;
        let outlier = e * e > gate * gate * judged;
        // An outlier is where rounding can break the covariance: checked this sample.
        self.check_covariance |= outlier;
        self.outlier |= outlier;
        let held = if outlier { Held::All } else { held };
        for i in held.states() {
            k[i] = 0.0;
        }
        for i in 0..8 {
            self.x[i] += k[i] * e;
        }
        // The Joseph form even with the optimal gain (where it is `P - ph phᵀ/s` in exact
        // arithmetic): the scale's variance is tiny against `P[U, U]` after a gap, and the
        // short form would cancel catastrophically there.
        // The same with `Pe` and `Pd` and the gain applied (not their own optimal gains).
        let mut peh = times_row(&self.Pe, h, nz);
        let mut hpeh = nz.iter().map(|&j| h[j] * peh[j]).sum::<f64>();
        // The accelerometer's row: its noise is the one the TCP's motion was integrated
        // from (`acc_noise.rs`); `Pe hᵀ - c` and `h Pe hᵀ - 2 h c` carry the correlation.
        // (The scale's row comes first after the prediction, where `c` is zero at `U`: it
        // leaves `c` as it is.)
        let acc = acc && self.band.is_none();
        let c = self.acc_cross;
        let hc = if acc {
            nz.iter().map(|&j| h[j] * c[j]).sum::<f64>()
        } else {
            0.0
        };
        if acc {
            for i in 0..8 {
                peh[i] -= c[i];
            }
            hpeh -= 2.0 * hc;
        }
        let pdh = times_row(&self.Pd, h, nz);
        let sd = nz.iter().map(|&j| h[j] * pdh[j]).sum::<f64>();
        if !outlier && !self.disturbed {
            // The innovation's variance under the gains applied: `h Pe₀ hᵀ + r` and `θ sd`.
            let stated = sq(self.cfg.noise.unmodelled_force_n);
            let s0 = hpeh - stated * sd + r * self.band_var;
            self.force_match.observe(e, s0, sd);
        }
        let se = hpeh + r;
        joseph_three(
            &mut self.P,
            (&ph, s),
            &mut self.Pe,
            (&peh, se),
            &mut self.Pd,
            (&pdh, sd),
            &k,
        );
        if acc {
            for i in 0..8 {
                self.acc_cross[i] = c[i] - k[i] * hc + k[i] * r;
            }
        }
        e * e / judged
    }

    /// `xi` below its bound, every variance above `1e-30`.
    pub(super) fn keep_physical(&mut self) {
        self.x[XI] = self.x[XI].min(XI_MAX.ln());
        for i in 0..8 {
            if self.P[(i, i)] < 1e-30 {
                self.P[(i, i)] = 1e-30;
            }
            if self.Pe[(i, i)] < 1e-30 {
                self.Pe[(i, i)] = 1e-30;
            }
            self.Pd[(i, i)] = self.Pd[(i, i)].max(0.0);
        }
    }
}
