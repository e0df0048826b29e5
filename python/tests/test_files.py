"""Model and controller files: save/load round trips at full precision, the class load returns by
content (StateSpace, Model, Controller), overwrite semantics, the JSON layout read back with the
json module, and the example files as numpy sees them."""

import json

import numpy as np
import pytest

import washout
from reference import EXAMPLES, remark1


def assert_same_system(a, b):
    for x, y in [(a.a, b.a), (a.b, b.b), (a.c, b.c), (a.d, b.d)]:
        np.testing.assert_array_equal(x, y)
    assert a.dt == b.dt


@pytest.mark.parametrize("name", ["pendulum", "pendulum_ct", "mimo", "feedthrough_plant"])
def test_state_space_round_trip(name, request, tmp_path):
    s = request.getfixturevalue(name)
    path = tmp_path / "s.json"
    s.save(path)
    back = washout.load(path)
    assert type(back) is washout.StateSpace
    assert_same_system(back, s)
    # StateSpace.load is the same reader; a str path works as well as a pathlib.Path.
    assert_same_system(washout.StateSpace.load(str(path)), s)


def test_full_precision(tmp_path):
    rng = np.random.default_rng(1)
    a = rng.standard_normal((3, 3)) * 10.0 ** rng.integers(-200, 200, (3, 3))
    s = washout.StateSpace(a, rng.standard_normal((3, 1)), rng.standard_normal((2, 3)), np.zeros((2, 1)), dt=1 / 3)
    s.save(tmp_path / "s.json")
    back = washout.load(tmp_path / "s.json")
    assert_same_system(back, s)
    # And json (Python's own parser) reads the same numbers.
    raw = json.loads((tmp_path / "s.json").read_text())
    np.testing.assert_array_equal(np.array(raw["a"]), a)
    assert raw["dt"] == 1 / 3


def test_controller_round_trip(pendulum, tmp_path):
    k = washout.design(pendulum, [0.9, 0.85], [0.8, 0.75])
    k.save(tmp_path / "k.json")
    back = washout.load(tmp_path / "k.json")
    assert type(back) is washout.Controller
    assert_same_system(back, k)
    np.testing.assert_array_equal(back.f, k.f)
    np.testing.assert_array_equal(back.l, k.l)
    # A loaded controller has no design record, but its gains still give Remark 1.
    assert back.method is None and back.diagnostics is None and back.h2 is None
    for got, want in zip((back.a, back.b, back.c, back.d), remark1(pendulum.a, pendulum.b, pendulum.c, pendulum.d, back.f, back.l)):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert washout.is_washout(back)
    raw = json.loads((tmp_path / "k.json").read_text())
    assert raw["kind"] == "washout"
    np.testing.assert_array_equal(np.array(raw["f"]), k.f)
    np.testing.assert_array_equal(np.array(raw["l"]), k.l)
    # Saved again, the file is the same.
    back.save(tmp_path / "k2.json")
    assert json.loads((tmp_path / "k2.json").read_text()) == raw


def test_controller_warnings_survive_the_file(mimo, tmp_path):
    k = washout.design(mimo, [0.9, 0.91, 0.8 + 0.1j, 0.8 - 0.1j], [0.7, 0.71, 0.6 + 0.2j, 0.6 - 0.2j])
    assert k.warnings and "modulus margin" in k.warnings[0]
    k.save(tmp_path / "k.json")
    assert washout.load(tmp_path / "k.json").warnings == k.warnings


def test_model_round_trip(identified, tmp_path):
    identified.save(tmp_path / "m.json")
    back = washout.load(tmp_path / "m.json")
    assert type(back) is washout.Model
    assert_same_system(back, identified)
    np.testing.assert_array_equal(back.k, identified.k)
    np.testing.assert_array_equal(back.noise_cov, identified.noise_cov)
    assert back.report is None and identified.report is not None
    raw = json.loads((tmp_path / "m.json").read_text())
    np.testing.assert_array_equal(np.array(raw["k"]), identified.k)
    np.testing.assert_array_equal(np.array(raw["noise_cov"]), identified.noise_cov)


def test_a_plain_state_space_saves_without_the_extras(identified, tmp_path):
    # StateSpace.save on the base class writes only a, b, c, d, dt.
    plain = washout.StateSpace(identified.a, identified.b, identified.c, identified.d, dt=identified.dt)
    plain.save(tmp_path / "p.json")
    assert type(washout.load(tmp_path / "p.json")) is washout.StateSpace
    assert set(json.loads((tmp_path / "p.json").read_text())) <= {"a", "b", "c", "d", "dt"}


def test_overwrite_true_replaces(pendulum, mimo, tmp_path):
    p = tmp_path / "m.json"
    pendulum.save(p)
    mimo.save(p, overwrite=True)
    assert_same_system(washout.load(p), mimo)
    k = washout.design(mimo)
    k.save(p, overwrite=True)
    assert type(washout.load(p)) is washout.Controller
    # Nothing but the file itself is left in the folder (the temporary file was renamed).
    assert sorted(x.name for x in tmp_path.iterdir()) == ["m.json"]


def test_overwrite_false_leaves_no_temporary_file(pendulum, tmp_path):
    p = tmp_path / "m.json"
    pendulum.save(p)
    with pytest.raises(washout.InputError):
        pendulum.save(p)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["m.json"]


@pytest.mark.parametrize("name", ["pendulum.json", "pendulum_ct.json", "mimo.json"])
def test_examples_as_numpy_reads_them(name):
    raw = json.loads((EXAMPLES / name).read_text())
    s = washout.load(EXAMPLES / name)
    for key in "abcd":
        np.testing.assert_array_equal(getattr(s, key), np.array(raw[key], dtype=float))
    assert s.dt == raw.get("dt")


def test_load_by_content(tmp_path):
    base = {"a": [[0.5]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "dt": 0.1}
    files = {
        "plain": (base, washout.StateSpace),
        "model": (dict(base, k=[[0.2]], noise_cov=[[0.01]]), washout.Model),
        "model without noise_cov": (dict(base, k=[[0.2]]), washout.Model),
        "controller": (dict(base, f=[[-0.1]], l=[[-0.2]]), washout.Controller),
    }
    for name, (content, cls) in files.items():
        p = tmp_path / f"{name}.json"
        p.write_text(json.dumps(content))
        obj = washout.load(p)
        assert type(obj) is cls, name
    m = washout.load(tmp_path / "model without noise_cov.json")
    assert m.noise_cov is None
    with pytest.raises(washout.InputError):
        washout.design(m, method="h2")


def test_save_is_not_blocked_by_a_stale_temporary_file(tmp_path):
    # A temporary file left by a killed process with this pid: the next save still works.
    import os
    s = washout.StateSpace([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1)
    (tmp_path / f".m.json.tmp-{os.getpid()}").write_text("stale")
    (tmp_path / f".m.json.tmp-{os.getpid()}-0-0").write_text("stale")
    s.save(tmp_path / "m.json")
    s.save(tmp_path / "m.json", overwrite=True)
    assert washout.load(tmp_path / "m.json").a.tolist() == [[0.5]]
