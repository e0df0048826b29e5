#!/usr/bin/env python3
"""A straightforward numpy/scipy SSARX, the reference for washout-ident's streaming estimator.

It does the steps of crates/ident/src/subspace.rs (paper Section IV.A; Jansson 2003) the obvious
way — explicit regressor/Hankel matrices, `np.linalg.lstsq`, covariances as matrix products,
`scipy.linalg.cholesky`, `np.linalg.svd` — with the same conventions:

* the data are centered on their mean and every channel scaled to unit RMS (after centering);
* windows k = p … N−f (0-based), past p(k) = [y(k−1); …; y(k−p); u(k−1); …; u(k−p)];
* 1. ARX of order p, y(k) = Θ p(k), no direct term, no ridge;
* 2./3. z(k) = y_f(k) − D̃ u_f(k) − K̃ y_f(k), block (i, j), i > j, of K̃ = A_{i−j} and of
  D̃ = B_{i−j}, zero diagonal;
* 4. CCA between z and p: Γ = Lz⁻¹ Σzp Lp⁻ᵀ = U S Vᵀ, x̂(k) = V_nᵀ Lp⁻¹ p(k);
* 5. y(k) = C x̂(k) + e(k), then x̂(k+1) = A x̂(k) + B u(k) + K e(k), x̂(k+1) = V_nᵀ Lp⁻¹ p(k+1)
  over the same windows;
* back to data units: B / s_u, s_y · C, K / s_y.

Covariances are plain sums over the windows (the Gram matrix RᵀR of the Rust estimator's
triangular factor R, which it never forms: it works in square-root form, QR solves and the
CCA from orthonormal bases), so the state basis has Σ_k x̂ x̂ᵀ = I there too; the basis is still
only defined up to the signs of the singular vectors, so compare poles, Markov parameters and
canonical correlations, not A, B, C, K. This reference deliberately takes the other, textbook
route (normal-equation covariances and Cholesky factors) so that the two are independent.

Run as a script for the self-test on a simulated closed-loop 2nd-order plant:
    python3 bench/ssarx_reference.py
"""

import os
import sys

import numpy as np
from scipy.linalg import cholesky, solve_triangular

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import ssarx_sim  # noqa: E402


def _columns(x):
    x = np.asarray(x, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def ssarx(y, u, n, p, f):
    """SSARX of order n with past horizon p (also the ARX order) and future horizon f ≤ p + 1.

    y: N×m (or length N), u: N×r (or length N). Returns (A, B, C, K, canonical_correlations)
    in the data's units; D = 0.
    """
    y, u = _columns(y), _columns(u)
    N, m = y.shape
    r = u.shape[1]
    if u.shape[0] != N:
        raise ValueError("y and u have different lengths")
    if f > p + 1:
        raise ValueError(f"future horizon {f} exceeds past horizon {p} + 1")
    if not 1 <= n <= min(f * m, p * (m + r)):
        raise ValueError(f"order {n} not possible with past {p}, future {f}")

    # Center, scale every channel to unit RMS.
    yc, uc = y - y.mean(axis=0), u - u.mean(axis=0)
    sy, su = np.sqrt(np.mean(yc**2, axis=0)), np.sqrt(np.mean(uc**2, axis=0))
    ys, us = yc / sy, uc / su

    # Windows k = p … N−f: x(k + o) for all of them is the slice x[p+o : N−f+1+o].
    end = N - f + 1
    if end - p < p * (m + r) + f * (m + r) + 1:
        raise ValueError("too few samples for these horizons")

    def at(x, o):
        return x[p + o:end + o]

    # Past regressors p(k) and p(k+1) (rows = windows), future outputs/inputs y(k+i), u(k+i).
    P = np.hstack([at(ys, -i) for i in range(1, p + 1)] + [at(us, -i) for i in range(1, p + 1)])
    P1 = np.hstack([at(ys, 1 - i) for i in range(1, p + 1)] + [at(us, 1 - i) for i in range(1, p + 1)])
    Yf = [at(ys, i) for i in range(f)]
    Uf = [at(us, i) for i in range(f)]

    # Step 1: high-order ARX, y(k) = Θ p(k).
    theta = np.linalg.lstsq(P, Yf[0], rcond=None)[0].T  # m × p(m+r)
    A_arx = [theta[:, i * m:(i + 1) * m] for i in range(p)]  # A_1 … A_p
    B_arx = [theta[:, p * m + i * r:p * m + (i + 1) * r] for i in range(p)]  # B_1 … B_p

    # Steps 2–3: z(k) = y_f − D̃ u_f − K̃ y_f, block i: y(k+i) − Σ_{j<i} A_{i−j} y(k+j) + B_{i−j} u(k+j).
    Z = np.hstack([
        Yf[i] - sum((Yf[j] @ A_arx[i - j - 1].T + Uf[j] @ B_arx[i - j - 1].T for j in range(i)),
                    np.zeros_like(Yf[i]))
        for i in range(f)
    ])

    # Step 4: canonical correlations between z and p.
    Szz, Spp, Szp = Z.T @ Z, P.T @ P, Z.T @ P
    Lz = cholesky(Szz, lower=True)
    Lp = cholesky(Spp, lower=True)
    G = solve_triangular(Lz, Szp, lower=True)  # Lz⁻¹ Σzp
    gamma = solve_triangular(Lp, G.T, lower=True).T  # Lz⁻¹ Σzp Lp⁻ᵀ
    _, s, vt = np.linalg.svd(gamma)
    tx = solve_triangular(Lp, vt[:n].T, lower=True, trans="T").T  # V_nᵀ Lp⁻¹
    X, X1 = P @ tx.T, P1 @ tx.T  # x̂(k), x̂(k+1) (rows = windows)

    # Step 5: output equation, then state equation in innovation form.
    C = np.linalg.lstsq(X, Yf[0], rcond=None)[0].T
    E = Yf[0] - X @ C.T
    abk = np.linalg.lstsq(np.hstack([X, Uf[0], E]), X1, rcond=None)[0].T
    A, B, K = abk[:, :n], abk[:, n:n + r], abk[:, n + r:]

    # Back to the data's units.
    return A, B / su, sy[:, None] * C, K / sy, np.minimum(s, 1.0)


def markov(A, B, C, count):
    """C A^i B for i = 0 … count−1 (invariant under a change of state basis)."""
    out, x = [], B
    for _ in range(count):
        out.append(C @ x)
        x = A @ x
    return np.array(out)


def max_pole_distance(z1, z2):
    """Largest |z1 − z2| after optimal matching of the two pole sets."""
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(np.asarray(z1)[:, None] - np.asarray(z2)[None, :])
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].max())


def self_test():
    loop = ssarx_sim.PLANT2
    u, y = ssarx_sim.simulate(loop, 20000, seed=11)
    A, B, C, K, cc = ssarx(y, u, n=2, p=15, f=10)
    poles = np.linalg.eigvals(A)
    err = max_pole_distance(poles, loop.plant_poles())
    pred_err = max_pole_distance(np.linalg.eigvals(A - K @ C), loop.predictor_poles().tolist() + [0.0])
    # The true plant's impulse response h(1..10) = C A^i B, i = 0..9: b(q)/a(q) applied to a pulse.
    from scipy.signal import lfilter

    h = lfilter(loop.b, loop.a, np.eye(1, 11).ravel())[1:]
    h_est = markov(A, B, C, 10).ravel()
    h_err = float(np.max(np.abs(h - h_est)) / np.max(np.abs(h)))
    print(f"self-test on '{loop.name}', N = 20000, p = 15, f = 10")
    print(f"  true poles      {np.sort_complex(loop.plant_poles())}")
    print(f"  estimated poles {np.sort_complex(poles)}   max |error| {err:.2e}")
    print(f"  canonical correlations {np.array2string(cc[:5], precision=4)}")
    print(f"  predictor poles eig(A-KC) {np.sort_complex(np.linalg.eigvals(A - K @ C))}"
          f" (true: roots of c and 0) max |error| {pred_err:.2e}")
    print(f"  impulse response h(1..10) max relative error {h_err:.2e}")
    ok = err < 0.02 and h_err < 0.05 and cc[1] > 5 * cc[2]
    print("self-test", "passed" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(self_test())
