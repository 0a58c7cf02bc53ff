//! `flexid identify`: the identifiers over a whole recording.

use super::{BoxError, UsageError, create, period_of, read_mapped};
use crate::Sample;
use crate::ident::ekf::{Ekf, EkfConfig};
use crate::ident::modal::{
    ModalConfig, SplitCheck, analyse, segment_length, split_check, welch_frf,
};
use crate::ident::rls::{RigidCheck, RigidConfig, RigidRls, Rls, RlsConfig};
use crate::ident::{Estimate, Identifier, Status};
use crate::model::ModalParams;
use crate::pipeline::StatedSensors;
use crate::sensors::{Measured, SensorNoise, measure};
use clap::{Args, ValueEnum};
use serde_json::{Value, json};
use std::io::Write;
use std::path::PathBuf;

/// Which identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// The 8-state extended Kalman filter.
    Ekf,
    /// Recursive least squares.
    Rls,
    /// Modal analysis (frequency responses and a two-mass fit).
    Modal,
}

impl Method {
    fn name(self) -> &'static str {
        match self {
            Method::Ekf => "ekf",
            Method::Rls => "rls",
            Method::Modal => "modal",
        }
    }
}

/// Arguments of `flexid identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// The recording (`t,u,f,ddy[,y]` CSV, columns in any order).
    #[arg(long)]
    input: PathBuf,
    #[command(flatten)]
    columns: super::ColumnsArgs,
    /// The identifier.
    #[arg(long, value_enum)]
    method: Method,
    #[command(flatten)]
    period: super::PeriodArgs,
    #[command(flatten)]
    init: super::InitArgs,
    /// Write the estimate over time: `t,wn_rad_s,xi,m1_kg,mu,std_wn_rad_s,std_xi,std_m1_kg,std_mu`.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// The accelerometer's bandwidth, a first-order low-pass [Hz]: the EKF and the RLS
    /// pass the scale and the force through the same lag. Leave it out for a sensor far
    /// faster than the resonance. Not taken by `--method modal` (refused).
    #[arg(long, value_name = "HZ")]
    acc_bandwidth_hz: Option<f64>,
    /// The drive's current loop as a first-order lag [s]: the force's shape between two
    /// samples, which the EKF integrates and the RLS filters (at 1 kHz it decides the EKF's
    /// damping and the RLS's masses). Leave it out to take the force as linear between
    /// samples. Taken by `--method ekf` and `rls` (modal analysis refuses it).
    #[arg(long, value_name = "SECONDS")]
    current_loop_s: Option<f64>,
    /// The accelerometer's noise, standard deviation per sample [m/s²]. Left out, it is
    /// read off the recording (the white floor of its quieter stretches); the figure used
    /// is in the output's `sensors`.
    #[arg(long, value_name = "M_S2")]
    acc_noise: Option<f64>,
    /// The linear scale's resolution [m]. Left out, it is read off the recording (the step
    /// its increments are whole multiples of).
    #[arg(long, value_name = "M")]
    scale_resolution: Option<f64>,
    /// The motor force's noise, standard deviation per sample [N]. Left out, it is read
    /// off the recording (the force's roughness the slide's motion does not explain; high
    /// where the force itself is rough from sample to sample, as at 1 kHz under a PRBS).
    #[arg(long, value_name = "N")]
    force_noise: Option<f64>,
    /// Print the result as one JSON object (the default output is the same object).
    #[arg(long)]
    json: bool,
}

/// The sensor figures the identifiers are given (the user's where stated, else those
/// read off the recording, else the defaults: the rule an axis of the service follows),
/// and where each came from.
struct SensorFigures {
    stated: StatedSensors,
    read: Measured,
    bandwidth_hz: Option<f64>,
}

impl SensorFigures {
    fn new(args: &IdentifyArgs, samples: &[Sample]) -> Result<Self, BoxError> {
        let figures = Self {
            stated: StatedSensors {
                acc_noise_m_s2: args.acc_noise,
                scale_resolution_m: args.scale_resolution,
                force_noise_n: args.force_noise,
            },
            read: measure(samples),
            bandwidth_hz: args.acc_bandwidth_hz,
        };
        figures.apply(SensorNoise::default()).validate().map_err(|e| {
            format!("the sensor figures ({e}): --acc-noise and --scale-resolution must be > 0, --force-noise >= 0")
        })?;
        Ok(figures)
    }

    /// An identifier's `base` noise figures with these.
    fn apply(&self, base: SensorNoise) -> SensorNoise {
        SensorNoise {
            acc_bandwidth_hz: self.bandwidth_hz,
            ..self.stated.apply(base, Some(&self.read))
        }
    }

    fn json(&self) -> Value {
        let n = self.apply(SensorNoise::default());
        let [acc, scale, force] = self.stated.sources(Some(&self.read)).map(|s| s.as_str());
        json!({
            "acc_noise_m_s2": n.acc_noise_m_s2,
            "acc_noise_source": acc,
            "scale_resolution_m": n.scale_resolution_m,
            "scale_resolution_source": scale,
            "force_noise_n": n.force_noise_n,
            "force_noise_source": force,
            "acc_bandwidth_hz": n.acc_bandwidth_hz,
        })
    }
}

/// Where the initial guess came from.
struct Initial {
    params: ModalParams,
    source: &'static str,
}

/// The initial guess: the user's, else a modal fit of the recording, else a rough one from
/// the rigid mass and the accelerance peak.
fn initial_guess(
    args: &IdentifyArgs,
    samples: &[Sample],
    period: f64,
) -> Result<Initial, BoxError> {
    if let Some(params) = args.init.params()? {
        return Ok(Initial {
            params,
            source: "user",
        });
    }
    let window = &samples[..samples.len().min((30.0 / period) as usize)];
    let cfg = ModalConfig::default();
    if let Ok((_, fit)) = analyse(window, period, &cfg) {
        return Ok(Initial {
            params: fit.params,
            source: "automatic (modal fit of the recording)",
        });
    }
    let seg = segment_length(period, &cfg)
        .min(window.len().next_power_of_two() / 2)
        .max(16);
    if let Ok(frf) = welch_frf(window, period, seg) {
        // Rough: the accelerance peak for the resonance, the rigid mass for M1 + M2.
        let peak = (0..frf.freq_hz.len())
            .filter(|&i| frf.freq_hz[i] >= 2.0)
            .max_by(|&a, &b| {
                frf.ddy_over_f[a]
                    .norm()
                    .total_cmp(&frf.ddy_over_f[b].norm())
            });
        let mut rigid = RigidRls::new(RigidConfig::default(), period);
        for s in samples {
            rigid.update(s);
        }
        let mt = rigid.estimate().mt_kg;
        if let Some(i) = peak
            && mt.is_finite()
            && mt > 0.0
        {
            let mu = 0.5;
            let fr = frf.freq_hz[i];
            let p = ModalParams::from_fn_hz(fr / (1.0f64 + mu).sqrt(), 0.05, mt / (1.0 + mu), mu)?;
            return Ok(Initial {
                params: p,
                source: "automatic (rough: accelerance peak and rigid mass)",
            });
        }
    }
    Err("no initial guess could be made from the recording: give --init-wn-hz, --init-xi, --init-m1, --init-mu".into())
}

fn two_mass_json(
    method: Method,
    e: &Estimate,
    initial: &Initial,
    second_mode_hz: Option<f64>,
) -> Value {
    let p = e.params;
    json!({
        "second_mode_hz": second_mode_hz,
        "method": method.name(),
        "model": "two_mass",
        "samples": e.samples,
        "status": e.status.as_str(),
        "wn_rad_s": p.wn(),
        "fn_hz": p.fn_hz(),
        "xi": p.xi(),
        "m1_kg": p.m1(),
        "mu": p.mu(),
        "m2_kg": p.m2(),
        "std": {"wn_rad_s": e.std.wn_rad_s, "xi": e.std.xi, "m1_kg": e.std.m1_kg, "mu": e.std.mu},
        "figures": {
            "nis": e.figures.nis,
            "excitation": e.figures.excitation,
            "excitation_threshold": e.figures.excitation_threshold,
            "tcp_force": e.figures.tcp_force,
            "resets": e.figures.resets,
            "tracking_std": {
                "wn_rad_s": e.figures.tracking_std.wn_rad_s,
                "xi": e.figures.tracking_std.xi,
                "m1_kg": e.figures.tracking_std.m1_kg,
                "mu": e.figures.tracking_std.mu,
            },
        },
        "initial": {
            "source": initial.source,
            "wn_rad_s": initial.params.wn(),
            "xi": initial.params.xi(),
            "m1_kg": initial.params.m1(),
            "mu": initial.params.mu(),
        },
    })
}

/// Runs `flexid identify`.
pub fn identify(args: &IdentifyArgs) -> Result<(), BoxError> {
    let (samples, has_ddy) = read_mapped(&args.input, args.columns.columns.as_ref())?;
    let period = period_of(&samples, &args.period)?;
    let mut trace = match &args.trace {
        Some(path) => {
            let mut w = create(path)?;
            writeln!(
                w,
                "t,wn_rad_s,xi,m1_kg,mu,std_wn_rad_s,std_xi,std_m1_kg,std_mu"
            )?;
            Some(w)
        }
        None => None,
    };
    let doc = if !has_ddy {
        if args.method != Method::Rls {
            // The flexible mode needs the TCP acceleration; the rigid fit is another model,
            // not this method on less data: refused rather than run under its name.
            return Err(UsageError(format!(
                "--method {} identifies the flexible mode from the TCP acceleration, and {} \
                 has no ddy column (map it with --columns ddy=HEADER); without an \
                 accelerometer only the rigid-axis fit (mass, friction) can be made: \
                 --method rls",
                args.method.name(),
                args.input.display()
            ))
            .into());
        }
        if args.acc_noise.is_some() || args.scale_resolution.is_some() || args.force_noise.is_some()
        {
            return Err(UsageError(format!(
                "{}: no `ddy` column, so the rigid-axis fit runs, and it does not use \
                 --acc-noise, --scale-resolution or --force-noise (leave them out)",
                args.input.display()
            ))
            .into());
        }
        rigid(&samples, period, trace.as_mut())?
    } else {
        if let Some(hz) = args.acc_bandwidth_hz
            && !(hz.is_finite() && hz > 0.0)
        {
            return Err(format!("--acc-bandwidth-hz {hz}: must be a positive frequency").into());
        }
        if let Some(tau) = args.current_loop_s {
            if !(tau.is_finite() && tau > 0.0) {
                return Err(format!("--current-loop-s {tau}: must be a positive time [s]").into());
            }
            if args.method == Method::Modal {
                return Err("--current-loop-s is taken by --method ekf and rls: modal analysis takes the force as it is sampled (leave it out, or use ekf or rls)".into());
            }
        }
        if args.method == Method::Modal
            && (args.acc_noise.is_some()
                || args.scale_resolution.is_some()
                || args.force_noise.is_some())
        {
            return Err("--acc-noise, --scale-resolution and --force-noise are taken by --method ekf and rls; modal analysis does not use the sensor figures (leave them out, or use ekf or rls)".into());
        }
        if args.acc_bandwidth_hz.is_some() && args.method == Method::Modal {
            return Err("--acc-bandwidth-hz is taken by --method ekf and rls; modal analysis does not model the accelerometer's lag (leave it out, or use ekf or rls)".into());
        }
        let initial = initial_guess(args, &samples, period)?;
        let figures = SensorFigures::new(args, &samples)?;
        let mut second_mode_hz = None;
        let mut consistency = None;
        let mut sensors = None;
        let estimate = match args.method {
            Method::Ekf => {
                let mut cfg = EkfConfig::new(initial.params);
                cfg.noise = figures.apply(cfg.noise);
                cfg.current_loop_time_constant_s = args.current_loop_s;
                cfg.force_noise_read = figures.stated.force_noise_read(Some(&figures.read));
                sensors = Some(figures.json());
                run(&mut Ekf::new(cfg), &samples, trace.as_mut())?
            }
            Method::Rls => {
                let mut cfg = RlsConfig::new(initial.params);
                cfg.noise = figures.apply(cfg.noise);
                cfg.current_loop_time_constant_s = args.current_loop_s;
                sensors = Some(figures.json());
                run(&mut Rls::new(cfg, period), &samples, trace.as_mut())?
            }
            Method::Modal => {
                let (e, second, split) = modal(&samples, period)?;
                second_mode_hz = second;
                consistency = Some(split_json(&split));
                e
            }
        };
        let mut doc = two_mass_json(args.method, &estimate, &initial, second_mode_hz);
        if let Some(c) = consistency {
            doc["consistency"] = c;
        }
        if let Some(s) = sensors {
            doc["sensors"] = s;
        }
        doc
    };
    if let Some(mut w) = trace {
        w.flush()?;
    }
    println!(
        "{}",
        if args.json {
            serde_json::to_string(&doc)?
        } else {
            serde_json::to_string_pretty(&doc)?
        }
    );
    Ok(())
}

fn run(
    id: &mut dyn Identifier,
    samples: &[Sample],
    mut trace: Option<&mut impl Write>,
) -> Result<Estimate, BoxError> {
    for s in samples {
        id.update(s);
        if let Some(w) = trace.as_deref_mut() {
            let e = id.estimate();
            let (p, d) = (e.params, e.std);
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{}",
                s.t,
                p.wn(),
                p.xi(),
                p.m1(),
                p.mu(),
                d.wn_rad_s,
                d.xi,
                d.m1_kg,
                d.mu
            )?;
        }
    }
    Ok(id.estimate())
}

/// The modal fit as an estimate, with the second mode it found (if any).
/// The modal fit of the whole recording, checked over split windows: `converged` when the
/// windows agree, `disturbed` when the resonance moved (the fit is then an average).
fn modal(samples: &[Sample], period: f64) -> Result<(Estimate, Option<f64>, SplitCheck), BoxError> {
    let cfg = ModalConfig::default();
    let seg = segment_length(period, &cfg);
    let (_, fit) = analyse(samples, period, &cfg)?;
    let split = split_check(samples, period, seg, &cfg);
    let estimate = Estimate {
        t: samples.last().map_or(0.0, |s| s.t),
        samples: samples.len() as u64,
        status: if split.consistent {
            Status::Converged
        } else {
            Status::Disturbed
        },
        params: fit.params,
        std: fit.std,
        figures: crate::ident::Figures {
            nis: fit.fit_error,
            excitation: fit.bins as f64,
            excitation_threshold: 8.0,
            tcp_force: false,
            resets: 0,
            second_mode_hz: fit.second_mode_hz,
            tracking_std: Default::default(),
        },
    };
    Ok((estimate, fit.second_mode_hz, split))
}

/// The split-window check as JSON: `{consistent, chi2, chi2_threshold, reason, windows:
/// [{t_start_s, t_end_s, fn_hz, std_fn_hz} | {t_start_s, t_end_s, error}]}`.
fn split_json(c: &SplitCheck) -> Value {
    let hz = std::f64::consts::TAU.recip();
    let windows: Vec<Value> = c
        .windows
        .iter()
        .map(|w| match &w.fit {
            Ok(f) => json!({
                "t_start_s": w.t_start,
                "t_end_s": w.t_end,
                "fn_hz": f.params.wn() * hz,
                "std_fn_hz": f.std.wn_rad_s * hz,
            }),
            Err(e) => json!({"t_start_s": w.t_start, "t_end_s": w.t_end, "error": e.to_string()}),
        })
        .collect();
    json!({
        "consistent": c.consistent,
        "chi2": c.chi2,
        "chi2_threshold": c.threshold,
        "reason": c.reason,
        "windows": windows,
    })
}

/// Why the rigid model does not hold, in words; none where it does.
fn rigid_reason(c: &RigidCheck) -> Option<String> {
    let hint = "a flexible mode in or near the fit's band; give the accelerometer as ddy for \
                the two-mass fit";
    match (c.residual, c.explained()) {
        (None, _) => Some(
            "not checked: under a second of data after the filter settled, or neither the \
             force nor the slide varied"
                .into(),
        ),
        _ if !c.same_mass => Some(format!(
            "the mass fitted below {:.1} Hz differs from the fit's: the axis is not rigid in \
             the band ({hint})",
            c.corner_hz
        )),
        (Some(r), Some(false)) => Some(format!(
            "the rigid model leaves {:.0} % (RMS) of the filtered force's variation unexplained \
             ({hint})",
            100.0 * r
        )),
        _ => None,
    }
}

fn rigid(
    samples: &[Sample],
    period: f64,
    mut trace: Option<&mut impl Write>,
) -> Result<Value, BoxError> {
    let mut rigid = RigidRls::new(RigidConfig::default(), period);
    for s in samples {
        rigid.update(s);
        if let Some(w) = trace.as_deref_mut() {
            let e = rigid.estimate();
            writeln!(w, "{},,,{},,,,{},", s.t, e.mt_kg, e.std[0])?;
        }
    }
    let e = rigid.estimate();
    let check = rigid.check();
    let status = if e.samples < 100 || !(e.mt_kg > 0.0) || check.residual.is_none() {
        // Too short to check the model (a second of learning), or nothing varied.
        Status::InsufficientExcitation
    } else if !check.consistent() {
        // A dynamic the rigid model does not hold (a flexible mode in or near its band).
        Status::Disturbed
    } else if e.std[0] <= 0.01 * e.mt_kg {
        Status::Converged
    } else {
        Status::Converging
    };
    Ok(json!({
        "method": "rls",
        "model": "rigid",
        "note": "no ddy column: rigid-axis fit F = Mt u'' + Fv u' + Fc sgn(u') + offset",
        "samples": e.samples,
        "status": status.as_str(),
        "mt_kg": e.mt_kg,
        "fv_n_s_per_m": e.fv_n_s_per_m,
        "fc_n": e.fc_n,
        "offset_n": e.offset_n,
        "std": {"mt_kg": e.std[0], "fv_n_s_per_m": e.std[1], "fc_n": e.std[2], "offset_n": e.std[3]},
        "rigid_check": {
            "low_band_corner_hz": check.corner_hz,
            "low_band_mt_kg": check.mt_kg,
            "low_band_std_mt_kg": check.std_kg,
            "relative_residual": check.residual,
            "consistent": check.consistent(),
            "reason": rigid_reason(&check),
        },
    }))
}
