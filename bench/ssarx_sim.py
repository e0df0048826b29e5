#!/usr/bin/env python3
"""Seeded closed-loop SISO data for the SSARX benchmarks, and the CSV writer (docs/formats.md).

The plants are ARMAX models in the delay operator q⁻¹,
    a(q) y(k) = b(q) u(k) + c(q) e(k),      a, c monic, b(0) = 0 (no direct term),
i.e. the innovation form x(k+1) = A x + B u + K e, y = C x + e whose predictor poles
(eig(A − K C)) are the roots of c. They run under the output feedback u(k) = −g y(k) + r(k)
with a white reference r and white innovations e, so the closed loop is
    (a + g b) y = b r + c e,      u = −g y + r,
which `scipy.signal.lfilter` simulates exactly and fast (no Python loop over samples).

Used by ssarx_reference.py (self-test), ssarx_vs_numpy.py and ident_memory.sh. As a script it
writes one data file:  python3 bench/ssarx_sim.py --samples 1000000 --out /tmp/data.csv
"""

import argparse
import sys
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class ClosedLoop:
    name: str
    a: tuple  # plant denominator 1 + a1 q^-1 + ... (monic)
    b: tuple  # plant numerator 0 + b1 q^-1 + ... (b0 = 0)
    c: tuple  # innovation polynomial 1 + c1 q^-1 + ... (monic, stable)
    gain: float  # u = -gain * y + r
    r_std: float = 1.0
    e_std: float = 0.1

    def plant_poles(self):
        return np.roots(self.a)

    def closed_loop_poles(self):
        a, b = _pad(self.a, self.b)
        return np.roots(a + self.gain * b)

    def predictor_poles(self):
        return np.roots(self.c)


def _pad(*polys):
    n = max(len(p) for p in polys)
    return [np.concatenate([np.asarray(p, float), np.zeros(n - len(p))]) for p in polys]


def _poly(roots):
    return tuple(float(v) for v in np.real(np.poly(roots)))


# 4th order, lightly damped: one slightly unstable pair (|z| = 1.005) and one at |z| = 0.97;
# the feedback u = −0.36 y + r stabilizes it (closed-loop spectral radius 0.9874).
PLANT4 = ClosedLoop(
    name="4th-order lightly damped, u = -0.36 y + r",
    a=_poly([1.005 * np.exp(0.25j), 1.005 * np.exp(-0.25j), 0.97 * np.exp(1.1j), 0.97 * np.exp(-1.1j)]),
    b=(0.0, 0.1, -0.05),
    c=_poly([0.6, -0.3]),
    gain=0.36,
)

# 2nd order (poles 0.95 e^{±0.4j}) under u = −0.4 y + r: the reference's self-test.
PLANT2 = ClosedLoop(
    name="2nd-order, u = -0.4 y + r",
    a=_poly([0.95 * np.exp(0.4j), 0.95 * np.exp(-0.4j)]),
    b=(0.0, 0.5, -0.25),
    c=_poly([0.5]),
    gain=0.4,
)


def simulate(loop: ClosedLoop, samples: int, seed: int):
    """(u, y) of `samples` closed-loop samples; deterministic in (loop, samples, seed)."""
    assert np.all(np.abs(loop.closed_loop_poles()) < 1), "feedback does not stabilize the plant"
    assert np.all(np.abs(loop.predictor_poles()) < 1), "predictor (roots of c) is not stable"
    rng = np.random.default_rng(seed)
    r = loop.r_std * rng.standard_normal(samples)
    e = loop.e_std * rng.standard_normal(samples)
    a, b, c = _pad(loop.a, loop.b, loop.c)
    den = a + loop.gain * b
    y = lfilter(b, den, r) + lfilter(c, den, e)
    u = -loop.gain * y + r
    return u, y


def write_csv(path, u, y, dt=0.01, digits=17):
    """Header `t,u,y`, t = k·dt with 2 decimals (exact for dt = 0.01). digits = 17 round-trips
    every double, so a reader of the file gets exactly the arrays in memory."""
    assert abs(dt - 0.01) < 1e-15, "t is written with 2 decimals"
    n = len(u)
    chunk = 1_000_000
    with open(path, "w") as fh:
        fh.write("t,u,y\n")
        for s in range(0, n, chunk):
            k = np.arange(s, min(n, s + chunk))
            block = np.column_stack([k * dt, u[k], y[k]])
            np.savetxt(fh, block, fmt=["%.2f", f"%.{digits}g", f"%.{digits}g"], delimiter=",")


def main():
    ap = argparse.ArgumentParser(description="write seeded closed-loop data (header t,u,y)")
    ap.add_argument("--samples", type=int, required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--plant", choices=["4", "2"], default="4")
    ap.add_argument("--digits", type=int, default=17, help="significant digits of u and y")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    loop = PLANT4 if args.plant == "4" else PLANT2
    u, y = simulate(loop, args.samples, args.seed)
    write_csv(args.out, u, y, digits=args.digits)
    print(f"wrote {args.samples} samples of '{loop.name}' (seed {args.seed}) to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
