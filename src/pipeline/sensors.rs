//! The sensor figures an axis was not given, read off its first second of samples
//! (`docs/model.md` §1.5): the accelerometer's noise and the scale's step. Until then the
//! identifiers run on the defaults and nothing acts on their estimates (no retune, no
//! drift); once read, the identifiers start again from where they started, on the samples
//! they saw since (bridged gaps included), with the figures read: from then on they are
//! what an axis given those figures computes, bit for bit (unless a gap too long to
//! bridge restarted them before the read, from an estimate learnt on the defaults: then
//! to a few parts in a million, measured on `dropouts`). The observer sets designed
//! from then on use them too (the set in use until the next swap keeps the defaults).
//! A restart of the identifiers (a long gap) before the read starts the count again; a
//! resumed axis reads them again.

use super::AxisPipeline;
use crate::ident::Identifier;
use crate::ident::ekf::Ekf;
use crate::ident::rls::Rls;
use crate::sample::Sample;
use crate::sensors::{SensorNoise, measure};

/// Where a sensor figure in use came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FigureSource {
    /// Given with the axis.
    Stated,
    /// Read off the axis's samples.
    Read,
    /// The default: not stated, and not (yet) read.
    Default,
}

impl FigureSource {
    /// The wire name: `stated`, `read`, `default`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Stated => "stated",
            Self::Read => "read",
            Self::Default => "default",
        }
    }
}

/// The sensor figures the identifiers use, each with where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFigures {
    /// The figures (the EKF's; the RLS's are the same but for the unmodelled force).
    pub noise: SensorNoise,
    /// Where the accelerometer's noise came from.
    pub acc_noise: FigureSource,
    /// Where the scale's resolution came from.
    pub scale_resolution: FigureSource,
    /// Where the force noise came from.
    pub force_noise: FigureSource,
}

impl AxisPipeline {
    /// Reads the figures not stated once the identifiers have seen enough samples since
    /// they (re)started, and starts them again on those samples with them.
    pub(super) fn read_sensors_when_due(&mut self, s: &Sample) {
        if !self.read_pending {
            return;
        }
        let Some(n) = self.cfg.read_sensors_after() else {
            self.read_pending = false;
            return;
        };
        self.since_start.push(*s);
        if self.since_start.len() < n {
            return;
        }
        self.read_pending = false;
        // Every sample the identifiers saw since they started, bridged gaps included: the
        // replay is their run again, with the figures read.
        let samples = std::mem::take(&mut self.since_start);
        let read = measure(&samples);
        self.read = Some(read);
        if let (Some(start), Some(_)) = (&self.ekf_start, &self.ekf) {
            let mut cfg = start.clone();
            cfg.noise = self.cfg.sensors.apply(cfg.noise, Some(&read));
            cfg.force_noise_read = self.cfg.sensors.force_noise_read(Some(&read));
            let mut ekf = Ekf::new(cfg.clone());
            for s in &samples {
                ekf.update(s);
            }
            self.ekf = Some(ekf);
            self.ekf_start = Some(cfg);
        }
        if self.rls.is_some() {
            let cfg = self.cfg.rls_config_with(self.rls_start, Some(&read));
            let mut rls = Rls::new(cfg, self.cfg.sample_period_s);
            for s in &samples {
                rls.update(s);
            }
            self.rls = Some(rls);
        }
        self.retuner.set_gain(self.cfg.observer_gain(Some(&read)));
    }

    /// The sensor figures the identifiers use now, with their sources.
    pub fn sensor_figures(&self) -> SensorFigures {
        let read = self.read.as_ref();
        let [acc_noise, scale_resolution, force_noise] = self.cfg.sensors.sources(read);
        SensorFigures {
            noise: self.cfg.ekf_config_with(self.cfg.initial, read).noise,
            acc_noise,
            scale_resolution,
            force_noise,
        }
    }
}
