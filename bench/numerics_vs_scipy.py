#!/usr/bin/env python3
"""Accuracy classes of washout-core's Riccati designs, eigenvalues and pole placement against
scipy/numpy, on the same seeded cases. Prints one table.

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

Eigenvalues: ``StateSpace::poles`` and numpy's ``eigvals`` of the scaled A_s, both against numpy's
eigenvalues of the unscaled A (max matched |error| / max |lambda|). Placement: ``place`` and
``scipy.signal.place_poles`` on the scaled (A_s, B_s); the achieved poles are computed here by
numpy from the unscaled equivalent A + B F (F = F_s T), error max matched |error| / max |pole|.

Run from the repository root:  python3 bench/numerics_vs_scipy.py [--cases N]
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
    if args.show_refusals:
        for cid, msg in refusal_msgs:
            print(f"{cid}: {msg}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
