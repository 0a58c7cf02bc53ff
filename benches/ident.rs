//! Criterion benchmarks of the identifiers: one step each, on simulated samples.

#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use flexid::ident::Identifier;
use flexid::ident::ekf::{Ekf, EkfConfig};
use flexid::ident::rls::{Rls, RlsConfig};
use flexid::sim::{Simulator, builtin};
use std::hint::black_box;

fn ident(c: &mut Criterion) {
    let scenario = builtin::by_name("parked_prbs").unwrap();
    let records: Vec<_> = Simulator::new(&scenario).unwrap().take(20_000).collect();
    let t = records[0].truth;
    let p = flexid::ModalParams::new(t.wn_rad_s, t.xi, t.m1_kg, t.mu).unwrap();
    // Warm the filter up so that the benchmark steps a converged filter.
    let mut ekf = Ekf::new(EkfConfig::new(p));
    for r in &records[..10_000] {
        ekf.update(&r.sample);
    }
    let samples: Vec<_> = records[10_000..].iter().map(|r| r.sample).collect();
    let period = scenario.sample_period_s;
    let mut rls = Rls::new(RlsConfig::new(p), period);
    for r in &records[..10_000] {
        rls.update(&r.sample);
    }
    // The recording replayed in a loop, time kept increasing.
    let next = {
        let mut k = 0;
        let mut offset = 0.0;
        move || {
            k += 1;
            if k == samples.len() {
                k = 0;
                offset += samples.len() as f64 * period;
            }
            let mut s = samples[k];
            s.t += offset;
            s
        }
    };
    let mut next_ekf = next.clone();
    c.bench_function("ekf_step", |b| {
        b.iter(|| ekf.update(black_box(&next_ekf())))
    });
    let mut next_rls = next;
    c.bench_function("rls_step", |b| {
        b.iter(|| rls.update(black_box(&next_rls())))
    });
}

criterion_group!(benches, ident);
criterion_main!(benches);
