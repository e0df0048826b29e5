"""The Python package against the `washout` command line on the same data and settings:
`washout identify` vs washout.identify (eigenvalues, the basis-independent Markov parameters
C Aⁱ B and C Aⁱ K, D, the innovation covariance), `washout design` vs washout.design, and the
files of one read by the other. The binary is $WASHOUT_CLI, else target/release/washout."""

import numpy as np
import pytest

import washout
from reference import CLOSED_LOOP_CSV, EXAMPLES, markov, pole_distance, rel

# Settings of washout.identify and the same as command-line flags.
IDENTIFY_VARIANTS = {
    "order 4": (dict(order=4), ["--order", 4]),
    "no refinement, horizons, no feedthrough": (
        dict(order=4, refine="none", past=20, future=10, feedthrough=False),
        ["--order", 4, "--refine", "none", "--past", 20, "--future", 10, "--no-feedthrough"],
    ),
    "feedthrough, simulation focus, holdout, ridge": (
        dict(order=3, feedthrough=True, focus="simulation", holdout=0.25, ridge=1e-6),
        ["--order", 3, "--feedthrough", "--focus", "simulation", "--holdout", 0.25, "--ridge", 1e-6],
    ),
    "cva": (dict(order=4, method="cva", refine="none"), ["--order", 4, "--method", "cva", "--refine", "none"]),
    "automatic order": (dict(max_order=6), ["--max-order", 6]),
}

MARKOV_COUNT = 30


def model_difference(py, cli):
    """The largest relative differences between two identified models, in quantities that do
    not depend on the state basis."""
    assert py.nstates == cli.nstates
    return {
        "poles": pole_distance(py.poles(), np.linalg.eigvals(cli.a)),
        "C A^i B": rel(markov(py.a, py.b, py.c, MARKOV_COUNT), markov(cli.a, cli.b, cli.c, MARKOV_COUNT)),
        "C A^i K": rel(markov(py.a, py.k, py.c, MARKOV_COUNT), markov(cli.a, cli.k, cli.c, MARKOV_COUNT)),
        "D": float(np.max(np.abs(py.d - cli.d))),
        "noise_cov": rel(py.noise_cov, cli.noise_cov),
    }


@pytest.mark.parametrize("variant", list(IDENTIFY_VARIANTS))
def test_identify_equals_the_command_line(variant, closed_loop_data, run_cli, tmp_path):
    kwargs, flags = IDENTIFY_VARIANTS[variant]
    run_cli("identify", CLOSED_LOOP_CSV, "--input", "u", "--output", "y", *flags, "-o", "m.json", cwd=tmp_path)
    cli = washout.load(tmp_path / "m.json")
    assert isinstance(cli, washout.Model)
    d = closed_loop_data
    py = washout.identify(d["u"], d["y"], dt=d["dt"], **kwargs)
    assert cli.dt == py.dt == d["dt"]
    assert (cli.nstates, cli.ninputs, cli.noutputs) == (py.nstates, 1, 1)
    if "order" in kwargs:
        assert py.nstates == kwargs["order"] == py.report.order
    diff = model_difference(py, cli)
    assert all(v < 1e-9 for v in diff.values()), diff
    # The same code on the same samples: the same doubles (the file holds them exactly).
    for name in ["a", "b", "c", "d", "k", "noise_cov"]:
        assert np.array_equal(getattr(py, name), getattr(cli, name)), name
    # The report describes what was asked.
    rep = py.report
    assert rep.samples == len(d["u"]) and rep.experiments == 1 and rep.dt == d["dt"]
    if "past" in kwargs:
        assert (rep.past, rep.future) == (kwargs["past"], kwargs["future"])
    if "feedthrough" in kwargs:
        assert rep.feedthrough == kwargs["feedthrough"]
        if not kwargs["feedthrough"]:
            assert np.all(py.d == 0)
    if kwargs.get("refine") == "none":
        assert rep.refinement.startswith("none")
    assert rep.method == kwargs.get("method", "ssarx")
    assert pole_distance(rep.poles, np.linalg.eigvals(py.a)) < 1e-12


def test_identify_several_experiments_equals_the_command_line_with_several_files(closed_loop_data, run_cli, tmp_path):
    lines = CLOSED_LOOP_CSV.read_text().splitlines()
    header, rows = lines[0], lines[1:]
    cut = 1800
    (tmp_path / "e1.csv").write_text("\n".join([header] + rows[:cut]) + "\n")
    (tmp_path / "e2.csv").write_text("\n".join([header] + rows[cut:]) + "\n")
    run_cli("identify", "e1.csv", "e2.csv", "--input", "u", "--output", "y", "--order", 4, "-o", "m.json", cwd=tmp_path)
    cli = washout.load(tmp_path / "m.json")
    d = closed_loop_data
    u, y = d["u"], d["y"]
    py = washout.identify([(u[:cut], y[:cut]), (u[cut:], y[cut:])], order=4, dt=d["dt"])
    assert py.report.experiments == 2 and py.report.samples == len(u)
    diff = model_difference(py, cli)
    assert all(v < 1e-9 for v in diff.values()), diff
    # Two experiments are not one record: the junction is not treated as continuous.
    one = washout.identify(u, y, order=4, dt=d["dt"])
    assert rel(markov(one.a, one.b, one.c, 10), markov(py.a, py.b, py.c, 10)) > 1e-9


def test_design_h2_equals_the_command_line(h2_controller, run_cli, tmp_path):
    # The CLI designs from the model file the CLI identified; Python from its own identify.
    run_cli("identify", CLOSED_LOOP_CSV, "--input", "u", "--output", "y", "--order", 4, "-o", "m.json", cwd=tmp_path)
    run_cli("design", "m.json", "--method", "h2", "-o", "k.json", cwd=tmp_path)
    cli = washout.load(tmp_path / "k.json")
    assert isinstance(cli, washout.Controller)
    py = h2_controller
    from_file = washout.design(washout.load(tmp_path / "m.json"), method="h2")
    for k in [py, from_file]:
        assert k.nstates == cli.nstates
        for x, y in [(k.a, cli.a), (k.b, cli.b), (k.c, cli.c), (k.d, cli.d), (k.f, cli.f), (k.l, cli.l)]:
            assert rel(x, y) < 1e-9


DESIGN_VARIANTS = {
    "poles": (
        "pendulum.json",
        dict(state_poles=[0.9, 0.85], observer_poles=[0.8, 0.75]),
        ["--state-poles", "0.9,0.85", "--observer-poles", "0.8,0.75"],
    ),
    "complex poles, mimo": (
        "mimo.json",
        dict(state_poles=[0.9, 0.91, 0.8 + 0.1j, 0.8 - 0.1j], observer_poles=[0.7, 0.71, 0.6 + 0.2j, 0.6 - 0.2j]),
        ["--state-poles", "0.9,0.91,0.8+0.1i,0.8-0.1i", "--observer-poles", "0.7,0.71,0.6+0.2i,0.6-0.2i"],
    ),
    "lqr weights, mimo": (
        "mimo.json",
        dict(method="lqr", state_weight=2, output_weight=5, input_weight=0.5, process_noise=3, measurement_noise=0.2),
        ["--method", "lqr", "--state-weight", 2, "--output-weight", 5, "--input-weight", 0.5,
         "--process-noise", 3, "--measurement-noise", 0.2],
    ),
    "modal zeta, mimo": ("mimo.json", dict(method="modal", zeta=0.5), ["--method", "modal", "--zeta", 0.5]),
    "continuous lqr": ("pendulum_ct.json", dict(), []),
}


@pytest.mark.parametrize("variant", list(DESIGN_VARIANTS))
def test_design_equals_the_command_line(variant, run_cli, tmp_path):
    plant_file, kwargs, flags = DESIGN_VARIANTS[variant]
    run_cli("design", EXAMPLES / plant_file, *flags, "-o", "k.json", cwd=tmp_path)
    cli = washout.load(tmp_path / "k.json")
    assert isinstance(cli, washout.Controller)
    py = washout.design(washout.load(EXAMPLES / plant_file), **kwargs)
    assert cli.dt == py.dt
    for x, y in [(py.a, cli.a), (py.b, cli.b), (py.c, cli.c), (py.d, cli.d), (py.f, cli.f), (py.l, cli.l)]:
        assert rel(x, y) < 1e-12


def test_the_command_line_reads_the_files_python_writes(identified, h2_controller, run_cli, tmp_path):
    identified.save(tmp_path / "m.json")
    run_cli("design", "m.json", "--method", "h2", "-o", "k.json", cwd=tmp_path)
    cli = washout.load(tmp_path / "k.json")
    py = h2_controller
    for x, y in [(py.a, cli.a), (py.b, cli.b), (py.c, cli.c), (py.d, cli.d)]:
        assert rel(x, y) < 1e-12
    # A controller file written by Python is one the command line inspects as a washout controller.
    py.save(tmp_path / "py_k.json")
    out = run_cli("inspect", "py_k.json", cwd=tmp_path).stdout
    assert "washout" in out.lower()
