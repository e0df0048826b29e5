"""Independent reference computations in numpy/scipy for the tests: the paper's closed forms,
closed loops, gains from scipy's Riccati solvers, a numpy simulation and runtime.

Nothing here calls the package: each function takes plain matrices, so that every test compares
what ``washout`` returns with a computation that does not share its code.
"""

import pathlib

import numpy as np
import scipy.linalg as sl
from scipy.optimize import linear_sum_assignment

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
CLOSED_LOOP_CSV = EXAMPLES / "closed_loop.csv"


def rel(got, want):
    """Largest absolute difference relative to the size of `want` (max |want|, at least tiny)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (got.shape, want.shape)
    if want.size == 0:
        return 0.0
    return float(np.max(np.abs(got - want)) / max(np.max(np.abs(want)), 1e-300))


def pole_distance(got, want):
    """Largest distance between two lists of complex numbers after the best pairing (Hungarian
    assignment), relative to max(1, |want|)."""
    got = np.asarray(got, dtype=complex).ravel()
    want = np.asarray(want, dtype=complex).ravel()
    assert got.size == want.size, (got, want)
    if got.size == 0:
        return 0.0
    cost = np.abs(got[:, None] - want[None, :])
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].max() / max(1.0, np.abs(want).max()))


def same_spectrum(got, want, tol=1e-9):
    """Two lists of eigenvalues agree: their monic polynomials to `tol` relative to the largest
    coefficient (robust where eigenvalues are repeated and move by ~sqrt(eps)), and the values
    themselves to sqrt(tol)·10."""
    pg, pw = np.poly(np.asarray(got, dtype=complex)), np.poly(np.asarray(want, dtype=complex))
    return rel(pg, pw) < tol and pole_distance(got, want) < 10 * np.sqrt(tol)


def remark1(a, b, c, d, f, l):
    """Remark 1 (discrete time): R = I − A + L D F,
    Â = I − (I − A − BF) R⁻¹ (I − A − LC), B̂ = −(I − A − BF) R⁻¹ L,
    Ĉ = F R⁻¹ (I − A − LC), D̂ = F R⁻¹ L."""
    n = a.shape[0]
    i = np.eye(n)
    ri = np.linalg.inv(i - a + l @ d @ f)
    p = i - a - b @ f
    o = i - a - l @ c
    return i - p @ ri @ o, -p @ ri @ l, f @ ri @ o, f @ ri @ l


def theorem1(a, b, c, d, f, l):
    """Theorem 1 (continuous time), the closed form (21): R₄ = A − L D F,
    Â = (A + BF) R₄⁻¹ (A + LC), B̂ = −(A + BF) R₄⁻¹ L, Ĉ = F R₄⁻¹ (A + LC), D̂ = −F R₄⁻¹ L.
    (Remark 1 with I − X replaced by −X: z = 1 becomes s = 0.)"""
    ri = np.linalg.inv(a - l @ d @ f)
    p = a + b @ f
    o = a + l @ c
    return p @ ri @ o, -p @ ri @ l, f @ ri @ o, -f @ ri @ l


def closed_loop(plant, ctrl):
    """State matrix of the plant (A, B, C, D) with the controller (Â, B̂, Ĉ, D̂) in positive
    feedback u = K y: y = C x + D u, u = Ĉ ξ + D̂ y, so u = E (D̂ C x + Ĉ ξ) with
    E = (I − D̂ D)⁻¹, and the state [x; ξ]."""
    a, b, c, d = plant
    ah, bh, ch, dh = ctrl
    r = b.shape[1]
    e = np.linalg.inv(np.eye(r) - dh @ d)
    ux = e @ dh @ c  # u in terms of x
    uxi = e @ ch  # u in terms of ξ
    top = np.hstack([a + b @ ux, b @ uxi])
    bottom = np.hstack([bh @ (c + d @ ux), ah + bh @ d @ uxi])
    return np.vstack([top, bottom])


def transfer(a, b, c, d, z):
    """D + C (zI − A)⁻¹ B at the complex point z (z = 1 or s = 0 for the steady-state gain)."""
    n = a.shape[0]
    if n == 0:
        return d.astype(complex)
    return d + c @ np.linalg.solve(z * np.eye(n) - a, b.astype(complex))


def steady_state_gain(a, b, c, d, discrete):
    """K(1) in discrete time, K(0) in continuous time, in real arithmetic."""
    n = a.shape[0]
    m = np.eye(n) - a if discrete else -a
    return d + c @ np.linalg.solve(m, b)


def blocking_scale(a, b, c, d, discrete):
    """The size of the terms that cancel in K(1) = D + C (I − A)⁻¹ B: |D| + |C (I − A)⁻¹ B|
    (entrywise max), the scale a residual is judged against."""
    n = a.shape[0]
    m = np.eye(n) - a if discrete else -a
    return np.abs(d).max() + np.abs(c @ np.linalg.solve(m, b)).max()


def markov(a, b, c, count):
    """C Aⁱ B for i = 0..count−1, stacked: invariant under a change of state basis."""
    out = []
    ai = np.eye(a.shape[0])
    for _ in range(count):
        out.append(c @ ai @ b)
        ai = ai @ a
    return np.array(out)


def simulate(a, b, c, d, u, x0=None):
    """x⁺ = A x + B u, y = C x + D u by a plain loop; u of shape (N, r)."""
    x = np.zeros(a.shape[0]) if x0 is None else np.asarray(x0, dtype=float).copy()
    y = np.zeros((u.shape[0], c.shape[0]))
    for k in range(u.shape[0]):
        y[k] = c @ x + d @ u[k]
        x = a @ x + b @ u[k]
    return y


def dlqr(a, b, q, r):
    """F (A + BF stable) of the discrete LQR from scipy's DARE: F = −(R + BᵀXB)⁻¹ BᵀXA."""
    x = sl.solve_discrete_are(a, b, q, r)
    return -np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)


def lqr(a, b, q, r):
    """F of the continuous LQR from scipy's CARE: F = −R⁻¹ BᵀX."""
    x = sl.solve_continuous_are(a, b, q, r)
    return -np.linalg.solve(r, b.T @ x)


def dkalman_predictor(a, c, qn, rn):
    """L (A + LC stable) of the steady-state discrete Kalman *predictor*, process noise on the
    state: P = DARE(Aᵀ, Cᵀ, Qn, Rn) (a-priori covariance), L = −A P Cᵀ (C P Cᵀ + Rn)⁻¹."""
    p = sl.solve_discrete_are(a.T, c.T, qn, rn)
    return -a @ p @ c.T @ np.linalg.inv(c @ p @ c.T + rn)


def kalman(a, c, qn, rn):
    """L of the continuous Kalman filter: P = CARE(Aᵀ, Cᵀ, Qn, Rn), L = −P Cᵀ Rn⁻¹."""
    p = sl.solve_continuous_are(a.T, c.T, qn, rn)
    return -p @ c.T @ np.linalg.inv(rn)


def continuous_damping(z, dt):
    """(ωn, ζ) of a discrete pole z through s = ln(z)/dt (of a continuous pole when dt is None)."""
    s = complex(z) if dt is None else np.log(complex(z)) / dt
    wn = abs(s)
    return wn, (-s.real / wn if wn > 0 else 1.0)


class RuntimeReference:
    """The documented behaviour of `washout.Runtime` written out in numpy: support starts off;
    switching on sets the state to the steady state w = (I − Â)⁻¹ B̂ y of the current
    measurement (bumpless) and fades the output in with the raised cosine
    g = ½ − ½ cos(π φ), φ rising by dt/fade_s per sample; off fades it out the same way, then
    idles (u = 0); a non-finite measurement gives u = 0, holds the state and re-engages
    bumplessly on the next finite sample."""

    def __init__(self, a, b, c, d, dt, fade_s):
        self.a, self.b, self.c, self.d = a, b, c, d
        self.step_size = 1.0 if fade_s == 0 else min(dt / fade_s, 1.0)
        self.wss = np.linalg.solve(np.eye(a.shape[0]) - a, b)
        self.w = np.zeros(a.shape[0])
        self.fade = 0.0
        self.on = False
        self.active = False
        self.needs_init = True
        self.gain = 0.0

    def set_support(self, on):
        if on and not self.active:
            self.needs_init = True
        self.on = on

    def step(self, y):
        y = np.asarray(y, dtype=float)
        if not np.all(np.isfinite(y)):
            self.fade, self.active, self.needs_init, self.gain = 0.0, False, True, 0.0
            return np.zeros(self.c.shape[0])
        if self.on and not self.active:
            if self.needs_init:
                self.w = self.wss @ y
                self.needs_init = False
            self.active = True
        if not self.active:
            self.gain = 0.0
            return np.zeros(self.c.shape[0])
        u = self.c @ self.w + self.d @ y
        self.w = self.a @ self.w + self.b @ y
        if not (self.on and self.fade >= 1.0):
            self.fade = min(self.fade + self.step_size, 1.0) if self.on else max(self.fade - self.step_size, 0.0)
            g = 1.0 if self.fade >= 1.0 else 0.5 - 0.5 * np.cos(np.pi * self.fade)
            u = g * u
            self.gain = g
        if not self.on and self.fade == 0.0:
            self.active, self.needs_init = False, True
        return u
