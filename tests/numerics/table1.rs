//! The paper's table 1 on the simulated 40 Hz test bed (`report::experiments::table1`):
//! acceleration feedback into the velocity loop at `Ka = 2 (M1 + M2)` (three-fold stiffness
//! predicted), the velocity gain raised by the same factor. Each figure is checked over
//! several noise seeds (8, or `FLEXID_SEEDS=N`), against the closed form where there is one
//! and against the figures BENCHMARKS.md quotes otherwise; median and worst are printed.

use flexid::report::experiments::table1::{
    AccelerationSource, LoopSetup, Mode, command_noise, compliance, ideal_velocity_loop_mode,
    velocity_loop_mode,
};

/// The seeds every figure is checked over.
fn seeds() -> std::ops::RangeInclusive<u64> {
    let n = std::env::var("FLEXID_SEEDS")
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or(8)
        .max(1);
    1..=n
}

/// Table 1's set-up with noise seed `seed`.
fn table_1(seed: u64) -> LoopSetup {
    let mut setup = LoopSetup::test_bed(2.0);
    setup.scenario.seed = seed;
    setup
}

/// A figure measured over the seeds: `(seed, value)`.
struct OverSeeds {
    what: String,
    values: Vec<(u64, f64)>,
}

impl OverSeeds {
    fn new(what: impl Into<String>) -> Self {
        Self {
            what: what.into(),
            values: vec![],
        }
    }

    fn push(&mut self, seed: u64, v: f64) {
        self.values.push((seed, v));
    }

    /// The median and the worst (largest magnitude) value, with its seed.
    fn median_worst(&self) -> (f64, (u64, f64)) {
        let mut v: Vec<f64> = self.values.iter().map(|p| p.1).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        let worst = *self
            .values
            .iter()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .expect("at least one seed");
        (median, worst)
    }

    fn print(&self, bound: &str) {
        let (median, (seed, worst)) = self.median_worst();
        println!(
            "  {}: median {median:+.4}, worst {worst:+.4} (seed {seed}) over {} seeds; {bound}",
            self.what,
            self.values.len()
        );
    }

    /// Prints the median and the worst, then asserts every value's magnitude is at most
    /// `bound`.
    fn assert_within(&self, bound: f64) {
        self.print(&format!("bound ±{bound}"));
        for &(seed, v) in &self.values {
            assert!(
                v.abs() <= bound,
                "{} = {v:+.4} on seed {seed} (bound ±{bound})",
                self.what
            );
        }
    }

    /// Prints the median and the worst, then asserts every value lies in `range`.
    fn assert_in(&self, range: std::ops::Range<f64>) {
        self.print(&format!("range {range:?}"));
        for &(seed, v) in &self.values {
            assert!(
                range.contains(&v),
                "{} = {v:+.4} on seed {seed} (outside {range:?})",
                self.what
            );
        }
    }
}

fn relative(a: f64, b: f64) -> f64 {
    a / b - 1.0
}

#[test]
fn table_1_damping_of_the_closed_velocity_loop_is_the_closed_forms_flexible_pole() {
    // Position loop open, a 300 N impact on the TCP, the ringing of u - y fitted (AR(4)),
    // the fitted pole nearest the closed form's flexible pole taken.
    use AccelerationSource as A;
    let closed = table_1(1);
    let ideal = |source| ideal_velocity_loop_mode(&closed, source).unwrap();
    let (ideal_none, ideal_ka) = (ideal(A::None), ideal(A::Estimated));
    // The closed form itself: the flexible pole (of order 1 deflection), not the slow
    // rigid-body pair of the PI loop near 12 Hz.
    println!(
        "closed form (continuous plant, ideal TCP acceleration): none {:.4} at {:.2} Hz, Ka = {:.0} kg {:.4} at {:.2} Hz",
        ideal_none.damping,
        ideal_none.frequency_hz,
        closed.ka_kg,
        ideal_ka.damping,
        ideal_ka.frequency_hz
    );
    // Frequency and damping bounds against the closed form. The raw accelerometer lags
    // (its 300 Hz bandwidth, which the closed form's ideal acceleration lacks): its
    // frequency comes out 8-9 % high on every seed.
    let mut rows = [
        (A::None, ideal_none, "none", 0.05, 0.10),
        (A::Estimated, ideal_ka, "estimated", 0.05, 0.10),
        (A::Accelerometer, ideal_ka, "raw", 0.15, 0.10),
    ]
    .map(|(src, ideal, name, f_bound, d_bound)| {
        (
            src,
            ideal,
            (
                OverSeeds::new(format!("{name}: frequency / closed form - 1")),
                f_bound,
            ),
            (
                OverSeeds::new(format!("{name}: damping / closed form - 1")),
                d_bound,
            ),
        )
    });
    let mut rise = OverSeeds::new("estimated: damping rise over none [%]");
    for seed in seeds() {
        let setup = table_1(seed);
        let mut modes: Vec<Mode> = vec![];
        for (src, ideal, f, d) in &mut rows {
            let m = velocity_loop_mode(&setup, *src, 300.0).unwrap();
            println!(
                "seed {seed}: {:<28} {:.4} at {:.2} Hz",
                src.label(),
                m.damping,
                m.frequency_hz
            );
            f.0.push(seed, relative(m.frequency_hz, ideal.frequency_hz));
            d.0.push(seed, relative(m.damping, ideal.damping));
            modes.push(m);
        }
        rise.push(seed, 100.0 * relative(modes[1].damping, modes[0].damping));
    }
    for (_, _, (f, f_bound), (d, d_bound)) in &rows {
        f.assert_within(*f_bound);
        d.assert_within(*d_bound);
    }
    // The paper: +40 % at least (the closed form: +200 %).
    println!(
        "  closed form rise {:+.1} %",
        100.0 * relative(ideal_ka.damping, ideal_none.damping)
    );
    rise.assert_in(40.0..f64::INFINITY);
}

#[test]
fn table_1_stiffness_against_a_tcp_force_rises_as_one_plus_ka_over_total_mass() {
    // A 100 N sinusoidal TCP force; stiffness = force / amplitude of the slide's motion.
    // At 2 Hz (quasi-static against the 40 Hz mode) 1 + Ka/(M1+M2) holds (the rigid-body
    // figure); at 5 and 10 Hz the flexible mode takes a share of it.
    use AccelerationSource as A;
    let predicted = table_1(1).stiffness_factor();
    let mut at_2hz = [
        (
            A::Estimated,
            OverSeeds::new("2 Hz, estimated / predicted - 1"),
        ),
        (
            A::Accelerometer,
            OverSeeds::new("2 Hz, raw / predicted - 1"),
        ),
    ];
    let mut spring = OverSeeds::new("2 Hz, C x only");
    // The figures BENCHMARKS.md quotes (seed 1): (frequency, estimated, raw). Over 40
    // seeds they lie within 0.009 (estimated) and 0.013 (raw) of them.
    let quoted = [(5.0, 2.58, 2.76), (10.0, 1.91, 2.23)];
    let bound = |src| if src == A::Estimated { 0.015 } else { 0.02 };
    let mut higher: Vec<(OverSeeds, f64, A)> = quoted
        .iter()
        .flat_map(|&(f, est, raw)| {
            [
                (
                    OverSeeds::new(format!("{f} Hz, estimated - {est}")),
                    est,
                    A::Estimated,
                ),
                (
                    OverSeeds::new(format!("{f} Hz, raw - {raw}")),
                    raw,
                    A::Accelerometer,
                ),
            ]
        })
        .collect();
    for seed in seeds() {
        let setup = table_1(seed);
        let c = |src, f| compliance(&setup, src, 100.0, f).unwrap();
        let base = c(A::None, 2.0);
        for (src, o) in &mut at_2hz {
            o.push(seed, relative(base / c(*src, 2.0), predicted));
        }
        spring.push(seed, base / c(A::EstimatedSpringOnly, 2.0));
        for (i, &(f, _, _)) in quoted.iter().enumerate() {
            let base = c(A::None, f);
            for (o, want, src) in &mut higher[2 * i..2 * i + 2] {
                let got = base / c(*src, f);
                o.push(seed, got - *want);
            }
        }
        println!(
            "seed {seed}: 2 Hz estimated {:+.4}, raw {:+.4} of predicted {predicted:.2}x",
            at_2hz[0].1.values.last().unwrap().1,
            at_2hz[1].1.values.last().unwrap().1
        );
    }
    for (_, o) in &at_2hz {
        o.assert_within(0.10);
    }
    for (o, _, src) in &higher {
        o.assert_within(bound(*src));
    }
    // The spring acceleration alone lacks P/M2: the loop pushes with the force, not
    // against it (a weaker axis; 0.70x quoted).
    spring.assert_in(0.0..1.0);
}

#[test]
fn estimated_acceleration_feedback_is_far_quieter_than_the_raw_accelerometer() {
    let setup = table_1(1);
    let est = command_noise(&setup, AccelerationSource::Estimated).unwrap();
    let raw = command_noise(&setup, AccelerationSource::Accelerometer).unwrap();
    let none = command_noise(&setup, AccelerationSource::None).unwrap();
    println!(
        "force command noise with Ka = {:.0} kg: estimated TCP acceleration {est:.2} N, raw accelerometer {raw:.2} N (no acceleration loop {none:.2} N)",
        setup.ka_kg
    );
    assert!(raw > 5.0 * est, "raw {raw} vs estimated {est}");
}
