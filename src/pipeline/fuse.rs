//! Which estimate the pipeline acts on when both identifiers run: their disagreement, and
//! the per-parameter pick of the one that states the smaller σ (`docs/model.md` §13.3).

use crate::ident::{Estimate, Figures, ParamStd, Status};
use crate::model::ModalParams;

/// Combined standard deviations beyond which the EKF and the RLS are said to disagree.
pub const DISAGREEMENT_SIGMA: f64 = 4.0;

/// Whether two trusted estimates disagree on `wn`, `M1` or `mu` by more than
/// [`DISAGREEMENT_SIGMA`] combined standard deviations plus 1 %
/// ([`super::AxisPipeline::identifiers_disagree`]). Untrusted estimates never disagree:
/// neither is acted on anyway.
pub(super) fn disagree(a: &Estimate, b: &Estimate) -> bool {
    if !(a.status.is_trusted() && b.status.is_trusted()) {
        return false;
    }
    let (pa, pb) = (a.params, b.params);
    [
        (pa.wn(), pb.wn(), a.std.wn_rad_s, b.std.wn_rad_s),
        (pa.m1(), pb.m1(), a.std.m1_kg, b.std.m1_kg),
        (pa.mu(), pb.mu(), a.std.mu, b.std.mu),
    ]
    .into_iter()
    .any(|(x, y, sx, sy)| {
        (x - y).abs() > DISAGREEMENT_SIGMA * sx.hypot(sy) + 0.01 * x.abs().max(y.abs())
    })
}

/// What is acted on, from the active estimate and both identifiers' (`a` the EKF's, `b`
/// the RLS's), and whether they disagree. Both trusted and agreeing: each parameter from
/// the one that states the smaller σ for it, with that σ and tracking σ (both see the same
/// data, so the σ's are not combined), `converged` only when both say so. Otherwise the
/// active estimate as it is.
pub(super) fn fuse(active: Estimate, a: &Estimate, b: &Estimate) -> (Estimate, bool) {
    let disagree = disagree(a, b);
    if !(a.status.is_trusted() && b.status.is_trusted()) || disagree {
        return (active, disagree);
    }
    let (pa, pb) = (
        a.params.per_param().to_array(),
        b.params.per_param().to_array(),
    );
    let (sa, sb) = (a.std.to_array(), b.std.to_array());
    let (ta, tb) = (
        a.figures.tracking_std.to_array(),
        b.figures.tracking_std.to_array(),
    );
    let pick: [bool; 4] = std::array::from_fn(|i| sb[i] < sa[i]);
    let of = |x: &[f64; 4], y: &[f64; 4], i: usize| if pick[i] { y[i] } else { x[i] };
    let value = |i: usize| of(&pa, &pb, i);
    let Ok(params) = ModalParams::new(value(0), value(1), value(2), value(3)) else {
        return (active, false);
    };
    let status = if a.status == Status::Converged && b.status == Status::Converged {
        Status::Converged
    } else {
        active.status
    };
    let fused = Estimate {
        status,
        params,
        std: ParamStd::from_array(std::array::from_fn(|i| of(&sa, &sb, i))),
        figures: Figures {
            tracking_std: ParamStd::from_array(std::array::from_fn(|i| of(&ta, &tb, i))),
            ..active.figures
        },
        ..active
    };
    (fused, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(status: Status, p: [f64; 4], sd: [f64; 4]) -> Estimate {
        Estimate {
            t: 1.0,
            samples: 10_000,
            status,
            params: ModalParams::new(p[0], p[1], p[2], p[3]).unwrap(),
            std: ParamStd::from_array(sd),
            figures: Figures {
                tracking_std: ParamStd::from_array(sd.map(|s| 0.1 * s)),
                ..Figures::default()
            },
        }
    }

    fn converging(p: [f64; 4], sd: [f64; 4]) -> Estimate {
        estimate(Status::Converging, p, sd)
    }

    /// The EKF knows `wn` best, the RLS the masses: each parameter from the smaller σ.
    #[test]
    fn agreeing_trusted_estimates_give_each_parameter_from_the_smaller_sigma() {
        let ekf = converging([250.0, 0.05, 40.0, 0.8], [0.5, 0.01, 2.0, 0.05]);
        let rls = estimate(
            Status::Converged,
            [251.0, 0.06, 41.0, 0.78],
            [2.0, 0.005, 0.5, 0.02],
        );
        let (f, disagree) = fuse(ekf, &ekf, &rls);
        assert!(!disagree);
        let got = f.params.per_param().to_array();
        assert_eq!(got, [250.0, 0.06, 41.0, 0.78]);
        assert_eq!(f.std.to_array(), [0.5, 0.005, 0.5, 0.02]);
        assert_eq!(
            f.figures.tracking_std.to_array(),
            [0.05, 0.0005, 0.05, 0.002]
        );
        // One of the two only converging: the active status.
        assert_eq!(f.status, Status::Converging);
        let both = Estimate {
            status: Status::Converged,
            ..ekf
        };
        assert_eq!(fuse(both, &both, &rls).0.status, Status::Converged);
    }

    /// Apart by more than 4 combined σ plus 1 % on `wn`, `M1` or `mu`: they disagree and
    /// the active estimate is returned as it is; an untrusted one is not fused with.
    #[test]
    fn disagreeing_or_untrusted_estimates_leave_the_active_one() {
        let ekf = converging([250.0, 0.05, 40.0, 0.8], [0.5, 0.01, 0.5, 0.01]);
        // M1 41.0: 1 kg against 4 · 0.71 + 0.41 = 3.2 kg, agreeing.
        let near = converging([250.0, 0.05, 41.0, 0.8], [0.5, 0.01, 0.5, 0.01]);
        assert!(!disagree(&ekf, &near));
        // M1 44.0: 4 kg, disagreeing.
        let far = converging([250.0, 0.05, 44.0, 0.8], [0.5, 0.001, 0.1, 0.001]);
        assert!(disagree(&ekf, &far));
        assert_eq!(fuse(ekf, &ekf, &far), (ekf, true));
        // xi is not compared: the two model its losses differently.
        let xi_off = converging([250.0, 0.5, 40.0, 0.8], [0.5, 0.001, 0.5, 0.01]);
        assert!(!disagree(&ekf, &xi_off));
        // Untrusted: neither disagreeing nor fused with, however far.
        let untrusted = Estimate {
            status: Status::Disturbed,
            ..far
        };
        assert!(!disagree(&ekf, &untrusted));
        assert_eq!(fuse(ekf, &ekf, &untrusted), (ekf, false));
    }
}
