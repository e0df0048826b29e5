"""washout.design against independent computations: the closed loop built in numpy from the plant
and the controller (positive feedback u = K y) has the requested poles, K(1) = 0 (K(0) = 0) by
C (I − A)⁻¹ B + D, Remark 1 / Theorem 1 from .f and .l reproduce the controller, the LQR and
Kalman gains equal scipy's Riccati solutions and python-control's, the modal design keeps the
modes it should keep, the H2 report's cost equals a Lyapunov computation, the diagnostics equal
a frequency sweep and the closed-loop stability boundary."""

import numpy as np
import pytest

import control
import scipy.linalg as sl

import washout
from reference import (
    blocking_scale,
    closed_loop,
    continuous_damping,
    dkalman_predictor,
    dlqr,
    kalman,
    lqr,
    pole_distance,
    rel,
    same_spectrum,
    remark1,
    steady_state_gain,
    theorem1,
    transfer,
)


def matrices(s):
    return s.a, s.b, s.c, s.d


def check_washout_design(plant, k, state_poles=None, observer_poles=None):
    """Everything a full-order washout design must satisfy, computed in numpy."""
    a, b, c, d = matrices(plant)
    discrete = plant.dt is not None
    stable = (lambda p: np.abs(p) < 1) if discrete else (lambda p: np.real(p) < 0)
    n, r, m = plant.nstates, plant.ninputs, plant.noutputs
    # Shapes: u = K y, n states, same time domain.
    assert (k.nstates, k.ninputs, k.noutputs) == (n, m, r)
    assert k.dt == plant.dt
    f, l = k.f, k.l
    assert f.shape == (r, n) and l.shape == (n, m)
    # F and L place what was asked, and are stabilizing.
    eig_f = np.linalg.eigvals(a + b @ f)
    eig_l = np.linalg.eigvals(a + l @ c)
    assert np.all(stable(eig_f)) and np.all(stable(eig_l))
    if state_poles is not None:
        assert pole_distance(eig_f, state_poles) < 1e-8
    if observer_poles is not None:
        assert pole_distance(eig_l, observer_poles) < 1e-8
    # The closed form of the paper from F and L reproduces the controller.
    form = remark1 if discrete else theorem1
    for got, want in zip(matrices(k), form(a, b, c, d, f, l)):
        assert rel(got, want) < 1e-9
    # The closed loop built independently has eig(A + BF) ∪ eig(A + LC).
    acl = closed_loop(matrices(plant), matrices(k))
    eig_cl = np.linalg.eigvals(acl)
    assert same_spectrum(eig_cl, np.concatenate([eig_f, eig_l]))
    if state_poles is not None and observer_poles is not None:
        assert pole_distance(eig_cl, np.concatenate([state_poles, observer_poles])) < 1e-7
    # The steady-state blocking zero: K(1) = 0 (discrete) or K(0) = 0 (continuous), relative
    # to the size of the terms that cancel.
    k1 = steady_state_gain(*matrices(k), discrete)
    assert np.abs(k1).max() < 1e-9 * blocking_scale(*matrices(k), discrete)
    assert washout.is_washout(k)
    np.testing.assert_allclose(k.dc_gain(), k1, atol=1e-9 * blocking_scale(*matrices(k), discrete))
    # The diagnostics agree with numpy.
    diag = k.diagnostics
    assert diag.closed_loop_stable
    assert same_spectrum(diag.closed_loop_poles, eig_cl)
    assert pole_distance(diag.controller_poles, np.linalg.eigvals(k.a)) < 1e-9
    assert pole_distance(diag.predicted_poles, np.concatenate([eig_f, eig_l])) < 1e-9
    assert diag.blocking_residual <= 1e-9 * blocking_scale(*matrices(k), discrete)
    return eig_cl


POLE_CASES = {
    "pendulum, real poles": ("pendulum", [0.9, 0.85], [0.8, 0.75]),
    "pendulum, complex poles": ("pendulum", [0.8 + 0.2j, 0.8 - 0.2j], [0.6 + 0.1j, 0.6 - 0.1j]),
    "mimo": ("mimo", [0.9, 0.91, 0.8 + 0.1j, 0.8 - 0.1j], [0.7, 0.71, 0.6 + 0.2j, 0.6 - 0.2j]),
    "feedthrough D != 0": ("feedthrough_plant", [0.2, 0.3, 0.4], [0.1, 0.15, -0.2]),
    "pendulum, continuous": ("pendulum_ct", [-3.0, -4.0], [-5.0, -6.0]),
    "pendulum, continuous, complex": ("pendulum_ct", [-3 + 2j, -3 - 2j], [-6 + 1j, -6 - 1j]),
    "continuous, D != 0": ("feedthrough_plant_ct", [-1.0, -2.0, -2.5], [-3.0, -3.5, -4.0]),
}


@pytest.mark.parametrize("case", list(POLE_CASES))
def test_pole_design_against_numpy(case, request):
    name, sp, op = POLE_CASES[case]
    plant = request.getfixturevalue(name)
    k = washout.design(plant, np.array(sp), np.array(op))
    assert isinstance(k, washout.Controller) and isinstance(k, washout.StateSpace)
    assert k.method == "poles"
    check_washout_design(plant, k, np.array(sp, dtype=complex), np.array(op, dtype=complex))


def test_pole_lists_may_be_plain_python_lists(pendulum):
    k1 = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    k2 = washout.design(pendulum, np.array([0.9, 0.85], dtype=complex), (0.8, 0.75), method="poles")
    for x, y in zip(matrices(k1), matrices(k2)):
        np.testing.assert_array_equal(x, y)


def test_continuous_controller_blocks_at_s_equals_zero_not_z_equals_one(pendulum_ct):
    k = washout.design(pendulum_ct, [-3.0, -4.0], [-5.0, -6.0])
    assert k.dt is None
    k0 = transfer(*matrices(k), 0.0)
    assert np.abs(k0).max() < 1e-9 * blocking_scale(*matrices(k), False)
    # Not a discrete blocking zero: K(s = 1) is far from 0.
    assert np.abs(transfer(*matrices(k), 1.0)).max() > 1e-3


def test_the_checks_reject_a_conventional_observer_based_controller(pendulum):
    # The same F and L in the conventional controller u = F x̂, x̂⁺ = (A + BF + LC) x̂ − L y:
    # the closed loop has the same poles, but K(1) ≠ 0, so the checks above must fail on it.
    k = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    a, b, c, _ = matrices(pendulum)
    conv = washout.StateSpace(a + b @ k.f + k.l @ c, -k.l, k.f, np.zeros((1, 1)), dt=pendulum.dt)
    acl = closed_loop(matrices(pendulum), matrices(conv))
    assert pole_distance(np.linalg.eigvals(acl), [0.9, 0.85, 0.8, 0.75]) < 1e-8
    k1 = steady_state_gain(*matrices(conv), True)
    assert np.abs(k1).max() > 1e-3 * blocking_scale(*matrices(conv), True)
    assert not washout.is_washout(conv)
    assert washout.diagnose(pendulum, conv).blocking_residual > 1e-3


# ---------------------------------------------------------------- LQR / Kalman against scipy

LQR_WEIGHTS = [
    dict(),
    dict(state_weight=2.0, output_weight=3.0, input_weight=0.5, process_noise=0.7, measurement_noise=0.3),
    dict(state_weight=0.0, output_weight=10.0, input_weight=2.0, process_noise=5.0, measurement_noise=0.01),
]


@pytest.mark.parametrize("weights", LQR_WEIGHTS, ids=["defaults", "weights", "output weight only"])
@pytest.mark.parametrize("name", ["pendulum", "mimo", "feedthrough_plant", "pendulum_ct", "feedthrough_plant_ct"])
def test_lqr_and_kalman_gains_equal_scipy(name, weights, request):
    plant = request.getfixturevalue(name)
    a, b, c, d = matrices(plant)
    n, r, m = plant.nstates, plant.ninputs, plant.noutputs
    w = dict(state_weight=1.0, output_weight=0.0, input_weight=1.0, process_noise=1.0, measurement_noise=1.0)
    w.update(weights)
    q = w["state_weight"] * np.eye(n) + w["output_weight"] * (c.T @ c)
    rr = w["input_weight"] * np.eye(r)
    qn = w["process_noise"] * np.eye(n)
    rn = w["measurement_noise"] * np.eye(m)
    k = washout.design(plant, method="lqr", **weights)
    assert k.method == "lqr"
    if plant.dt is not None:
        f_ref, l_ref = dlqr(a, b, q, rr), dkalman_predictor(a, c, qn, rn)
        # python-control: dlqr returns K = −F, dlqe the predictor gain −L.
        f_ctl = -control.dlqr(a, b, q, rr)[0]
        l_ctl = -control.dlqe(a, np.eye(n), c, qn, rn)[0]
    else:
        f_ref, l_ref = lqr(a, b, q, rr), kalman(a, c, qn, rn)
        f_ctl = -control.lqr(a, b, q, rr)[0]
        l_ctl = -control.lqe(a, np.eye(n), c, qn, rn)[0]
    assert rel(k.f, f_ref) < 1e-9
    assert rel(k.l, l_ref) < 1e-9
    assert rel(k.f, f_ctl) < 1e-9
    assert rel(k.l, l_ctl) < 1e-9
    check_washout_design(plant, k)


def test_default_method_is_lqr_with_unit_weights(mimo):
    k = washout.design(mimo)
    assert k.method == "lqr"
    a, b, c, _ = matrices(mimo)
    assert rel(k.f, dlqr(a, b, np.eye(4), np.eye(2))) < 1e-9
    assert rel(k.l, dkalman_predictor(a, c, np.eye(4), np.eye(2))) < 1e-9


def test_kalman_gain_is_the_predictor_not_the_filter_gain(pendulum):
    # The predictor gain A P Cᵀ (C P Cᵀ + R)⁻¹ and the filter gain P Cᵀ (C P Cᵀ + R)⁻¹ differ by
    # A; the design must use the predictor (A + LC is the a-priori error dynamics).
    a, c = pendulum.a, pendulum.c
    k = washout.design(pendulum, method="lqr", process_noise=2.0, measurement_noise=0.5)
    p = sl.solve_discrete_are(a.T, c.T, 2.0 * np.eye(2), 0.5 * np.eye(1))
    filter_gain = -p @ c.T @ np.linalg.inv(c @ p @ c.T + 0.5)
    assert rel(k.l, a @ filter_gain) < 1e-9
    assert rel(k.l, filter_gain) > 1e-3


# ---------------------------------------------------------------- modal design


@pytest.fixture
def slow_mode_plant():
    """A discrete plant with a slow mode at z = 0.99 (within keep = 0.03 of z = 1), a lightly
    damped pair 0.97 e^{±0.4j} and an unstable mode at 1.05, in a dense basis; 2 in, 2 out."""
    rng = np.random.default_rng(3)
    p = 0.97 * np.exp(0.4j)
    a0 = np.zeros((4, 4))
    a0[0, 0] = 0.99
    a0[1:3, 1:3] = [[p.real, p.imag], [-p.imag, p.real]]
    a0[3, 3] = 1.05
    t = np.eye(4) + 0.3 * rng.standard_normal((4, 4))
    a = t @ a0 @ np.linalg.inv(t)
    b = rng.standard_normal((4, 2))
    c = rng.standard_normal((2, 4))
    return washout.StateSpace(a, b, c, np.zeros((2, 2)), dt=0.02)


def test_modal_design_keeps_the_slow_mode_and_moves_the_others(slow_mode_plant):
    plant = slow_mode_plant
    a, b, c, _ = matrices(plant)
    k = washout.design(plant, method="modal")
    assert k.method == "modal"
    eig_cl = check_washout_design(plant, k)
    for m in [a + b @ k.f, a + k.l @ c]:
        e = np.linalg.eigvals(m)
        assert np.min(np.abs(e - 0.99)) < 1e-9, e  # kept exactly
        assert np.all(np.abs(e - 1.05) > 1e-3), e  # the unstable mode moved
        assert np.all(np.abs(e - 0.97 * np.exp(0.4j)) > 1e-3), e  # the pair moved
    assert np.min(np.abs(eig_cl - 0.99)) < 1e-8


def test_modal_design_with_a_larger_keep_keeps_the_pair_too(slow_mode_plant):
    # |1 − 0.97 e^{0.4j}| ≈ 0.39: with keep = 0.5 the pair stays, the unstable mode still moves.
    plant = slow_mode_plant
    a, b = plant.a, plant.b
    k = washout.design(plant, method="modal", keep=0.5)
    check_washout_design(plant, k)
    e = np.linalg.eigvals(a + b @ k.f)
    p = 0.97 * np.exp(0.4j)
    for want in [0.99, p, np.conj(p)]:
        assert np.min(np.abs(e - want)) < 1e-8, e
    assert np.all(np.abs(e - 1.05) > 1e-3)


def test_modal_zeta_raises_damping_and_keeps_natural_frequency(mimo):
    # The two lightly damped pairs of the two-cart plant are moved to ζ = 0.5 at the same ωn.
    dt = mimo.dt
    plant_modes = [continuous_damping(z, dt) for z in np.linalg.eigvals(mimo.a)]
    assert all(zeta < 0.5 for _, zeta in plant_modes)
    k = washout.design(mimo, method="modal", zeta=0.5)
    check_washout_design(mimo, k)
    for m in [mimo.a + mimo.b @ k.f, mimo.a + k.l @ mimo.c]:
        for z in np.linalg.eigvals(m):
            wn, zeta = continuous_damping(z, dt)
            assert zeta >= 0.5 - 1e-6
            assert min(abs(wn - w0) / w0 for w0, _ in plant_modes) < 1e-6


def test_modal_max_damping_moves_only_the_lightly_damped_modes():
    # Poles 0.5 (ζ = 1, kept by max_damping = 0.3) and the pair 0.95 e^{±0.5j} (ζ ≈ 0.1, moved).
    p = 0.95 * np.exp(0.5j)
    a = np.array([[0.5, 0.0, 0.0], [0.0, p.real, p.imag], [0.0, -p.imag, p.real]])
    b = np.array([[1.0], [0.5], [1.0]])
    c = np.array([[1.0, 1.0, 0.3]])
    plant = washout.StateSpace(a, b, c, np.zeros((1, 1)), dt=0.02)
    k = washout.design(plant, method="modal", zeta=0.6, max_damping=0.3)
    check_washout_design(plant, k)
    e = np.linalg.eigvals(a + b @ k.f)
    assert np.min(np.abs(e - 0.5)) < 1e-9
    assert np.all(np.abs(e - p) > 1e-3)


# ---------------------------------------------------------------- H2 on an identified model


def h2_cost(model, k, rho):
    """J = var y + ρ var u of the innovation model x⁺ = Ax + Bu + Ke, y = Cx + Du + e,
    E[eeᵀ] = Σ, in closed loop with u = K y, by the discrete Lyapunov equation (scipy)."""
    a, b, c, d = matrices(model)
    kk, sigma = model.k, model.noise_cov
    ah, bh, ch, dh = matrices(k)
    assert np.all(d == 0)
    nk = ah.shape[0]
    acl = np.block([[a + b @ dh @ c, b @ ch], [bh @ c, ah]])
    g = np.vstack([b @ dh + kk, bh])
    p = sl.solve_discrete_lyapunov(acl, g @ sigma @ g.T)
    cy = np.hstack([c, np.zeros((c.shape[0], nk))])
    cu = np.hstack([dh @ c, ch])
    var_y = np.trace(cy @ p @ cy.T + sigma)
    var_u = np.trace(cu @ p @ cu.T + dh @ sigma @ dh.T)
    return var_y, var_u


def test_h2_design_cost_equals_a_lyapunov_computation(identified, h2_controller):
    k = h2_controller
    assert k.method == "h2"
    check_washout_design(identified, k)
    h = k.h2
    rho = washout.EFFORT_WEIGHT
    assert h.effort_weight == rho
    assert h.blocking == "single"
    var_y, var_u = h2_cost(identified, k, rho)
    assert abs(h.output_variance - var_y) < 1e-8 * var_y
    assert abs(h.effort_variance - var_u) < 1e-8 * var_u
    assert abs(h.cost - (var_y + rho * var_u)) < 1e-8 * h.cost
    # The optimum is no worse than the start it descended from and than the modal design.
    used = [s for s in h.starts if s.cost is not None]
    assert used and h.start in [s.name for s in used]
    assert all(h.cost <= s.start_cost * (1 + 1e-12) for s in used)
    if h.modal_cost is not None:
        assert h.cost <= h.modal_cost * (1 + 1e-12)
        modal = washout.design(identified, method="modal")
        mv_y, mv_u = h2_cost(identified, modal, rho)
        assert abs(h.modal_cost - (mv_y + rho * mv_u)) < 1e-8 * h.modal_cost


def test_h2_effort_weight_trades_output_for_effort(identified):
    cheap = washout.design(identified, method="h2", effort_weight=0.01)
    dear = washout.design(identified, method="h2", effort_weight=1.0)
    vy_c, vu_c = h2_cost(identified, cheap, 0.01)
    vy_d, vu_d = h2_cost(identified, dear, 1.0)
    assert vu_d < vu_c and vy_d > vy_c
    assert abs(cheap.h2.cost - (vy_c + 0.01 * vu_c)) < 1e-8 * cheap.h2.cost
    assert abs(dear.h2.cost - (vy_d + vu_d)) < 1e-8 * dear.h2.cost


def test_h2_double_blocking_zero(identified, h2_controller):
    k = washout.design(identified, method="h2", blocking="double")
    n, m = identified.nstates, identified.noutputs
    assert k.h2.blocking == "double"
    assert k.nstates == n + m
    ah, bh, ch, dh = matrices(k)
    # K(1) = D̂ + Ĉ (I − Â)⁻¹ B̂ = 0 and K'(1) = −Ĉ (I − Â)⁻² B̂ = 0, relative to the terms.
    assert np.abs(steady_state_gain(ah, bh, ch, dh, True)).max() < 1e-9 * blocking_scale(ah, bh, ch, dh, True)
    ima = np.eye(k.nstates) - ah
    x2 = np.linalg.solve(ima, np.linalg.solve(ima, bh))
    assert np.abs(ch @ x2).max() < 1e-8 * np.abs(ch).sum(axis=1).max() * np.abs(x2).max()
    # On the unit circle near z = 1 a double zero makes |K| fall 4x when the frequency halves
    # (a single one 2x).
    ratio = lambda kk: np.abs(transfer(*matrices(kk), np.exp(1e-5j))).max() / np.abs(
        transfer(*matrices(kk), np.exp(2e-5j))
    ).max()
    assert abs(ratio(k) - 0.25) < 1e-3
    assert abs(ratio(h2_controller) - 0.5) < 1e-3
    acl = closed_loop(matrices(identified), matrices(k))
    assert np.abs(np.linalg.eigvals(acl)).max() < 1
    var_y, var_u = h2_cost(identified, k, washout.EFFORT_WEIGHT)
    assert abs(k.h2.cost - (var_y + washout.EFFORT_WEIGHT * var_u)) < 1e-8 * k.h2.cost


# ---------------------------------------------------------------- diagnostics


def test_diagnostics_margins_against_a_frequency_sweep_and_the_stability_boundary(pendulum):
    k = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    d = k.diagnostics
    dt = pendulum.dt
    w = np.linspace(1e-4, np.pi / dt, 100001)
    loop = pendulum.freqresp(w)[0, 0] * k.freqresp(w)[0, 0]
    # Modulus margin min |1 − L| (positive feedback: the critical point is +1).
    ret = np.abs(1 - loop)
    assert abs(d.modulus_margin - ret.min()) < 1e-5 * ret.min()
    l_at = pendulum.freqresp([d.modulus_margin_freq])[0, 0, 0] * k.freqresp([d.modulus_margin_freq])[0, 0, 0]
    assert abs(abs(1 - l_at) - d.modulus_margin) < 1e-12
    # Peak controller gain over frequency.
    kmag = np.abs(k.freqresp(w)[0, 0])
    assert abs(d.peak_gain - kmag.max()) < 1e-6 * kmag.max()
    # Gain margins: the loop u = g K y is stable for g just inside (lower, upper), not outside.
    def radius(g):
        a, b, c, dd = matrices(k)
        return np.abs(np.linalg.eigvals(closed_loop(matrices(pendulum), (a, b, g * c, g * dd)))).max()

    lo, up = d.gain_margin_lower, d.gain_margin_upper
    assert lo < 1 < up
    assert radius(up * 0.999) < 1 < radius(up * 1.001)
    assert radius(lo * 1.001) < 1 < radius(lo * 0.999)
    # Phase margin at the crossover |L| = 1: the angle of L from +1.
    l_c = pendulum.freqresp([d.crossover_freq])[0, 0, 0] * k.freqresp([d.crossover_freq])[0, 0, 0]
    assert abs(abs(l_c) - 1) < 1e-4
    assert abs(abs(np.degrees(np.angle(l_c))) - d.phase_margin_deg) < 0.01


def test_diagnose_a_static_gain_that_is_not_a_washout_controller(pendulum):
    g = -30.0
    kg = washout.StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[g]]), dt=0.02)
    assert not washout.is_washout(kg)
    d = washout.diagnose(pendulum, kg)
    a, b, c, _ = matrices(pendulum)
    want = np.linalg.eigvals(a + g * b @ c)
    assert pole_distance(d.closed_loop_poles, want) < 1e-12
    assert d.closed_loop_stable == bool(np.all(np.abs(want) < 1))
    assert abs(d.blocking_residual - abs(g)) < 1e-12
    assert d.predicted_poles is None


def test_diagnose_a_designed_controller_equals_its_own_diagnostics(mimo):
    k = washout.design(mimo, method="lqr", state_weight=3.0)
    d = washout.diagnose(mimo, k)
    acl = closed_loop(matrices(mimo), matrices(k))
    assert pole_distance(d.closed_loop_poles, np.linalg.eigvals(acl)) < 1e-8
    assert pole_distance(d.predicted_poles, k.diagnostics.predicted_poles) < 1e-12
    assert abs(d.modulus_margin - k.diagnostics.modulus_margin) < 1e-12


def test_no_washout_controller_for_the_simulator_linearization_with_the_cart():
    # The 4-state linearization of the simulator (cart included) in continuous time.
    p = washout.ManualControlSystem.pendulum()
    assert p.dt is None and p.nstates == 4
    # It has a double pole at s = 0 (the cart), so no washout controller exists for it
    # (Theorem 1 needs A invertible).
    assert np.min(np.abs(np.linalg.eigvals(p.a))) < 1e-12
    with pytest.raises(washout.NumericalError):
        washout.design(p)
