//! Criterion benchmarks of the simulated axis: one second of axis time (10 000 samples
//! at 100 µs) per iteration. The real-time factor is `100 µs / (time per sample)`.

#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use flexid::sim::{Simulator, builtin};
use std::hint::black_box;

const SAMPLES: u64 = 10_000;

fn simulate(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulate_1s_at_10kHz");
    group.throughput(Throughput::Elements(SAMPLES));
    for name in ["traverse", "parked_prbs", "cutting"] {
        let scenario = builtin::by_name(name).unwrap();
        let prototype = Simulator::new(&scenario).unwrap();
        group.bench_function(name, |b| {
            b.iter_batched_ref(
                || prototype.clone(),
                |sim| {
                    let mut acc = 0.0;
                    for _ in 0..SAMPLES {
                        acc += sim.step().sample.u;
                    }
                    black_box(acc)
                },
                criterion::BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, simulate);
criterion_main!(benches);
