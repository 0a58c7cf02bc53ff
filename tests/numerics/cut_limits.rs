//! Why flexid does not learn `wn` and `mu` through a cut (`docs/model.md` §12.1): the
//! TCP's equation `y'' = wn² δ + 2 xi wn δ' + P/M2` is the only place `M2` enters, and
//! under `machining`'s cutting force least squares on it is biased even when it is handed
//! the simulator's *true* deflection `δ = u - y` and `δ'` — no estimation error at all.
//! The same regression on the parked axis recovers `wn` and `2 xi wn` (the check that
//! the regression is right).
//!
//! Three ways of fitting it, each over the steady cut (2-10 s), against the truth's mean
//! over that window (the resonance follows the slide while it feeds):
//! - *plain*: `[δ, δ', 1]`;
//! - *lines*: with a sine and a cosine at each tooth-passing harmonic as regressors (the
//!   tooth frequency known, as a CNC knows it);
//! - *oracle*: lines, and every signal first whitened with the broadband force's own pole
//!   and high-passed (two first-order stages at 2 Hz: the static deflection under the mean
//!   force follows the travelling slide's stiffness). This uses what the simulator knows
//!   of the force and no identifier does.
//!
//! `cargo test --release --test numerics cut_limits:: -- --nocapture` prints the table; the figures
//! are in `docs/model.md` §12.1.

use flexid::sim::scenario::TcpForce;
use flexid::sim::{Record, Simulator, builtin};
use nalgebra::{DMatrix, DVector};
use std::f64::consts::PI;

/// One row of the regression: the regressors and the measured `y''`.
type Row = (Vec<f64>, f64);

/// How the TCP equation is fitted.
#[derive(Clone, Copy)]
enum Fit {
    Plain,
    Lines,
    Oracle,
}

/// The relative errors of `wn` and `2 xi wn` fitted from `records` as `fit` says.
/// `lines_hz` are the tooth-passing harmonics, `pole` the broadband force's AR(1) pole.
fn tcp_regression(
    records: &[Record],
    period: f64,
    fit: Fit,
    lines_hz: &[f64],
    pole: f64,
) -> (f64, f64) {
    let lines: &[f64] = if matches!(fit, Fit::Plain) {
        &[]
    } else {
        lines_hz
    };
    let mut rows: Vec<Row> = records
        .iter()
        .map(|r| {
            let t = &r.truth;
            let mut v = vec![t.u - t.y, t.du - t.dy, 1.0];
            for &f in lines {
                v.extend([(2.0 * PI * f * t.t).sin(), (2.0 * PI * f * t.t).cos()]);
            }
            (v, r.sample.ddy.expect("an accelerometer"))
        })
        .collect();
    let n = rows[0].0.len();
    if matches!(fit, Fit::Oracle) {
        // Whitened: x_k - a x_(k-1), newest first so each uses the unwhitened one before.
        for k in (1..rows.len()).rev() {
            let (before, y0) = rows[k - 1].clone();
            let (v, y) = &mut rows[k];
            v.iter_mut()
                .zip(&before)
                .for_each(|(x, x0)| *x -= pole * x0);
            *y -= pole * y0;
        }
        // High-passed: two first-order stages, out_k = e (out_(k-1) + in_k - in_(k-1)).
        let e = (-2.0 * PI * 2.0 * period).exp();
        for _ in 0..2 {
            let mut last: Option<(Row, Row)> = None;
            for r in rows.iter_mut() {
                let input = r.clone();
                match &last {
                    Some((inp, out)) => {
                        for j in 0..n {
                            r.0[j] = e * (out.0[j] + input.0[j] - inp.0[j]);
                        }
                        r.1 = e * (out.1 + input.1 - inp.1);
                    }
                    None => *r = (vec![0.0; n], 0.0),
                }
                last = Some((input, r.clone()));
            }
        }
    }
    let (mut a, mut b) = (DMatrix::<f64>::zeros(n, n), DVector::<f64>::zeros(n));
    let (mut wn2, mut c, mut count) = (0.0, 0.0, 0.0);
    for (r, (v, y)) in records.iter().zip(&rows) {
        if (2.0..10.0).contains(&r.truth.t) {
            let phi = DVector::from_column_slice(v);
            a += &phi * phi.transpose();
            b += &phi * *y;
            wn2 += r.truth.wn_rad_s.powi(2);
            c += 2.0 * r.truth.xi * r.truth.wn_rad_s;
            count += 1.0;
        }
    }
    if matches!(fit, Fit::Oracle) {
        // The offset is high-passed away: its column is zero.
        a[(2, 2)] += 1.0;
    }
    let th = a.lu().solve(&b).expect("a regular regression");
    (
        (th[0] / (wn2 / count)).sqrt() - 1.0,
        th[1] / (c / count) - 1.0,
    )
}

#[test]
fn the_tcp_equation_under_a_cut_is_biased_even_with_the_true_deflection() {
    let mut worst = [[0.0_f64; 2]; 4];
    // Seeds whose `wn` misses by more than 2 %: plain, lines.
    let mut beyond = [0; 2];
    println!("| seed | parked wn, 2 xi wn % | cut, plain | cut, lines | cut, oracle |");
    for seed in 0..8 {
        let run = |name: &str| {
            let s = builtin::draw(name, seed).unwrap();
            let records: Vec<Record> = Simulator::new(&s).unwrap().collect();
            (s, records)
        };
        let (s, parked) = run("parked_prbs");
        let mut row = vec![tcp_regression(
            &parked,
            s.sample_period_s,
            Fit::Plain,
            &[],
            0.0,
        )];
        let (s, cut) = run("machining");
        let Some(TcpForce::Machining {
            tooth_hz,
            harmonics_n,
            broadband_hz,
            ..
        }) = s.tcp_forces.first().cloned()
        else {
            panic!("machining cuts");
        };
        let lines: Vec<f64> = (1..=harmonics_n.len())
            .map(|h| h as f64 * tooth_hz)
            .collect();
        let pole = (-2.0 * PI * broadband_hz * s.sample_period_s).exp();
        for fit in [Fit::Plain, Fit::Lines, Fit::Oracle] {
            row.push(tcp_regression(&cut, s.sample_period_s, fit, &lines, pole));
        }
        print!("| {seed} |");
        for (b, (e_wn, _)) in beyond.iter_mut().zip(&row[1..3]) {
            *b += usize::from(e_wn.abs() > 0.02);
        }
        for (w, (e_wn, e_c)) in worst.iter_mut().zip(&row) {
            print!(" {:+.2}, {:+.0} |", 100.0 * e_wn, 100.0 * e_c);
            w[0] = w[0].max(e_wn.abs());
            w[1] = w[1].max(e_c.abs());
        }
        println!();
    }
    // The regression is right where no force acts on the TCP (measured 0.11 %, 2.0 %) ...
    assert!(
        worst[0][0] <= 0.003,
        "parked wn: {:.2} %",
        100.0 * worst[0][0]
    );
    assert!(
        worst[0][1] <= 0.04,
        "parked 2 xi wn: {:.1} %",
        100.0 * worst[0][1]
    );
    // ... and misses issue 13's 1 %, a floor on the worst seed, under the cut however it is
    // fitted, even knowing the force's colour and lines (measured worst 14.7, 24.7, 3.1 %).
    // Plain and with the lines it misses on most seeds too (measured 8 of 8 beyond
    // 2 % for both); the oracle's median seed is within 1 % (0.7 %).
    for (i, fit) in ["plain", "lines", "oracle"].into_iter().enumerate() {
        let w = worst[i + 1][0];
        assert!(w >= 0.02, "cut, {fit}: worst wn {:.2} %", 100.0 * w);
    }
    for (i, fit) in [(2, "plain"), (3, "lines")] {
        assert!(
            beyond[i - 2] >= 6,
            "cut, {fit}: {} of 8 seeds beyond 2 %",
            beyond[i - 2]
        );
    }
}

/// `mu` alone through the TCP's equation, with everything else handed over: the true
/// deflection, the true `K/M1 = mu wn²` and `C/M1 = 2 mu xi wn` along the feed (what the
/// slide's equation can give, §12.1), and the tooth lines as regressors. Least squares on
/// `y'' = (1/mu) (K/M1 δ + C/M1 δ') + lines + offset` over the steady cut (2-10 s) still
/// misses issue 13's 4 % on `mu` on some seeds (measured over seeds 0-9: +1.1, +2.3, +3.4,
/// -1.4, +2.8, +3.7, -0.5, +4.1, +5.2, -2.3 %), biased high: the broadband force is not
/// white to the regression.
#[test]
fn mu_through_the_tcp_equation_is_percents_off_even_handed_the_stiffness() {
    let mut worst: f64 = 0.0;
    let mut high = 0;
    for seed in 0..8 {
        let s = builtin::draw("machining", seed).unwrap();
        let Some(TcpForce::Machining { tooth_hz, .. }) = s.tcp_forces.first().cloned() else {
            panic!("machining cuts");
        };
        let records: Vec<Record> = Simulator::new(&s).unwrap().collect();
        let lines = [tooth_hz, 2.0 * tooth_hz, 3.0 * tooth_hz];
        let n = 2 + 2 * lines.len();
        let (mut a, mut b) = (DMatrix::<f64>::zeros(n, n), DVector::<f64>::zeros(n));
        let mut mu = 0.0;
        for r in &records {
            let t = &r.truth;
            if !(2.0..10.0).contains(&t.t) {
                continue;
            }
            mu = t.mu;
            let z = t.mu * t.wn_rad_s.powi(2) * (t.u - t.y)
                + 2.0 * t.xi * t.wn_rad_s * t.mu * (t.du - t.dy);
            let mut v = vec![z, 1.0];
            for &f in &lines {
                v.extend([(2.0 * PI * f * t.t).sin(), (2.0 * PI * f * t.t).cos()]);
            }
            let phi = DVector::from_column_slice(&v);
            a += &phi * phi.transpose();
            b += &phi * r.sample.ddy.expect("an accelerometer");
        }
        let th = a.lu().solve(&b).expect("a regular regression");
        let err = 1.0 / th[0] / mu - 1.0;
        println!(
            "seed {seed}: mu through the TCP's equation {:+.2} %",
            100.0 * err
        );
        worst = worst.max(err.abs());
        high += usize::from(err > 0.0);
    }
    // Measured over seeds 0-7: worst 4.1 %, 6 of 8 high.
    assert!(worst >= 0.03, "worst {:.2} %", 100.0 * worst);
    assert!(high >= 5, "{high} of 8 high");
}
