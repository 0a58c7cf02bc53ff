//! The command line's pieces (the binary only): argument groups, file helpers, and one
//! module per family of commands. Only here and in the service is anything printed,
//! written, or formatted as JSON.

pub mod identify;
pub mod observer;
pub mod simulate;

use clap::Args;
use flexid::Sample;
use flexid::exchange::SampleReader;
use flexid::model::ModalParams;
use flexid::observer::{GainDesign, SensorNoise};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Errors of the commands, shown to the user as they are.
pub type BoxError = Box<dyn std::error::Error>;

/// The modal parameters of the axis.
#[derive(Args)]
pub struct ParamArgs {
    /// Natural frequency fn = wn/2π [Hz].
    #[arg(long = "wn-hz", allow_negative_numbers = true)]
    pub fn_hz: f64,
    /// Damping ratio.
    #[arg(long, allow_negative_numbers = true)]
    pub xi: f64,
    /// Slide mass M1 [kg].
    #[arg(long, allow_negative_numbers = true)]
    pub m1: f64,
    /// Mass ratio M2/M1.
    #[arg(long, allow_negative_numbers = true)]
    pub mu: f64,
}

impl ParamArgs {
    pub fn params(&self) -> Result<ModalParams, flexid::ParamError> {
        ModalParams::from_fn_hz(self.fn_hz, self.xi, self.m1, self.mu)
    }
}

/// The sensor figures behind the default Q and R.
#[derive(Args)]
pub struct NoiseArgs {
    /// Accelerometer noise, standard deviation per sample [m/s²].
    #[arg(long, default_value_t = SensorNoise::default().acc_noise_m_s2)]
    pub acc_noise: f64,
    /// Motor-force noise, standard deviation per sample [N].
    #[arg(long, default_value_t = SensorNoise::default().force_noise_n)]
    pub force_noise: f64,
    /// Linear-scale resolution [m].
    #[arg(long, default_value_t = SensorNoise::default().scale_resolution_m)]
    pub scale_resolution: f64,
    /// Unmodelled slide forces (friction, ripple), standard deviation [N].
    #[arg(long, default_value_t = SensorNoise::default().unmodelled_force_n)]
    pub unmodelled_force: f64,
}

impl NoiseArgs {
    pub fn gain(&self) -> GainDesign {
        GainDesign::Kalman(SensorNoise {
            acc_noise_m_s2: self.acc_noise,
            force_noise_n: self.force_noise,
            scale_resolution_m: self.scale_resolution,
            unmodelled_force_n: self.unmodelled_force,
        })
    }
}

/// Creates `path` for buffered writing, the error naming the file.
pub fn create(path: &Path) -> Result<BufWriter<File>, BoxError> {
    let f = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

/// Reads a recording in the exchange format, the error naming the file.
pub fn read_recording(path: &Path) -> Result<(Vec<Sample>, bool), BoxError> {
    let file = File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let reader = SampleReader::new(std::io::BufReader::new(file))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let has_ddy = reader.has_ddy();
    let samples = reader
        .read_all()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if samples.len() < 2 {
        return Err(format!("{}: need at least two samples", path.display()).into());
    }
    Ok((samples, has_ddy))
}

/// The sample period: the one given, or the median time step of the recording; warns
/// about irregular steps.
pub fn period_of(samples: &[Sample], given: Option<f64>) -> Result<f64, BoxError> {
    let period = match given {
        Some(t) => t,
        None => median_step(samples),
    };
    if !(period.is_finite() && period > 0.0) {
        return Err(format!("sample period {period} s: must be finite and > 0").into());
    }
    let irregular = samples
        .windows(2)
        .filter(|w| ((w[1].t - w[0].t) / period - 1.0).abs() > 0.01)
        .count();
    if irregular > 0 {
        eprintln!(
            "flexid: warning: {irregular} time steps differ from T = {period} s by more than 1 %"
        );
    }
    Ok(period)
}

fn median_step(samples: &[Sample]) -> f64 {
    let mut dt: Vec<f64> = samples
        .windows(2)
        .take(10_001)
        .map(|w| w[1].t - w[0].t)
        .collect();
    dt.sort_by(f64::total_cmp);
    dt[dt.len() / 2]
}
