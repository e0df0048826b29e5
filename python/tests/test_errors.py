"""Every error path raises its documented type — washout.InputError (a ValueError) for input that
cannot be used, washout.NumericalError (an ArithmeticError) when the mathematics says no — with
a message that names the quantity."""

import numpy as np
import pytest
from scipy.signal import lfilter

import control

import washout
from reference import EXAMPLES

I2 = np.eye(2)
B2 = np.ones((2, 1))
C2 = np.ones((1, 2))
D1 = np.zeros((1, 1))


def pendulum():
    return washout.load(EXAMPLES / "pendulum.json")


def pendulum_ct():
    return washout.load(EXAMPLES / "pendulum_ct.json")


def data(n=600, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    y = lfilter([0.0, 0.5], [1.0, -0.8], u) + 0.01 * rng.standard_normal(n)
    return u, y


def model():
    u, y = data()
    return washout.identify(u, y, order=1)


def controller():
    return washout.design(pendulum(), [0.9, 0.85], [0.8, 0.75])


def runtime():
    return washout.Runtime(controller())


def integrator():
    return washout.StateSpace(np.eye(1), np.eye(1), np.eye(1), D1, dt=0.02)


U, Y = data()

# (callable, exception, substrings the message must contain (case-insensitive))
CASES = {
    # --- StateSpace shapes and values
    "A not square": (lambda: washout.StateSpace(np.ones((2, 3)), B2, C2, D1, dt=0.1), washout.InputError, ["A", "square"]),
    "B rows": (lambda: washout.StateSpace(I2, np.ones((3, 1)), C2, D1, dt=0.1), washout.InputError, ["B", "rows"]),
    "C columns": (lambda: washout.StateSpace(I2, B2, np.ones((1, 3)), D1, dt=0.1), washout.InputError, ["C", "columns"]),
    "D shape": (lambda: washout.StateSpace(I2, B2, C2, np.zeros((2, 1)), dt=0.1), washout.InputError, ["D", "2x1"]),
    "3-D matrix": (lambda: washout.StateSpace(np.ones((2, 2, 2)), B2, C2, D1, dt=0.1), washout.InputError, ["a:", "dimensions"]),
    "not numbers": (lambda: washout.StateSpace("abc", B2, C2, D1, dt=0.1), washout.InputError, ["a:", "not an array"]),
    "dt = 0": (lambda: washout.StateSpace(I2, B2, C2, D1, dt=0.0), washout.InputError, ["dt", "positive"]),
    "dt < 0": (lambda: washout.StateSpace(I2, B2, C2, D1, dt=-1.0), washout.InputError, ["dt", "-1"]),
    "dt NaN": (lambda: washout.StateSpace(I2, B2, C2, D1, dt=float("nan")), washout.InputError, ["dt", "NaN"]),
    "dt inf": (lambda: washout.StateSpace(I2, B2, C2, D1, dt=float("inf")), washout.InputError, ["dt", "inf"]),
    "simulate continuous": (lambda: pendulum_ct().simulate(np.zeros(10)), washout.InputError, ["simulate", "discrete"]),
    "simulate u columns": (lambda: pendulum().simulate(np.zeros((10, 2))), washout.InputError, ["u has 2 columns"]),
    "simulate x0 length": (lambda: pendulum().simulate(np.zeros((10, 1)), x0=np.zeros(3)), washout.InputError, ["x0", "3"]),
    "simulate 3-D u": (lambda: pendulum().simulate(np.zeros((2, 2, 2))), washout.InputError, ["u:", "dimensions"]),
    "freqresp NaN": (lambda: pendulum().freqresp([np.nan]), washout.InputError, ["in w", "non-finite"]),
    "from_control not a system": (lambda: washout.StateSpace.from_control(3), washout.InputError, ["from_control", "dt"]),
    "from_control transfer function": (
        lambda: washout.StateSpace.from_control(control.tf([1], [1, 1])), washout.InputError, ["from_control", "`A`"]),
    "from_control dt=True": (
        lambda: washout.StateSpace.from_control(control.ss(-0.5, 1, 1, 0, True)), washout.InputError, ["dt = True", "sampling time"]),
    # --- design
    "non-conjugate state poles": (
        lambda: washout.design(pendulum(), [0.5 + 0.1j, 0.6], [0.5, 0.6]), washout.InputError, ["state feedback F", "conjugat", "0.5+0.1i"]),
    "non-conjugate observer poles": (
        lambda: washout.design(pendulum(), [0.5, 0.6], [0.5 + 0.1j, 0.4]), washout.InputError, ["observer L", "conjugat"]),
    "unstable state pole": (lambda: washout.design(pendulum(), [1.5, 0.6], [0.5, 0.6]), washout.InputError, ["state feedback F", "1.5", "not stable", "|z| < 1"]),
    "unstable observer pole": (lambda: washout.design(pendulum(), [0.5, 0.6], [0.5, -1.2]), washout.InputError, ["observer L", "-1.2", "not stable"]),
    "pole on the unit circle": (lambda: washout.design(pendulum(), [1.0, 0.6], [0.5, 0.6]), washout.InputError, ["not stable"]),
    "unstable continuous pole": (lambda: washout.design(pendulum_ct(), [1.0, -2.0], [-3.0, -4.0]), washout.InputError, ["Re s < 0"]),
    "wrong number of poles": (lambda: washout.design(pendulum(), [0.5, 0.6, 0.7], [0.5, 0.6]), washout.InputError, ["3 poles", "2 states"]),
    "only state poles": (lambda: washout.design(pendulum(), [0.5, 0.6]), washout.InputError, ["observer_poles"]),
    "only observer poles": (lambda: washout.design(pendulum(), observer_poles=[0.5, 0.6]), washout.InputError, ["state_poles"]),
    "poles not numbers": (lambda: washout.design(pendulum(), ["a", "b"], [0.5, 0.6]), washout.InputError, ["state_poles", "not a list"]),
    "pole at z = 1": (lambda: washout.design(integrator(), [0.5], [0.5]), washout.NumericalError, ["no washout controller", "z = 1"]),
    "pole at z = 1, lqr": (lambda: washout.design(integrator()), washout.NumericalError, ["no washout controller", "z = 1"]),
    "pole at s = 0": (lambda: washout.design(washout.StateSpace([[0.0]], 1, 1, 0)), washout.NumericalError, ["no washout controller", "s = 0"]),
    "undetectable unstable mode": (
        lambda: washout.design(washout.StateSpace(np.diag([1.2, 0.5]), [[1], [1]], [[0, 1]], 0, dt=1)),
        washout.NumericalError, ["unobservable", "A + LC"]),
    "unstabilizable unstable mode": (
        lambda: washout.design(washout.StateSpace(np.diag([1.2, 0.5]), [[0], [1]], [[1, 1]], 0, dt=1)),
        washout.NumericalError, ["uncontrollable", "A + BF"]),
    "h2 on a plain StateSpace": (lambda: washout.design(pendulum(), method="h2"), washout.InputError, ["h2", "k", "noise_cov"]),
    "h2 on a continuous plant": (lambda: washout.design(pendulum_ct(), method="h2"), washout.InputError, ["h2"]),
    "unknown method": (lambda: washout.design(pendulum(), method="foo"), washout.InputError, ["method", "foo", "lqr"]),
    "unknown blocking": (lambda: washout.design(pendulum(), method="lqr", blocking="triple"), washout.InputError, ["blocking", "triple", "single"]),
    "negative weight": (lambda: washout.design(pendulum(), method="lqr", state_weight=-1), washout.InputError, ["state_weight", "-1"]),
    "NaN weight": (lambda: washout.design(pendulum(), method="lqr", process_noise=float("nan")), washout.InputError, ["process_noise", "NaN"]),
    "zero input weight": (lambda: washout.design(pendulum(), method="lqr", input_weight=0), washout.InputError, ["input_weight"]),
    "zeta out of range": (lambda: washout.design(pendulum(), method="modal", zeta=1.5), washout.InputError, ["zeta", "1.5"]),
    "keep NaN": (lambda: washout.design(pendulum(), method="modal", keep=float("nan")), washout.InputError, ["keep"]),
    "plant not a StateSpace": (lambda: washout.design("x"), washout.InputError, ["plant", "StateSpace"]),
    "diagnose not a controller": (lambda: washout.diagnose(pendulum(), "x"), washout.InputError, ["k:", "StateSpace"]),
    "diagnose size mismatch": (
        lambda: washout.diagnose(pendulum(), washout.design(washout.load(EXAMPLES / "mimo.json"))), washout.InputError, ["dimension", "2x2"]),
    "diagnose time domains": (lambda: washout.diagnose(pendulum(), washout.design(pendulum_ct())), washout.InputError, ["time domains"]),
    # --- identify
    "too few samples": (lambda: washout.identify(U[:10], Y[:10], order=2), washout.InputError, ["too few samples", "10"]),
    "no samples": (lambda: washout.identify(np.zeros(0), np.zeros(0), order=1), washout.InputError, ["too few samples", "0 given"]),
    "u and y lengths": (lambda: washout.identify(U[:100], Y[:90], order=2), washout.InputError, ["100 input samples", "90 output samples"]),
    "NaN in u": (lambda: washout.identify(np.r_[np.nan, U[1:]], Y, order=2), washout.InputError, ["non-finite", "u1", "sample 0"]),
    "inf in y": (lambda: washout.identify(U, np.r_[Y[:-1], np.inf], order=2), washout.InputError, ["non-finite", "y1", "599"]),
    "constant input": (lambda: washout.identify(np.ones(600), Y, order=1), washout.InputError, ["u1", "constant"]),
    "unknown identify method": (lambda: washout.identify(U, Y, order=2, method="foo"), washout.InputError, ["method", "foo", "ssarx"]),
    "unknown focus": (lambda: washout.identify(U, Y, order=2, focus="foo"), washout.InputError, ["focus", "foo", "prediction"]),
    "unknown refine": (lambda: washout.identify(U, Y, order=2, refine="foo"), washout.InputError, ["refine", "foo", "pem"]),
    "identify dt = 0": (lambda: washout.identify(U, Y, order=2, dt=0), washout.InputError, ["dt", "0"]),
    "order 0": (lambda: washout.identify(U, Y, order=0), washout.InputError, ["order", "0"]),
    "past 0": (lambda: washout.identify(U, Y, order=2, past=0), washout.InputError, ["past", "0"]),
    "max_order 0": (lambda: washout.identify(U, Y, max_order=0), washout.InputError, ["largest order"]),
    "order too large for the data": (lambda: washout.identify(U, Y, order=50), washout.InputError, ["too few samples", "order 50"]),
    "lags 0": (lambda: washout.identify(U, Y, order=2, lags=0), washout.InputError, ["lag", "0"]),
    "lags too many": (lambda: washout.identify(U, Y, order=1, lags=10**6), washout.InputError, ["lags", "1000000"]),
    "holdout > 1": (lambda: washout.identify(U, Y, holdout=2), washout.InputError, ["held-out fraction", "2"]),
    "negative ridge": (lambda: washout.identify(U, Y, order=2, ridge=-1), washout.InputError, ["ridge", "-1"]),
    "empty list of experiments": (lambda: washout.identify([]), washout.InputError, ["list of experiments", "empty"]),
    "experiment not a pair": (lambda: washout.identify([(U,)]), washout.InputError, ["experiment 0", "(u, y) pair"]),
    "experiment an array": (lambda: washout.identify([(U, Y), U]), washout.InputError, ["experiment 1", "(u, y) pair"]),
    "experiment a list, not a tuple": (lambda: washout.identify([[U, Y]]), washout.InputError, ["experiment 0", "pair"]),
    "experiments of different widths": (
        lambda: washout.identify([(U, Y), (np.c_[U, U], Y)], order=1), washout.InputError, ["experiment 1", "2 input(s)"]),
    "experiment with NaN": (lambda: washout.identify([(U, Y), (U, np.r_[np.nan, Y[1:]])], order=1), washout.InputError, ["experiment 1", "non-finite", "y1"]),
    "experiment 3-D": (lambda: washout.identify([(np.zeros((3, 3, 3)), Y)], order=1), washout.InputError, ["experiment 0", "u:", "dimensions"]),
    "no y and not a list": (lambda: washout.identify(U), washout.InputError, ["list of (u, y) pairs"]),
    "a tuple of experiments": (lambda: washout.identify(((U, Y), (U, Y))), washout.InputError, ["list of (u, y) pairs"]),
    # --- compare
    "compare continuous model": (lambda: washout.compare(pendulum_ct(), U, Y), washout.InputError, ["discrete-time"]),
    "compare widths": (lambda: washout.compare(model(), np.c_[U, U], Y), washout.InputError, ["model has 1 input", "data 2 input"]),
    "compare too few samples": (lambda: washout.compare(model(), U[:3], Y[:3]), washout.InputError, ["too few samples"]),
    "compare horizon 0": (lambda: washout.compare(model(), U, Y, horizons=[0]), washout.InputError, ["horizons"]),
    "compare NaN": (lambda: washout.compare(model(), np.r_[np.nan, U[1:]], Y), washout.InputError, ["non-finite", "u1"]),
    "compare not a model": (lambda: washout.compare("x", U, Y), washout.InputError, ["model:"]),
    # --- files
    "load a missing file": (lambda: washout.load("/nonexistent/model.json"), washout.InputError, ["/nonexistent/model.json", "cannot read"]),
    "load a directory": (lambda: washout.load(EXAMPLES), washout.InputError, ["not a regular file"]),
    # --- runtime
    "Runtime continuous controller": (lambda: washout.Runtime(washout.design(pendulum_ct())), washout.InputError, ["discrete-time controller"]),
    "Runtime negative fade": (lambda: washout.Runtime(controller(), fade_s=-1), washout.InputError, ["fade", "-1"]),
    "Runtime NaN fade": (lambda: runtime().set_fade(float("nan")), washout.InputError, ["fade", "NaN"]),
    "step with two measurements": (lambda: runtime().step(np.zeros(2)), washout.InputError, ["y:", "1 measurements", "got 2"]),
    "step with a list of two": (lambda: runtime().step([1.0, 2.0]), washout.InputError, ["y:", "got 2"]),
    "step with none": (lambda: runtime().step(np.zeros(0)), washout.InputError, ["y:", "got 0"]),
    "step with a string": (lambda: runtime().step("x"), washout.InputError, ["y:", "float"]),
    "step with a 2-D array": (lambda: runtime().step(np.zeros((1, 1))), washout.InputError, ["y:"]),
    "mimo step with one float": (
        lambda: (lambda r: r.step(1.0))(washout.Runtime(washout.design(washout.load(EXAMPLES / "mimo.json")))),
        washout.InputError, ["2 measurements", "got 1"]),
    # --- manual control system
    "operator unknown key": (lambda: washout.ManualControlSystem(operator={"bogus": 1}), washout.InputError, ["operator", "bogus", "delay"]),
    "operator bad value": (lambda: washout.ManualControlSystem(operator={"delay": -1.0}), washout.InputError, ["operator", "delay", "-1"]),
    "manual dt = 0": (lambda: washout.ManualControlSystem(dt=0), washout.InputError, ["dt", "0"]),
    "manual substeps 0": (lambda: washout.ManualControlSystem(substeps=0), washout.InputError, ["substeps", "0"]),
    "manual alpha NaN": (lambda: washout.ManualControlSystem(alpha=float("nan")), washout.InputError, ["alpha", "NaN"]),
    "manual theta0 inf": (lambda: washout.ManualControlSystem(theta0=float("inf")), washout.InputError, ["theta0"]),
    "manual step NaN": (lambda: washout.ManualControlSystem().step(float("nan")), washout.InputError, ["u", "finite"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_error_type_and_message(case):
    fn, exc, words = CASES[case]
    with pytest.raises(exc) as info:
        fn()
    e = info.value
    assert type(e) is exc, f"{type(e).__name__}: {e}"
    # The documented bases.
    assert isinstance(e, ValueError if exc is washout.InputError else ArithmeticError)
    assert not isinstance(e, ArithmeticError if exc is washout.InputError else ValueError)
    msg = str(e)
    for w in words:
        assert w.lower() in msg.lower(), f"{w!r} not in {msg!r}"


def test_garbage_files(tmp_path):
    cases = {
        "not json": "not json{",
        "a number for a": '{"a": 1}',
        "empty": "",
        "missing matrices": '{"a": [[0.5]]}',
        "shapes": '{"a": [[0.5]], "b": [[1.0], [2.0]], "c": [[1.0]], "d": [[0.0]], "dt": 0.1}',
        "dt negative": '{"a": [[0.5]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "dt": -0.1}',
    }
    for name, text in cases.items():
        p = tmp_path / f"{name}.json"
        p.write_text(text)
        with pytest.raises(washout.InputError) as info:
            washout.load(p)
        assert str(p) in str(info.value), name


def test_save_refuses_to_overwrite(tmp_path):
    p = tmp_path / "m.json"
    s = pendulum()
    s.save(p)
    before = p.read_bytes()
    for obj in [s, controller(), model()]:
        with pytest.raises(washout.InputError) as info:
            obj.save(p)
        assert str(p) in str(info.value) and "overwrite=True" in str(info.value)
        assert p.read_bytes() == before
    with pytest.raises(washout.InputError) as info:
        s.save(tmp_path / "no such dir" / "m.json")
    assert "cannot write" in str(info.value)


# ---------------------------------------------------------------- numbers from Python: non-finite values, negative counts, operator dicts

NON_FINITE_INPUT = {
    "NaN in A": lambda: washout.StateSpace(np.array([[np.nan, 0.0], [0.0, 1.0]]), B2, C2, D1, dt=0.1),
    "inf in B": lambda: washout.StateSpace(I2, np.array([[np.inf], [0.0]]), C2, D1, dt=0.1),
    "NaN in D": lambda: washout.StateSpace(I2, B2, C2, np.array([[np.nan]]), dt=0.1),
    "overflow to inf in A": lambda: washout.StateSpace([[1e308 * 10]], 1, 1, 0, dt=1),
    "NaN in a pole list": lambda: washout.design(pendulum(), [np.nan, 0.6], [0.5, 0.6]),
    "NaN in simulate's u": lambda: pendulum().simulate(np.array([[np.nan]])),
}


@pytest.mark.parametrize("case", list(NON_FINITE_INPUT))
def test_non_finite_input_is_bad_input(case):
    with pytest.raises(washout.InputError) as info:
        NON_FINITE_INPUT[case]()
    assert "non-finite" in str(info.value).lower()


NEGATIVE_INTEGERS = {
    "identify order=-1": lambda: washout.identify(U, Y, order=-1),
    "identify past=-1": lambda: washout.identify(U, Y, order=1, past=-1),
    "compare horizons=[-1]": lambda: washout.compare(model(), U, Y, horizons=[-1]),
    "ManualControlSystem seed=-1": lambda: washout.ManualControlSystem(seed=-1),
    "ManualControlSystem substeps=-1": lambda: washout.ManualControlSystem(substeps=-1),
}


@pytest.mark.parametrize("case", list(NEGATIVE_INTEGERS))
def test_negative_integer_settings_are_bad_input(case):
    with pytest.raises(washout.InputError):
        NEGATIVE_INTEGERS[case]()


OPERATOR_VALUES = {
    "NaN delay": ({"delay": float("nan")}, "delay"),
    "string delay": ({"delay": "x"}, "delay"),
    "obs_std of length 2": ({"obs_std": [0.1, 0.2]}, "obs_std"),
}


@pytest.mark.parametrize("case", list(OPERATOR_VALUES))
def test_operator_value_errors_name_the_key(case):
    params, key = OPERATOR_VALUES[case]
    with pytest.raises(washout.InputError) as info:
        washout.ManualControlSystem(operator=params)
    assert key in str(info.value)


def test_experiment_error_messages_do_not_repeat_the_type():
    with pytest.raises(washout.InputError) as info:
        washout.identify([(U, Y), (U, np.r_[np.nan, Y[1:]])], order=1)
    assert "InputError" not in str(info.value)
