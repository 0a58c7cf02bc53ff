//! What the identifier tests share: simulated recordings of drawn plants (cached, so every
//! identifier sees the same data), the 30 %-off starting guess, relative errors.

use flexid::ident::Estimate;
use flexid::model::{ModalParams, PerParam};
use flexid::sim::{Record, Scenario, Simulator, Truth, builtin};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

/// One simulated run: the scenario as run and its records.
pub struct Recording {
    pub scenario: Scenario,
    pub records: Vec<Record>,
}

impl Recording {
    /// The truth at the last sample.
    pub fn truth(&self) -> Truth {
        self.records.last().expect("a recording has records").truth
    }

    /// The sample period [s].
    pub fn period_s(&self) -> f64 {
        self.scenario.sample_period_s
    }
}

/// The built-in scenario `name` with its plant drawn from `seed` (`builtin::draw`), cut to
/// `duration_s`, simulated once per test binary and shared.
pub fn recording(name: &str, seed: u64, duration_s: f64) -> Arc<Recording> {
    type Cache = Mutex<BTreeMap<(String, u64, u64), Arc<Recording>>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let key = (name.to_string(), seed, duration_s.to_bits());
    let cache = CACHE.get_or_init(Default::default);
    if let Some(r) = cache.lock().unwrap().get(&key) {
        return r.clone();
    }
    let mut scenario = builtin::draw(name, seed).expect("a built-in scenario");
    scenario.duration_s = duration_s;
    let records = Simulator::new(&scenario).expect("a valid draw").collect();
    let r = Arc::new(Recording { scenario, records });
    cache.lock().unwrap().entry(key).or_insert(r).clone()
}

/// The starting guess every identifier test uses: `wn`, `xi`, `mu` 30 % high, `M1` 30 % low.
pub fn off_by_30_percent(t: &Truth) -> ModalParams {
    ModalParams::new(t.wn_rad_s * 1.3, t.xi * 1.3, t.m1_kg * 0.7, t.mu * 1.3).unwrap()
}

/// Relative errors of an estimate against the truth.
pub fn rel_errors(e: &Estimate, t: &Truth) -> PerParam<f64> {
    let p = &e.params;
    PerParam {
        wn: p.wn() / t.wn_rad_s - 1.0,
        xi: p.xi() / t.xi - 1.0,
        m1: p.m1() / t.m1_kg - 1.0,
        mu: p.mu() / t.mu - 1.0,
    }
}

/// How many random draws a sweep runs: `FLEXID_SEEDS` (default 8, what CI runs; the
/// figures in `BENCHMARKS.md` are mostly for 20). Zero or unreadable: the default.
pub fn seeds() -> u64 {
    std::env::var("FLEXID_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(8)
}
