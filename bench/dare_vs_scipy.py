#!/usr/bin/env python3
"""Times washout-core's `dare` against scipy's `solve_discrete_are` on the very same matrices.

The problems (n = 6 and n = 30 states, m = 2 inputs, seeded, stabilizable: random A with spectral
radius 1.2, random B, Q = W W^T / n + 0.01 I, R = I) are stored in
crates/core/benches/dare_cases.json, which the criterion bench `crates/core/benches/dare.rs`
reads; `--regenerate` rewrites that file from the seed.

Runs `cargo bench -p washout-core --bench dare`, reads criterion's median estimates from
target/criterion/dare/<case>/new/estimates.json, times scipy with timeit (median of many
repeats) and prints both medians and the ratio ours/scipy.

Run from the repository root:  python3 bench/dare_vs_scipy.py [--regenerate] [--no-cargo]
"""

import argparse
import json
import os
import subprocess
import sys
import timeit

# Ours is single-threaded: time scipy on one BLAS thread too (threads spinning on a busy 2-core
# machine also make its timings erratic).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = os.path.join(ROOT, "crates", "core", "benches", "dare_cases.json")


def generate():
    cases = []
    for n in (6, 30):
        rng = np.random.default_rng(4242 + n)
        m = 2
        a = rng.standard_normal((n, n))
        a *= 1.2 / max(abs(np.linalg.eigvals(a)))
        b = rng.standard_normal((n, m))
        w = rng.standard_normal((n, n))
        q = w @ w.T / n + 0.01 * np.eye(n)
        cases.append({"name": f"n{n}", "a": a.tolist(), "b": b.tolist(), "q": q.tolist(), "r": np.eye(m).tolist()})
    with open(CASES, "w") as fh:
        json.dump({"generator": "bench/dare_vs_scipy.py --regenerate", "cases": cases}, fh, separators=(",", ":"))
        fh.write("\n")
    print(f"wrote {CASES}")


def scipy_median(a, b, q, r):
    fn = lambda: sla.solve_discrete_are(a, b, q, r)  # noqa: E731
    t0 = timeit.timeit(fn, number=1)
    number = max(1, int(0.02 / max(t0, 1e-9)))
    times = timeit.repeat(fn, number=number, repeat=max(31, int(2.0 / max(t0 * number, 1e-9)) // 1))
    times = times[:201] if len(times) > 201 else times
    return float(np.median(times)) / number


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--regenerate", action="store_true", help="rewrite the committed cases from the seed")
    ap.add_argument("--no-cargo", action="store_true", help="only read the criterion results of an earlier run")
    args = ap.parse_args()
    if args.regenerate:
        generate()
    if not args.no_cargo:
        subprocess.run(["cargo", "bench", "-p", "washout-core", "--bench", "dare"], cwd=ROOT, check=True)
    with open(CASES) as fh:
        cases = json.load(fh)["cases"]
    print(f"{'case':<6}{'ours (criterion median)':>26}{'scipy (timeit median)':>24}{'ours/scipy':>12}")
    for c in cases:
        est = os.path.join(ROOT, "target", "criterion", "dare", c["name"], "new", "estimates.json")
        with open(est) as fh:
            ours = json.load(fh)["median"]["point_estimate"] * 1e-9
        a, b, q, r = (np.array(c[k]) for k in ("a", "b", "q", "r"))
        # Same problem check: scipy's X must solve it (so the timing is of a successful solve).
        x = sla.solve_discrete_are(a, b, q, r)
        k = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
        assert max(abs(np.linalg.eigvals(a - b @ k))) < 1
        theirs = scipy_median(a, b, q, r)
        print(f"{c['name']:<6}{ours * 1e6:>23.1f} us{theirs * 1e6:>21.1f} us{ours / theirs:>12.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
