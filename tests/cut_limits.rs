//! Why flexid does not learn `wn` and `mu` through a cut (`docs/model.md` §12.1): the
//! TCP's equation `y'' = wn² δ + 2 xi wn δ' + P/M2` is the only place `M2` enters, and
//! under `machining`'s cutting force least squares on it is biased even when it is handed
//! the simulator's *true* deflection `δ = u - y` and `δ'` — no estimation error at all.
//! The same regression on the parked axis recovers `wn` and `xi` (the check that the
//! regression is right). Notching the tooth-passing lines does not help: the broadband
//! part of the force, correlated with `δ'` within its own correlation time, is the bias.
//!
//! Measured (8 seeds of `builtin::draw`, steady cut 2-10 s, against the truth's mean over
//! that window): plain least squares `wn` -3.6…+14.7 %, `2 xi wn` -94…-207 %; with notches
//! at the first six tooth harmonics (Q 3) `wn` -13…-26 %. Parked: `wn` within 0.11 %,
//! `2 xi wn` within 2.0 %.
//! `cargo test --release --test cut_limits -- --nocapture` prints the table.

use flexid::sim::{Record, Simulator, builtin};
use nalgebra::{Matrix3, Vector3};

/// A second-order notch (the bilinear transform's, RBJ's cookbook form).
#[derive(Clone, Copy)]
struct Notch {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl Notch {
    fn new(f0_hz: f64, q: f64, rate_hz: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * f0_hz / rate_hz;
        let alpha = w.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        Self {
            b: [1.0 / a0, -2.0 * w.cos() / a0, 1.0 / a0],
            a: [-2.0 * w.cos() / a0, (1.0 - alpha) / a0],
            x: [0.0; 2],
            y: [0.0; 2],
        }
    }

    fn step(&mut self, v: f64) -> f64 {
        let o = self.b[0] * v + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [v, self.x[0]];
        self.y = [o, self.y[0]];
        o
    }
}

/// Least squares of the measured `y''` on `[δ, δ', 1]` (the truth's deflection) over
/// `2 s <= t < 10 s`, each signal through notches at `notch_hz`: the relative errors of
/// `wn` and `2 xi wn`.
fn tcp_regression(records: &[Record], period: f64, notch_hz: &[f64]) -> (f64, f64) {
    let mut chains: Vec<Vec<Notch>> = (0..3)
        .map(|_| {
            notch_hz
                .iter()
                .map(|&f| Notch::new(f, 3.0, 1.0 / period))
                .collect()
        })
        .collect();
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for r in records {
        let t = &r.truth;
        let mut v = [
            t.u - t.y,
            t.du - t.dy,
            r.sample.ddy.expect("an accelerometer"),
        ];
        for (chain, x) in chains.iter_mut().zip(v.iter_mut()) {
            for n in chain.iter_mut() {
                *x = n.step(*x);
            }
        }
        if (2.0..10.0).contains(&t.t) {
            let phi = Vector3::new(v[0], v[1], 1.0);
            a += phi * phi.transpose();
            b += phi * v[2];
        }
    }
    let th = a.lu().solve(&b).expect("a regular regression");
    let wn = th[0].sqrt();
    // The truth over the window (the resonance follows the slide while it feeds): the
    // regression's `wn²` and `2 xi wn` against their means.
    let window: Vec<_> = records
        .iter()
        .filter(|r| (2.0..10.0).contains(&r.truth.t))
        .map(|r| r.truth)
        .collect();
    let mean = |f: &dyn Fn(&flexid::sim::Truth) -> f64| {
        window.iter().map(f).sum::<f64>() / window.len() as f64
    };
    let wn2 = mean(&|t| t.wn_rad_s * t.wn_rad_s);
    let c = mean(&|t| 2.0 * t.xi * t.wn_rad_s);
    ((th[0] / wn2).sqrt() - 1.0, th[1] / c - 1.0)
}

#[test]
fn the_tcp_equation_under_a_cut_is_biased_even_with_the_true_deflection() {
    let mut worst = [0.0_f64; 4];
    println!(
        "| seed | parked wn % | parked 2 xi wn % | cut wn % | cut 2 xi wn % | cut, notched wn % |"
    );
    for seed in 0..8 {
        let run = |name: &str| {
            let s = builtin::draw(name, seed).unwrap();
            let records: Vec<Record> = Simulator::new(&s).unwrap().collect();
            (records, s.sample_period_s)
        };
        let (parked, period) = run("parked_prbs");
        let (p_wn, p_xi) = tcp_regression(&parked, period, &[]);
        let (cut, period) = run("machining");
        let (c_wn, c_xi) = tcp_regression(&cut, period, &[]);
        let tooth: Vec<f64> = (1..=6).map(|h| 200.0 * h as f64).collect();
        let (n_wn, _) = tcp_regression(&cut, period, &tooth);
        println!(
            "| {seed} | {:+.2} | {:+.1} | {:+.2} | {:+.0} | {:+.1} |",
            100.0 * p_wn,
            100.0 * p_xi,
            100.0 * c_wn,
            100.0 * c_xi,
            100.0 * n_wn
        );
        for (w, e) in worst.iter_mut().zip([p_wn, p_xi, c_wn, n_wn]) {
            *w = w.max(e.abs());
        }
    }
    // The regression is right where no force acts on the TCP (measured 0.11 %, 2.0 %) ...
    assert!(worst[0] <= 0.003, "parked wn: {:.2} %", 100.0 * worst[0]);
    assert!(
        worst[1] <= 0.04,
        "parked 2 xi wn: {:.1} %",
        100.0 * worst[1]
    );
    // ... and misses issue 13's 1 % under the cut, notched or not (measured 14.7 %, 25.7 %).
    assert!(worst[2] >= 0.05, "cut wn: {:.2} %", 100.0 * worst[2]);
    assert!(
        worst[3] >= 0.05,
        "cut, notched wn: {:.2} %",
        100.0 * worst[3]
    );
}
