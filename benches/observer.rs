//! Criterion benchmarks of the observer: one step of equation (6), and the design of a
//! new observer set (discretisation + Riccati gain), the work behind every hot swap.

#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use flexid::Sample;
use flexid::model::ModalParams;
use flexid::observer::{GainDesign, ObserverSet, TcpObserver, solve_dare, zoh};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn observer(c: &mut Criterion) {
    let p = ModalParams::from_fn_hz(40.0, 0.05, 50.0, 0.6).unwrap();
    let set = ObserverSet::design(p, 1e-4, &GainDesign::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let samples: Vec<Sample> = (0..1024)
        .map(|k| Sample {
            t: k as f64 * 1e-4,
            u: rng.random_range(-1e-6..1e-6),
            f: rng.random_range(-100.0..100.0),
            ddy: Some(rng.random_range(-1.0..1.0)),
            y: None,
        })
        .collect();
    let mut obs = TcpObserver::new(set, 0.0);
    let mut k = 0;
    c.bench_function("observer_step", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(obs.step(black_box(&samples[k])))
        })
    });
    let m = p.continuous();
    c.bench_function("discretise_zoh", |b| {
        b.iter(|| zoh(black_box(&m.A), black_box(&m.B), 1e-4).unwrap())
    });
    let design = ObserverSet::design(p, 1e-4, &GainDesign::default()).unwrap();
    c.bench_function("riccati_gain", |b| {
        b.iter(|| solve_dare(black_box(&design.G), &design.C, &design.Q, &design.R).unwrap())
    });
    c.bench_function("discretise_and_gain", |b| {
        b.iter(|| ObserverSet::design(black_box(p), 1e-4, &GainDesign::default()).unwrap())
    });
}

criterion_group!(benches, observer);
criterion_main!(benches);
