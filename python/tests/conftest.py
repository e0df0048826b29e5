"""Shared fixtures: the example plants of examples/, the closed-loop record examples/closed_loop.csv,
models identified from it, small hand-made plants, and the command-line binary."""

import os
import pathlib
import subprocess

import numpy as np
import pytest

import washout
from reference import CLOSED_LOOP_CSV, EXAMPLES, ROOT


def example(name):
    return washout.load(EXAMPLES / name)


@pytest.fixture
def pendulum():
    """The inclined-rail pendulum, force → θ − α, ZOH at 20 ms (unstable: z ≈ 1.086, 0.920)."""
    return example("pendulum.json")


@pytest.fixture
def pendulum_ct():
    """The same pendulum in continuous time."""
    return example("pendulum_ct.json")


@pytest.fixture
def mimo():
    """Two carts coupled by a spring: 2 forces in, 2 positions out, 4 states, 20 ms."""
    return example("mimo.json")


@pytest.fixture
def feedthrough_plant():
    """A discrete plant with a direct term D ≠ 0 (3 states, 2 inputs, 2 outputs), so that the
    L D F term of R = I − A + L D F matters."""
    rng = np.random.default_rng(5)
    a = np.diag([0.5, -0.3, 0.8]) + 0.1 * rng.standard_normal((3, 3))
    b = rng.standard_normal((3, 2))
    c = rng.standard_normal((2, 3))
    d = 0.3 * rng.standard_normal((2, 2))
    return washout.StateSpace(a, b, c, d, dt=0.1)


@pytest.fixture
def feedthrough_plant_ct():
    """A continuous plant with D ≠ 0 (3 states, 2 inputs, 1 output), one unstable pole."""
    rng = np.random.default_rng(11)
    a = np.diag([0.7, -1.5, -3.0]) + 0.2 * rng.standard_normal((3, 3))
    b = rng.standard_normal((3, 2))
    c = rng.standard_normal((1, 3))
    d = 0.2 * rng.standard_normal((1, 2))
    return washout.StateSpace(a, b, c, d)


@pytest.fixture
def stable_plant():
    """A stable, lightly damped discrete SISO plant (poles 0.95 e^{±0.3j}, 0.6), 20 ms."""
    p = 0.95 * np.exp(0.3j)
    a = np.array([[2 * p.real, -abs(p) ** 2, 0.0], [1.0, 0.0, 0.0], [0.0, 0.3, 0.6]])
    b = np.array([[1.0], [0.0], [0.5]])
    c = np.array([[0.2, 0.1, 0.4]])
    return washout.StateSpace(a, b, c, np.zeros((1, 1)), dt=0.02)


@pytest.fixture(scope="session")
def closed_loop_data():
    """examples/closed_loop.csv read with numpy: t, u, y and the sampling time the t column
    implies, (t_last − t_first)/(N − 1) (the command line's rule)."""
    data = np.genfromtxt(CLOSED_LOOP_CSV, delimiter=",", names=True)
    t = data["t"]
    dt = float((t[-1] - t[0]) / (len(t) - 1))
    return {"t": t, "u": data["u"], "y": data["y"], "dt": dt}


@pytest.fixture(scope="session")
def identified(closed_loop_data):
    """washout.identify on examples/closed_loop.csv, order 4 (the default refinement)."""
    d = closed_loop_data
    return washout.identify(d["u"], d["y"], order=4, dt=d["dt"])


@pytest.fixture(scope="session")
def h2_controller(identified):
    """washout.design(identified, method="h2") with the default settings (computed once)."""
    return washout.design(identified, method="h2")


@pytest.fixture(scope="session")
def cli():
    """The command-line binary: $WASHOUT_CLI, else target/release/washout of this repository.
    Missing is a failure, not a skip: the comparisons with the command line are required."""
    env = os.environ.get("WASHOUT_CLI")
    path = pathlib.Path(env) if env else ROOT / "target" / "release" / "washout"
    if not (path.is_file() and os.access(path, os.X_OK)):
        how = (
            f"WASHOUT_CLI={env!r} is not an executable file"
            if env
            else f"WASHOUT_CLI is not set and {path} does not exist"
        )
        pytest.fail(
            f"the washout command-line binary is needed for the CLI comparisons: {how}; "
            "build it with `cargo build --release` or point WASHOUT_CLI at it",
            pytrace=False,
        )
    return path


@pytest.fixture(scope="session")
def run_cli(cli):
    """run_cli(*args, cwd=...) runs the binary, fails the test with its stderr on a non-zero
    exit status, and returns the completed process."""

    def run(*args, cwd):
        proc = subprocess.run(
            [str(cli), *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=120
        )
        if proc.returncode != 0:
            pytest.fail(f"`washout {' '.join(map(str, args))}` exited {proc.returncode}: {proc.stderr}")
        return proc

    return run
