#!/usr/bin/env python3
"""Regenerate (or check) tests/data/observer_reference.json from independent tools.

The numbers in that file are NOT computed by flexid: they come from scipy (float64) and from
mpmath in 50-digit arithmetic, so that the crate's ZOH, DARE and gains are checked against
something that shares no code with them. This script is how they were made; it needs only
the repository and the packages in `requirements.txt` beside it:

    python3 -m venv /tmp/ref && /tmp/ref/bin/pip install -r tests/data/requirements.txt
    OPENBLAS_NUM_THREADS=1 /tmp/ref/bin/python tests/data/regenerate_observer_reference.py --check
    OPENBLAS_NUM_THREADS=1 /tmp/ref/bin/python tests/data/regenerate_observer_reference.py --write

`--check` (the default) recomputes everything and compares it with the committed file
within the tolerances of `TOLERANCES` below, printing the worst deviation per block; it exits
1 if any entry is outside. `--write` overwrites the file (`json.dump(indent=1)`, the
committed layout). `cargo test --test numerics reference_data:: -- --ignored` runs `--check` (set
FLEXID_REFERENCE_PYTHON to the interpreter that has the packages).

What is computed (docs/model.md §§2-3, for the paper's axis):
- inputs: wn = 2 pi 40 rad/s, xi = 0.05, M1 = 50 kg, mu = 0.6, T = 100 us; Q, R diagonal;
  A, B, C of equation (3) from the closed forms; one observer step's x0, v, z.
- `scipy`: G, H from `scipy.linalg.expm` of the 6x6 block matrix [[A, B], [0, 0]] T;
  P = `solve_discrete_are(G.T, C.T, Q, R)` (a-priori); S = C P C^T + R;
  K = G P C^T S^-1; Kf = P C^T S^-1; P_post = P - Kf S Kf^T; |eig(G - K C)| ascending.
- `high_precision`: the same in 50-digit mpmath (`mp.expm` of the same block matrix built
  from the float64 inputs, the DARE by the structured doubling algorithm), rounded to float64.
- `scipy_vs_high_precision`: how far scipy (and `scipy.signal.cont2discrete`, and a float64
  doubling solver) are from the 50-digit figures rounded to float64, measured in float64;
  the DARE residuals of scipy's P and of the 50-digit P, evaluated in 50 digits.
- `observer_step`: x1 = G x0 + H v + K (z - C x0) with each set of matrices.
- `versions`: the machine and the packages (not compared by --check).
"""

import argparse
import json
import math
import os
import platform
import sys

import mpmath
import numpy as np
import scipy
import scipy.linalg
import scipy.signal
from mpmath import mp

HERE = os.path.dirname(os.path.abspath(__file__))
FILE = os.path.join(HERE, "observer_reference.json")

DIGITS = 50
# SDA stops when the largest change of an entry of P, over the largest entry, is below this.
SDA_STOP_MP = mpmath.mpf(10) ** (-(DIGITS - 5))
SDA_STOP_F64 = 1e-15

# Tolerances of --check, per block: relative to each entry (an exact zero must stay zero).
TOLERANCES = {
    # Inputs and constants: written by this script from closed forms, must not move at all.
    "inputs": 0.0,
    # 50-digit results rounded to float64: identical but for a rounding at half an ulp.
    "high_precision": 2.3e-16,
    # scipy in float64: its DARE is good to about 1e-10 relative here, and another BLAS or
    # version of scipy moves it within that.
    "scipy": 1e-9,
    # Error statistics (scipy or float64 SDA against 50 digits): the same order of magnitude.
    "error_statistics_factor": 10.0,
}


def modal_matrices(wn, xi, M1, mu):
    """A, B, C of docs/model.md §2, equation (3)."""
    w2 = wn**2
    A = [
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-w2 * mu, w2 * mu, -2.0 * xi * wn * mu, 2.0 * xi * wn * mu],
        [0.0, 0.0, 0.0, 0.0],
    ]
    B = [[0.0, 0.0], [0.0, 0.0], [1.0 / M1, 0.0], [0.0, 1.0]]
    C = [[1.0, 0.0, 0.0, 0.0], [w2, -w2, 2.0 * xi * wn, -2.0 * xi * wn]]
    return A, B, C


def inputs():
    p = {"wn": 2.0 * math.pi * 40.0, "xi": 0.05, "M1": 50.0, "mu": 0.6, "T": 1e-4}
    A, B, C = modal_matrices(p["wn"], p["xi"], p["M1"], p["mu"])
    Q = np.diag([1e-12, 1e-12, 1e-6, 1e-6]).tolist()
    R = np.diag([1e-12, 1e-4]).tolist()
    step = {"x0": [1e-3, 0.98e-3, 2e-3, 1.5e-3], "v": [40.0, 0.3], "z": [1.01e-3, 0.5]}
    return p, A, B, C, Q, R, step


# ---------------------------------------------------------------- float64 (numpy, scipy)


def gains_f64(G, C, P, R):
    S = C @ P @ C.T + R
    Kf = P @ C.T @ np.linalg.inv(S)
    K = G @ Kf
    P_post = P - Kf @ S @ Kf.T
    return S, K, Kf, P_post


def sda_f64(G, C, Q, R):
    """The filter DARE by structured doubling in float64; returns (P, iterations)."""
    n = G.shape[0]
    Ak, Gk, Hk = G.T.copy(), C.T @ np.linalg.inv(R) @ C, Q.copy()
    I = np.eye(n)
    for k in range(1, 100):
        W = np.linalg.inv(I + Gk @ Hk)
        A1 = Ak @ W @ Ak
        G1 = Gk + Ak @ W @ Gk @ Ak.T
        H1 = Hk + Ak.T @ Hk @ W @ Ak
        change = np.max(np.abs(H1 - Hk)) / np.max(np.abs(H1))
        Ak, Gk, Hk = A1, (G1 + G1.T) / 2, (H1 + H1.T) / 2
        if change < SDA_STOP_F64:
            return Hk, k
    raise RuntimeError("float64 SDA did not converge")


# ---------------------------------------------------------------- 50 digits (mpmath)


def mpm(rows):
    return mp.matrix([[mpmath.mpf(x) for x in row] for row in rows])


def mp_max_abs(M):
    return max(abs(M[i, j]) for i in range(M.rows) for j in range(M.cols))


def sda_mp(G, C, Q, R):
    n = G.rows
    Ak, Gk, Hk = G.T, C.T * mp.inverse(R) * C, Q.copy()
    I = mp.eye(n)
    for k in range(1, 200):
        W = mp.inverse(I + Gk * Hk)
        A1 = Ak * W * Ak
        G1 = Gk + Ak * W * Gk * Ak.T
        H1 = Hk + Ak.T * Hk * W * Ak
        change = mp_max_abs(H1 - Hk) / mp_max_abs(H1)
        Ak, Gk, Hk = A1, (G1 + G1.T) / 2, (H1 + H1.T) / 2
        if change < SDA_STOP_MP:
            return Hk, k
    raise RuntimeError("50-digit SDA did not converge")


def gains_mp(G, C, P, R):
    S = C * P * C.T + R
    Kf = P * C.T * mp.inverse(S)
    K = G * Kf
    P_post = P - Kf * S * Kf.T
    return S, K, Kf, P_post


def dare_residual_mp(G, C, Q, R, P):
    """max |G P G^T - G P C^T S^-1 C P G^T + Q - P| / max |P|, in 50 digits."""
    S = C * P * C.T + R
    X = G * P * G.T - G * P * C.T * mp.inverse(S) * C * P * G.T + Q
    return mp_max_abs(X - P) / mp_max_abs(P)


def to_f64(M):
    return [[float(M[i, j]) for j in range(M.cols)] for i in range(M.rows)]


# ---------------------------------------------------------------- comparison statistics


def err_stats(got, ref):
    """How far the float64 `got` is from the 50-digit `ref` rounded to float64, in float64."""
    got, ref = np.asarray(got, dtype=float), np.array(to_f64(ref))
    err, nonzero = np.abs(got - ref), ref != 0
    return {
        "max_rel_err_nonzero_entries": float(np.max(err[nonzero] / np.abs(ref[nonzero]))),
        "max_abs_err_where_exact_zero": float(np.max(err[~nonzero], initial=0.0)),
        "max_abs_err_over_max_abs": float(np.max(err) / np.max(np.abs(ref))),
    }


# ---------------------------------------------------------------- the file


def compute():
    mp.dps = DIGITS
    p, A, B, C, Q, R, step = inputs()
    T = p["T"]
    An, Bn, Cn, Qn, Rn = map(np.array, (A, B, C, Q, R))

    # scipy, float64
    M = np.zeros((6, 6))
    M[:4, :4], M[:4, 4:] = An, Bn
    E = scipy.linalg.expm(M * T)
    G, H = E[:4, :4], E[:4, 4:]
    P = scipy.linalg.solve_discrete_are(G.T, Cn.T, Qn, Rn)
    S, K, Kf, P_post = gains_f64(G, Cn, P, Rn)
    eig = sorted(float(abs(e)) for e in np.linalg.eigvals(G - K @ Cn))
    Gc, Hc, _, _, _ = scipy.signal.cont2discrete((An, Bn, Cn, np.zeros((2, 2))), T, "zoh")
    P_sda, sda_f64_iterations = sda_f64(G, Cn, Qn, Rn)
    _, K_sda, _, _ = gains_f64(G, Cn, P_sda, Rn)

    # mpmath, 50 digits, from the same float64 inputs
    Mm = mp.zeros(6, 6)
    for i in range(4):
        for j in range(4):
            Mm[i, j] = mpmath.mpf(A[i][j])
        for j in range(2):
            Mm[i, 4 + j] = mpmath.mpf(B[i][j])
    Em = mp.expm(Mm * mpmath.mpf(T))
    Gm, Hm = Em[0:4, 0:4], Em[0:4, 4:6]
    Cm, Qm, Rm = mpm(C), mpm(Q), mpm(R)
    Pm, sda_mp_iterations = sda_mp(Gm, Cm, Qm, Rm)
    Sm, Km, Kfm, P_postm = gains_mp(Gm, Cm, Pm, Rm)

    # one observer step
    x0, v, z = (np.array(step[k]) for k in ("x0", "v", "z"))
    x1 = G @ x0 + H @ v + K @ (z - Cn @ x0)
    x0m, vm, zm = (mp.matrix(step[k]) for k in ("x0", "v", "z"))
    x1m = Gm * x0m + Hm * vm + Km * (zm - Cm * x0m)

    hp = {"G": Gm, "H": Hm, "P": Pm, "S": Sm, "K": Km, "Kf": Kfm, "P_post": P_postm}
    sp = {"G": G, "H": H, "P": P, "S": S, "K": K, "Kf": Kf, "P_post": P_post}
    vs = {name: err_stats(sp[name], hp[name]) for name in ("G", "H")}
    vs["G_cont2discrete"] = err_stats(Gc, Gm)
    vs["H_cont2discrete"] = err_stats(Hc, Hm)
    for name in ("P", "S", "K", "Kf", "P_post"):
        vs[name] = err_stats(sp[name], hp[name])
    vs["dare_residual_scipyP_over_maxP"] = float(dare_residual_mp(Gm, Cm, Qm, Rm, mpm(P.tolist())))
    vs["dare_residual_mpP_over_maxP"] = float(dare_residual_mp(Gm, Cm, Qm, Rm, Pm))
    vs["sda_iterations"] = sda_mp_iterations
    vs["P_float64_sda"] = err_stats(P_sda, Pm)
    vs["K_float64_sda"] = err_stats(K_sda, Km)
    vs["float64_sda_iterations"] = sda_f64_iterations

    out = {
        "description": (
            "ZOH G, H; DARE P; Kalman gains (scipy 1.17) and the same in 50-digit arithmetic "
            "(mpmath); one observer step. Conventions: row-major; G,H from "
            "expm([[A,B],[0,0]]T) = [[G,H],[0,I]]; P = scipy.linalg.solve_discrete_are(G.T, "
            "C.T, Q, R) (a-priori); S = C P C^T + R; K = G P C^T S^-1 (predictor gain, "
            "x+ = G x + H v + K (z - C x)); Kf = P C^T S^-1 (filter gain); "
            "P_post = P - Kf S Kf^T."
        ),
        "parameters": p,
        "A": A,
        "B": B,
        "C": C,
        "Q": Q,
        "R": R,
        "scipy": {name: m.tolist() for name, m in sp.items()},
        "high_precision": {
            "how": (
                "mpmath 50 digits: mp.expm of the same augmented matrix built from the float64 "
                "inputs; DARE by the structured doubling algorithm; rounded to float64"
            ),
        },
        "scipy_vs_high_precision": vs,
        "observer_step": {
            "x0": step["x0"],
            "v": step["v"],
            "z": step["z"],
            "x1_scipy_matrices": x1.tolist(),
            "x1_high_precision": [float(x) for x in x1m],
            "formula": "x1 = G x0 + H v + K (z - C x0)",
        },
        "versions": versions(),
    }
    out["scipy"]["eig_G_minus_KC_abs"] = eig
    out["scipy"]["how"] = (
        "G,H: scipy.linalg.expm of the 6x6 augmented matrix; P: "
        "scipy.linalg.solve_discrete_are(G.T, C.T, Q, R); gains as in description"
    )
    for name, m in hp.items():
        out["high_precision"][name] = to_f64(m)
    return out


def versions():
    cpu, mhz = platform.processor(), 0.0
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name") and cpu in ("", platform.processor()):
                    cpu = line.split(":", 1)[1].strip()
                elif line.startswith("cpu MHz") and mhz == 0.0:
                    mhz = float(line.split(":", 1)[1])
    except OSError:
        pass
    return {
        "loadavg_at_end": list(os.getloadavg()),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        "cpu": cpu,
        "mhz": mhz,
        "ncpu": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


# ---------------------------------------------------------------- --check


def flatten(v, path=""):
    if isinstance(v, dict):
        for k, x in v.items():
            yield from flatten(x, f"{path}.{k}" if path else k)
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from flatten(x, f"{path}[{i}]")
    else:
        yield path, v


def block_of(path):
    head = path.split(".")[0].split("[")[0]
    if head == "versions":
        return None
    if head == "scipy_vs_high_precision":
        return "iterations" if path.endswith("iterations") else "error_statistics_factor"
    if head == "high_precision" or path.startswith("observer_step.x1_high_precision"):
        return "high_precision"
    if head == "scipy" or path.startswith("observer_step.x1_scipy"):
        return "scipy"
    return "inputs"


def check(new, old):
    a, b = dict(flatten(new)), dict(flatten(old))
    failures, worst = [], {}
    for path in sorted(set(a) | set(b)):
        block = block_of(path)
        if block is None:
            continue
        if path not in a or path not in b:
            failures.append(f"{path}: only in {'the new' if path in a else 'the committed'} file")
            continue
        x, y = a[path], b[path]
        if isinstance(x, str) or isinstance(y, str) or block == "iterations":
            if x != y:
                failures.append(f"{path}: {x!r} != committed {y!r}")
            continue
        if block == "error_statistics_factor":
            f = TOLERANCES[block]
            # Below 1e-15 an error statistic is rounding noise: both tiny is a match.
            ok = (x <= 1e-15 and y <= 1e-15) or (y / f <= x <= y * f)
            dev = max(x, y) / max(min(x, y), 1e-300) if ok and min(x, y) > 0 else 0.0
        else:
            tol = TOLERANCES[block]
            dev = abs(x - y) / abs(y) if y != 0 else (0.0 if x == 0 else math.inf)
            ok = dev <= tol
        worst[block] = max(worst.get(block, 0.0), dev)
        if not ok:
            failures.append(f"{path}: {x!r}, committed {y!r} (block {block})")
    for block, dev in sorted(worst.items()):
        unit = "x" if block == "error_statistics_factor" else " relative"
        print(f"{block}: worst {dev:.3g}{unit} (tolerance {TOLERANCES[block]:g})")
    return failures


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="overwrite the committed file")
    ap.add_argument("--check", action="store_true", help="compare with it (the default)")
    ap.add_argument("--out", default=FILE, help="where --write writes (default: the file)")
    args = ap.parse_args()
    new = compute()
    if args.write:
        with open(args.out, "w") as f:
            json.dump(new, f, indent=1)
        print(f"wrote {args.out}")
        return 0
    with open(FILE) as f:
        old = json.load(f)
    failures = check(new, old)
    for line in failures:
        print("MISMATCH", line)
    print(f"{len(failures)} mismatches against {os.path.relpath(FILE)}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
