#!/usr/bin/env python3
"""The washout pendulum from Python: the README's worked example, then Section IV.B in simulation.

Run from the repository root (needs the `washout` Python package, numpy; scipy is not needed;
matplotlib for the figure):

    python examples/python/pendulum.py [--out DIR] [--force] [--seed S] [--alpha RAD]

Part 1 repeats the README's "Worked example: washout design" and its H2 part
(`washout design examples/pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75`,
`washout identify examples/closed_loop.csv --input u --output y --order 4` and
`washout design m.json --method h2`) through the Python binding, prints the numbers in the
command line's format and checks the closed loop independently with numpy.

Part 2 runs the iterative tuning of the paper's Section IV.B on the simulated experiment of
Section V, with the settings of `washout experiment` (crates/sim/src/experiment.rs,
docs/experiment.md): identify the manual control system from 20 s of manual control with a
0.05 N white excitation, design the initial washout controller (modal LQG), run it with the
excitation for 60 s, re-identify in closed loop (SSARX), redesign H2-optimally, and score
manual control, the initial and the tuned controller for 60 s each without excitation, with
the same operator noise stream. A Fig. 5-style figure goes to --out (default: a new temporary
directory).

Paper: T. Takimoto and S. Yamamoto, "Washout Control for Manual Operations", IEEE TCST 2008.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import washout

REPO = Path(__file__).resolve().parents[2]
H = 0.02  # sampling time of the experiment (s), Section V

# The experiment's settings (crates/sim/src/experiment.rs, ExperimentConfig::default and the
# constants beside it).
EXCITATION_STD = 0.05  # N, white, added to u in the identification runs only
IDENT_DURATION = 20.0  # s, the initial (manual-control) identification record
DURATION = 60.0  # s, every scored phase and the closed-loop identification run
ORDER, PAST, FUTURE = 4, 40, 20  # SSARX order and horizons (Section IV.A)
CLOSED_LOOP_SKIP = 100  # samples dropped at the start of the closed-loop record (the fade-in)
KEEP = 0.03  # modes closer than this to z = 1 are left alone by the modal design
OBSERVER_R = 0.1  # measurement weight of the modal observer (experiment.rs OBSERVER_R)
EFFORT_WEIGHT = washout.EFFORT_WEIGHT  # rho of J = var theta + rho var u (0.1 rad^2/N^2)
BACK_OFF = [3.0**-k for k in range(9)]  # the state weight is cut 3x until the checks pass
SKIP = 10.0  # s, the metrics skip the first 10 s (crates/sim/src/metrics.rs)
LAST = 30.0  # s, |mean u| is taken over the last 30 s

# Section IV.B acceptance policy before a controller is applied (Policy::apply,
# docs/experiment.md "The checks before a controller is applied").
MIN_MODULUS_MARGIN = 0.3
MAX_CONTROLLER_POLE = 0.995
MAX_PEAK_GAIN = 50.0
MAX_BLOCKING_REL = 1e-9
MAX_POLE_MISMATCH = 1e-6

# The supervisor of the sampled loop (crates/sim/src/sampled.rs, Supervisor::default): it sees
# only the measured theta and x, never alpha.
SUP_THETA, SUP_X, SUP_TAU, SUP_LOOKAHEAD, CUT_THETA, CUT_X = 0.25, 0.8, 10.0, 0.25, 0.45, 0.92

# Cart plus pendulum mass (kg) and g, docs/plant.md: the holding force is (M + m) g sin(alpha).
TOTAL_MASS, G = 0.235 + 0.056, 9.81


# ----------------------------------------------------------------------------------------
# Formatting in the command line's style (crates/cli/src/report.rs)
# ----------------------------------------------------------------------------------------


def rust_e(x: float, digits: int) -> str:
    """Rust's `{:.Ne}`: 1.5339e-1, 0.000e0 (no '+', no zero padding in the exponent)."""
    if x == 0.0:
        return f"{0.0:.{digits}f}e0"
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def pole_str(p: complex) -> str:
    p = complex(p)
    if p.imag == 0.0:
        return f"{p.real:.6f}"
    return f"{p.real:.6f}{p.imag:+.6f}i"


def pole_line(poles) -> str:
    return ", ".join(f"{pole_str(p)} |{abs(p):.4f}|" for p in sorted(poles, key=lambda z: (abs(z), z.imag)))


# ----------------------------------------------------------------------------------------
# Independent numpy checks
# ----------------------------------------------------------------------------------------


def closed_loop(plant, k):
    """The loop of plant (A, B, C, D) and controller u = K y (positive feedback, the paper's
    sign convention), state [x; x_k]: returns A_cl."""
    a, b, c, d = plant.a, plant.b, plant.c, plant.d
    ak, bk, ck, dk = k.a, k.b, k.c, k.d
    # y = C x + D u, u = Ck xk + Dk y  =>  u = (I - Dk D)^-1 (Dk C x + Ck xk)
    m = np.linalg.inv(np.eye(dk.shape[0]) - dk @ d)
    u_x, u_xk = m @ dk @ c, m @ ck
    y_x, y_xk = c + d @ u_x, d @ u_xk
    return np.block([[a + b @ u_x, b @ u_xk], [bk @ y_x, ak + bk @ y_xk]])


def dc_gain(sys) -> np.ndarray:
    """G(1) = C (I - A)^-1 B + D of a discrete-time system."""
    n = sys.a.shape[0]
    return sys.c @ np.linalg.solve(np.eye(n) - sys.a, sys.b) + sys.d


def remark1(plant, f, l):
    """Remark 1's closed form of the discrete-time washout controller from F and L."""
    a, b, c, d = plant.a, plant.b, plant.c, plant.d
    i = np.eye(a.shape[0])
    r = i - a + l @ d @ f
    p, q = i - a - b @ f, i - a - l @ c
    ri = np.linalg.inv(r)
    return i - p @ ri @ q, -p @ ri @ l, f @ ri @ q, f @ ri @ l


def dlyap(a, q):
    """P = A P A^T + Q by the Kronecker form (small systems only)."""
    n = a.shape[0]
    p = np.linalg.solve(np.eye(n * n) - np.kron(a, a), q.reshape(-1))
    return p.reshape(n, n)


def loop_variances(model, k):
    """var y and var u of the loop of the innovation model x+ = A x + B u + K e,
    y = C x + D u + e (E[e e^T] = noise_cov) with u = K(z) y, from a Lyapunov equation."""
    a, b, c, d, kk, s = model.a, model.b, model.c, model.d, model.k, model.noise_cov
    ak, bk, ck, dk = k.a, k.b, k.c, k.d
    e = np.linalg.inv(np.eye(d.shape[0]) - d @ dk)  # y = E (C x + D Ck xk + e)
    cy = np.hstack([e @ c, e @ d @ ck])
    dy = e
    cu = dk @ cy + np.hstack([np.zeros((ck.shape[0], a.shape[0])), ck])
    du = dk @ dy
    acl = np.block([[a, np.zeros((a.shape[0], ak.shape[0]))], [np.zeros((ak.shape[0], a.shape[0])), ak]])
    acl = acl + np.vstack([b, np.zeros((ak.shape[0], b.shape[1]))]) @ cu
    acl = acl + np.vstack([np.zeros((a.shape[0], bk.shape[1])), bk]) @ cy
    bcl = np.vstack([kk, np.zeros((ak.shape[0], kk.shape[1]))])
    bcl = bcl + np.vstack([b, np.zeros((ak.shape[0], b.shape[1]))]) @ du
    bcl = bcl + np.vstack([np.zeros((a.shape[0], bk.shape[1])), bk]) @ dy
    p = dlyap(acl, bcl @ s @ bcl.T)
    var_y = np.trace(cy @ p @ cy.T + dy @ s @ dy.T)
    var_u = np.trace(cu @ p @ cu.T + du @ s @ du.T)
    return float(var_y), float(var_u)


# ----------------------------------------------------------------------------------------
# Part 1: the README's worked example
# ----------------------------------------------------------------------------------------


# The README's printed numbers (its worked example and its H2 example), to 4-6 digits.
README_NUMBERS = {
    "plant poles": [0.9206, 1.0862],
    "controller poles": [0.283532, 1.152913],
    "H2 J": 1.5339e-1,
    "H2 var y": 1.0248e-1,
    "H2 var u": 5.0904e-1,
    "modal J": 2.4188e-1,
    "modal var y": 2.2312e-1,
    "modal var u": 1.8753e-1,
}


def differs_from_readme(name, value) -> bool:
    """Whether `value` differs from the README's number in its last printed digit."""
    want = np.atleast_1d(README_NUMBERS[name]).astype(float)
    got = np.sort(np.real(np.atleast_1d(value)).astype(float))
    return got.shape != want.shape or bool(np.any(np.abs(got - want) > 6e-5 * np.abs(want)))


def part1() -> None:
    print("=" * 88)
    print("Part 1. The README's worked example from Python")
    print("=" * 88)
    plant = washout.load(REPO / "examples" / "pendulum.json")
    print("$ washout design examples/pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75")
    print(f"plant poles: {pole_line(plant.poles())}   (README: 1.0862 and 0.9206)")

    # Theorem 2 / Remark 1 with F placing eig(A + BF) = {0.9, 0.85} and L placing
    # eig(A + LC) = {0.8, 0.75}; the closed loop has exactly these four poles.
    k = washout.design(plant, [0.9, 0.85], [0.8, 0.75])
    d = k.diagnostics
    print(f"closed-loop poles: {pole_line(d.closed_loop_poles)}")
    print(
        f"blocking-zero residual |K(1)| = {rust_e(d.blocking_residual, 3)} "
        f"(relative {rust_e(d.blocking_residual_rel, 3)})"
    )
    print(f"controller poles: {pole_line(d.controller_poles)}")
    print("README:            0.283532 |0.2835|, 1.152913 |1.1529|")
    print(f"washout.is_washout(K): {washout.is_washout(k)} (Definition 3: K(1) = 0)")

    # Independent checks in numpy: the loop (16) of plant and controller, eig(A + BF),
    # eig(A + LC), K(1), and Remark 1's closed form from F and L.
    a, b, c = plant.a, plant.b, plant.c
    cl = np.sort_complex(np.linalg.eigvals(closed_loop(plant, k)))
    want = np.sort_complex(np.array([0.75, 0.8, 0.85, 0.9], dtype=complex))
    placed = np.sort_complex(np.concatenate([np.linalg.eigvals(a + b @ k.f), np.linalg.eigvals(a + k.l @ c)]))
    ah, bh, ch, dh = remark1(plant, k.f, k.l)
    k1 = ch @ np.linalg.solve(np.eye(ah.shape[0]) - ah, bh) + dh
    remark_vs_binding = max(np.abs(x - y).max() for x, y in zip((ah, bh, ch, dh), (k.a, k.b, k.c, k.d)))
    print("numpy check:")
    print(f"  eig of the loop [x; x_k] (numpy): {', '.join(f'{z.real:.6f}' for z in cl)}")
    print(f"  max |eig(loop) - requested| = {np.abs(cl - want).max():.2e}, "
          f"max |eig(A+BF) U eig(A+LC) - requested| = {np.abs(placed - want).max():.2e}")
    print(f"  |K(1)| from Remark 1's formulas = {abs(k1).max():.2e}; "
          f"Remark 1 (numpy) vs the binding's (A^, B^, C^, D^): max difference {remark_vs_binding:.2e}")
    print(f"  controller poles (numpy): {', '.join(f'{z.real:.6f}' for z in np.sort(np.linalg.eigvals(k.a).real))}")

    # The H2 part: identify the closed-loop example record (SSARX + PEM, order 4, as
    # `washout identify examples/closed_loop.csv --input u --output y --order 4`) and choose F, L
    # minimizing J = var y + rho var u on the innovation model (docs/optimal-design.md).
    data = np.genfromtxt(REPO / "examples" / "closed_loop.csv", delimiter=",", names=True)
    dt = float(np.median(np.diff(data["t"])))
    print()
    print("$ washout identify examples/closed_loop.csv --input u --output y --order 4 -o m.json")
    m = washout.identify(data["u"], data["y"], order=4, dt=dt)
    rep = m.report
    print(f"SSARX order {rep.order}, past {rep.past}, future {rep.future}, {rep.samples} samples, "
          f"focus {rep.focus}; refinement: {rep.refinement}")
    print(f"model poles: {pole_line(m.poles())}")
    print("$ washout design m.json --method h2 -o k.json")
    kh = washout.design(m, method="h2")
    h2 = kh.h2
    print(
        f"H2 design ({h2.blocking}), rho = {h2.effort_weight}: J = var y + rho var u = {rust_e(h2.cost, 4)} "
        f"(var y {rust_e(h2.output_variance, 4)}, var u {rust_e(h2.effort_variance, 4)}) from the {h2.start} start"
    )
    for s in h2.starts:
        if s.start_cost is not None and s.cost is not None:
            print(f"  start {s.name}: J {rust_e(s.start_cost, 4)} -> {rust_e(s.cost, 4)} in {s.iterations} iterations")
        elif s.refused:
            print(f"  start {s.name}: not used: {s.refused}")
    # The modal design with the command's modal options (the H2 descent's modal start).
    print(
        f"modal washout design, K(1) = 0 (the command's modal options): J = {rust_e(h2.modal_cost, 4)} "
        f"(var y {rust_e(h2.modal_output_variance, 4)}, var u {rust_e(h2.modal_effort_variance, 4)})"
    )
    km = washout.design(m, method="modal")
    mvy, mvu = loop_variances(m, km)
    print("README: J = 1.5339e-1 (var y 1.0248e-1, var u 5.0904e-1) from the modal start;"
          " modal J = 2.4188e-1 (var y 2.2312e-1, var u 1.8753e-1)")
    hvy, hvu = loop_variances(m, kh)
    print(
        f"numpy check: H2 controller var y {rust_e(hvy, 4)}, var u {rust_e(hvu, 4)}, "
        f"J {rust_e(hvy + EFFORT_WEIGHT * hvu, 4)}; modal J {rust_e(mvy + EFFORT_WEIGHT * mvu, 4)}; "
        f"|K(1)| of the H2 controller {np.abs(dc_gain(kh)).max():.1e}"
    )
    ctrl_poles = np.linalg.eigvals(kh.a)
    print(f"  H2 controller's largest pole modulus {np.abs(ctrl_poles).max():.4f} (the policy's limit 0.995)")
    # The README's numbers, checked: a newcomer gets what it prints.
    ours = {
        "plant poles": plant.poles(),
        "controller poles": d.controller_poles,
        "H2 J": h2.cost,
        "H2 var y": h2.output_variance,
        "H2 var u": h2.effort_variance,
        "modal J": h2.modal_cost,
        "modal var y": h2.modal_output_variance,
        "modal var u": h2.modal_effort_variance,
    }
    off = [name for name, value in ours.items() if differs_from_readme(name, value)]
    if off:
        sys.exit(f"error: these numbers differ from the README's: {', '.join(off)}")
    print("README's numbers: all reproduced")


# ----------------------------------------------------------------------------------------
# Part 2: Section IV.B on the simulated pendulum (Section V)
# ----------------------------------------------------------------------------------------


def simulate(alpha, op_seed, controller, duration, excitation, exc_seed):
    """One run of the sampled loop of Section V (crates/sim/src/sampled.rs `run`): per sample
    the encoder reads theta, the support u = K(z) theta (with the excitation, if any) is
    computed, the simulated operator acts and F = v + u drives the cart. The supervisor fades
    the support out when theta leaves its running mean by 0.25 rad or the cart heads beyond
    0.8 m, and cuts it at 0.45 rad / 0.92 m."""
    sys_ = washout.ManualControlSystem(alpha=alpha, seed=op_seed, dt=H)
    rng = np.random.default_rng(exc_seed)
    rt = None
    if controller is not None:
        rt = washout.Runtime(controller, fade_s=1.0)  # bumpless 1 s raised-cosine fade-in
        rt.set_support(True)
    n = int(round(duration / H))
    out = {k: np.full(n, np.nan) for k in ("theta", "x", "v", "u", "gain")}
    theta_mean, x_prev = None, sys_.state[0]
    interventions, fell, first_intervention = 0, None, None
    for k in range(n):
        theta, x = sys_.theta, sys_.state[0]
        if theta_mean is None:
            theta_mean = theta
        dev = theta - theta_mean
        theta_mean += (H / SUP_TAU) * dev
        x_ahead = x + SUP_LOOKAHEAD * (x - x_prev) / H
        x_prev = x
        u, gain = 0.0, 0.0
        if rt is not None:
            if rt.status.support and not (abs(dev) <= SUP_THETA and abs(x_ahead) <= SUP_X):
                rt.set_support(False)
                interventions += 1
                first_intervention = first_intervention if first_intervention is not None else k * H
            if rt.status.gain > 0.0 and not (abs(dev) <= CUT_THETA and abs(x) <= CUT_X):
                rt.set_support(False)
                rt.reset()
            u = float(rt.step(theta)[0])
            gain = rt.status.gain
        if excitation > 0.0:
            u += excitation * rng.standard_normal()
        out["theta"][k], out["x"][k], out["u"][k], out["gain"][k] = theta, x, u, gain
        sys_.step(u)  # the operator acts on what it perceives; F = v + u over the interval
        out["v"][k] = sys_.v
        if sys_.fallen:
            fell = (k + 1) * H
            for key in out:
                out[key] = out[key][: k + 1]
            break
    out["t"] = np.arange(len(out["theta"])) * H
    out["fell"], out["interventions"], out["alpha"] = fell, interventions, alpha
    out["first_intervention"] = first_intervention
    return out


def metrics(run):
    """The experiment's metrics (crates/sim/src/metrics.rs): RMS(theta - alpha) and std(v)
    after the first 10 s, mean u over the last 30 s, mean v; a fall is the worst outcome."""
    if run["fell"] is not None:
        return dict(rms=np.inf, std_v=np.inf, mean_u=np.inf, mean_v=np.nan)
    k0 = int(round(SKIP / H))
    dev = run["theta"][k0:] - run["alpha"]
    v = run["v"][k0:]
    return dict(
        rms=float(np.sqrt(np.mean(dev**2))),
        std_v=float(np.std(v)),
        mean_u=float(np.mean(run["u"][-int(round(LAST / H)) :])),
        mean_v=float(np.mean(v)),
    )


def ssarx(u, y):
    """SSARX as the experiment runs it (Section IV.A): order 4, past 40, future 20, D = 0, the
    subspace estimate without prediction-error refinement."""
    return washout.identify(u, y, order=ORDER, past=PAST, future=FUTURE, dt=H, feedthrough=False, refine="none")


def refusals(plant, k, washout_required=True):
    """Why `k` may not be applied to `plant` (Policy::apply): [] when it passes."""
    d = washout.diagnose(plant, k)
    why = []
    if not d.closed_loop_stable:
        why.append("closed loop unstable on the model")
    if d.pole_mismatch is not None and d.pole_mismatch > MAX_POLE_MISMATCH:
        why.append(f"closed-loop poles off the placed ones by {d.pole_mismatch:.1e}")
    if washout_required and d.blocking_residual_rel > MAX_BLOCKING_REL:
        why.append(f"|K(1)| relative {d.blocking_residual_rel:.1e}")
    if d.modulus_margin < MIN_MODULUS_MARGIN:
        why.append(f"modulus margin {d.modulus_margin:.3f} < {MIN_MODULUS_MARGIN}")
    if d.controller_poles and max(abs(p) for p in d.controller_poles) > MAX_CONTROLLER_POLE:
        why.append(f"controller pole |z| = {max(abs(p) for p in d.controller_poles):.4f} > {MAX_CONTROLLER_POLE}")
    if d.peak_gain >= MAX_PEAK_GAIN:
        why.append(f"peak gain {d.peak_gain:.1f} >= {MAX_PEAK_GAIN}")
    return why


def checked_modal(model):
    """The experiment's initial design (experiment.rs `checked_design`): modal LQG that moves
    only the modes farther than 0.03 from z = 1 (state weight q I, input weight 1, process
    noise 1, measurement noise 0.1 on the modal coordinates), q cut 3x until Policy::apply
    passes. Returns (controller, q, notes)."""
    notes = []
    for q in BACK_OFF:
        try:
            k = washout.design(
                model, method="modal", state_weight=q, input_weight=1.0, process_noise=1.0,
                measurement_noise=OBSERVER_R, keep=KEEP,
            )
        except (washout.NumericalError, washout.InputError) as e:
            notes.append(f"q = {q:.3g}: design refused: {e}")
            continue
        why = refusals(model, k)
        if not why:
            return k, q, notes
        notes.append(f"q = {q:.3g}: " + "; ".join(why))
    return None, None, notes


def describe(name, model, k):
    d = washout.diagnose(model, k)
    cp = max(abs(p) for p in d.controller_poles) if d.controller_poles else 0.0
    return (
        f"{name}: closed loop {'stable' if d.closed_loop_stable else 'UNSTABLE'} on the model, "
        f"|K(1)| = {rust_e(d.blocking_residual, 1)} (washout: {washout.is_washout(k)}), "
        f"modulus margin {d.modulus_margin:.3f}, controller poles max |z| {cp:.4f}, "
        f"peak gain {d.peak_gain:.6g} (limits: 0.3, 0.995, 50)"
    )


def part2(args):
    print()
    print("=" * 88)
    print("Part 2. Section IV.B on the simulated pendulum (Section V)")
    print("=" * 88)
    alpha, seed = args.alpha, args.seed
    hold = TOTAL_MASS * G * np.sin(alpha)
    print(f"rail incline alpha = {alpha} rad (unknown to the controller; holding force (M+m) g sin alpha"
          f" = {hold:.3f} N), operator seed {seed}, sampling {H * 1e3:.0f} ms")
    print(f"identification runs carry a {EXCITATION_STD} N white excitation on u; scored runs do not")

    # Step 1 of Section IV.B: identify the manual control system (operator + pendulum, input u,
    # output theta) from manual control with the excitation, "initial open-loop identification":
    # 20 s, SSARX order 4, past 40, future 20 (Section IV.A).
    r0 = simulate(alpha, seed + 2, None, IDENT_DURATION, EXCITATION_STD, seed + 12)
    if r0["fell"] is not None:
        sys.exit(f"the pendulum fell at {r0['fell']:.2f} s in the identification run; try another --seed")
    m0 = ssarx(r0["u"], r0["theta"])
    c0 = washout.compare(m0, r0["u"], r0["theta"], horizons=[1, 20])
    print()
    print(f"(a) manual control + excitation, {IDENT_DURATION:.0f} s -> SSARX (order {ORDER}, past {PAST}, future {FUTURE})")
    print(f"    initial model poles: {pole_line(m0.poles())}")
    print(f"    fit on its record: 1-step {c0.prediction_fit[1][0]:.1f} %, 20-step {c0.prediction_fit[20][0]:.1f} %, "
          f"simulation {c0.simulation_fit[0]:.1f} %")

    # Step 2: the initial washout controller (Theorem 2 / Remark 1 with modal F and L), checked
    # with the acceptance policy before it is applied.
    k0, q0, notes = checked_modal(m0)
    print()
    print("(b) initial washout controller: modal LQG, keep 0.03, observer measurement weight 0.1")
    for n in notes:
        print(f"    refused: {n}")
    if k0 is None:
        sys.exit("    no initial design passed the checks")
    print(f"    state weight q = {q0:.4g}")
    print("    " + describe("diagnose(initial model, K0)", m0, k0))

    # Steps 3-4: apply it (Runtime, bumpless fade) with the excitation, record the closed-loop
    # data, identify again with SSARX (unbiased under feedback, Jansson 2003) from sample 100 on.
    r1 = simulate(alpha, seed + 3, k0, DURATION, EXCITATION_STD, seed + 13)
    if r1["fell"] is not None:
        sys.exit(f"the pendulum fell at {r1['fell']:.2f} s in the closed-loop identification run")
    u1, y1 = r1["u"][CLOSED_LOOP_SKIP:], r1["theta"][CLOSED_LOOP_SKIP:]
    m1 = ssarx(u1, y1)
    c1 = washout.compare(m1, u1, y1, horizons=[1, 20])
    mid = len(u1) // 2
    halves = [ssarx(u1[:mid], y1[:mid]), ssarx(u1[mid:], y1[mid:])]
    print()
    print(f"(c) initial controller + excitation, {DURATION:.0f} s -> closed-loop SSARX from sample {CLOSED_LOOP_SKIP} on")
    print(f"    closed-loop model poles: {pole_line(m1.poles())}")
    print(f"    innovation variance {rust_e(float(m1.noise_cov[0, 0]), 3)} rad^2; fit: 1-step "
          f"{c1.prediction_fit[1][0]:.1f} %, 20-step {c1.prediction_fit[20][0]:.1f} %")

    # Step 5 (the redesign, "if necessary" repeated): H2-optimal F and L on the closed-loop
    # innovation model, J = var theta + rho var u, from the modal start (the checked modal
    # design on this model) and the LQR start, every iterate inside Policy::apply; the modal
    # design is kept when H2 does not beat it, and the design must also give a stable loop
    # with the models of each half of the record (experiment.rs `tuned_family`).
    km1, q1, _ = checked_modal(m1)
    q1 = q1 if q1 is not None else 1.0
    print()
    print(f"(d) redesign on the closed-loop model: H2, rho = {EFFORT_WEIGHT}, modal start q = {q1:.4g}")
    tuned, how = None, ""
    try:
        kh = washout.design(m1, method="h2", state_weight=q1, measurement_noise=OBSERVER_R, keep=KEEP,
                            effort_weight=EFFORT_WEIGHT)
        h2 = kh.h2
        print(f"    H2: J = {rust_e(h2.cost, 4)} (var theta {rust_e(h2.output_variance, 4)}, "
              f"var u {rust_e(h2.effort_variance, 4)}) from the {h2.start} start; modal design J "
              f"{rust_e(h2.modal_cost, 4) if h2.modal_cost is not None else '-'}")
        for s in h2.starts:
            if s.refused:
                print(f"    start {s.name}: not used: {s.refused}")
        unstable = [i for i, hm in enumerate(halves) if not washout.diagnose(hm, kh).closed_loop_stable]
        if unstable:
            how = f"H2 design unstable with the model of half {unstable[0] + 1}"
        elif h2.modal_cost is not None and h2.modal_cost <= h2.cost:
            how = "modal design (H2 did not improve it)"
        else:
            tuned, how = kh, f"H2 from the {h2.start} start"
    except (washout.NumericalError, washout.InputError) as e:
        how = f"H2 refused: {e}"
    if tuned is None:
        tuned = km1 if km1 is not None and all(washout.diagnose(hm, km1).closed_loop_stable for hm in halves) else k0
        how += "; kept the " + ("modal design on the closed-loop model" if tuned is km1 else "initial controller")
    print(f"    tuned controller: {how}")
    print("    " + describe("diagnose(closed-loop model, K)", m1, tuned))

    # A conventional observer-based controller for comparison (no blocking zero, K(1) != 0):
    # x^+ = (A + BF + LC + LDF) x^ - L y, u = F x^ with the modal F, L on the closed-loop model.
    conv = None
    if km1 is not None:
        a, b, c, d = m1.a, m1.b, m1.c, m1.d
        f, l = km1.f, km1.l
        conv = washout.StateSpace(a + b @ f + l @ c + l @ d @ f, -l, f, np.zeros((f.shape[0], l.shape[1])), H)
        why = refusals(m1, conv, washout_required=False)
        if why:
            print(f"    conventional controller refused ({'; '.join(why)}): not scored")
            conv = None

    # Scoring (Section V, Fig. 5): 60 s each without excitation, the same operator and operator
    # noise stream for every phase, so the differences are the controllers'.
    print()
    print(f"(e) scored runs, {DURATION:.0f} s each, no excitation, the same operator seed ({seed + 100})")
    phases = [("manual", None), ("initial", k0), ("tuned", tuned)]
    if conv is not None:
        phases.append(("conventional", conv))
    runs = {}
    for name, k in phases:
        runs[name] = simulate(alpha, seed + 100, k, DURATION, 0.0, 0)
    manual_v = metrics(runs["manual"])["mean_v"]
    print(f"    {'phase':<14}{'RMS(θ−α) rad':>14}{'std(v) N':>11}{'|mean u| N':>12}{'mean v − manual N':>19}"
          f"{'supv':>6}  fell")
    for name, _ in phases:
        r, mt = runs[name], metrics(runs[name])
        shift = mt["mean_v"] - manual_v if np.isfinite(mt["mean_v"]) else np.inf
        fell = f"at {r['fell']:.2f} s" if r["fell"] is not None else "no"
        mean_u = rust_e(abs(mt["mean_u"]), 1) if np.isfinite(mt["mean_u"]) else "inf"
        print(f"    {name:<14}{mt['rms']:>14.4f}{mt['std_v']:>11.4f}{mean_u:>12}{shift:>+19.4f}"
              f"{r['interventions']:>6}  {fell}")
    mm, mt_ = metrics(runs["manual"]), metrics(runs["tuned"])
    if np.isfinite(mm["rms"]) and np.isfinite(mt_["rms"]):
        print(f"    tuned / manual: RMS(θ−α) {mt_['rms'] / mm['rms']:.3f}, std(v) {mt_['std_v'] / mm['std_v']:.3f}")
    print(f"    |mean u| is over the last {LAST:.0f} s: the washout controllers' u -> 0 although alpha = {alpha} rad")
    if conv is not None:
        # Eq. (7): with K(1) != 0 the support converges to u = (I - K(1)P(1))^-1 K(1) y~, here
        # y~ = alpha (the unknown operating point) and P the identified manual control system.
        k1 = float(dc_gain(conv)[0, 0])
        p1 = float(dc_gain(m1)[0, 0])
        bias = k1 / (1.0 - k1 * p1) * alpha
        print(f"    conventional observer-based controller (same modal F, L, no blocking zero): K(1) = {k1:.3f};")
        print(f"      eq. (7) on the closed-loop model: u -> (1 - K(1)P(1))^-1 K(1) alpha = {bias:+.4f} N "
              f"(P(1) = {p1:.3f} rad/N)")
        r = runs["conventional"]
        if r["fell"] is not None:
            print(f"      simulated: it pushes against the incline from the start and the pendulum fell at "
                  f"{r['fell']:.2f} s (support faded out at {r['first_intervention']:.2f} s)"
                  if r["first_intervention"] is not None else
                  f"      simulated: the pendulum fell at {r['fell']:.2f} s")
        elif r["first_intervention"] is not None:
            print(f"      simulated: the supervisor faded the support out at {r['first_intervention']:.2f} s"
                  f" (so u = 0 afterwards)")
        else:
            mt = metrics(r)
            print(f"      simulated: mean u {mt['mean_u']:+.4f} N over the last {LAST:.0f} s; the operator's mean v "
                  f"moved by {mt['mean_v'] - manual_v:+.4f} N to hold the pendulum against it")
    return runs, [n for n, _ in phases if n in ("manual", "initial", "tuned")], hold


# ----------------------------------------------------------------------------------------
# The figure
# ----------------------------------------------------------------------------------------


def figure(runs, names, hold, alpha, path):
    """Fig. 5 of the paper: one column per phase, rows theta - alpha, v and u, shared axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    titles = {
        "manual": "(a) manual control only",
        "initial": "(b) initial washout controller",
        "tuned": "(c) tuned washout controller (H2)",
    }
    rows = [("theta", r"$\theta-\alpha$ [rad]"), ("v", r"operator's force $v$ [N]"), ("u", r"support input $u$ [N]")]
    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8.5,
                         "mathtext.default": "regular"})
    fig, axes = plt.subplots(3, len(names), figsize=(10.0, 6.4), sharex=True, sharey="row", squeeze=False)
    ref = dict(color="0.45", lw=0.8, ls=":", zorder=3)
    for j, name in enumerate(names):
        r, mt = runs[name], metrics(runs[name])
        t = r["t"]
        for i, (key, label) in enumerate(rows):
            ax = axes[i, j]
            y = r["theta"] - alpha if key == "theta" else r[key]
            ax.plot(t, y, color="k", lw=0.6, zorder=2)
            if key == "v":
                ax.axhline(hold, color="tab:blue", lw=1.1, ls="--", zorder=3)
            else:
                ax.axhline(0.0, **ref)
            if key == "u" and name != "manual" and np.isfinite(mt["mean_u"]):
                t30 = t[-int(round(LAST / H)):]
                ax.plot(t30, np.full_like(t30, mt["mean_u"]), color="tab:red", lw=1.6, zorder=4)
            if key == "u" and name == "manual":
                ax.text(0.5, 0.78, "no support (u = 0)", transform=ax.transAxes, ha="center", va="center",
                        color="0.3")
            ax.grid(True, lw=0.3, color="0.88", zorder=0)
            ax.tick_params(direction="in", top=True, right=True)
            if j == 0:
                ax.set_ylabel(label)
            if i == 2:
                ax.set_xlabel("time t [s]")
        if r["fell"] is not None:
            status = f"fell at t = {r['fell']:.1f} s"
        else:
            status = f"RMS(θ−α) {mt['rms']:.4f} rad, std(v) {mt['std_v']:.3f} N"
            if name != "manual":
                status += f",\n|mean u| over the last {LAST:.0f} s {abs(mt['mean_u']):.1e} N"
        axes[0, j].set_title(f"{titles[name]}\n{status}", loc="center")
    axes[0, 0].set_xlim(0.0, DURATION)
    axes[0, 0].set_xticks(np.arange(0.0, DURATION + 1e-9, 10.0))
    # One legend for all panels, below the axes (outside the data).
    handles = [
        Line2D([], [], color="k", lw=0.8),
        Line2D([], [], **{k: v for k, v in ref.items() if k != "zorder"}),
        Line2D([], [], color="tab:blue", lw=1.1, ls="--"),
        Line2D([], [], color="tab:red", lw=1.6),
    ]
    labels = [
        "simulated response",
        "upright (θ = α), u = 0",
        f"holding force (M+m) g sin α = {hold:.3f} N",
        f"mean of u over the last {LAST:.0f} s",
    ]
    fig.legend(handles, labels, loc="lower center", ncol=4, frameon=False, bbox_to_anchor=(0.5, 0.005))
    fig.suptitle(f"Simulated inclined-rail pendulum, α = {alpha} rad (unknown to the controller), "
                 f"{DURATION:.0f} s per phase without excitation (cf. Fig. 5)", fontsize=10)
    fig.tight_layout(rect=(0, 0.045, 1, 1), h_pad=0.6, w_pad=0.8)
    fig.savefig(path, dpi=150)
    plt.close(fig)


# ----------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="directory for the figure (default: a new temporary directory)")
    ap.add_argument("--force", action="store_true", help="replace the figure if it exists")
    ap.add_argument("--seed", type=int, default=0, help="seed of the operator and excitation streams")
    ap.add_argument("--alpha", type=float, default=0.18, help="rail incline (rad), unknown to the controller "
                    "(default 0.18, the experiment's plant)")
    args = ap.parse_args(argv)

    if args.out is None:
        out = Path(tempfile.mkdtemp(prefix="washout-pendulum-"))
    else:
        out = args.out
        if out.exists() and not out.is_dir():
            ap.error(f"--out {out}: exists and is not a directory")
    fig_path = out / "fig5_pendulum.png"
    # Checked before any work, as the command line does.
    if fig_path.exists() and not args.force:
        ap.error(f"{fig_path} exists (pass --force to replace it)")

    t0 = time.perf_counter()
    part1()
    runs, names, hold = part2(args)

    print()
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("matplotlib is not importable: no figure (pip install matplotlib)")
    else:
        out.mkdir(parents=True, exist_ok=True)
        figure(runs, names, hold, args.alpha, fig_path)
        print(f"wrote {fig_path}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
