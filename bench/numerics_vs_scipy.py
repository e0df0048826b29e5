#!/usr/bin/env python3
"""Accuracy classes of washout-core's Riccati designs, eigenvalues and pole placement against
scipy/numpy, on the same seeded cases, with a high-precision (mpmath) Riccati reference on a
subset. Prints the tables.

Classes (each with CASES random plants per domain and design; n = 2..30, 2..3 inputs/outputs):

* ``random``        A, B, C, weights random (some unstable plants).
* ``scaled1e4``     the random plant in the coordinates x_s = T x, T = diag(logspace(-4, 4, n)):
                    A_s = T A T^-1, B_s = T B, C_s = C T^-1, and the weights transformed
                    consistently (Q_s = T^-T Q T^-1 for LQR, Qn_s = T Qn T^T for Kalman), so that
                    the physical problem is unchanged.
* ``cheap``         LQR with R = 1e-12 I; Kalman with measurement noise Rn = 1e-10 I.
* ``lightdamp``     two modes 1e-7 inside the stability boundary (|z| = 1 - 1e-7, resp.
                    Re s = -1e-7), controllable and observable.
* ``uncontr``       a stable mode near the boundary that is uncontrollable (LQR) or unobservable
                    (Kalman): z = -0.99999999, resp. s = -1e-8.
* ``nosolution``    no stabilizing solution exists: an unweighted uncontrollable mode on the
                    boundary (z = 1 or -1; s = 0 or +-i), an unstable uncontrollable mode
                    (z = 1.5; s = 0.5), or a controllable but unweighted mode on the boundary.

For each Riccati case: scipy's ``solve_continuous_are`` / ``solve_discrete_are`` gives X, the
gain is formed from it (LQR K; Kalman predictor gain), and scipy's solution counts as
stabilizing when numpy's eigenvalues of its closed loop are strictly stable; as a second
reference, scipy's X is refined by Newton steps here (numpy + scipy's Lyapunov solvers) while
its residual decreases. Ours comes from the
Rust example ``numerics_cases`` (lqr / dlqr / kalman / dkalman). Reported: the worst relative
gain difference ||K_ours - K_scipy||_F / ||K_scipy||_F over cases where both give a
stabilizing solution, the worst relative residual of OUR X recomputed here by the textbook
formula (||Res||_F over the sum of the Frobenius norms of the terms), our refusals, and scipy's
non-stabilizing results or failures.

High-precision reference (second Riccati table). Where scipy's residual is far worse than ours
(cheap and scaled1e4 continuous, uncontr), scipy is no yardstick, so for a subset -- the first
8 cases with n <= 10 of each class, domain and design, in index order; not ``nosolution``, which
has no stabilizing solution -- the stabilizing X is computed with mpmath at 60 digits from the
same float64 data (converted exactly). Newton's method starts from scipy's X where that is
stabilizing, else from ours: continuous Newton-Kleinman, solve (A - B K)^T D + D (A - B K) =
-Res(X) with K = R^-1 B^T X; discrete Newton-Hewer, solve the Stein equation D - (A - B K)^T D
(A - B K) = Res(X) with K = (R + B^T X B)^-1 B^T X A; then X <- X + D, until the relative
residual (as above, in mpmath) is below 1e-40. The Lyapunov / Stein equations are solved as
Kronecker linear systems restricted to symmetric D (n(n+1)/2 unknowns) by ``mpmath.lu_solve``.
A case that has not converged in 30 steps (or whose system is singular) is counted as "no conv";
a converged X whose closed loop A - B K is not strictly stable (numpy's eigenvalues of the
rounded matrix, mpmath's when numpy's margin is below 1e-10) as "not stab". The gain is formed
from the converged X in mpmath by the same formulas as above and rounded; reported are the worst
||K_ours - K_hp||_F / ||K_hp||_F and ||K_scipy - K_hp||_F / ||K_hp||_F (each over the cases where
that solver gives a stabilizing solution). The stabilizing solution is unique, so the start must
not matter: ``--hp-both-starts`` also runs the iteration from our X and reports the worst
relative distance of the two mpmath solutions. This table needs mpmath (skipped without it).

Eigenvalues: ``StateSpace::poles`` and numpy's ``eigvals`` of the scaled A_s, both against numpy's
eigenvalues of the unscaled A (max matched |error| / max |lambda|). Placement: ``place`` and
``scipy.signal.place_poles`` on the scaled (A_s, B_s); the achieved poles are computed here by
numpy from the unscaled equivalent A + B F (F = F_s T), error max matched |error| / max |pole|.

Run from the repository root:  python3 bench/numerics_vs_scipy.py [--cases N] [--hp-both-starts]
[--hp-nmax N] [--hp-per-group N]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import warnings

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment
from scipy.signal import place_poles

try:  # the high-precision reference needs mpmath; without it that table is skipped
    from mpmath import mp
except ImportError:  # pragma: no cover
    mp = None

CLASSES = ("random", "scaled1e4", "cheap", "lightdamp", "uncontr", "nosolution")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def orth(rng, n):
    q, r = np.linalg.qr(rng.standard_normal((n, n)))
    return q * np.sign(np.diag(r))


def spd(rng, k, floor=1e-2):
    w = rng.standard_normal((k, k))
    return w @ w.T / k + floor * np.eye(k)


def random_a(rng, n, discrete):
    a = rng.standard_normal((n, n)) / np.sqrt(n)
    return 1.1 * a if discrete else a


def boundary_block(values):
    """Real block-diagonal matrix with the given eigenvalues (complex ones as 2x2 blocks)."""
    blocks = []
    for v in values:
        if abs(np.imag(v)) > 0:
            blocks.append(np.array([[v.real, v.imag], [-v.imag, v.real]]))
        else:
            blocks.append(np.array([[float(np.real(v))]]))
    return sla.block_diag(*blocks)


def special_plant(rng, n, m, discrete, cls, variant):
    """(A, B, Qweight) of the lightdamp / uncontr / nosolution classes, in a random orthogonal
    basis. Returns also the number of special (last) coordinates before rotation."""
    if cls == "lightdamp":
        th = rng.uniform(0.2, 2.5, 2)
        if discrete:
            sp = [(1 - 1e-7) * np.exp(1j * t) for t in th]
        else:
            sp = [complex(-1e-7, t) for t in th]
        a1 = random_a(rng, n - 4, discrete)
        a = sla.block_diag(a1, boundary_block(sp))
        b = rng.standard_normal((n, m))
        qw = spd(rng, n)
    else:
        if cls == "uncontr":
            lam = -0.99999999 if discrete else -1e-8
            weighted, controllable = True, False
        else:
            kind = variant % 3
            if kind == 0:  # unweighted, uncontrollable, on the boundary
                lam = (1.0 if variant % 2 else -1.0) if discrete else (0.0 if variant % 2 else 1j)
                weighted, controllable = False, False
            elif kind == 1:  # unstable uncontrollable
                lam = 1.5 if discrete else 0.5
                weighted, controllable = True, False
            else:  # controllable but unweighted, on the boundary
                lam = (1.0 if variant % 2 else -1.0) if discrete else (0.0 if variant % 2 else 1j)
                weighted, controllable = False, True
        sp = boundary_block([lam])
        k = sp.shape[0]
        a1 = random_a(rng, n - k, discrete)
        a = sla.block_diag(a1, sp)
        b = rng.standard_normal((n, m))
        if not controllable:
            b[n - k:, :] = 0.0
        qw = spd(rng, n)
        if not weighted:
            q1 = spd(rng, n - k)
            qw = sla.block_diag(q1, np.zeros((k, k)))
    u = orth(rng, n)
    return u @ a @ u.T, u @ b, u @ qw @ u.T


def make_case(cls, domain, design, idx, seed0, nmax=30):
    discrete = domain == "d"
    rng = np.random.default_rng([seed0, CLASSES.index(cls), int(discrete), int(design == "kalman"), idx, nmax])
    n = int(rng.integers(6, nmax + 1)) if cls != "random" else int(rng.integers(2, nmax + 1))
    m = int(rng.integers(2, 4))
    if cls in ("lightdamp", "uncontr", "nosolution"):
        a, b, qw = special_plant(rng, n, m, discrete, cls, idx)
        r = spd(rng, m, 0.1)
    else:
        a = random_a(rng, n, discrete)
        b = rng.standard_normal((n, m))
        qw = spd(rng, n)
        r = spd(rng, m, 0.1)
        if cls == "cheap":
            r = (1e-12 if design == "lqr" else 1e-10) * np.eye(m)
    case = {"class": cls, "domain": domain, "design": design}
    if design == "lqr":
        if cls == "scaled1e4":
            t = np.logspace(-4, 4, n)
            a = a * t[:, None] / t[None, :]
            b = b * t[:, None]
            qw = qw / t[:, None] / t[None, :]
        case.update(kind="lqr", a=a, b=b, q=qw, r=r)
    else:
        # Kalman for the plant (A, C) with C = B^T-like data: the dual of the LQR data, so that
        # unobservable = uncontrollable of the dual, undisturbed = unweighted.
        a, c, qn = a.T.copy(), b.T.copy(), qw
        if cls == "scaled1e4":
            t = np.logspace(-4, 4, n)
            a = a * t[:, None] / t[None, :]
            c = c / t[None, :]
            qn = qn * t[:, None] * t[None, :]
        case.update(kind="kalman", a=a, c=c, qn=qn, rn=r)
    case["id"] = f"{cls}-{domain}-{design}-{idx}"
    return case


def scipy_riccati(case):
    """(X, gain K with A_d - B_d K stable, stabilizing?) of the Riccati problem of the case, in the
    LQR form (Kalman as the dual: A_d = A^T, B_d = C^T). None for X on failure."""
    a, b, q, r = dual_data(case)
    discrete = case["domain"] == "d"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x = (sla.solve_discrete_are if discrete else sla.solve_continuous_are)(a, b, q, r)
    except Exception as e:  # noqa: BLE001 - scipy raises LinAlgError / ValueError
        return None, None, False, str(e)
    k = gain(a, b, r, x, discrete)
    if not np.all(np.isfinite(k)):
        return x, k, False, "non-finite"
    ev = np.linalg.eigvals(a - b @ k)
    stab = bool(np.all(np.abs(ev) < 1)) if discrete else bool(np.all(ev.real < 0))
    return x, k, stab, ""


def dual_data(case):
    if case["kind"] == "lqr":
        return case["a"], case["b"], case["q"], case["r"]
    return case["a"].T, case["c"].T, case["qn"], case["rn"]


def gain(a, b, r, x, discrete):
    if discrete:
        return np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    return np.linalg.solve(r, b.T @ x)


def residual(a, b, q, r, x, discrete):
    """Relative residual of the textbook Riccati equation at X (no S term)."""
    if discrete:
        atxa = a.T @ x @ a
        m = a.T @ x @ b
        term = m @ np.linalg.solve(r + b.T @ x @ b, m.T)
        res = atxa - x - term + q
        scale = np.linalg.norm(atxa) + np.linalg.norm(x) + np.linalg.norm(term) + np.linalg.norm(q)
    else:
        xa = x @ a
        term = x @ b @ np.linalg.solve(r, b.T @ x)
        res = xa.T + xa - term + q
        scale = 2 * np.linalg.norm(xa) + np.linalg.norm(term) + np.linalg.norm(q)
    res = (res + res.T) / 2
    return float(np.linalg.norm(res) / scale)


def rounding_floor(a, b, q, r, x, discrete, seed=0):
    """Residual of X after a symmetric relative perturbation of one unit roundoff per entry: what
    storing X in double precision alone costs (cheap control makes it large)."""
    e = np.random.default_rng(seed).choice([-1.0, 1.0], x.shape)
    e = np.triu(e) + np.triu(e, 1).T
    return residual(a, b, q, r, x * (1 + np.finfo(float).eps * e), discrete)


def newton_refined(a, b, q, r, x, discrete, steps=8):
    """scipy's X refined here by Newton steps (Hewer / Kleinman in correction form, numpy and
    scipy's Lyapunov solvers) while the textbook residual decreases: a second reference where
    scipy's own residual shows it is inaccurate."""
    best = residual(a, b, q, r, x, discrete)
    for _ in range(steps):
        k = gain(a, b, r, x, discrete)
        ak = a - b @ k
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if discrete:
                res = a.T @ x @ a - x - a.T @ x @ b @ k + q
                d = sla.solve_discrete_lyapunov(ak.T, (res + res.T) / 2, method="bilinear")
            else:
                res = a.T @ x + x @ a - x @ b @ k + q
                d = sla.solve_continuous_lyapunov(ak.T, -(res + res.T) / 2)
        x1 = x + (d + d.T) / 2
        r1 = residual(a, b, q, r, x1, discrete)
        if not r1 < best:
            break
        x, best = x1, r1
    return x


# --- High-precision reference (mpmath) -------------------------------------------------------

HP_DPS = 60  # working precision of the reference, decimal digits
HP_TOL = 1e-40  # relative residual at which the Newton iteration counts as converged
HP_STEPS = 30  # Newton steps before a case counts as not converged
HP_NMAX = 10  # largest state dimension in the subset (Kronecker systems of n(n+1)/2 unknowns)
HP_PER_GROUP = 8  # first cases (in index order) with n <= HP_NMAX per class, domain and design


def mp_mat(a):
    """Exact conversion of a float64 array to an mpmath matrix (every double is an mpf)."""
    return mp.matrix(np.asarray(a, dtype=float).tolist())


def mp_to_np(a):
    return np.array(a.tolist(), dtype=float)


def mp_sym(x):
    return (x + x.T) * mp.mpf(0.5)


def mp_gain(a, b, r, x, discrete):
    """The gain of ``gain`` in mpmath: discrete (R + B^T X B)^-1 B^T X A, continuous R^-1 B^T X
    (the m x m inverse, m <= 3, at the working precision)."""
    if discrete:
        return mp.inverse(r + b.T * x * b) * (b.T * x * a)
    return mp.inverse(r) * (b.T * x)


def mp_residual(a, b, q, r, x, discrete):
    """(Res(X), relative residual) of the textbook Riccati equation, as ``residual`` but in mpmath.
    Continuous Res = A^T X + X A - X B R^-1 B^T X + Q; discrete Res = A^T X A - X
    - A^T X B (R + B^T X B)^-1 B^T X A + Q."""
    f = lambda m: mp.mnorm(m, "f")  # noqa: E731
    if discrete:
        atxa = a.T * x * a
        term = a.T * x * b * mp_gain(a, b, r, x, True)
        res = atxa - x - term + q
        scale = f(atxa) + f(x) + f(term) + f(q)
    else:
        xa = x * a
        term = x * b * mp_gain(a, b, r, x, False)
        res = xa.T + xa - term + q
        scale = 2 * f(xa) + f(term) + f(q)
    res = mp_sym(res)
    return res, f(res) / scale


def sym_index(n):
    """Position of the unknown Delta_ij = Delta_ji (i <= j) in the vectorized upper triangle."""
    pos, k = {}, 0
    for i in range(n):
        for j in range(i, n):
            pos[i, j] = pos[j, i] = k
            k += 1
    return pos


def mp_lyap_sym(ak, rhs, discrete):
    """Symmetric Delta with  ak^T Delta + Delta ak = rhs  (continuous) or  Delta - ak^T Delta ak = rhs
    (discrete), as the Kronecker linear system restricted to symmetric matrices (the upper
    triangle of the equation in the upper-triangle unknowns, n(n+1)/2 of them), solved by
    mpmath.lu_solve."""
    n = ak.rows
    pos = sym_index(n)
    nu = n * (n + 1) // 2
    m = mp.zeros(nu, nu)
    v = mp.zeros(nu, 1)
    for i in range(n):
        for j in range(i, n):
            e = pos[i, j]
            v[e] = rhs[i, j]
            if discrete:
                m[e, e] += 1
                for p in range(n):
                    api = ak[p, i]
                    if api == 0:
                        continue
                    for s in range(n):
                        m[e, pos[p, s]] -= api * ak[s, j]
            else:
                for p in range(n):
                    m[e, pos[p, j]] += ak[p, i]
                    m[e, pos[i, p]] += ak[p, j]
    u = mp.lu_solve(m, v)
    d = mp.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            d[i, j] = d[j, i] = u[pos[i, j]]
    return d


def hp_riccati(a, b, q, r, x0, discrete):
    """Stabilizing Riccati solution in mpmath (HP_DPS digits) by Newton's method from the float64
    X0: continuous Newton-Kleinman, (A - B K)^T Delta + Delta (A - B K) = -Res(X); discrete
    Newton-Hewer, Delta - (A - B K)^T Delta (A - B K) = Res(X); X <- X + Delta, K = ``mp_gain``(X),
    until the relative residual is below HP_TOL. Returns (status, X, K, steps): status "ok"; "no
    conv" after HP_STEPS steps or on a singular Lyapunov/Stein system; "not stab" if the converged
    X does not stabilize (closed-loop eigenvalues of the rounded A - B K by numpy, by mpmath when
    numpy's margin is within 1e-10 of the boundary)."""
    if x0 is None or not np.all(np.isfinite(x0)):
        return "no conv", None, None, 0
    with mp.workdps(HP_DPS):
        a, b, q, r = mp_mat(a), mp_mat(b), mp_mat(q), mp_mat(r)
        x = mp_sym(mp_mat(x0))
        steps = 0
        try:
            while True:
                res, relres = mp_residual(a, b, q, r, x, discrete)
                if relres < HP_TOL:
                    break
                if steps == HP_STEPS or not mp.isfinite(relres):
                    return "no conv", None, None, steps
                ak = a - b * mp_gain(a, b, r, x, discrete)
                x = mp_sym(x + mp_lyap_sym(ak, res if discrete else -res, discrete))
                steps += 1
        except (ZeroDivisionError, ValueError, OverflowError):  # singular system in lu_solve / inverse
            return "no conv", None, None, steps
        k = mp_gain(a, b, r, x, discrete)
        ak = a - b * k
        ev = np.linalg.eigvals(mp_to_np(ak))
        margin = (1 - np.abs(ev)) if discrete else -ev.real
        if margin.min() < 1e-10 * max(1.0, float(np.abs(ev).max())):
            ev = np.array([complex(z) for z in mp.eig(ak, left=False, right=False)])
            margin = (1 - np.abs(ev)) if discrete else -ev.real
        if not margin.min() > 0:
            return "not stab", x, k, steps
        return "ok", x, k, steps


def hp_table(ric, ours, both_starts, nmax=HP_NMAX, per_group=HP_PER_GROUP):
    """Second Riccati table: ours and scipy's gains against the mpmath reference on the subset."""
    print()
    if mp is None:
        print("High-precision reference skipped: mpmath is not installed (pip install mpmath)")
        return
    print(f"High-precision reference (mpmath, {HP_DPS} digits, Newton to relative residual < {HP_TOL:.0e}) on the first")
    print(f"<= {per_group} cases with n <= {nmax} of each class, domain and design (nosolution: none exists)")
    head = f"{'class':<11}{'dom':>4}{'design':>8}{'subset':>7}{'hp ok':>6}{'no conv':>8}{'not stab':>9}" \
           f"{'ours-hp':>9}{'scipy-hp':>9}{'ours-sp':>9}{'sp bad':>7}{'steps':>6}{'starts':>9}"
    print(head)
    print("-" * len(head))
    for cls in CLASSES:
        if cls == "nosolution":
            continue
        for dom in ("c", "d"):
            for des in ("lqr", "kalman"):
                sel = [c for c in ric if c["class"] == cls and c["domain"] == dom and c["design"] == des
                       and c["a"].shape[0] <= nmax][:per_group]
                ok = noconv = notstab = sp_bad = steps_max = 0
                eo = es = eos = dstart = None
                for c in sel:
                    discrete = dom == "d"
                    a, b, q, r = dual_data(c)
                    xs, ks, stab, _ = scipy_riccati(c)
                    o = ours[c["id"]]
                    xo = np.array(o["x"]) if o["ok"] else None
                    ko = (-np.array(o["f"]) if c["kind"] == "lqr" else -np.array(o["l"]).T) if o["ok"] else None
                    if not stab:
                        sp_bad += 1
                    x0 = xs if stab else xo
                    if x0 is None:  # neither is stabilizing: no start for Newton-Kleinman / Hewer
                        noconv += 1
                        continue
                    try:
                        status, xh, kh, steps = hp_riccati(a, b, q, r, x0, discrete)
                    except Exception as e:  # noqa: BLE001 - counted, never fatal for the other tables
                        print(f"  {c['id']}: high-precision Newton failed: {e}")
                        status, xh, kh, steps = "no conv", None, None, 0
                    steps_max = max(steps_max, steps)
                    if status == "no conv":
                        noconv += 1
                        continue
                    if status == "not stab":
                        notstab += 1
                        continue
                    ok += 1
                    khn = mp_to_np(kh)
                    if ko is not None:
                        eo = max(eo or 0.0, rel(ko, khn))
                    if stab:
                        es = max(es or 0.0, rel(ks, khn))
                    if ko is not None and stab:
                        eos = max(eos or 0.0, rel(ko, ks))
                    if both_starts and stab and xo is not None:
                        st2, xh2, _, _ = hp_riccati(a, b, q, r, xo, discrete)
                        with mp.workdps(HP_DPS):
                            d = float(mp.mnorm(xh2 - xh, "f") / mp.mnorm(xh, "f")) if st2 == "ok" else float("inf")
                        dstart = max(dstart or 0.0, d)
                print(f"{cls:<11}{dom:>4}{des:>8}{len(sel):>7}{ok:>6}{noconv:>8}{notstab:>9}"
                      f"{fmt(eo):>9}{fmt(es):>9}{fmt(eos):>9}{sp_bad:>7}{steps_max:>6}{fmt(dstart):>9}")


def rel(x, y):
    return float(np.linalg.norm(x - y) / max(np.linalg.norm(y), 1e-300))


def matched_error(got, want):
    got, want = np.asarray(got), np.asarray(want)
    cost = np.abs(got[:, None] - want[None, :])
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].max()) / max(float(np.abs(want).max()), 1e-300)


def random_poles(rng, n, discrete):
    pairs = n // 4
    nreal = n - 2 * pairs
    if discrete:
        rad = rng.uniform(0.2, 0.9, pairs)
        ang = rng.uniform(0.1, np.pi - 0.1, pairs)
        cpx = rad * np.exp(1j * ang)
        real = rng.uniform(0.2, 0.9, nreal) * rng.choice([-1.0, 1.0], nreal)
    else:
        cpx = -rng.uniform(0.2, 2.0, pairs) + 1j * rng.uniform(0.1, 2.0, pairs)
        real = -rng.uniform(0.2, 2.0, nreal)
    return np.concatenate([real, cpx, cpx.conj()])


def scaled_plants(ncases, seed0):
    """(domain, id, A, B, T) of the scaled class (the LQR plants before weighting)."""
    out = []
    for domain in ("c", "d"):
        for idx in range(ncases):
            rng = np.random.default_rng([seed0, 99, int(domain == "d"), idx])
            n = int(rng.integers(6, 31))
            m = int(rng.integers(1, 4))
            a = random_a(rng, n, domain == "d")
            b = rng.standard_normal((n, m))
            t = np.logspace(-4, 4, n)
            out.append((domain, f"scaled1e4-{domain}-{idx}", a, b, t, random_poles(rng, n, domain == "d")))
    return out


def to_json(v):
    if isinstance(v, np.ndarray):
        if np.iscomplexobj(v):
            return [[float(z.real), float(z.imag)] for z in v]
        return v.tolist()
    return v


def run_ours(cases):
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump({"cases": [{k: to_json(v) for k, v in c.items()} for c in cases]}, f)
        path = f.name
    try:
        cmd = ["cargo", "run", "-q", "-p", "washout-core", "--example", "numerics_cases", "--", path]
        out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    finally:
        os.unlink(path)
    return {r["id"]: r for r in json.loads(out)["results"]}


def fmt(v):
    return "-" if v is None else f"{v:.1e}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=50, help="cases per class, domain and design")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--show-refusals", action="store_true", help="print our refusal messages")
    ap.add_argument("--hp-both-starts", action="store_true",
                    help="also run the high-precision Newton from our X and report the distance of the two")
    ap.add_argument("--hp-nmax", type=int, default=HP_NMAX,
                    help="largest n in the high-precision subset (cost grows like n^6)")
    ap.add_argument("--hp-per-group", type=int, default=HP_PER_GROUP,
                    help="high-precision cases per class, domain and design")
    args = ap.parse_args()

    ric = [make_case(cls, dom, des, i, args.seed)
           for cls in CLASSES for dom in ("c", "d") for des in ("lqr", "kalman") for i in range(args.cases)]
    plants = scaled_plants(args.cases, args.seed)
    extra = []
    for domain, pid, a, b, t, poles in plants:
        a_s = a * t[:, None] / t[None, :]
        b_s = b * t[:, None]
        extra.append({"id": "eig-" + pid, "kind": "eig", "domain": domain, "a": a_s})
        extra.append({"id": "place-" + pid, "kind": "place", "domain": domain, "a": a_s, "b": b_s, "poles": poles})
        extra.append({"id": "placeu-" + pid, "kind": "place", "domain": domain, "a": a, "b": b, "poles": poles})
    ours = run_ours(ric + extra)

    print("Riccati designs (gain error vs scipy where both are stabilizing; residual of our X recomputed in numpy)")
    head = f"{'class':<11}{'dom':>4}{'design':>8}{'cases':>6}{'gain err':>10}{'residual':>10}" \
           f"{'res/floor':>10}{'vs sp+N':>10}{'sp resid':>10}{'ours ref':>9}{'sp bad':>7}{'both ok':>8}{'ref&sp ok':>10}"
    print(head)
    print("-" * len(head))
    refusal_msgs = []
    for cls in CLASSES:
        for dom in ("c", "d"):
            for des in ("lqr", "kalman"):
                sel = [c for c in ric if c["class"] == cls and c["domain"] == dom and c["design"] == des]
                gerr = gwell = res = sres = None
                excess = 0.0
                refused = sp_bad = both = wrong_ref = 0
                for c in sel:
                    o = ours[c["id"]]
                    xs, ks, stab, _ = scipy_riccati(c)
                    a, b, q, r = dual_data(c)
                    if not stab:
                        sp_bad += 1
                    else:
                        sr = residual(a, b, q, r, xs, dom == "d")
                        sres = sr if sres is None else max(sres, sr)
                    if not o["ok"]:
                        refused += 1
                        refusal_msgs.append((c["id"], o["error"]))
                        if stab:
                            wrong_ref += 1
                        continue
                    x = np.array(o["x"])
                    # Our gain in the dual/LQR form: LQR K = -F; Kalman K_d = -L^T.
                    k = -np.array(o["f"]) if c["kind"] == "lqr" else -np.array(o["l"]).T
                    rr = residual(a, b, q, r, x, dom == "d")
                    res = rr if res is None else max(res, rr)
                    if rr > 1e-12:
                        excess = max(excess, rr / rounding_floor(a, b, q, r, x, dom == "d"))
                    if stab:
                        both += 1
                        e = rel(k, ks)
                        gerr = e if gerr is None else max(gerr, e)
                        xn = newton_refined(a, b, q, r, xs, dom == "d")
                        en = rel(k, gain(a, b, r, xn, dom == "d"))
                        gwell = en if gwell is None else max(gwell, en)
                print(f"{cls:<11}{dom:>4}{des:>8}{len(sel):>6}{fmt(gerr):>10}{fmt(res):>10}{fmt(excess if res and res > 1e-12 else None):>10}{fmt(gwell):>10}{fmt(sres):>10}"
                      f"{refused:>9}{sp_bad:>7}{both:>8}{wrong_ref:>10}")
    hp_table(ric, ours, args.hp_both_starts, args.hp_nmax, args.hp_per_group)
    print()
    print("Eigenvalues of the scaled A_s = T A T^-1 (T = diag(logspace(-4,4))), error vs numpy eig of the unscaled A")
    print(f"{'dom':<5}{'cases':>6}{'ours worst':>12}{'numpy(A_s) worst':>18}{'ours refused':>14}")
    for dom in ("c", "d"):
        sel = [p for p in plants if p[0] == dom]
        ew = nw = 0.0
        bad = 0
        for _, pid, a, b, t, _ in sel:
            ref = np.linalg.eigvals(a)
            o = ours["eig-" + pid]
            a_s = a * t[:, None] / t[None, :]
            nw = max(nw, matched_error(np.linalg.eigvals(a_s), ref))
            if not o["ok"]:
                bad += 1
                continue
            got = np.array([complex(*z) for z in o["eig"]])
            ew = max(ew, matched_error(got, ref))
        print(f"{dom:<5}{len(sel):>6}{ew:>12.1e}{nw:>18.1e}{bad:>14}")
    print()
    print("Pole placement on the scaled (A_s, B_s) and on the unscaled (A, B); achieved poles = numpy eig")
    print("of the unscaled A + B (F_s T), resp. A + B F. Random pole sets on random plants with n up to 30")
    print("and 1-3 inputs are often ill-conditioned (cond of the eigenvectors up to ~1e12), so the")
    print("unscaled placement is the yardstick: 'well-cond.' are the cases it places to 1e-9.")
    print(f"{'dom':<5}{'cases':>6}{'ours A_s':>10}{'ours A':>10}{'scipy A_s':>11}{'scipy A':>10}"
          f"{'well-cond.':>11}{'ours A_s there':>16}{'ref A_s/A':>11}")
    for dom in ("c", "d"):
        sel = [p for p in plants if p[0] == dom]
        ow = uw = sw = suw = well_w = 0.0
        obad = ubad = well = 0
        for _, pid, a, b, t, poles in sel:
            a_s = a * t[:, None] / t[None, :]
            b_s = b * t[:, None]
            o, u = ours["place-" + pid], ours["placeu-" + pid]
            es = eu = None
            if o["ok"]:
                es = matched_error(np.linalg.eigvals(a + b @ (np.array(o["f"]) * t[None, :])), poles)
                ow = max(ow, es)
            else:
                obad += 1
            if u["ok"]:
                eu = matched_error(np.linalg.eigvals(a + b @ np.array(u["f"])), poles)
                uw = max(uw, eu)
            else:
                ubad += 1
            if eu is not None and eu <= 1e-9:
                well += 1
                well_w = max(well_w, es if es is not None else float("inf"))
            for aa, bb, tt, which in ((a_s, b_s, t, "s"), (a, b, np.ones_like(t), "u")):
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        ks = place_poles(aa, bb, poles).gain_matrix
                    e = matched_error(np.linalg.eigvals(a - b @ (ks * tt[None, :])), poles)
                    if which == "s":
                        sw = max(sw, e)
                    else:
                        suw = max(suw, e)
                except Exception:  # noqa: BLE001
                    pass
        print(f"{dom:<5}{len(sel):>6}{ow:>10.1e}{uw:>10.1e}{sw:>11.1e}{suw:>10.1e}{well:>11}{well_w:>16.1e}"
              f"{str(obad) + '/' + str(ubad):>11}")
    print()
    print("columns: gain err = worst ||K-K_scipy||/||K_scipy|| where both stabilizing; residual = worst of our X;")
    print("res/floor = over our residuals > 1e-12, the worst ratio to the residual of X perturbed by one")
    print("roundoff per entry (the floor of X stored in double precision);")
    print("vs sp+N = worst gain error against scipy's X refined by Newton steps in numpy/scipy;")
    print("sp resid = worst of scipy's X where stabilizing; ours ref = our refusals; sp bad = scipy non-stabilizing")
    print("or failed; both ok = cases compared; ref&sp ok = our refusals where scipy found a stabilizing X.")
    print(f"high-precision table: subset = first <= {args.hp_per_group} cases with n <= {args.hp_nmax}; X_hp = stabilizing solution in")
    print(f"mpmath ({HP_DPS} digits) by Newton-Kleinman (continuous) / Newton-Hewer (discrete) from scipy's X")
    print("(ours where scipy's is not stabilizing), Lyapunov/Stein steps as symmetric Kronecker systems")
    print(f"(mpmath.lu_solve), stopped at relative residual < {HP_TOL:.0e}; hp ok = converged and stabilizing;")
    print(f"no conv = not converged in {HP_STEPS} steps, singular step, or no stabilizing start; not stab = converged")
    print("to a non-stabilizing X; ours-hp / scipy-hp = worst ||K-K_hp||/||K_hp|| where that solver is")
    print("stabilizing; ours-sp = worst ||K_ours-K_scipy||/||K_scipy|| on the same subset; sp bad = scipy")
    print("non-stabilizing in the subset; steps = most Newton steps; starts = worst ||X_hp(ours)-X_hp(scipy)||/")
    print("||X_hp|| with --hp-both-starts (the iteration also run from our X), else '-'.")
    if args.show_refusals:
        for cid, msg in refusal_msgs:
            print(f"{cid}: {msg}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
