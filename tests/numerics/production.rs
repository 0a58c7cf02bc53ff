//! The measuring stick (issue 13 item 4, issue 17 "claims over seeds"): the EKF and the
//! RLS on the built-in scenarios of a working machine, each over `FLEXID_SEEDS` random
//! draws of the plant, the force levels and the noise (`builtin::draw`, default 8 seeds).
//!
//! Every run starts both identifiers 30 % off the truth (`wn`, `xi`, `mu` +30 %, `M1`
//! -30 %) and records, at the end and every 10 ms over the last quarter of the run: the
//! relative error of each parameter, the error over its stated σ, whether the truth lies
//! within ±2σ, the status and the NIS figure. One table per scenario is printed
//! (`-- --nocapture`); `BENCHMARKS.md` holds the figures for 20 seeds:
//!
//! ```text
//! FLEXID_SEEDS=20 cargo test --test numerics production:: -- --nocapture --include-ignored
//! ```
//!
//! `FLEXID_SCENARIOS=a,b` runs only those scenarios; `FLEXID_PER_SEED=1` prints each seed's end;
//! `FLEXID_CURRENT_LOOP=unstated` tells neither identifier the drive's current loop.
//!
//! The principle (issue 13: never a confident wrong answer), per look, is [`trustworthy`];
//! per parameter over the seeds, `where_trusted_the_sigma_covers_the_truth` holds it on
//! every built-in scenario but the pairs in `NOT_YET` (one, on `sweep`), and
//! `no_scenario_gives_a_confident_wrong_answer` on the stick's seven with no exemption;
//! `where_converged_the_sigma_covers_the_truth` holds issue 17's 90 % where `converged`.

use flexid::ident::ekf::{Ekf, EkfConfig};
use flexid::ident::rls::{Rls, RlsConfig};
use flexid::ident::{Estimate, Identifier, Status};
use flexid::model::ModalParams;
use flexid::sim::{Record, Simulator, Truth, builtin};
use std::collections::BTreeMap;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::common;
use common::ident::seeds;

/// Every built-in scenario, in the order of the tables: the stick of issue 13 first
/// ([`STICK`]), then the others.
const SCENARIOS: [&str; 13] = [
    "parked_prbs",
    "traverse",
    "machining",
    "reversals",
    "slow_drive",
    "dropouts",
    "second_mode",
    "step_impact",
    "sweep",
    "parked_quiet",
    "load_change",
    "ageing",
    "cutting",
];

/// The scenarios of the stick (issue 13: a working machine), the first of [`SCENARIOS`],
/// held to the principle with no exemption.
const STICK: &[&str] = SCENARIOS.split_at(7).0;

const PARAMS: [&str; 4] = ["wn", "xi", "M1", "mu"];
const IDENTIFIERS: [&str; 2] = ["EKF", "RLS"];

/// Length of each run [s]: the scenario's own, capped to keep the default run short.
const MAX_DURATION_S: f64 = 10.0;
/// The last part of the run that is watched [fraction of the run].
const TAIL: f64 = 0.25;
/// Samples between two looks in the tail [s].
const LOOK_EVERY_S: f64 = 0.01;

/// Relative errors `[wn, xi, M1, mu]` of an estimate against the truth.
fn rel_errors(e: &Estimate, t: &Truth) -> [f64; 4] {
    let p = &e.params;
    [
        p.wn() / t.wn_rad_s - 1.0,
        p.xi() / t.xi - 1.0,
        p.m1() / t.m1_kg - 1.0,
        p.mu() / t.mu - 1.0,
    ]
}

/// Errors over the stated standard deviations, `[wn, xi, M1, mu]` (infinite where a σ is
/// zero and the error is not).
fn z_scores(e: &Estimate, t: &Truth) -> [f64; 4] {
    let (p, s) = (&e.params, &e.std);
    let z = |err: f64, sd: f64| {
        if err == 0.0 {
            0.0
        } else if sd > 0.0 {
            err / sd
        } else {
            f64::INFINITY
        }
    };
    [
        z(p.wn() - t.wn_rad_s, s.wn_rad_s),
        z(p.xi() - t.xi, s.xi),
        z(p.m1() - t.m1_kg, s.m1_kg),
        z(p.mu() - t.mu, s.mu),
    ]
}

/// Errors over the estimation part of the σ, `sqrt(σ² - tracking²)` (issue 17: for a
/// parameter that holds still, the part that is not the allowance for one that moves).
fn estimation_z_scores(e: &Estimate, t: &Truth) -> [f64; 4] {
    let (s, l) = (&e.std, &e.figures.tracking_std);
    let part = |sd: f64, lag: f64| (sd * sd - lag * lag).max(0.0).sqrt();
    let z = z_scores(e, t);
    let full = [s.wn_rad_s, s.xi, s.m1_kg, s.mu];
    let est = [
        part(s.wn_rad_s, l.wn_rad_s),
        part(s.xi, l.xi),
        part(s.m1_kg, l.m1_kg),
        part(s.mu, l.mu),
    ];
    std::array::from_fn(|i| {
        if est[i] > 0.0 {
            z[i] * full[i] / est[i]
        } else {
            f64::INFINITY
        }
    })
}

/// Whether an estimate's status claims it can be used (`converging`, `converged`).
fn claims_trust(status: Status) -> bool {
    matches!(status, Status::Converging | Status::Converged)
}

/// Issue 13's principle for one estimate: every parameter within ±2σ of the truth, or a
/// status that says why it is not to be trusted (`insufficient_excitation`, `diverged`,
/// later `disturbed`).
pub fn trustworthy(e: &Estimate, t: &Truth) -> bool {
    !claims_trust(e.status) || z_scores(e, t).iter().all(|z| z.abs() <= 2.0)
}

/// What one identifier did on one run.
#[derive(Debug, Clone)]
struct Outcome {
    /// At the end: relative errors, z-scores, status, NIS.
    err: [f64; 4],
    z: [f64; 4],
    /// The z-scores on the estimation part of the σ alone.
    estimation_z: [f64; 4],
    status: Status,
    nis: f64,
    /// Over the tail: the worst relative error per parameter, the looks, the looks with
    /// every parameter within ±2σ, the looks that break the principle, statuses seen.
    tail_worst: [f64; 4],
    looks: u32,
    covered: u32,
    broken: u32,
    /// Looks whose status claims trust, and among them those with each parameter's truth
    /// within ±2σ.
    trusted: u32,
    trusted_covered: [u32; 4],
    /// Looks whose status is `converged`, and among them those with each parameter's truth
    /// within ±2σ.
    converged: u32,
    converged_covered: [u32; 4],
    /// The sums of the squared z-scores over the trusted looks, on the whole σ and on its
    /// estimation part.
    trusted_sq_z: [f64; 4],
    trusted_sq_estimation_z: [f64; 4],
    /// The largest |error|/σ per parameter among the trusted looks.
    trusted_worst_z: [f64; 4],
    statuses: Vec<Status>,
    /// The second mode named at the end [Hz], and the truth's [Hz].
    second_mode_hz: Option<f64>,
    true_second_mode_hz: Option<f64>,
}

impl Outcome {
    fn new(e: &Estimate, t: &Truth) -> Self {
        Self {
            err: rel_errors(e, t),
            z: z_scores(e, t),
            estimation_z: estimation_z_scores(e, t),
            status: e.status,
            nis: e.figures.nis,
            tail_worst: [0.0; 4],
            looks: 0,
            covered: 0,
            broken: 0,
            trusted: 0,
            trusted_covered: [0; 4],
            converged: 0,
            converged_covered: [0; 4],
            trusted_sq_z: [0.0; 4],
            trusted_sq_estimation_z: [0.0; 4],
            trusted_worst_z: [0.0; 4],
            statuses: vec![],
            second_mode_hz: e.figures.second_mode_hz,
            true_second_mode_hz: t
                .second_mode_rad_s
                .map(|w| w / (2.0 * std::f64::consts::PI)),
        }
    }

    fn look(&mut self, e: &Estimate, t: &Truth) {
        let err = rel_errors(e, t);
        for (w, x) in self.tail_worst.iter_mut().zip(err) {
            *w = w.max(x.abs());
        }
        self.looks += 1;
        self.covered += u32::from(z_scores(e, t).iter().all(|z| z.abs() <= 2.0));
        self.broken += u32::from(!trustworthy(e, t));
        if claims_trust(e.status) {
            self.trusted += 1;
            let z = z_scores(e, t);
            for (c, z) in self.trusted_covered.iter_mut().zip(z) {
                *c += u32::from(z.abs() <= 2.0);
            }
            for (w, z) in self.trusted_worst_z.iter_mut().zip(z) {
                *w = w.max(z.abs());
            }
            for (q, z) in self.trusted_sq_z.iter_mut().zip(z) {
                *q += z * z;
            }
            let ze = estimation_z_scores(e, t);
            for (q, z) in self.trusted_sq_estimation_z.iter_mut().zip(ze) {
                *q += z * z;
            }
            if e.status == Status::Converged {
                self.converged += 1;
                for (c, z) in self.converged_covered.iter_mut().zip(z) {
                    *c += u32::from(z.abs() <= 2.0);
                }
            }
        }
        if !self.statuses.contains(&e.status) {
            self.statuses.push(e.status);
        }
    }
}

/// What the identifiers are told of the sensors, and which sensors the plant has.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Sensors {
    /// The scenario's sensors, their figures given to the identifiers (as a user states
    /// them).
    Stated,
    /// The scenario's sensors; the identifiers take the default figures.
    Defaults,
    /// The scenario's sensors; the figures read off the recording (`sensors::measure`,
    /// what `flexid identify` does where they are not stated).
    Measured,
    /// Sensors unlike the defaults (accelerometer noise 0.02-1 m/s², scale step 1 nm-1 µm,
    /// force noise 0.3-20 N, log-uniform per seed), the figures read off the recording.
    DrawnMeasured,
    /// The same drawn sensors, the identifiers taking the default figures (what a user who
    /// states nothing got before the figures were read off the recording).
    DrawnDefaults,
}

impl Sensors {
    /// The main sweep's: `FLEXID_NOISE` (`measured`, `default`) and `FLEXID_SENSORS=drawn`
    /// explore the others.
    fn from_env() -> Self {
        let drawn = std::env::var("FLEXID_SENSORS").as_deref() == Ok("drawn");
        match (std::env::var("FLEXID_NOISE").as_deref(), drawn) {
            (Ok("measured"), false) => Self::Measured,
            (Ok("default"), false) => Self::Defaults,
            (Ok("default"), true) => Self::DrawnDefaults,
            (_, true) => Self::DrawnMeasured,
            _ => Self::Stated,
        }
    }
}

/// One scenario drawn with one seed: the EKF's and the RLS's outcomes.
/// `current_loop`: whether the identifiers are told the drive's current loop.
/// `slide_force_n`: a white force on the slide that no identifier models
/// (`PlantConfig::slide_force_noise_n`; 0 in the built-in scenarios).
fn run(
    name: &str,
    seed: u64,
    sensors: Sensors,
    current_loop: bool,
    slide_force_n: f64,
) -> [Outcome; 2] {
    let mut s = builtin::draw(name, seed).expect("a built-in scenario");
    s.duration_s = s.duration_s.min(MAX_DURATION_S);
    s.plant.slide_force_noise_n = slide_force_n;
    if matches!(sensors, Sensors::DrawnMeasured | Sensors::DrawnDefaults) {
        // Sensors unlike the defaults: accelerometer noise 0.02-1 m/s², scale step
        // 1 nm-1 µm, force noise 0.3-20 N, log-uniform, per seed.
        let r = |k: u64| {
            let z = (seed * 2 + k + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
            let z = (z ^ (z >> 31)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            (z >> 11) as f64 / (1u64 << 53) as f64
        };
        s.sensors.acc_noise_m_s2 = 0.02 * 50f64.powf(r(0));
        s.sensors.scale_resolution_m = 1e-9 * 1000f64.powf(r(1));
        s.sensors.force_noise_n = 0.3 * (20f64 / 0.3).powf(r(2));
    }
    let records: Vec<Record> = Simulator::new(&s).expect("a valid draw").collect();
    let t0 = records[0].truth;
    let guess =
        ModalParams::new(t0.wn_rad_s * 1.3, t0.xi * 1.3, t0.m1_kg * 0.7, t0.mu * 1.3).unwrap();
    let mut ekf_cfg = EkfConfig::new(guess);
    // What the configurations know of the sensors (slow_drive's coarser scale).
    match sensors {
        Sensors::Measured | Sensors::DrawnMeasured => {
            let samples: Vec<_> = records.iter().map(|r| r.sample).collect();
            let m = flexid::sensors::measure(&samples);
            if let Some(q) = m.scale_resolution_m {
                ekf_cfg.noise.scale_resolution_m = q;
            }
            if let Some(a) = m.acc_noise_m_s2 {
                ekf_cfg.noise.acc_noise_m_s2 = a;
            }
            if let Some(n) = m.force_noise_n {
                ekf_cfg.noise.force_noise_n = n;
                ekf_cfg.force_noise_read = true;
            }
        }
        Sensors::Defaults | Sensors::DrawnDefaults => {}
        Sensors::Stated => {
            ekf_cfg.noise.scale_resolution_m = s.sensors.scale_resolution_m;
            ekf_cfg.noise.acc_noise_m_s2 = s.sensors.acc_noise_m_s2;
            ekf_cfg.noise.force_noise_n = s.sensors.force_noise_n;
        }
    }
    // The accelerometer's bandwidth, given as a user gives it (`--acc-bandwidth-hz`).
    ekf_cfg.noise.acc_bandwidth_hz = s.sensors.acc_bandwidth_hz;
    // The drive's current-loop time constant, as a user gives it (`--current-loop-s`): the
    // force's shape between two samples, which at 1 kHz decides the damping (`slow_drive`
    // EKF xi: +7..+18 % with the force linear between samples, under 1 % with it given).
    ekf_cfg.current_loop_time_constant_s =
        Some(s.drive.current_loop_time_constant_s).filter(|&tau| tau > 0.0 && current_loop);
    let mut rls_cfg = RlsConfig::new(guess);
    rls_cfg.noise = flexid::sensors::SensorNoise {
        unmodelled_force_n: rls_cfg.noise.unmodelled_force_n,
        ..ekf_cfg.noise
    };
    // The same current loop (`slow_drive` RLS: `M1` to -1.6 %, `mu` to +3.6 % with the
    // force linear between samples, within 0.6 % with it given; `docs/model.md` §8.1).
    rls_cfg.current_loop_time_constant_s = ekf_cfg.current_loop_time_constant_s;
    let mut ids: [Box<dyn Identifier>; 2] = [
        Box::new(Ekf::new(ekf_cfg)),
        Box::new(Rls::new(rls_cfg, s.sample_period_s)),
    ];
    let tail_from = s.duration_s * (1.0 - TAIL);
    let look_every = ((LOOK_EVERY_S / s.sample_period_s).round() as u64).max(1);
    let mut outcomes: [Option<Outcome>; 2] = [None, None];
    for r in &records {
        let k = (r.truth.t / s.sample_period_s).round() as u64;
        for (id, out) in ids.iter_mut().zip(outcomes.iter_mut()) {
            id.update(&r.sample);
            if r.truth.t >= tail_from && k.is_multiple_of(look_every) {
                let e = id.estimate();
                out.get_or_insert_with(|| Outcome::new(&e, &r.truth))
                    .look(&e, &r.truth);
            }
        }
    }
    let last = records.last().unwrap().truth;
    std::array::from_fn(|i| {
        let e = ids[i].estimate();
        let mut out = outcomes[i]
            .take()
            .unwrap_or_else(|| Outcome::new(&e, &last));
        let end = Outcome::new(&e, &last);
        (out.err, out.z, out.estimation_z) = (end.err, end.z, end.estimation_z);
        (out.status, out.nis) = (end.status, end.nis);
        (out.second_mode_hz, out.true_second_mode_hz) =
            (end.second_mode_hz, end.true_second_mode_hz);
        out.look(&e, &last);
        out
    })
}

/// The whole sweep: per scenario, per seed, the two outcomes. Computed once per test
/// binary, on both cores.
fn sweep() -> &'static BTreeMap<&'static str, Vec<[Outcome; 2]>> {
    static SWEEP: OnceLock<BTreeMap<&'static str, Vec<[Outcome; 2]>>> = OnceLock::new();
    // `FLEXID_CURRENT_LOOP=unstated`: as a user who does not know it.
    let current_loop = std::env::var("FLEXID_CURRENT_LOOP").as_deref() != Ok("unstated");
    SWEEP.get_or_init(|| sweep_of(&SCENARIOS, Sensors::from_env(), current_loop, 0.0))
}

/// `scenarios` over [`seeds`] with `sensors`, on both cores, its tables printed.
fn sweep_of(
    scenarios: &[&'static str],
    sensors: Sensors,
    current_loop: bool,
    slide_force_n: f64,
) -> BTreeMap<&'static str, Vec<[Outcome; 2]>> {
    {
        let n = seeds();
        let jobs: Vec<(&'static str, u64)> = scenarios
            .iter()
            .filter(|s| !left_out(s))
            .flat_map(|&s| (0..n).map(move |seed| (s, seed)))
            .collect();
        let next = AtomicUsize::new(0);
        let workers = std::thread::available_parallelism().map_or(2, |n| n.get().min(2));
        let start = std::time::Instant::now();
        let mut done: Vec<(usize, [Outcome; 2])> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    scope.spawn(|| {
                        let mut mine = vec![];
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            let Some(&(name, seed)) = jobs.get(i) else {
                                break mine;
                            };
                            mine.push((i, run(name, seed, sensors, current_loop, slide_force_n)));
                        }
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().expect("a sweep worker"))
                .collect()
        });
        done.sort_by_key(|(i, _)| *i);
        let mut map: BTreeMap<&'static str, Vec<[Outcome; 2]>> = BTreeMap::new();
        for (i, o) in done {
            map.entry(jobs[i].0).or_default().push(o);
        }
        println!(
            "sweep ({sensors:?}, slide force {slide_force_n} N): {} scenarios x {n} seeds in {:.1} s ({workers} threads)\n",
            scenarios.len(),
            start.elapsed().as_secs_f64()
        );
        for name in scenarios {
            if let Some(runs) = map.get(name) {
                println!("{}", table(name, runs));
            }
        }
        map
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The table of one scenario: per identifier and parameter, the median and worst |error|
/// at the end, the worst over the tail, the ±2σ coverage at the end and the median |z|;
/// then the statuses at the end, the median NIS, the tail's coverage and its breaches of
/// the principle.
fn table(name: &str, runs: &[[Outcome; 2]]) -> String {
    let pct = |x: f64| format!("{:.2}", 100.0 * x);
    let mut t = format!(
        "{name} ({} seeds)\n| id | param | median abs err % | worst abs err % | worst tail % | within 2σ | median abs z |\n|---|---|---|---|---|---|---|\n",
        runs.len()
    );
    for (i, id) in IDENTIFIERS.iter().enumerate() {
        for (j, param) in PARAMS.iter().enumerate() {
            let err: Vec<f64> = runs.iter().map(|r| r[i].err[j].abs()).collect();
            let worst = err.iter().copied().fold(0.0, f64::max);
            let tail = runs.iter().map(|r| r[i].tail_worst[j]).fold(0.0, f64::max);
            let within = runs.iter().filter(|r| r[i].z[j].abs() <= 2.0).count();
            let z = median(runs.iter().map(|r| r[i].z[j].abs()).collect());
            t += &format!(
                "| {id} | {param} | {} | {} | {} | {within}/{} | {z:.2} |\n",
                pct(median(err)),
                pct(worst),
                pct(tail),
                runs.len()
            );
        }
    }
    // `FLEXID_PER_SEED=1`: each seed's end state, to find what the worst figures are.
    if std::env::var_os("FLEXID_PER_SEED").is_some() {
        for (seed, r) in runs.iter().enumerate() {
            for (i, id) in IDENTIFIERS.iter().enumerate() {
                let o = &r[i];
                t += &format!(
                    "seed {seed} {id}: {} err % {:+.2} {:+.2} {:+.2} {:+.2} z {:+.1} {:+.1} {:+.1} {:+.1}; trusted looks {}, broken {}\n",
                    o.status.as_str(),
                    100.0 * o.err[0],
                    100.0 * o.err[1],
                    100.0 * o.err[2],
                    100.0 * o.err[3],
                    o.z[0],
                    o.z[1],
                    o.z[2],
                    o.z[3],
                    o.trusted,
                    o.broken
                );
            }
        }
    }
    for (i, id) in IDENTIFIERS.iter().enumerate() {
        let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
        for r in runs {
            *seen.entry(r[i].status.as_str()).or_default() += 1;
        }
        let statuses: Vec<String> = seen.iter().map(|(s, n)| format!("{s} {n}")).collect();
        let nis = median(runs.iter().map(|r| r[i].nis).collect());
        let looks: u32 = runs.iter().map(|r| r[i].looks).sum();
        let covered: u32 = runs.iter().map(|r| r[i].covered).sum();
        let broken: u32 = runs.iter().map(|r| r[i].broken).sum();
        let runs_broken = runs.iter().filter(|r| r[i].broken > 0).count();
        let trusted: u32 = runs.iter().map(|r| r[i].trusted).sum();
        let per: Vec<String> = (0..4)
            .map(|j| {
                let c: u32 = runs.iter().map(|r| r[i].trusted_covered[j]).sum();
                format!(
                    "{} {:.0} %",
                    PARAMS[j],
                    100.0 * c as f64 / trusted.max(1) as f64
                )
            })
            .collect();
        let named = runs
            .iter()
            .filter(|r| r[i].second_mode_hz.is_some())
            .count();
        let off = runs
            .iter()
            .filter_map(|r| Some(r[i].second_mode_hz? / r[i].true_second_mode_hz? - 1.0))
            .fold(0.0_f64, |m, x| m.max(x.abs()));
        t += &format!(
            "{id}: end status {}; median NIS {nis:.2}; tail all-4-within-2σ {:.0} %; principle broken in {runs_broken}/{} runs ({broken}/{looks} looks); trusted looks {trusted}, ±2σ coverage among them: {}; a second mode named in {named}/{} runs (worst {:.1} % off the truth's)\n",
            statuses.join(", "),
            100.0 * covered as f64 / looks.max(1) as f64,
            runs.len(),
            per.join(", "),
            runs.len(),
            100.0 * off,
        );
    }
    t
}

/// Whether `FLEXID_SCENARIOS` leaves `scenario` out of the sweep: a check on it is then
/// skipped, and says so.
fn left_out(scenario: &str) -> bool {
    let only = std::env::var("FLEXID_SCENARIOS").unwrap_or_default();
    if let Some(unknown) = only
        .split(',')
        .find(|o| !o.is_empty() && !SCENARIOS.contains(o))
    {
        panic!("FLEXID_SCENARIOS names '{unknown}', not one of {SCENARIOS:?}");
    }
    let out = !only.is_empty() && !only.split(',').any(|o| o == scenario);
    if out {
        println!("{scenario}: left out by FLEXID_SCENARIOS, not checked");
    }
    out
}

/// The worst end |error| of identifier `id` on `scenario`, per parameter.
fn worst(scenario: &str, id: usize) -> [f64; 4] {
    let runs = &sweep()[scenario];
    std::array::from_fn(|j| runs.iter().map(|r| r[id].err[j].abs()).fold(0.0, f64::max))
}

#[test]
fn the_threshold_logic_tells_a_confident_wrong_answer_from_an_honest_one() {
    let truth = builtin::by_name("parked_prbs")
        .map(|s| Simulator::new(&s).unwrap().next().unwrap().truth)
        .unwrap();
    let params = |wn_factor: f64| {
        ModalParams::new(truth.wn_rad_s * wn_factor, truth.xi, truth.m1_kg, truth.mu).unwrap()
    };
    let estimate = |wn_factor: f64, status: Status| Estimate {
        t: 1.0,
        samples: 10_000,
        status,
        params: params(wn_factor),
        std: flexid::ident::ParamStd {
            wn_rad_s: 0.01 * truth.wn_rad_s,
            xi: 0.1 * truth.xi,
            m1_kg: 0.01 * truth.m1_kg,
            mu: 0.01 * truth.mu,
        },
        figures: Default::default(),
    };
    // 1.5 σ off: fine; 3 σ off and claiming trust: broken; 3 σ off but saying why not: fine.
    assert!(trustworthy(&estimate(1.015, Status::Converged), &truth));
    assert!(!trustworthy(&estimate(1.03, Status::Converged), &truth));
    assert!(!trustworthy(&estimate(0.97, Status::Converging), &truth));
    assert!(trustworthy(
        &estimate(1.03, Status::InsufficientExcitation),
        &truth
    ));
    assert!(trustworthy(&estimate(1.03, Status::Diverged), &truth));
}

/// Per scenario, identifier and parameter: the share of the looks whose status claims
/// trust that have the truth within ±2σ (`None`: no trusted look).
fn trusted_coverage(scenario: &str, id: usize, param: usize) -> Option<(f64, u32)> {
    coverage_among(&sweep()[scenario], id, param)
}

fn coverage_among(runs: &[[Outcome; 2]], id: usize, param: usize) -> Option<(f64, u32)> {
    let trusted: u32 = runs.iter().map(|r| r[id].trusted).sum();
    let covered: u32 = runs.iter().map(|r| r[id].trusted_covered[param]).sum();
    (trusted > 0).then(|| (covered as f64 / trusted as f64, trusted))
}

/// Each parameter of identifier `id` whose ±2σ covers the truth in less than 90 % of the
/// trusted looks of `runs`, one line each.
fn short_of_90(scenario: &str, runs: &[[Outcome; 2]], id: usize) -> Vec<String> {
    (0..PARAMS.len())
        .filter_map(|j| {
            let (share, looks) = coverage_among(runs, id, j)?;
            (share < 0.90).then(|| {
                format!(
                    "{scenario} {} {}: ±2σ covers {:.1} % of {looks} trusted looks",
                    IDENTIFIERS[id],
                    PARAMS[j],
                    100.0 * share
                )
            })
        })
        .collect()
}

/// Where ±2σ covers the truth less than 90 % of the trusted looks today (issue 13 item 2
/// not yet met), with the share measured over 20 seeds. Everything else is asserted.
///
/// Made honest, and out of this list (20 seeds): `slow_drive` RLS `wn` 85 % -> 99 % of 3770
/// trusted looks (the flexible mode takes the scale through the accelerometer's lag as the
/// sensor applies it, `docs/model.md` §10.3); `second_mode` RLS `wn` 38 %, `M1` 59 %, `mu`
/// 40 % of 4646 -> no trusted look (below a mode this near its mass split can be off by
/// more than its ±2σ, and it says `disturbed`, §12.5; the EKF's σ covers it); `reversals`
/// RLS `xi` 88 % of 233 -> 98 % of 64 trusted looks (stuck after travel, a lapse of the
/// excitation withholds trust for the forgetting's memory, `docs/model.md` §8.4; the
/// estimates are unchanged); `sweep` EKF `M1` 85 % -> 95 % of 5020 (the force's high band,
/// its noise alone below the mode, in the sensitivity to `M1` by its signal share only,
/// `docs/model.md` §7.8; `mu` 72 % -> 84 %, still short); `sweep` RLS `M1` 79 % -> 91 %
/// -> 97 %, `mu` 77 % -> 91 % -> 97 % of 4622 -> 4463 -> 4612 trusted looks (first the
/// accelerometer's noise taken in the masses' least excited direction, and the split it
/// leaves unseen in their σ, §8.7; then the sweep's first seconds, a 5 Hz oscillation of
/// some 20 mm/s, no longer read as travel, after which the force balance had waited at
/// every zero crossing of the velocity for the rest of the run; 97 % of 1734 on the
/// default eight).
///
/// Found in session 21, when the sweep took every built-in scenario: on `sweep` (cut at the
/// sweep's 10 s, as every run here, it has reached 22 Hz of its 5-120 Hz, all below the
/// resonance) the accelerations of the two masses are nearly one, their split barely seen,
/// and both identifiers take `M1` high and `mu` low (the total mass right) past their σ:
/// EKF `M1` +18 % median, `mu` -36 %, RLS worst `M1` +36 %, `mu` -98 % at the end. A
/// ceiling on the relative σ a trusted estimate may have (ten times its `converged`
/// threshold) took the EKF's trusted looks from 5020 to 201, but held the estimates after a
/// reset or a stuck slide (`M1`'s σ 19 % with the estimate 0.05 % off) untrusted and was not
/// kept.
const NOT_YET: [(&str, usize, usize, &str); 1] =
    [("sweep", 0, 3, "EKF mu: 84 % of 5020 trusted looks")];

/// The same for the looks that say `converged` (none today). Made honest: on
/// `second_mode` the EKF said `converged` in 10 of its 5020 looks over 20 seeds, `wn`
/// within ±2σ in 4 of them, `mu` in 2; beside a second mode its innovations cannot tell
/// that its σ holds and it now says `converging` there (`src/ident/ekf/report.rs`).
const NOT_YET_CONVERGED: [(&str, usize, usize, &str); 0] = [];

fn listed(list: &[(&str, usize, usize, &str)], scenario: &str, id: usize, param: usize) -> bool {
    list.iter()
        .any(|&(s, i, p, _)| s == scenario && i == id && p == param)
}

fn not_yet(scenario: &str, id: usize, param: usize) -> bool {
    listed(&NOT_YET, scenario, id, param)
}

/// Issue 17's calibrated uncertainty in its own terms: on every built-in scenario, where
/// the status is `converged`, ±2σ covers the truth in at least 90 % of the looks, per
/// identifier and parameter (the looks every 10 ms over the last quarter of each run, from
/// a guess 30 % off). Printed for every pair with converged looks; the pairs in
/// [`NOT_YET_CONVERGED`] are printed, not asserted.
/// `f(scenario, identifier index, its name, the runs)` for every pair of the sweep.
fn each_pair(mut f: impl FnMut(&'static str, usize, &str, &[[Outcome; 2]])) {
    for scenario in SCENARIOS.into_iter().filter(|s| !left_out(s)) {
        for (i, id) in IDENTIFIERS.iter().enumerate() {
            f(scenario, i, id, &sweep()[scenario]);
        }
    }
}

#[test]
fn where_converged_the_sigma_covers_the_truth() {
    let mut short = vec![];
    each_pair(|scenario, i, id, runs| {
        let converged: u32 = runs.iter().map(|r| r[i].converged).sum();
        if converged == 0 {
            println!("{scenario} {id}: no converged look");
            return;
        }
        let shares: Vec<f64> = (0..PARAMS.len())
            .map(|j| {
                let c: u32 = runs.iter().map(|r| r[i].converged_covered[j]).sum();
                c as f64 / converged as f64
            })
            .collect();
        println!(
            "{scenario} {id}: ±2σ among {converged} converged looks: wn {:.1} %, xi {:.1} %, M1 {:.1} %, mu {:.1} %",
            100.0 * shares[0],
            100.0 * shares[1],
            100.0 * shares[2],
            100.0 * shares[3]
        );
        for (j, share) in shares.iter().enumerate() {
            if *share < 0.90 && !listed(&NOT_YET_CONVERGED, scenario, i, j) {
                short.push(format!(
                    "{scenario} {id} {}: ±2σ covers {:.1} % of {converged} converged looks",
                    PARAMS[j],
                    100.0 * share
                ));
            }
        }
    });
    assert!(short.is_empty(), "{}", short.join("\n"));
}

/// Issue 17's calibration, as the RMS of |error|/σ over the trusted looks of the last
/// quarter of every run, per identifier and parameter, on the whole σ and on its
/// estimation part (printed for every scenario with trusted looks): nowhere over 1.4 (no
/// overconfidence) but for the pairs in [`NOT_YET`]; where the resonance drifts as the
/// filters assume (`traverse`: it follows the slide) `wn`'s at least 0.7 too. Measured over
/// 20 seeds: at most 1.34 (`reversals` RLS `wn`, 64 looks) but `sweep`'s EKF `mu` (2.73;
/// its `M1` 1.22); `sweep`'s RLS `M1` / `mu` 0.84 / 0.88 (5.46 / 7.53 in session 21, 0.95 /
/// 1.11 in session 22; 0.83 / 0.87 on the default eight); `traverse` `wn` EKF 0.81, RLS
/// 0.79. Not yet as issue 17
/// asks: on `traverse` `M1` and `mu`, which hold still, are stated two to six times too
/// wide (EKF 0.16 / 0.42, estimation part 0.44 / 0.61; RLS 0.31 / 0.37, all of it the
/// travelled slide's floor), and `ageing`'s EKF `wn` is 0.69 over this tail (0.70 in
/// `ident_tracking::under_ageing`, which asserts it).
#[test]
fn where_the_parameters_drift_the_sigma_is_calibrated() {
    let mut short = vec![];
    each_pair(|scenario, i, id, runs| {
        let trusted: u32 = runs.iter().map(|r| r[i].trusted).sum();
        if trusted == 0 {
            return;
        }
        let rms = |of: fn(&Outcome) -> [f64; 4]| -> Vec<f64> {
            (0..PARAMS.len())
                .map(|j| {
                    let q: f64 = runs.iter().map(|r| of(&r[i])[j]).sum();
                    (q / trusted as f64).sqrt()
                })
                .collect()
        };
        let (whole, est) = (rms(|o| o.trusted_sq_z), rms(|o| o.trusted_sq_estimation_z));
        println!(
            "{scenario} {id}: RMS |error|/σ over {trusted} trusted looks: wn {:.2}, xi {:.2}, M1 {:.2}, mu {:.2}; on the estimation part {:.2}, {:.2}, {:.2}, {:.2}",
            whole[0], whole[1], whole[2], whole[3], est[0], est[1], est[2], est[3]
        );
        for (j, r) in whole.iter().enumerate() {
            if *r > 1.4 && !not_yet(scenario, i, j) {
                short.push(format!("{scenario} {id} {}: RMS z {r:.2}", PARAMS[j]));
            }
        }
        if scenario == "traverse" && whole[0] < 0.7 {
            short.push(format!("traverse {id} wn: RMS z {:.2} under 0.7", whole[0]));
        }
    });
    assert!(short.is_empty(), "{}", short.join("\n"));
}

/// The principle in the issue's terms, per parameter (issue 13 item 2): on every built-in
/// scenario, for both identifiers, the truth lies within ±2σ in at least 90 % of the looks
/// whose status claims trust — but for the pairs in [`NOT_YET`] (one, on `sweep`, none
/// on the stick, which the test below holds with no exemption). A status that says why not (`disturbed`, `insufficient_excitation`,
/// `diverged`) is honest whatever the value; on `machining` neither claims trust at all
/// (both `disturbed`: measured 0 trusted looks in 20 seeds).
///
/// The joint per-look figure in the tables (all four within ±2σ at once) is stricter: four
/// calibrated parameters give about 81 % there, so it is shown, not asserted.
#[test]
fn where_trusted_the_sigma_covers_the_truth() {
    let mut short = vec![];
    for scenario in SCENARIOS.into_iter().filter(|s| !left_out(s)) {
        for (i, id) in IDENTIFIERS.iter().enumerate() {
            for (j, name) in PARAMS.iter().enumerate() {
                let Some((share, looks)) = trusted_coverage(scenario, i, j) else {
                    continue;
                };
                if share < 0.90 && !not_yet(scenario, i, j) {
                    short.push(format!(
                        "{scenario} {id} {name}: ±2σ covers {:.1} % of {looks} trusted looks",
                        100.0 * share
                    ));
                }
            }
        }
    }
    assert!(short.is_empty(), "{}", short.join("\n"));
    for (i, id) in IDENTIFIERS.iter().enumerate() {
        assert!(
            left_out("machining") || trusted_coverage("machining", i, 0).is_none(),
            "machining {id}: trusted while cutting"
        );
        // The benign scenarios must be trusted somewhere, or the assertion above is empty.
        for scenario in ["parked_prbs", "traverse", "dropouts"]
            .into_iter()
            .filter(|s| !left_out(s))
        {
            assert!(
                trusted_coverage(scenario, i, 0).is_some(),
                "{scenario} {id}: no trusted look"
            );
        }
    }
}

/// An independent plant's sensors are not flexid's defaults, and a user may state
/// nothing: accelerometer noise 0.02-1 m/s², scale steps 1 nm-1 µm and force noise
/// 0.3-20 N drawn per seed, the figures read off the recording (`sensors::measure`). The
/// EKF's trusted looks keep ±2σ coverage of at least 90 % (measured over 20 seeds:
/// 94-100 %; before its slide mass was corrected for the force's noise, `M1` 78-82 % on
/// `parked_prbs`, `traverse`, `dropouts`; with the default figures instead,
/// `FLEXID_SENSORS=drawn FLEXID_NOISE=default`, it said `disturbed` at the end of 13 of 20
/// parked runs and learnt nothing there). The RLS's figures are printed, not yet asserted:
/// with such sensors its trusted coverage falls to 89 % (`reversals` `wn`) and, over 8
/// seeds, 85 % (`parked_prbs` `M1`: one draw's 0.8 µm scale step) read off the recording,
/// and to 29 % (`reversals` `wn`) with the defaults (issue 13); `slow_drive` `xi`, 77 %
/// before its filter's corner was kept below a twelfth of the sample rate, is 99 %.
#[test]
fn with_sensors_unlike_the_defaults_read_off_the_recording_the_ekf_stays_honest() {
    let scenarios = [
        "parked_prbs",
        "traverse",
        "reversals",
        "slow_drive",
        "dropouts",
    ];
    let map = sweep_of(&scenarios, Sensors::DrawnMeasured, true, 0.0);
    let mut short = vec![];
    let mut trusted_runs = 0;
    for scenario in scenarios {
        let Some(runs) = map.get(scenario) else {
            continue; // left out by FLEXID_SCENARIOS
        };
        trusted_runs += runs.iter().filter(|r| r[0].trusted > 0).count();
        for i in 0..IDENTIFIERS.len() {
            for line in short_of_90(scenario, runs, i) {
                println!("{line}");
                if i == 0 {
                    short.push(line);
                }
            }
        }
    }
    assert!(short.is_empty(), "{}", short.join("\n"));
    // And it learns: most runs have trusted looks (measured: 72 of 100 over 20 seeds).
    let runs = map.values().map(Vec::len).sum::<usize>();
    println!("EKF runs with trusted looks: {trusted_runs} of {runs}");
    assert!(
        trusted_runs * 2 >= runs,
        "trusted looks in only {trusted_runs} of {runs} runs"
    );
}

/// A user at 1 kHz who does not know the drive's current loop: both identifiers take the
/// force as linear between samples, the middle of what it can be, and state the force's
/// unknown shape in their σ (`docs/model.md` §7.2, §8.1). Over the `slow_drive` draws
/// (1 kHz, 0.2 ms loop, 300 Hz accelerometer given) the trusted looks keep ±2σ coverage of
/// at least 90 % for every parameter of both (measured over 20 seeds: EKF 99-100 %, RLS
/// 99-100 %; before, the EKF's `xi` 66 % and `mu` 81 %, the RLS's `M1` 89 % and `mu` 82 %).
/// The estimates are those of the linear force: the EKF's `xi` ends up to 14 % high
/// (median 4 %).
#[test]
fn at_1_khz_with_the_current_loop_unstated_the_sigma_covers_the_force_s_shape() {
    let map = sweep_of(&["slow_drive"], Sensors::Stated, false, 0.0);
    let Some(runs) = map.get("slow_drive") else {
        return; // left out by FLEXID_SCENARIOS
    };
    let mut short = vec![];
    for (i, id) in IDENTIFIERS.iter().enumerate() {
        assert!(
            runs.iter().any(|r| r[i].trusted > 0),
            "{id}: no trusted look"
        );
        short.extend(short_of_90("slow_drive", runs, i));
    }
    assert!(short.is_empty(), "{}", short.join("\n"));
}

/// A real axis has unmodelled slide forces (drive ripple, guideway), which the simulated
/// ones lack: a white slide force of 3 and of 10 N (the EKF's gains allow for 20 N) on
/// the parked axis. The EKF's σ takes the force the innovations show (`docs/model.md`
/// §13.1) and must cover what it does to the estimate, its bias included: ±2σ covers every
/// parameter in at least 90 % of the trusted looks of the tail, and the median end
/// |error|/σ of each is at most 1.3 (measured over 8 seeds, with the matched force counted
/// five times: coverage 99-100 %, `M1` / `mu` median |z| 0.46-0.47 / 0.43-0.46 at 3 N,
/// 0.39 / 0.32 at 10 N, the current loop stated or not; counted once, 0.76-0.94 /
/// 0.68-0.75 here, and `mu` at 1.7-2.1 in a review's probe with the EKF at its default
/// sensor figures, `docs/model.md` §13.1). The RLS's coverage is printed.
#[test]
fn with_a_white_slide_force_the_ekf_s_sigma_covers_its_bias() {
    if left_out("parked_prbs") {
        return;
    }
    let mut short = vec![];
    for (stated, force) in [(true, 3.0), (true, 10.0), (false, 3.0), (false, 10.0)] {
        let force_s = if stated {
            format!("{force}")
        } else {
            format!("loop unstated, {force}")
        };
        let map = sweep_of(&["parked_prbs"], Sensors::Stated, stated, force);
        let runs = &map["parked_prbs"];
        assert!(
            runs.iter().any(|r| r[0].trusted > 0),
            "{force_s} N: no trusted look of the EKF"
        );
        for line in short_of_90("parked_prbs", runs, 1) {
            println!("{force_s} N: {line}");
        }
        short.extend(
            short_of_90("parked_prbs", runs, 0)
                .into_iter()
                .map(|l| format!("{force_s} N: {l}")),
        );
        // And at the end, where the bias has built up: median |error|/σ at most 1.3.
        for (j, name) in PARAMS.iter().enumerate() {
            let mz = median(runs.iter().map(|r| r[0].z[j].abs()).collect());
            println!("{force_s} N: EKF {name} median end |z| {mz:.2}");
            if mz > 1.3 {
                short.push(format!(
                    "{force_s} N: EKF {name} median end |error|/σ {mz:.2}"
                ));
            }
        }
    }
    assert!(short.is_empty(), "{}", short.join("\n"));
}

/// Issue 13's principle without exemptions (on since the RLS's damping through
/// `reversals`, the last pair in [`NOT_YET`] then, was made honest), on the scenarios of
/// the stick.
#[test]
fn no_scenario_gives_a_confident_wrong_answer() {
    let mut short = vec![];
    for scenario in STICK.iter().copied().filter(|s| !left_out(s)) {
        for i in 0..IDENTIFIERS.len() {
            short.extend(short_of_90(scenario, &sweep()[scenario], i));
        }
    }
    assert!(short.is_empty(), "{}", short.join("\n"));
}

/// The EKF's σ on the parked axis is calibrated in both directions (issue 17): its
/// estimation part takes the unmodelled slide force the innovations show, not the 20 N the
/// gains allow for, and the accelerometer's noise as it enters, correlated with its row
/// (`docs/model.md` §13.1). At the end of every seed's run the median |error|/σ of `wn`,
/// `M1` and `mu` lies in [0.2, 1.3] (0.67 for a calibrated normal error; measured over 20
/// seeds: 0.42, 0.77 and 0.69, over the default 8: 0.22, 0.40, 0.69; `M1`, `mu` 0.47, 0.60
/// before the matched force counted beyond its own standard error; where the stated force
/// gave `M1`, `mu` 0.08 and 0.13, five to eight times too wide, and the accelerometer's
/// noise taken as independent `wn` 0.27), `xi`'s is printed (0.23 over 20 seeds: its σ
/// counts a bias as large as the scatter, and its tracking allowance, the trend's noise, is
/// up to twice its estimation part on some draws). On the estimation part alone
/// (`sqrt(σ² - tracking²)`, issue 17: these parameters hold still) all four lie in
/// [0.2, 1.3]: measured 0.42 / 0.36 / 0.77 / 0.70 over 20 seeds, 0.22 / 0.36 / 0.42 / 0.69
/// over 8. No trusted look of any seed is beyond 4σ
/// (measured: worst |z| printed). That ±2σ covers at least 90 % of the trusted looks is asserted with every
/// scenario's in [`where_trusted_the_sigma_covers_the_truth`]. (Until the σ was calibrated
/// this test asserted no look with any parameter beyond 2σ at all, which a calibrated σ
/// misses in some 5 % of the looks per parameter.)
#[test]
fn on_the_parked_axis_the_ekf_s_sigma_is_calibrated_both_ways() {
    if left_out("parked_prbs") {
        return;
    }
    let runs = &sweep()["parked_prbs"];
    let mut worst = [0.0f64; 4];
    for r in runs {
        for (w, z) in worst.iter_mut().zip(r[0].trusted_worst_z) {
            *w = w.max(z);
        }
    }
    println!("parked_prbs EKF: worst trusted |z| wn / xi / M1 / mu {worst:.2?}");
    for (j, name) in PARAMS.iter().enumerate() {
        assert!(
            worst[j] <= 4.0,
            "parked_prbs EKF {name}: a trusted look {:.2} σ off",
            worst[j]
        );
    }
    for j in 0..4 {
        let mz = median(runs.iter().map(|r| r[0].z[j].abs()).collect());
        let me = median(runs.iter().map(|r| r[0].estimation_z[j].abs()).collect());
        println!(
            "parked_prbs EKF {}: median end |z| {mz:.2}, on the estimation part {me:.2}",
            PARAMS[j]
        );
        assert!(
            (0.2..=1.3).contains(&me),
            "parked_prbs EKF {}: median end |error|/σ on the estimation part {me:.2} outside [0.2, 1.3]",
            PARAMS[j]
        );
        if j == 1 {
            continue; // xi: the whole σ printed, not asserted (see above)
        }
        assert!(
            (0.2..=1.3).contains(&mz),
            "parked_prbs EKF {}: median end |error|/σ {mz:.2} outside [0.2, 1.3]",
            PARAMS[j]
        );
    }
}

/// What holds today, over every seed: the floors of the benign scenarios, the 1 kHz drive and
/// the reversals, at the end of
/// the run. Each bound is about twice the worst measured over 20 seeds (`BENCHMARKS.md`);
/// the message names the measured figure.
#[test]
fn the_scenarios_hold_their_floors_over_seeds() {
    // (scenario, identifier, bounds on |error| of wn, xi, M1, mu). Measured worst over
    // seeds 0-19 (test profile), in %: parked_prbs EKF 0.54 1.27 0.12 0.64, RLS 2.37 23.3
    // 0.50 1.05; traverse (10 s) EKF 3.28 4.47 12.1 22.0, RLS 5.14 62.8 0.80 1.95. The
    // default 8 seeds are seeds 0-7, a subset.
    //
    // After the EKF learnt the Coulomb friction's flip at a reversal and holds its
    // parameters through stops (this round), traverse EKF: 2.96 4.21 7.04 4.60 (M1 was
    // 12.1, mu 22.0). slow_drive with the accelerometer's bandwidth given (its lag matched):
    // EKF 0.80 12.3 1.97 6.59, where without it xi was 50-90 % off. These are what holds,
    // not yet issue 13's floors (slow_drive: wn 0.5, xi 10, M1 2, mu 3).
    //
    // This session (masses held while the slide is slow after travel, the drive's current
    // loop given), over 20 seeds: traverse EKF 3.03 4.11 0.66 5.62; slow_drive EKF 0.81 4.77
    // 1.60 1.43 (issue 13's floors wn 0.5, xi 10, M1 2, mu 3: all but wn); reversals EKF
    // 0.51 2.92 1.10 8.25, RLS 3.65 58.1 0.63 1.16 (floors wn 1, xi 15, M1 3, mu 5).
    //
    // The friction's flip sized at the travel speed and the masses held while the speed
    // changes (`docs/model.md` §11.2), over 20 seeds: reversals EKF 0.50 3.41 1.54 3.68
    // (mu was 8.25: issue 13's floors met), traverse EKF 2.99 4.02 0.16 1.45.
    //
    // The EKF's scale through the lag's response to the cubic of its readings, its force
    // through the lag's response to the current loop's shape, that shape integrated
    // (`docs/model.md` §10.3), over 20 seeds: slow_drive EKF 0.49 3.82 0.54 1.33 (was 0.81
    // 4.77 1.60 1.43; median wn 0.22 -> 0.14, its mean signed error +0.23 -> +0.02 %):
    // issue 13's floors met.
    //
    // The RLS's flexible mode with a second, 1 s memory on a parked slide (`docs/model.md`
    // §8.4), over 20 seeds: parked_prbs RLS 0.92 8.64 0.50 1.05 (was 2.37 23.3); slow_drive
    // RLS wn 3.77 -> 2.03, xi 55.4 -> 25.5 (not yet issue 13's 0.5 and 10); dropouts RLS
    // wn 2.45 -> 1.09. With the flexible mode's errors-in-variables bias taken out
    // (§8.4): parked_prbs RLS wn 0.68, slow_drive RLS 1.09 27.0 10.6 6.63 (M1, mu: one seed
    // that the PRBS never excites, `insufficient_excitation`; not yet issue 13's floors).
    let floors: [(&str, usize, [f64; 4]); 8] = [
        ("parked_prbs", 0, [0.01, 0.025, 0.0025, 0.013]),
        ("parked_prbs", 1, [0.015, 0.18, 0.01, 0.02]),
        ("traverse", 0, [0.06, 0.085, 0.015, 0.11]),
        ("traverse", 1, [0.10, 1.25, 0.016, 0.04]),
        ("slow_drive", 0, [0.01, 0.08, 0.011, 0.027]),
        ("slow_drive", 1, [0.02, 0.55, 0.22, 0.14]),
        ("reversals", 0, [0.01, 0.06, 0.022, 0.075]),
        ("reversals", 1, [0.075, 1.2, 0.013, 0.025]),
    ];
    for (scenario, id, bounds) in floors.into_iter().filter(|f| !left_out(f.0)) {
        let w = worst(scenario, id);
        for j in 0..4 {
            assert!(
                w[j] <= bounds[j],
                "{scenario} {}: worst |error| of {} over {} seeds is {:.3} %, above the floor {:.3} %",
                IDENTIFIERS[id],
                PARAMS[j],
                seeds(),
                100.0 * w[j],
                100.0 * bounds[j]
            );
        }
    }
}

/// Under a cut the EKF learns what the slide's equation gives (`docs/model.md` §12.4) and
/// says `disturbed` throughout: at the end of `machining` (9 s of cutting, from 30 % off)
/// every seed is `disturbed`, `M1` is within issue 13's 2 % and `xi` within its 20 %, and
/// the stated ±2σ covers the truth of every parameter in at least 90 % of the seeds — `wn`
/// and `mu` included, whose split that equation does not give (they are as good as the
/// second before the cut made them: issue 13's 1 % and 4 % are not met). Measured over 20
/// seeds: worst end error wn 6.0, xi 16.2, M1 0.16, mu 13.5 %; before this, held (`M1`
/// 72 %, `wn` 13 % off at the end).
#[test]
fn under_a_cut_the_ekf_learns_the_slide_s_equation_and_says_how_well() {
    if left_out("machining") {
        return;
    }
    let runs = &sweep()["machining"];
    for r in runs {
        assert_eq!(
            r[0].status,
            Status::Disturbed,
            "machining EKF ends {:?}",
            r[0].status
        );
    }
    let w = worst("machining", 0);
    assert!(
        w[2] <= 0.02,
        "machining EKF M1: worst {:.2} %",
        100.0 * w[2]
    );
    assert!(
        w[1] <= 0.20,
        "machining EKF xi: worst {:.2} %",
        100.0 * w[1]
    );
    for (p, name) in PARAMS.iter().enumerate() {
        let covered = runs.iter().filter(|r| r[0].z[p].abs() <= 2.0).count();
        assert!(
            covered as f64 >= 0.9 * runs.len() as f64,
            "machining EKF {name}: ±2σ covers {covered} of {} seeds",
            runs.len()
        );
    }
}

/// The RLS's standard deviations are calibrated on the parked and the dropped-sample axis:
/// over the seeds, the end estimate's ±2σ covers the truth for at least 85 % of the runs
/// per parameter (measured over 20 seeds: 19-20 of 20 on both), and σ is not too wide
/// either: the median |error|/σ is between 0.2 and 1.3 (measured 0.33-0.91; 0.67 for an
/// exactly calibrated normal error). Before the batch-means covariance `mu` was covered in
/// 13 of 20 parked runs (σ too small).
#[test]
fn the_rls_sigma_is_calibrated_in_both_directions() {
    for scenario in ["parked_prbs", "dropouts"]
        .into_iter()
        .filter(|s| !left_out(s))
    {
        let runs = &sweep()[scenario];
        for (p, name) in PARAMS.iter().enumerate() {
            let z: Vec<f64> = runs.iter().map(|r| r[1].z[p].abs()).collect();
            let covered = z.iter().filter(|z| **z <= 2.0).count() as f64 / z.len() as f64;
            let med = median(z.clone());
            assert!(
                covered >= 0.85,
                "{scenario} RLS {name}: ±2σ covers {:.0} % of {} runs",
                100.0 * covered,
                z.len()
            );
            assert!(
                (0.2..=1.3).contains(&med),
                "{scenario} RLS {name}: median |z| {med:.2}"
            );
        }
    }
}

/// Issue 17: where the parameter moves as the filter assumes (the resonance following the
/// slide on `traverse`), the EKF's σ of `wn` is calibrated, not only wide enough: at the end
/// (a reversal 0.9 s earlier) ±2σ covers the truth in at least 90 % of the draws and the
/// median |error|/σ lies in [0.5, 1.4] (measured over 20 draws: 20/20 and 1.07; before the
/// tracking lag followed the slide, `docs/model.md` §13.1: 9/20 and 2.14).
#[test]
fn on_a_traverse_the_ekf_s_sigma_of_wn_is_calibrated() {
    if left_out("traverse") {
        return;
    }
    let runs = &sweep()["traverse"];
    let z: Vec<f64> = runs.iter().map(|r| r[0].z[0].abs()).collect();
    let covered = z.iter().filter(|z| **z <= 2.0).count() as f64 / z.len() as f64;
    let med = median(z.clone());
    println!(
        "traverse EKF wn: ±2σ covers {:.0} % of {} runs, median |z| {med:.2}",
        100.0 * covered,
        z.len()
    );
    assert!(covered >= 0.9, "±2σ covers {:.0} %", 100.0 * covered);
    assert!((0.5..=1.4).contains(&med), "median |z| {med:.2}");
}

/// A second mode above the first (`docs/model.md` §12.5): named by both identifiers on
/// every seed of `second_mode`, within 6 % of the truth's frequency (measured over 20
/// seeds: 3.9 % at worst, about a bin of the 0.4 s segments), and on no seed of any other
/// scenario; below it, issue 13's floors for the first mode's equivalent axis: `wn` within
/// 2 %, `mu` within 5 % (measured worst: EKF 0.36 % and 1.36 %, RLS 0.95 % and 1.70 %), and
/// the EKF's damping within 10 % (measured 8.3 %; 17.4 % before the band limit).
#[test]
fn a_second_mode_is_named_and_the_first_is_learnt_below_it() {
    for (name, runs) in sweep() {
        for (seed, r) in runs.iter().enumerate() {
            for (i, id) in IDENTIFIERS.iter().enumerate() {
                let (named, truth) = (r[i].second_mode_hz, r[i].true_second_mode_hz);
                match truth {
                    Some(hz) => {
                        let named = named.unwrap_or_else(|| {
                            panic!("{name} seed {seed} {id}: no second mode named ({hz:.1} Hz)")
                        });
                        assert!(
                            (named / hz - 1.0).abs() <= 0.06,
                            "{name} seed {seed} {id}: named {named:.1} Hz, truth {hz:.1} Hz"
                        );
                    }
                    None => assert_eq!(named, None, "{name} seed {seed} {id}: a mode named"),
                }
            }
        }
    }
    let Some(runs) = sweep().get("second_mode") else {
        return;
    };
    assert!(!runs.is_empty());
    for (i, id) in IDENTIFIERS.iter().enumerate() {
        let w = worst("second_mode", i);
        assert!(
            w[0] <= 0.02,
            "second_mode {id} wn: worst {:.2} %",
            100.0 * w[0]
        );
        assert!(
            w[3] <= 0.05,
            "second_mode {id} mu: worst {:.2} %",
            100.0 * w[3]
        );
    }
    // Below the mode the RLS learns on but does not claim trust: its mass split may be off
    // by more than its ±2σ (`docs/model.md` §12.5). Measured: `disturbed` at the end of
    // 20/20 runs, not held (its estimate is the one checked above).
    for (seed, r) in runs.iter().enumerate() {
        assert_eq!(
            r[1].status,
            Status::Disturbed,
            "second_mode seed {seed}: the RLS ends {:?}",
            r[1].status
        );
    }
    // Measured worst over 20 seeds: EKF 8.3 %, RLS 8.6 % (BENCHMARKS.md).
    for (i, id, bound) in [(0, "EKF", 0.10), (1, "RLS", 0.15)] {
        let w = worst("second_mode", i);
        assert!(
            w[1] <= bound,
            "second_mode {id} xi: worst {:.2} %",
            100.0 * w[1]
        );
    }
}
