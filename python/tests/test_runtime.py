"""washout.Runtime in plant loops simulated in numpy (the support input washes out whatever the
unknown offset, fades in and out in fade_s, is 0 on a NaN measurement), against a numpy
implementation of its documented behaviour; and washout.ManualControlSystem (seeded, stays up
without support for 20 s, reproducible, seed-dependent)."""

import numpy as np
import pytest

import washout
from reference import EXAMPLES, RuntimeReference, closed_loop, steady_state_gain


def run_loop(plant, rt, steps, y_offset, u_offset, x0=None):
    """The plant x⁺ = A x + B (u + u_offset), y = C x + y_offset (D = 0) driven by the runtime;
    returns u and y per step."""
    a, b, c = plant.a, plant.b, plant.c
    x = np.zeros(plant.nstates) if x0 is None else np.array(x0, dtype=float)
    us, ys = [], []
    for _ in range(steps):
        y = c @ x + y_offset
        u = rt.step(y)
        x = a @ x + b @ (u + u_offset)
        us.append(u.copy())
        ys.append(y)
    return np.array(us), np.array(ys)


@pytest.mark.parametrize("y_offset,u_offset", [(0.1, 0.05), (-0.3, 0.0), (0.0, -0.02)])
def test_support_input_washes_out_with_an_unknown_offset(pendulum, y_offset, u_offset):
    # The unstable pendulum held by the washout controller, with a constant measurement offset
    # (the unknown operating point) and a constant input disturbance.
    k = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    rt = washout.Runtime(k, fade_s=0.2)
    rt.set_support(True)
    us, ys = run_loop(pendulum, rt, 1500, np.array([y_offset]), np.array([u_offset]), x0=[0.05, 0.0])
    assert np.abs(us[-500:]).max() < 1e-6
    # Not trivially: support acted while the loop settled.
    assert np.abs(us).max() > 1e-2
    # The state settled where x = A x + B u_offset: u = 0 holds the plant with the offsets.
    x_ss = np.linalg.solve(np.eye(2) - pendulum.a, pendulum.b[:, 0] * u_offset)
    assert np.abs(ys[-1] - (pendulum.c @ x_ss + y_offset)).max() < 1e-6
    st = rt.status
    assert (st.fault, st.gain, st.faults, st.support) == (False, 1.0, 0, True)


def test_support_input_washes_out_on_a_mimo_plant(mimo):
    k = washout.design(mimo)
    rt = washout.Runtime(k, fade_s=0.1)
    rt.set_support(True)
    us, _ = run_loop(mimo, rt, 3000, np.array([0.2, -0.1]), np.array([0.01, 0.02]), x0=[0.01, 0, 0, 0])
    assert us.shape == (3000, 2)
    assert np.abs(us[-300:]).max() < 1e-6
    assert np.abs(us).max() > 1e-4


def test_runtime_equals_a_numpy_implementation(mimo):
    k = washout.design(mimo, method="lqr", state_weight=5.0)
    fade_s = 0.1
    rt = washout.Runtime(k, fade_s=fade_s)
    ref = RuntimeReference(k.a, k.b, k.c, k.d, mimo.dt, fade_s)
    rng = np.random.default_rng(0)
    ys = 0.3 + rng.standard_normal((400, 2))
    ys[150] = [np.nan, 0.0]
    ys[151] = [0.0, np.inf]
    schedule = {0: True, 60: False, 70: True, 120: False, 200: True, 330: False}
    for t, y in enumerate(ys):
        if t in schedule:
            rt.set_support(schedule[t])
            ref.set_support(schedule[t])
        u = rt.step(y)
        want = ref.step(y)
        np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12, err_msg=f"step {t}")
        assert rt.status.gain == pytest.approx(ref.gain, abs=1e-15), t
        assert rt.status.fault == (not np.all(np.isfinite(y)))
    assert rt.status.faults == 2


def test_fade_in_and_out_follow_the_raised_cosine(stable_plant):
    dt, fade_s = stable_plant.dt, 0.3
    steps = round(fade_s / dt)  # 15
    k = washout.design(stable_plant, method="lqr")
    rt = washout.Runtime(k, fade_s=fade_s)
    # Support starts off: u = 0 and gain 0.
    us, _ = run_loop(stable_plant, rt, 10, np.array([0.4]), np.array([0.0]), x0=[0.3, 0.1, 0.0])
    assert np.all(us == 0) and rt.status.gain == 0 and not rt.status.support
    rt.set_support(True)
    gains = []
    for _ in range(steps + 5):
        rt.step(np.array([0.4 + 0.1 * np.sin(len(gains))]))
        gains.append(rt.status.gain)
    want = [0.5 - 0.5 * np.cos(np.pi * min((i + 1) / steps, 1.0)) for i in range(steps + 5)]
    np.testing.assert_allclose(gains, want, atol=1e-12)
    assert gains[steps - 2] < 1 and gains[steps - 1] == 1.0
    # Off: the gain falls to 0 in fade_s, then u is exactly 0.
    rt.set_support(False)
    gains, us = [], []
    for i in range(steps + 20):
        us.append(rt.step(np.array([0.4 + 0.1 * np.cos(i)]))[0])
        gains.append(rt.status.gain)
    want = [0.5 - 0.5 * np.cos(np.pi * max(1 - (i + 1) / steps, 0.0)) for i in range(steps + 20)]
    np.testing.assert_allclose(gains, want, atol=1e-12)
    assert gains[steps - 2] > 0 and gains[steps - 1] == 0.0
    assert all(u == 0.0 for u in us[steps - 1:])
    assert not rt.status.support


def test_bumpless_engagement_on_a_running_plant(stable_plant):
    # Switching on in the middle of a constant measurement gives u = 0 at once (the state starts
    # at the washout steady state), and then u stays 0 while y stays constant.
    k = washout.design(stable_plant, method="modal", zeta=0.5)
    assert k.is_stable()  # else rounding errors grow in open loop
    rt = washout.Runtime(k, fade_s=0.0)
    for _ in range(5):
        rt.step(np.array([1.7]))
    rt.set_support(True)
    us = np.array([rt.step(np.array([1.7]))[0] for _ in range(50)])
    scale = np.abs(k.d).max() * 1.7 + np.abs(k.c).max() * np.abs(np.linalg.solve(np.eye(3) - k.a, k.b)).max() * 1.7
    assert np.abs(us).max() < 1e-12 * scale
    assert rt.status.gain == 1.0  # fade_s = 0: on at once
    # A step in y gives the controller's D̂ at once (gain 1), and washes out.
    u0 = rt.step(np.array([2.7]))[0]
    assert abs(u0 - k.d[0, 0] * 1.0) < 1e-12 * scale
    for _ in range(400):
        u = rt.step(np.array([2.7]))[0]
    assert abs(u) < 1e-9 * scale
    # K(1) = 0 is what makes that so.
    assert abs(steady_state_gain(k.a, k.b, k.c, k.d, True)[0, 0]) < 1e-9 * scale


def test_nan_measurement_gives_zero_and_a_fault_then_recovers(pendulum):
    k = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    rt = washout.Runtime(k, fade_s=0.1)
    rt.set_support(True)
    us, _ = run_loop(pendulum, rt, 50, np.array([0.1]), np.array([0.0]), x0=[0.02, 0.0])
    assert np.abs(us).max() > 0
    for bad in [np.nan, np.inf, -np.inf]:
        u = rt.step(np.array([bad]))
        assert u.shape == (1,) and u[0] == 0.0
        st = rt.status
        assert st.fault and st.gain == 0.0 and st.support
    assert rt.status.faults == 3
    # The next finite sample re-engages bumplessly and fades in again.
    u = rt.step(np.array([0.3]))
    assert not rt.status.fault and 0 < rt.status.gain < 1
    assert abs(u[0]) < 1e-9 * np.abs(k.c).max()
    assert rt.status.faults == 3


def test_reset_and_set_fade(stable_plant):
    k = washout.design(stable_plant, method="lqr")
    rt = washout.Runtime(k, fade_s=1.0)
    rt.set_support(True)
    for i in range(100):
        rt.step(np.array([np.sin(0.1 * i)]))
    assert rt.status.gain == 1.0
    rt.reset()
    rt.set_fade(0.0)
    rt.step(np.array([0.2]))
    # After a reset the gain starts from 0 again; with fade 0 it is 1 at once.
    assert rt.status.gain == 1.0 and rt.status.support
    rt.set_fade(0.04)  # two samples
    rt.set_support(False)
    rt.step(np.array([0.2]))
    assert rt.status.gain == pytest.approx(0.5)
    rt.step(np.array([0.2]))
    assert rt.status.gain == 0.0
    assert (rt.ninputs, rt.noutputs) == (1, 1)


@pytest.mark.parametrize(
    "y",
    [0.4, [0.4], (0.4,), np.array([0.4]), np.array([0.4], dtype=np.float32), np.float64(0.4), np.array([1, 0.4])[1:]],
    ids=["float", "list", "tuple", "array", "float32", "numpy scalar", "strided view"],
)
def test_step_accepts_floats_sequences_and_arrays(stable_plant, y):
    k = washout.design(stable_plant, method="lqr")
    want, got = washout.Runtime(k, fade_s=0.0), washout.Runtime(k, fade_s=0.0)
    for rt in (want, got):
        rt.set_support(True)
        rt.step(np.array([0.1]))
    np.testing.assert_allclose(got.step(y), want.step(np.array([float(np.asarray(y, dtype=float).ravel()[0])])), rtol=1e-7)


def test_a_non_washout_controller_in_the_runtime_does_not_wash_out(stable_plant):
    # The property is the controller's, not the runtime's: a static gain keeps u = g y.
    g = 0.05
    kg = washout.StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[g]]), dt=0.02)
    rt = washout.Runtime(kg, fade_s=0.0)
    rt.set_support(True)
    us, ys = run_loop(stable_plant, rt, 500, np.array([0.3]), np.array([0.0]))
    assert abs(us[-1, 0] - g * ys[-1, 0]) < 1e-12
    assert abs(us[-1, 0]) > 0.01
    acl = closed_loop((stable_plant.a, stable_plant.b, stable_plant.c, stable_plant.d), (kg.a, kg.b, kg.c, kg.d))
    assert np.abs(np.linalg.eigvals(acl)).max() < 1


# ---------------------------------------------------------------- the manual control system

SECONDS = 20.0


def run_manual(seed, alpha=0.05, u=0.0, seconds=SECONDS, **kw):
    s = washout.ManualControlSystem(alpha=alpha, seed=seed, **kw)
    steps = round(seconds / s.dt)
    theta, v, fell = np.zeros(steps), np.zeros(steps), False
    for i in range(steps):
        theta[i] = s.step(u)
        v[i] = s.v
        fell = fell or s.fallen
    return s, theta, v, fell


def test_the_operator_alone_keeps_the_pendulum_up_for_20_s():
    s, theta, v, fell = run_manual(seed=1)
    assert not fell and not s.fallen
    assert np.all(np.isfinite(theta))
    assert np.abs(theta - s.alpha).max() < 0.6
    # The operator really works: its force varies around the holding force.
    assert v.std() > 1e-3
    assert len(s.state) == 4 and s.theta == theta[-1] and s.dt == 0.02


def test_the_manual_control_system_is_reproducible_and_seeded():
    _, t1, v1, _ = run_manual(seed=5, seconds=5)
    _, t2, v2, _ = run_manual(seed=5, seconds=5)
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(v1, v2)
    _, t3, v3, _ = run_manual(seed=6, seconds=5)
    assert np.abs(t1 - t3).max() > 1e-6 and np.abs(v1 - v3).max() > 1e-6


def test_operator_parameters_change_the_run():
    _, t1, _, _ = run_manual(seed=2, seconds=5)
    _, t2, _, _ = run_manual(seed=2, seconds=5, operator={"remnant_std": 0.0, "tremor_amp": 0.0})
    assert np.abs(t1 - t2).max() > 1e-6
    # An empty dict is the default operator.
    _, t3, _, _ = run_manual(seed=2, seconds=5, operator={})
    np.testing.assert_array_equal(t1, t3)


def supported_run(controller, alpha, seed, seconds):
    rt = washout.Runtime(controller, fade_s=0.5)
    rt.set_support(True)
    s = washout.ManualControlSystem(alpha=alpha, seed=seed)
    steps = round(seconds / s.dt)
    us = np.zeros(steps)
    theta = s.theta
    for i in range(steps):
        us[i] = rt.step(theta)[0]
        theta = s.step(us[i])
        assert not s.fallen, f"fell at {i * s.dt:.2f} s"
    assert rt.status.faults == 0
    return us


def test_identified_washout_support_on_the_manual_control_system_has_no_bias():
    # Section IV in small: 20 s of manual control with a 0.05 N white excitation, SSARX
    # (order 4, past 40, future 20), a modal LQG washout design; then 60 s with support. The
    # support input averages to ~0 although the controller does not know α, while the
    # conventional observer-based controller u = F x̂ built in numpy from the same F and L
    # (K(1) ≠ 0) settles at the bias K(1) α (paper eq. 7).
    alpha, seed = 0.1, 0
    s = washout.ManualControlSystem(alpha=alpha, seed=seed)
    rng = np.random.default_rng(100)
    excitation = 0.05 * rng.standard_normal(1000)
    theta = np.array([s.step(u) for u in excitation])
    assert not s.fallen
    model = washout.identify(excitation, theta, order=4, past=40, future=20, dt=s.dt, refine="none", feedthrough=False)
    k = washout.design(model, method="modal", measurement_noise=0.1)
    a, b, c, f, l = model.a, model.b, model.c, k.f, k.l
    conventional = washout.StateSpace(a + b @ f + l @ c, -l, f, np.zeros((1, 1)), dt=s.dt)
    k1 = steady_state_gain(conventional.a, conventional.b, conventional.c, conventional.d, True)[0, 0]
    assert abs(k1) > 1e-3
    tail = slice(1500, None)  # the last 30 s
    u_w = supported_run(k, alpha, seed, 60.0)[tail]
    u_c = supported_run(conventional, alpha, seed, 60.0)[tail]
    assert u_w.std() > 1e-4  # support acts
    assert abs(u_w.mean()) < 0.05 * abs(k1 * alpha)
    assert abs(u_c.mean() - k1 * alpha) < 0.05 * abs(k1 * alpha)


def test_the_simulator_pendulum_matches_the_example_model(pendulum_ct):
    # pendulum() is the 4-state linearization (cart included); force → θ is the example's
    # 2-state model: the same frequency response.
    p = washout.ManualControlSystem.pendulum()
    w = np.logspace(-1, 2, 30)
    np.testing.assert_allclose(p.freqresp(w), pendulum_ct.freqresp(w), rtol=1e-9)


def test_alpha_can_be_changed():
    s = washout.ManualControlSystem(alpha=0.0, seed=0)
    s.alpha = 0.2
    assert s.alpha == 0.2
    with pytest.raises(washout.InputError):
        s.alpha = float("nan")


def test_manual_control_system_takes_the_default_operator_at_a_fine_sampling():
    # The default delay (0.16 s) is 16 samples at 10 ms: no run length limits it here.
    sys = washout.ManualControlSystem(alpha=0.05, seed=1, dt=0.01)
    for _ in range(200):
        sys.step(0.0)
    assert not sys.fallen


def test_diagnose_ignores_gains_designed_for_a_plant_of_other_shape():
    # A controller designed for the single-input pendulum, diagnosed on a plant with the
    # same number of states but two inputs: F and L do not fit it; no panic, a clear error.
    k = washout.design(washout.load(EXAMPLES / "pendulum.json"), [0.9, 0.85], [0.8, 0.75])
    p = washout.StateSpace(np.diag([0.5, 0.6]), np.eye(2), [[1.0, 1.0]], [[0.0, 0.0]], dt=0.02)
    for call in (lambda: washout.diagnose(p, k), lambda: washout.assess(p, k)):
        with pytest.raises(washout.InputError) as info:
            call()
        assert "dimension" in str(info.value).lower()
