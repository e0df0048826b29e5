#!/usr/bin/env python3
"""Time the washout Python package (washout._washout) against numpy: identify and Runtime.step.

Two measurements, side by side in one process and one run, wall clock (time.perf_counter), the
median of --repeats runs each:

1. identification. For each N (--sizes, default 1e6) it simulates the seeded closed-loop SISO
   data of ssarx_vs_numpy.py (ssarx_sim.PLANT4, seed 2008 + N, the same arrays that benchmark
   writes to its CSV) and times, on the same numpy arrays in memory,
   * washout  `washout.identify(u, y, order=4, past=20, future=20, dt=0.01, refine="none",
              feedthrough=False)`: the streaming SSARX estimate (one accumulation pass; the
              D-free and D = 0 models share its factor) plus, as `washout identify` does, the
              feedback check: two validation passes over the samples side by side on two
              threads (fits, residual tests), one of which the report reuses; the conversion
              of the arrays is included;
   * numpy    ssarx_reference.ssarx(y, u, 4, 20, 20), the textbook numpy/scipy SSARX
              (estimator only, no validation);
   * auto     the same identify call with feedthrough=None (the default, the CLI's
              `--refine none` without --feedthrough): D is then chosen by the feedthrough
              check, which here keeps D = 0 (closed-loop data): the same estimate, and the same
              passes. Informational (not in the ratio).
   Options: `feedthrough=False` fixes D = 0, the reference's model (it estimates no direct
   term), and `refine="none"` keeps the subspace estimate (the default refines it by PEM);
   with both the two compute the same thing, so it checks that they agree: the largest
   |pole washout - pole numpy| (matched) and the largest difference of the Markov parameters
   C A^i B, C A^i K (i < 20, invariant to the state basis) relative to their largest
   magnitude, both must be <= --tol (1e-6). Ratio = numpy / washout.

2. Runtime.step per call from Python. Two designed controllers:
   * pendulum: washout.design(washout.load("examples/pendulum.json"), [0.9, 0.85],
     [0.8, 0.75]) (2 states);
   * six-state: a 6-state discrete SISO plant (three lightly damped modes, dt = 0.01)
     designed by poles (6 state, 6 observer poles).
   Each Runtime has support switched on. A Python loop calls `step` (bound once) --calls
   times (default 1e6) with y a Python float and with y a 1-element numpy array (one
   array reused), y = 0.0: the controller rests at its operating point (state exactly 0,
   support fully faded in after the first second), the path of every sample in steady
   operation. A nonzero constant y would not do: the pendulum's washout controller is
   necessarily unstable (unstable plant, K(1) = 0), so run open loop its state drifts away
   from the bumpless steady state, overflows and takes the fault path (reset) every few
   thousand samples; the arithmetic costs the same for any normal doubles. Per-call µs = loop time / calls, median of --repeats loops, after one
   untimed warm-up loop, gc disabled during each timed loop (as timeit does). For reference
   the same loop over an empty function `f(y): return y` (the Python call overhead
   included in every step time), and a numpy step of the same linear controller written
   in Python (u = C x + D y; x = A x + B y with `@`; no fades, no fault check), the
   obvious alternative. "net" = step - trivial call.

Threads: numpy's BLAS gets --blas-threads (default 1, set before numpy is imported, as in
ssarx_vs_numpy.py: on this shared 2-core machine more threads made the reference slower);
washout.identify releases the GIL and uses its own threads (validation passes). The load
average is printed at the start and the end.

Run from the repository root with the package installed:
    python bench/python_vs_numpy.py [--sizes 1e4 1e5 1e6] [--repeats 5] [--json out.json]
    python bench/python_vs_numpy.py --quick      # smoke test: N = 1e4, 2 repeats, 1e4 calls
"""

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
# Sets OPENBLAS_NUM_THREADS etc. from --blas-threads before numpy loads its BLAS, and gives the
# timing helper, the Markov parameters, the seed and the horizons of the CLI benchmark.
import ssarx_vs_numpy as base  # noqa: E402

import numpy as np  # noqa: E402
from scipy.linalg import block_diag  # noqa: E402

import ssarx_reference as ref  # noqa: E402
import ssarx_sim  # noqa: E402
import washout  # noqa: E402

ORDER, PAST, FUTURE, SEED = base.ORDER, base.PAST, base.FUTURE, base.SEED
DT = 0.01  # ssarx_sim.write_csv's sample time


def loadavg():
    try:
        return tuple(round(v, 2) for v in os.getloadavg())
    except OSError:
        return None


# ---------------------------------------------------------------- 1. identification


def identify(u, y, feedthrough):
    return washout.identify(u, y, order=ORDER, past=PAST, future=FUTURE, dt=DT, refine="none",
                            feedthrough=feedthrough)


def agreement(model, est):
    """(largest matched pole difference, relative Markov parameter difference) of a washout
    Model and the reference's (A, B, C, K, cc)."""
    a, b, c, k, _cc = est
    mats = [np.asarray(v, dtype=float) for v in (model.a, model.b, model.c, model.k)]
    dpole = ref.max_pole_distance(np.linalg.eigvals(mats[0]), np.linalg.eigvals(a))
    h_np = base.markov_all(a, b, c, k)
    h_ours = base.markov_all(*mats)
    return dpole, float(np.max(np.abs(h_ours - h_np)) / np.max(np.abs(h_np)))


def bench_identify(n, repeats, auto):
    u, y = ssarx_sim.simulate(ssarx_sim.PLANT4, n, seed=SEED + n)
    row = {"n": n}
    row["washout"], model = base.median_time(lambda: identify(u, y, False), repeats, warmup=True)
    row["numpy"], est = base.median_time(lambda: ref.ssarx(y, u, ORDER, PAST, FUTURE), repeats,
                                         warmup=True)
    row["dpole"], row["dmarkov"] = agreement(model, est)
    row["ratio"] = row["numpy"] / row["washout"]
    row["fit"] = model.report.fit_prediction[0]
    row["auto"] = row["auto_dpole"] = row["auto_d"] = None
    if auto:
        row["auto"], m2 = base.median_time(lambda: identify(u, y, None), repeats, warmup=True)
        row["auto_dpole"], _ = agreement(m2, est)
        row["auto_d"] = bool(m2.report.feedthrough)
    return row


# ---------------------------------------------------------------- 2. Runtime.step


def six_state_plant():
    """x⁺ = A x + B u, y = C x: three lightly damped modes (|z| 0.99, 0.97, 0.95) in real
    modal form, dt = 0.01."""
    def mode(r, w):
        return r * np.array([[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]])

    a = block_diag(mode(0.99, 0.1), mode(0.97, 0.5), mode(0.95, 1.2))
    b = np.array([[1.0], [0.0], [1.0], [0.0], [1.0], [0.0]])
    c = np.array([[1.0, 0.5, 1.0, 0.3, 1.0, 0.2]])
    return washout.StateSpace(a, b, c, np.zeros((1, 1)), dt=DT)


def controllers():
    pend = washout.design(washout.load(os.path.join(ROOT, "examples", "pendulum.json")),
                          [0.9, 0.85], [0.8, 0.75])
    six = washout.design(six_state_plant(), [0.9, 0.88, 0.86, 0.84, 0.82, 0.8],
                         [0.7, 0.68, 0.66, 0.64, 0.62, 0.6])
    out = []
    for name, ctl in (("pendulum", pend), ("six-state", six)):
        if not washout.is_washout(ctl):
            raise RuntimeError(f"{name}: the design is not a washout controller")
        out.append((name, ctl))
    return out


def per_call(loop, calls, repeats):
    """Median and minimum of `repeats` runs of loop(calls), in µs per call, after one untimed
    warm-up run of min(calls, 10^4); gc off while timing."""
    loop(min(calls, 10_000))
    times = []
    for _ in range(repeats):
        gc_was = gc.isenabled()
        gc.disable()
        try:
            t0 = time.perf_counter()
            loop(calls)
            times.append(time.perf_counter() - t0)
        finally:
            if gc_was:
                gc.enable()
    return statistics.median(times) / calls * 1e6, min(times) / calls * 1e6


def step_loop(step, y):
    def loop(calls):
        for _ in range(calls):
            step(y)
    return loop


def numpy_step_loop(ctl, y):
    """The controller's linear update in numpy, as one would write it without the package."""
    a, b, c, d = (np.asarray(v, dtype=float) for v in (ctl.a, ctl.b, ctl.c, ctl.d))
    x = np.zeros(a.shape[0])
    b1, d1 = b[:, 0], d[:, 0]

    def loop(calls):
        nonlocal x
        for _ in range(calls):
            u = c @ x + d1 * y
            x = a @ x + b1 * y
        return u
    return loop


def trivial(y):
    return y


def bench_step(calls, repeats):
    rows = []
    yf, ya = 0.0, np.array([0.0])
    rows.append({"what": "Python loop, trivial f(y)", "states": None, "y": "float",
                 **dict(zip(("us", "us_min"), per_call(step_loop(trivial, yf), calls, repeats)))})
    for name, ctl in controllers():
        for kind, y in (("float", yf), ("ndarray[1]", ya)):
            rt = washout.Runtime(ctl)
            rt.set_support(True)
            us, us_min = per_call(step_loop(rt.step, y), calls, repeats)
            if rt.status.faults:
                raise RuntimeError(f"{name}: faults while stepping")
            rows.append({"what": f"Runtime.step {name}", "states": ctl.nstates, "y": kind,
                         "us": us, "us_min": us_min})
        us, us_min = per_call(numpy_step_loop(ctl, yf), calls, repeats)
        rows.append({"what": f"numpy x+=Ax+By {name}", "states": ctl.nstates, "y": "float",
                     "us": us, "us_min": us_min})
    return rows


# ---------------------------------------------------------------- main


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e6], help="samples N (default 1e6)")
    ap.add_argument("--repeats", type=int, default=5, help="runs per timing (median), default 5")
    ap.add_argument("--calls", type=float, default=1e6, help="Runtime.step calls per timed loop")
    ap.add_argument("--tol", type=float, default=1e-6,
                    help="largest pole / relative Markov parameter difference washout vs numpy")
    ap.add_argument("--target", type=float, default=50.0, help="identify ratio to reach at the largest N")
    ap.add_argument("--step-target", type=float, default=2.0, help="µs per Runtime.step call to stay under")
    ap.add_argument("--no-auto", action="store_true", help="skip the feedthrough=None timing")
    ap.add_argument("--blas-threads", type=int, default=1, help="BLAS threads of numpy (default 1)")
    ap.add_argument("--quick", action="store_true", help="smoke test: N = 1e4, 2 repeats, 1e4 calls")
    ap.add_argument("--json", help="write the results to this file")
    args = ap.parse_args()
    if args.quick:
        args.sizes, args.repeats, args.calls = [1e4], 2, 1e4
    calls = int(args.calls)

    load0 = loadavg()
    print(f"washout {washout.__version__} ({washout._washout.__file__}); numpy {np.__version__}; "
          f"Python {platform.python_version()}; {os.cpu_count()} cores; BLAS threads {base.BLAS_THREADS}")
    print(f"load average at start {load0}; wall clock, median of {args.repeats}", flush=True)

    id_rows = []
    for size in args.sizes:
        id_rows.append(bench_identify(int(size), args.repeats, not args.no_auto))
        print(f"  identify N = {int(size)}: done", flush=True)
    step_rows = bench_step(calls, args.repeats)
    load1 = loadavg()

    def f3(t):
        return "-" if t is None else f"{t:.3g}"

    print()
    print(f"identification: order {ORDER}, past {PAST}, future {FUTURE}, dt {DT}, seeded "
          f"'{ssarx_sim.PLANT4.name}'")
    print(f"{'N':>9} {'washout s':>10} {'numpy s':>9} {'ratio':>7} {'pole diff':>10} {'markov':>9} "
          f"{'auto s':>8} {'auto diff':>10}")
    for r in id_rows:
        ad = "-" if r["auto_dpole"] is None else f"{r['auto_dpole']:.1e}" + (" D" if r["auto_d"] else "")
        print(f"{r['n']:>9} {f3(r['washout']):>10} {f3(r['numpy']):>9} {r['ratio']:>7.1f} "
              f"{r['dpole']:>10.1e} {r['dmarkov']:>9.1e} {f3(r['auto']):>8} {ad:>10}")
    print("washout = identify(..., refine=\"none\", feedthrough=False): estimate AND the feedback check's two")
    print("validation passes (side by side, one reused by the report), as the CLI; numpy = ssarx_reference.ssarx,")
    print("estimator only; ratio = numpy / washout.")
    print("pole diff = largest |pole washout - pole numpy| (matched); markov = max |diff| / max |value| of")
    print(f"C A^i B, C A^i K, i < 20; both must be <= {args.tol:g}. auto = feedthrough=None (D chosen")
    print("by the feedthrough check; ' D' if it estimated D), not in the ratio.")

    print()
    print(f"Runtime.step from Python: {calls} calls per loop, µs per call")
    trivial_us = step_rows[0]["us"]
    print(f"{'':32} {'states':>6} {'y':>10} {'median':>7} {'min':>7} {'net':>7}")
    for r in step_rows:
        net = "-" if r["states"] is None else f"{r['us'] - trivial_us:.3f}"
        st = "-" if r["states"] is None else r["states"]
        print(f"{r['what']:32} {st:>6} {r['y']:>10} {r['us']:>7.3f} {r['us_min']:>7.3f} {net:>7}")
    print("net = median - trivial call (the Python loop and call overhead). numpy = the same linear")
    print("update written in numpy (u = C x + D y; x = A x + B y), no fades or fault check.")
    print(f"load average at end {load1}")

    big = max(id_rows, key=lambda r: r["n"])
    worst_step = max(r["us"] for r in step_rows if r["what"].startswith("Runtime.step"))
    print()
    print(f"ratio at N = {big['n']}: numpy {big['numpy']:.3g} s / washout.identify {big['washout']:.3g} s "
          f"= {big['ratio']:.1f}x (target >= {args.target:g}x); slowest Runtime.step "
          f"{worst_step:.3f} µs/call (target < {args.step_target:g} µs)")

    failed = any(not (r["dpole"] <= args.tol and r["dmarkov"] <= args.tol) for r in id_rows)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"command": sys.argv, "repeats": args.repeats, "calls": calls,
                       "order": ORDER, "past": PAST, "future": FUTURE, "dt": DT,
                       "blas_threads": base.BLAS_THREADS, "cores": os.cpu_count(),
                       "loadavg_start": load0, "loadavg_end": load1,
                       "identify": id_rows, "step": step_rows, "agree": not failed}, fh, indent=1)
    if big["n"] < 10**6:
        print(f"(the identify target is for N = 1e6; largest N here {big['n']})")
    elif big["ratio"] < args.target:
        print(f"BELOW TARGET: identify ratio {big['ratio']:.1f}x < {args.target:g}x")
    if worst_step >= args.step_target:
        print(f"BELOW TARGET: Runtime.step {worst_step:.3f} µs >= {args.step_target:g} µs")
    if failed:
        print(f"FAILED: washout and numpy differ by more than {args.tol:g}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
