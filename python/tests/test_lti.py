"""washout.StateSpace against numpy and python-control: attributes, poles, stability, steady-state
gain, frequency response, simulation, and the conversions from/to python-control."""

import warnings

import numpy as np
import pytest

import control

import washout
from reference import pole_distance, rel, simulate, steady_state_gain, transfer


def control_freqresp(sys, w):
    """python-control's frequency response as a complex array (outputs, inputs, len(w))."""
    resp = sys.frequency_response(w, squeeze=False)
    np.testing.assert_array_equal(np.asarray(resp.omega), w)
    return np.asarray(resp.magnitude) * np.exp(1j * np.asarray(resp.phase))


def test_attributes_are_the_matrices_given(mimo):
    a, b, c, d = (np.asarray(x) for x in (mimo.a, mimo.b, mimo.c, mimo.d))
    s = washout.StateSpace(a, b, c, d, dt=0.02)
    for x, y in [(s.a, a), (s.b, b), (s.c, c), (s.d, d)]:
        assert isinstance(x, np.ndarray) and x.dtype == np.float64
        np.testing.assert_array_equal(x, y)
    assert (s.nstates, s.ninputs, s.noutputs, s.dt) == (4, 2, 2, 0.02)
    assert washout.StateSpace(a, b, c, d).dt is None


def test_matrix_layouts_and_array_likes_are_read_correctly(pendulum):
    a, b, c, d = pendulum.a, pendulum.b, pendulum.c, pendulum.d
    big = np.zeros((4, 4))
    big[::2, ::2] = a
    variants = {
        "fortran order": np.asfortranarray(a),
        "strided view": big[::2, ::2],
        "reversed view": a[::-1, ::-1][::-1, ::-1],
        "nested lists": a.tolist(),
    }
    for name, av in variants.items():
        s = washout.StateSpace(av, b, c, d, dt=0.02)
        np.testing.assert_array_equal(s.a, a, err_msg=name)
    # 1-D b is a column, 1-D c a row, a scalar d is 1×1; integer arrays are converted.
    s = washout.StateSpace(np.array([[1, 2], [3, 4]]), [1, 0], [0, 1], 2, dt=1.0)
    assert s.b.shape == (2, 1) and s.c.shape == (1, 2) and s.d.shape == (1, 1)
    np.testing.assert_array_equal(s.a, [[1.0, 2.0], [3.0, 4.0]])
    assert s.d[0, 0] == 2.0


@pytest.mark.parametrize("name", ["pendulum", "pendulum_ct", "mimo", "feedthrough_plant", "stable_plant"])
def test_poles_stability_and_steady_state_gain(name, request):
    s = request.getfixturevalue(name)
    eig = np.linalg.eigvals(s.a)
    assert pole_distance(s.poles(), eig) < 1e-12
    discrete = s.dt is not None
    stable = np.all(np.abs(eig) < 1) if discrete else np.all(eig.real < 0)
    assert s.is_stable() == bool(stable)
    assert rel(s.dc_gain(), steady_state_gain(s.a, s.b, s.c, s.d, discrete)) < 1e-12


@pytest.mark.parametrize("name", ["pendulum", "pendulum_ct", "mimo", "feedthrough_plant", "feedthrough_plant_ct"])
def test_freqresp_equals_python_control(name, request):
    s = request.getfixturevalue(name)
    top = 0.999 * np.pi / s.dt if s.dt else 1e3
    w = np.logspace(-3, np.log10(top), 60)
    g = s.freqresp(w)
    assert g.shape == (s.noutputs, s.ninputs, len(w)) and g.dtype == np.complex128
    ref = control_freqresp(s.to_control(), w)
    scale = np.abs(ref).max()
    assert np.abs(g - ref).max() < 1e-10 * scale
    # And directly: D + C (zI − A)⁻¹ B at z = e^{jω dt} (s = jω).
    for i in [0, 17, 59]:
        z = np.exp(1j * w[i] * s.dt) if s.dt else 1j * w[i]
        assert np.abs(g[:, :, i] - transfer(s.a, s.b, s.c, s.d, z)).max() < 1e-10 * scale


def test_freqresp_of_a_controller_equals_python_control(mimo):
    k = washout.design(mimo, method="lqr")
    w = np.linspace(0.01, 0.999 * np.pi / mimo.dt, 40)
    assert rel(k.freqresp(w), control_freqresp(k.to_control(), w)) < 1e-10
    # At (nearly) zero frequency the response is the steady-state gain, ≈ 0 for a washout design.
    assert np.abs(k.freqresp([0.0])).max() < 1e-9 * np.abs(k.freqresp(w)).max()


@pytest.mark.parametrize("name", ["pendulum", "pendulum_ct", "mimo", "feedthrough_plant"])
def test_to_control_and_back(name, request):
    s = request.getfixturevalue(name)
    cs = s.to_control()
    assert isinstance(cs, control.StateSpace)
    for x, y in [(cs.A, s.a), (cs.B, s.b), (cs.C, s.c), (cs.D, s.d)]:
        np.testing.assert_array_equal(np.asarray(x), y)
    if s.dt is None:
        assert cs.dt == 0 and control.isctime(cs)
    else:
        assert cs.dt == s.dt and control.isdtime(cs)
    back = washout.StateSpace.from_control(cs)
    assert type(back) is washout.StateSpace
    assert back.dt == s.dt
    for x, y in [(back.a, s.a), (back.b, s.b), (back.c, s.c), (back.d, s.d)]:
        np.testing.assert_array_equal(x, y)


def test_from_control_of_systems_built_by_python_control():
    # A transfer function realized by python-control, discretized by it (ZOH).
    g = control.tf([2.0, 1.0], [1.0, 3.0, 2.0])
    gs = control.ss(g)
    gd = control.c2d(gs, 0.05, method="zoh")
    w = np.logspace(-2, np.log10(0.999 * np.pi / 0.05), 30)
    for sys in [gs, gd]:
        s = washout.StateSpace.from_control(sys)
        assert s.dt == (None if sys.dt == 0 else 0.05)
        assert rel(s.freqresp(w), control_freqresp(sys, w)) < 1e-10
    # dt=None in python-control means continuous as well.
    s = washout.StateSpace.from_control(control.ss(-1.0, 1.0, 1.0, 0.0, None))
    assert s.dt is None


def test_a_controller_converts_to_control_as_a_state_space(pendulum):
    k = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    kc = k.to_control()
    back = washout.StateSpace.from_control(kc)
    assert type(back) is washout.StateSpace
    np.testing.assert_array_equal(back.a, k.a)
    # The loop closed by python-control (positive feedback) has the designed poles.
    cl = control.feedback(pendulum.to_control(), kc, sign=+1)
    assert pole_distance(control.poles(cl), [0.9, 0.85, 0.8, 0.75]) < 1e-8


@pytest.mark.parametrize("name", ["stable_plant", "mimo", "feedthrough_plant"])
def test_simulate_equals_a_numpy_loop_and_forced_response(name, request):
    s = request.getfixturevalue(name)
    rng = np.random.default_rng(7)
    n = 200
    u = rng.standard_normal((n, s.ninputs))
    x0 = rng.standard_normal(s.nstates)
    for x in [None, x0]:
        y = s.simulate(u) if x is None else s.simulate(u, x0=x)
        assert y.shape == (n, s.noutputs)
        ref = simulate(s.a, s.b, s.c, s.d, u, x)
        assert rel(y, ref) < 1e-12
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            resp = control.forced_response(
                s.to_control(), T=np.arange(n) * s.dt, U=u.T, X0=0 if x is None else x
            )
        yc = np.asarray(resp.outputs).reshape(s.noutputs, n).T
        assert rel(y, yc) < 1e-10


def test_simulate_one_input_as_a_1d_array(stable_plant):
    u = np.sin(np.arange(50) * 0.3)
    y1 = stable_plant.simulate(u)
    y2 = stable_plant.simulate(u[:, None])
    np.testing.assert_array_equal(y1, y2)
    assert y1.shape == (50, 1)


def test_simulate_converges_to_the_steady_state_gain(stable_plant):
    u = np.ones((3000, 1))
    y = stable_plant.simulate(u)
    assert abs(y[-1, 0] - stable_plant.dc_gain()[0, 0]) < 1e-9 * abs(stable_plant.dc_gain()[0, 0])


def test_repr_names_the_sizes(mimo):
    assert repr(mimo) == "StateSpace(states=4, inputs=2, outputs=2, dt=0.02)"
    k = washout.design(mimo)
    assert repr(k).startswith("Controller(states=4, inputs=2, outputs=2")
