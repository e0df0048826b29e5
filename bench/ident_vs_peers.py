#!/usr/bin/env python3
"""Held-out simulation fit of `washout identify` beside nfoursid and SIPPY on measured records.

What it measures
----------------
For each measured record of ``examples/measured/`` (DaISy: heat exchanger 97-002, flexible
robot arm 96-009, heating system 99-001) and each model order of a list, the script identifies a
model on the first 2/3 of the record (estimation data) and scores it on the last 1/3
(validation data) by its *free-run simulation fit*, the number MATLAB's ``compare`` prints:

    fit = 100 (1 - ||y - y_sim|| / ||y - mean(y)||)   per output, in percent,

where ``y_sim`` is the model's simulation driven by the measured validation input alone (no
output feedback, the innovation gain K is not used), started from the initial state x0 that
fits the validation data best in least squares. Estimation and validation data are each
detrended by their own mean (input and output) before use. A model whose A has a spectral
radius >= 1 is not simulated: its cell reads ``unstable``.

The x0 least squares and the simulation are plain numpy written here (no identification
package is trusted for the score): the response is y_sim[k] = C A^k x0 + y_zs[k], where y_zs is
the zero-state response of the recursion x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k];
x0 solves min ||(y - y_zs) - Phi x0|| with the rows of Phi the blocks C A^k. The same code
scores every method, washout included.

The methods
-----------
- ``nfoursid``: PO-MOESP of the ``nfoursid`` package (``NFourSID(...).subspace_identification()``,
  ``.system_identification(rank=n)``) with ``num_block_rows`` = 20, the same horizon as
  SIPPY's default f = 20 (``--nfoursid-block-rows``); it always estimates D. Its fits depend on
  that choice (on the robot arm at order 6 it gives an unstable model for 8-15 block rows and
  90.8 % for 20), so the horizon is printed with the results.
- ``SIPPY N4SID``, ``SIPPY MOESP``, ``SIPPY CVA``, ``SIPPY PARSIM-K``: ``sippy_unipi``'s
  ``system_identification(y, u, method, SS_fixed_order=n, SS_f=f, SS_p=p)`` with the package's
  default horizons f = p = 20 (the values of its signature and of its state-space examples;
  ``--sippy-f``/``--sippy-p``) and its default ``SS_D_required=False`` (D = 0). The same four
  methods with ``SS_D_required=True`` are the rows ``... +D``.
- ``washout <variant>``: the ``washout`` binary, ``washout identify EST.csv --input u --output y
  --order n -o MODEL.json --force`` plus the variant's flags (``WASHOUT_VARIANTS`` below). Its
  model JSON (``a``, ``b``, ``c``, ``d``, ``dt``) is scored by the same Python code. A flag the
  binary rejects (exit 2, a usage error) shows as ``n/a`` (flag unsupported) for that variant.
  The rows ``cva``, ``cva+D``, ``moesp``, ``moesp+D`` are the open-loop subspace methods alone
  (``--method cva|moesp --refine none`` with ``--no-feedthrough`` or ``--feedthrough``, the
  binary's default horizons and automatic past), beside SIPPY's CVA and MOESP rows and
  nfoursid (PO-MOESP with D); ``cva @20/20`` and ``moesp+D @20/20`` use the peers' horizons
  p = f = 20. ``--variant NAME`` (repeatable) runs only those washout rows.
  Variants without ``--order`` let the binary choose the order; they fill the ``auto`` column,
  with the chosen order in brackets. When the binary has a ``compare`` subcommand, its
  ``simulation_fit`` for each washout model is read too and printed beside the Python number as
  a cross-check, with the largest difference.

Every method is deterministic: no random seed is involved anywhere.

How to run
----------
From the repository root, with the virtual environment that has numpy, pandas, nfoursid and
sippy-unipi (``pip install numpy pandas nfoursid sippy-unipi``)::

    python3 bench/ident_vs_peers.py                       # all records, target/release/washout
    python3 bench/ident_vs_peers.py --record exchanger --json /tmp/fits.json
    python3 bench/ident_vs_peers.py --washout /path/to/washout --orders robot_arm=4,6,8

Without ``--washout`` the script uses ``target/release/washout`` and builds it with ``cargo build
--release -p washout-cli`` if it is missing.

What the output means
---------------------
One table per record: a row per method or washout variant, a column per model order (the
record's reference order is marked ``(ref)``), and the ``auto`` column for automatic order.
A cell is the held-out simulation fit in percent; ``*`` marks the best peer (nfoursid or
SIPPY) at that order; ``unstable``, ``n/a`` (flag unsupported), ``fail`` (the method raised or
the binary refused; the reason is listed under the table) and ``-`` (not run) stand for the
number. The ``best peer`` row is the maximum over the peers per order, and ``best peer at any
order`` the maximum over the whole table. The target summary checks (a) ``washout simulation``
(``--focus simulation``) at each fixed order against the best peer at that order, and (b)
``washout default`` (no flags: automatic order and feedthrough) within 5 points of the best
peer at any order. ``--json OUT`` writes every number, status and setting.
"""

import argparse
import contextlib
import importlib.metadata
import io
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings

import numpy as np
import pandas as pd

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The measured records, their order lists and reference orders. The reference orders of the
# exchanger (3) and the robot arm (6) are the ones the identification issue compared at.
RECORDS = [
    {
        "name": "exchanger",
        "title": "liquid-saturated steam heat exchanger (DaISy 97-002), Ts = 1 s",
        "csv": "examples/measured/exchanger.csv",
        "orders": [1, 2, 3, 4, 5, 6],
        "reference": 3,
    },
    {
        "name": "robot_arm",
        "title": "flexible robot arm (DaISy 96-009), time in samples",
        "csv": "examples/measured/robot_arm.csv",
        "orders": [2, 3, 4, 5, 6, 7, 8, 9, 10],
        "reference": 6,
    },
    {
        "name": "heating_system",
        "title": "SISO heating system (DaISy 99-001), Ts = 2 s",
        "csv": "examples/measured/heating_system.csv",
        # reference 2: the smallest order whose best peer fit is within 0.5 points of the best
        # peer fit over orders 1-6 (93.4 % vs 93.7 % in the committed run).
        "orders": [1, 2, 3, 4, 5, 6],
        "reference": 2,
    },
]

# washout variants: (row name, extra flags, fixed order?). "ssarx" is the binary's own
# defaults at a given order (today: SSARX, D = 0, no refinement); the last two give no --order.
WASHOUT_VARIANTS = [
    ("ssarx", [], True),
    ("ssarx+D", ["--feedthrough"], True),
    # The open-loop subspace methods alone (no refinement), D = 0 like SIPPY's default rows
    # and with D like nfoursid; "@20/20" at SIPPY's and nfoursid's horizons p = f = 20.
    ("cva", ["--method", "cva", "--refine", "none", "--no-feedthrough"], True),
    ("cva+D", ["--method", "cva", "--refine", "none", "--feedthrough"], True),
    ("moesp", ["--method", "moesp", "--refine", "none", "--no-feedthrough"], True),
    ("moesp+D", ["--method", "moesp", "--refine", "none", "--feedthrough"], True),
    ("cva @20/20", ["--method", "cva", "--refine", "none", "--no-feedthrough", "--past", "20",
                    "--future", "20"], True),
    ("moesp+D @20/20", ["--method", "moesp", "--refine", "none", "--feedthrough", "--past",
                        "20", "--future", "20"], True),
    ("subspace", ["--refine", "none"], True),
    ("prediction", ["--focus", "prediction"], True),
    ("simulation", ["--focus", "simulation"], True),
    ("auto", ["--focus", "simulation"], False),
    ("auto-prediction", ["--focus", "prediction"], False),
    ("default", [], False),
]

SIPPY_METHODS = ["N4SID", "MOESP", "CVA", "PARSIM-K"]
TARGET_SIMULATION = "washout simulation"
TARGET_DEFAULT = "washout default"
DEFAULT_MARGIN = 5.0


# ----------------------------------------------------------------------------- scoring


def simulation_fit(a, b, c, d, u, y):
    """Free-run simulation fit (%) per output, x0 by least squares, or None if A is unstable.

    u: (N, r) and y: (N, m), both already detrended. Returns (fits, spectral radius).
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = a.shape[0] if a.size else 0
    m, r = y.shape[1], u.shape[1]
    b = np.asarray(b, dtype=float).reshape(n, r)
    c = np.asarray(c, dtype=float).reshape(m, n)
    d = np.asarray(d, dtype=float).reshape(m, r)
    if not all(np.all(np.isfinite(x)) for x in (a, b, c, d)):
        return None, float("nan")
    rho = float(np.max(np.abs(np.linalg.eigvals(a)))) if n else 0.0
    if rho >= 1.0:
        return None, rho
    samples = y.shape[0]
    y_zs = np.empty((samples, m))  # zero-state response
    phi = np.empty((samples, m, n))  # free-response regressor: C A^k
    x = np.zeros(n)
    power = np.eye(n)
    for k in range(samples):
        y_zs[k] = c @ x + d @ u[k]
        x = a @ x + b @ u[k]
        phi[k] = c @ power
        power = a @ power
    regressor = phi.reshape(samples * m, n)
    target = (y - y_zs).reshape(samples * m)
    if n:
        x0, *_ = np.linalg.lstsq(regressor, target, rcond=None)
        y_sim = y_zs + (regressor @ x0).reshape(samples, m)
    else:
        y_sim = y_zs
    err = np.linalg.norm(y - y_sim, axis=0)
    spread = np.linalg.norm(y - y.mean(axis=0), axis=0)
    return [float(v) for v in 100.0 * (1.0 - err / spread)], rho


# ----------------------------------------------------------------------------- peers


def nfoursid_model(u, y, order, block_rows):
    from nfoursid.nfoursid import NFourSID

    frame = pd.DataFrame({"u": u[:, 0], "y": y[:, 0]})
    ident = NFourSID(frame, output_columns=["y"], input_columns=["u"], num_block_rows=block_rows)
    ident.subspace_identification()
    model, _ = ident.system_identification(rank=order)
    return model.a, model.b, model.c, model.d


def sippy_model(u, y, order, method, f, p, feedthrough):
    from sippy_unipi import system_identification

    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = system_identification(
            y.T, u.T, method, SS_fixed_order=order, SS_f=f, SS_p=p,
            SS_D_required=feedthrough)
    return model.A, model.B, model.C, model.D


def score(fn, u_val, y_val):
    """Run a model-producing callable and score it; returns a result dict."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a, b, c, d = fn()
    except Exception as exc:  # a peer that raises is reported, not fatal
        return {"status": "fail", "reason": f"{type(exc).__name__}: {exc}"}
    fits, rho = simulation_fit(a, b, c, d, u_val, y_val)
    if fits is None:
        return {"status": "unstable", "spectral_radius": rho}
    return {"status": "ok", "fit": fits[0], "spectral_radius": rho,
            "order": int(np.atleast_2d(a).shape[0])}


# ----------------------------------------------------------------------------- washout


def find_washout(path):
    if path:
        return os.path.abspath(path)
    binary = os.path.join(ROOT, "target", "release", "washout")
    if not os.path.exists(binary):
        print("building target/release/washout (cargo build --release -p washout-cli) ...",
              flush=True)
        subprocess.run(["cargo", "build", "--release", "-p", "washout-cli"], cwd=ROOT,
                       check=True)
    return binary


def washout_version(binary):
    out = subprocess.run([binary, "--version"], capture_output=True, text=True)
    return out.stdout.strip() or out.stderr.strip()


def has_compare(binary):
    out = subprocess.run([binary, "compare", "--help"], capture_output=True, text=True)
    return out.returncode == 0


def flag_rejected(stderr):
    """A clap usage error: the binary does not know a flag or a value."""
    text = stderr.lower()
    return any(s in text for s in ("unexpected argument", "invalid value", "unrecognized",
                                   "unknown argument"))


def run_washout(binary, est_csv, val_csv, order, flags, work, tag, compare):
    model = os.path.join(work, f"{tag}.json")
    cmd = [binary, "identify", est_csv, "--input", "u", "--output", "y", "-o", model, "--force"]
    if order is not None:
        cmd += ["--order", str(order)]
    cmd += flags
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode == 2 and flag_rejected(out.stderr):
        return {"status": "unsupported", "reason": out.stderr.strip().splitlines()[0]}
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines()
        return {"status": "fail", "reason": f"exit {out.returncode}: "
                + (lines[0] if lines else "(no message)")}
    with open(model) as f:
        spec = json.load(f)
    result = {"status": "ok", "order": len(spec["a"])}
    if compare:
        cmp = subprocess.run([binary, "compare", model, val_csv, "--input", "u", "--output",
                              "y", "--json"], capture_output=True, text=True)
        if cmp.returncode == 0:
            try:
                fit = json.loads(cmp.stdout)["simulation_fit"][0]
                if fit is None:  # compare's word for an unstable model
                    result["compare_unstable"] = True
                else:
                    result["compare_fit"] = float(fit)
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                result["compare_error"] = f"unreadable output: {exc}"
        else:
            lines = cmp.stderr.strip().splitlines()
            result["compare_error"] = lines[0] if lines else f"exit {cmp.returncode}"
    result["spec"] = spec
    return result


def score_washout(result, u_val, y_val):
    if result["status"] != "ok":
        return result
    spec = result.pop("spec")
    fits, rho = simulation_fit(spec["a"], spec["b"], spec["c"], spec["d"], u_val, y_val)
    result["spectral_radius"] = rho
    if fits is None:
        result["status"] = "unstable"
    else:
        result["fit"] = fits[0]
    return result


# ----------------------------------------------------------------------------- one record


def load_record(rec):
    path = os.path.join(ROOT, rec["csv"])
    if not os.path.exists(path):
        sys.exit(f"no {rec['csv']}: run from a checkout that has examples/measured/ "
                 "(examples/measured/make_csv.py makes the CSVs from the DaISy files)")
    frame = pd.read_csv(path)
    samples = len(frame)
    n_est = (2 * samples) // 3
    est, val = frame.iloc[:n_est], frame.iloc[n_est:]
    return frame, est, val


def detrended(part):
    u = part[["u"]].to_numpy(dtype=float)
    y = part[["y"]].to_numpy(dtype=float)
    return u - u.mean(axis=0), y - y.mean(axis=0)


def evaluate_record(rec, args, binary, compare, work):
    frame, est, val = load_record(rec)
    u_est, y_est = detrended(est)
    u_val, y_val = detrended(val)
    orders = rec["orders"]
    rows = {}  # method -> {column key -> result}

    rows["nfoursid"] = {
        n: score(lambda n=n: nfoursid_model(u_est, y_est, n, args.nfoursid_block_rows),
                 u_val, y_val) for n in orders}
    for feed in (False, True):
        for method in SIPPY_METHODS:
            name = f"SIPPY {method}" + (" +D" if feed else "")
            rows[name] = {
                n: score(lambda n=n, method=method, feed=feed: sippy_model(
                    u_est, y_est, n, method, args.sippy_f, args.sippy_p, feed), u_val, y_val)
                for n in orders}

    if binary:
        est_csv = os.path.join(work, f"{rec['name']}_est.csv")
        val_csv = os.path.join(work, f"{rec['name']}_val.csv")
        est.to_csv(est_csv, index=False)
        val.to_csv(val_csv, index=False)
        for variant, flags, fixed in WASHOUT_VARIANTS:
            if args.variant and variant not in args.variant:
                continue
            name = f"washout {variant}"
            rows[name] = {}
            for key in (orders if fixed else ["auto"]):
                order = key if fixed else None
                res = run_washout(binary, est_csv, val_csv, order, flags, work,
                                  f"{rec['name']}_{variant}_{key}", compare)
                rows[name][key] = score_washout(res, u_val, y_val)
                if res["status"] == "unsupported":  # same answer at every order
                    for rest in (orders if fixed else []):
                        rows[name].setdefault(rest, dict(res))
                    break

    peers = [k for k in rows if not k.startswith("washout")]
    best = {}
    for n in orders:
        fits = [(rows[p][n]["fit"], p) for p in peers if rows[p][n]["status"] == "ok"]
        best[n] = max(fits) if fits else None
    any_fits = [(v, p, n) for n, pair in best.items() if pair for v, p in [pair]]
    best_any = max(any_fits) if any_fits else None
    return {
        "title": rec["title"], "csv": rec["csv"], "samples": len(frame),
        "estimation_samples": len(est), "validation_samples": len(val),
        "orders": orders, "reference": rec["reference"], "rows": rows,
        "best_peer": {n: (None if b is None else {"fit": b[0], "method": b[1]})
                      for n, b in best.items()},
        "best_peer_any": (None if best_any is None else
                          {"fit": best_any[0], "method": best_any[1], "order": best_any[2]}),
    }


# ----------------------------------------------------------------------------- printing


def cell(res, mark=False):
    if res is None:
        return "-"
    status = res["status"]
    if status == "ok":
        text = f"{res['fit']:.1f}" + ("*" if mark else "")
        return text
    return {"unstable": "unstable", "unsupported": "n/a", "fail": "fail"}.get(status, status)


def print_record(name, rep):
    orders = rep["orders"]
    headers = [f"n={n}" + (" (ref)" if n == rep["reference"] else "") for n in orders]
    has_auto = any("auto" in r for r in rep["rows"].values())
    if has_auto:
        headers.append("auto")
    lines = []
    for method, results in rep["rows"].items():
        cells = []
        for n in orders:
            best = rep["best_peer"][n]
            mark = (best is not None and best["method"] == method)
            cells.append(cell(results.get(n), mark))
        if has_auto:
            res = results.get("auto")
            text = cell(res)
            if res is not None and res["status"] in ("ok", "unstable"):
                text += f" [{res['order']}]"
            cells.append(text)
        lines.append((method, cells))
    best_cells = [("-" if rep["best_peer"][n] is None else f"{rep['best_peer'][n]['fit']:.1f}")
                  for n in orders] + ([""] if has_auto else [])
    lines.append(("best peer", best_cells))
    width0 = max(len(m) for m, _ in lines)
    widths = [max(len(h), *(len(c[i]) for _, c in lines)) for i, h in enumerate(headers)]
    print(f"\n== {name}: {rep['title']}")
    print(f"   {rep['samples']} samples: estimation {rep['estimation_samples']}, validation "
          f"{rep['validation_samples']}; held-out simulation fit %, x0 by least squares")
    print("   " + " " * width0 + "  " + "  ".join(h.rjust(w) for h, w in zip(headers, widths)))
    for method, cells in lines:
        if method == "best peer":
            print("   " + "-" * (width0 + 2 + sum(widths) + 2 * (len(widths) - 1)))
        print("   " + method.ljust(width0) + "  "
              + "  ".join(c.rjust(w) for c, w in zip(cells, widths)))
    ba = rep["best_peer_any"]
    if ba:
        print(f"   best peer at any order: {ba['fit']:.1f} % ({ba['method']}, n = {ba['order']})")
    reasons = {}
    for method, results in rep["rows"].items():
        for key, res in results.items():
            if res["status"] in ("fail", "unsupported"):
                reasons.setdefault((method, res["status"], res.get("reason", "")), []).append(key)
    for (method, status, reason), keys in reasons.items():
        if status == "unsupported":
            print(f"   {method}: n/a (flag unsupported): {reason}")
        else:
            print(f"   {method}: fail at {', '.join(str(k) for k in keys)}: {reason}")


def print_crosscheck(name, rep, compare):
    if not compare:
        return
    diffs = []
    for method, results in rep["rows"].items():
        if not method.startswith("washout"):
            continue
        for key, res in results.items():
            if res["status"] == "ok" and "compare_fit" in res:
                diffs.append((abs(res["fit"] - res["compare_fit"]), method, key,
                              res["fit"], res["compare_fit"]))
    errors = [(m, k, r["compare_error"]) for m, res in rep["rows"].items()
              if m.startswith("washout") for k, r in res.items() if "compare_error" in r]
    if errors:
        m, k, e = errors[0]
        print(f"   washout compare failed on {len(errors)} models, first {m} at {k}: {e}")
    if not diffs:
        print(f"   washout compare cross-check ({name}): no comparable model")
        return
    orders = rep["orders"]
    keys = orders + ["auto"]
    print("   washout compare (its own simulation_fit of the same models, same columns):")
    for method, results in rep["rows"].items():
        if not method.startswith("washout"):
            continue
        cells = []
        for key in keys:
            res = results.get(key)
            cells.append("-" if res is None or "compare_fit" not in res
                         else f"{res['compare_fit']:.1f}")
        if any(c != "-" for c in cells):
            print(f"     {method:<20}" + " ".join(f"{c:>8}" for c in cells))
    worst = max(diffs)
    print(f"   washout compare cross-check: {len(diffs)} models, largest |Python - compare| "
          f"= {worst[0]:.3f} points ({worst[1]}, {worst[2]}: {worst[3]:.2f} vs {worst[4]:.2f})")


def targets(report):
    summary = {}
    for name, rep in report.items():
        sim = rep["rows"].get(TARGET_SIMULATION, {})
        per_order = {}
        for n in rep["orders"]:
            best = rep["best_peer"][n]
            res = sim.get(n)
            if res is None or res["status"] == "unsupported":
                per_order[n] = {"status": "n/a"}
            elif best is None:
                per_order[n] = {"status": "no peer"}
            elif res["status"] != "ok":
                per_order[n] = {"status": res["status"], "best_peer": best["fit"]}
            else:
                per_order[n] = {"status": "pass" if res["fit"] >= best["fit"] else "FAIL",
                                "fit": res["fit"], "best_peer": best["fit"]}
        dflt = rep["rows"].get(TARGET_DEFAULT, {}).get("auto")
        ba = rep["best_peer_any"]
        if dflt is None or dflt["status"] == "unsupported":
            b = {"status": "n/a"}
        elif dflt["status"] != "ok" or ba is None:
            b = {"status": dflt["status"]}
        else:
            b = {"status": "pass" if dflt["fit"] >= ba["fit"] - DEFAULT_MARGIN else "FAIL",
                 "fit": dflt["fit"], "order": dflt["order"], "best_peer_any": ba["fit"]}
        summary[name] = {"a_simulation_vs_best_peer": per_order, "b_default_within_5": b,
                         "not_run": TARGET_SIMULATION not in rep["rows"],
                         "default_not_run": TARGET_DEFAULT not in rep["rows"]}
    return summary


def print_targets(summary):
    print("\n== targets")
    for name, s in summary.items():
        per = s["a_simulation_vs_best_peer"]
        if s.get("not_run"):
            a_text = "not run (--variant)"
        elif all(v["status"] == "n/a" for v in per.values()):
            a_text = "n/a (washout --focus simulation unsupported)"
        else:
            parts = []
            for n, v in per.items():
                if "fit" in v:
                    parts.append(f"n={n} {v['status']} ({v['fit']:.1f} vs {v['best_peer']:.1f})")
                else:
                    parts.append(f"n={n} {v['status']}")
            passed = sum(v["status"] == "pass" for v in per.values())
            a_text = f"{passed}/{len(per)} orders: " + "; ".join(parts)
        b = s["b_default_within_5"]
        if s.get("default_not_run"):
            b_text = "not run (--variant)"
        elif "fit" in b:
            b_text = (f"{b['status']}: {b['fit']:.1f} % at order {b['order']} vs best peer "
                      f"{b['best_peer_any']:.1f} % (needs >= {b['best_peer_any'] - 5:.1f})")
        else:
            b_text = b["status"]
        print(f"   {name}:")
        print(f"     (a) washout --focus simulation >= best peer at each order: {a_text}")
        print(f"     (b) washout defaults within 5 points of the best peer at any order: "
              f"{b_text}")


def versions(binary):
    out = {"python": platform.python_version()}
    for pkg in ("numpy", "pandas", "nfoursid", "sippy_unipi"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    out["washout"] = washout_version(binary) if binary else "not run"
    return out


def parse_orders(specs):
    out = {}
    for spec in specs or []:
        name, _, values = spec.partition("=")
        if not values:
            sys.exit(f"--orders {spec!r}: expected RECORD=N,N,... or RECORD=LO-HI")
        orders = []
        for part in values.split(","):
            lo, _, hi = part.partition("-")
            orders += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
        out[name] = orders
    return out


def main():
    parser = argparse.ArgumentParser(
        description="Held-out simulation fit of washout identify vs nfoursid and SIPPY on "
                    "measured DaISy records (see the module docstring).")
    parser.add_argument("--washout", help="washout binary (default: target/release/washout, "
                                          "built if missing)")
    parser.add_argument("--no-washout", action="store_true", help="peers only")
    parser.add_argument("--record", action="append", choices=[r["name"] for r in RECORDS],
                        help="only this record (repeatable)")
    parser.add_argument("--orders", action="append", metavar="RECORD=N,N|LO-HI",
                        help="replace a record's order list, e.g. robot_arm=4,6,8")
    parser.add_argument("--reference", action="append", metavar="RECORD=N",
                        help="replace a record's reference order")
    parser.add_argument("--nfoursid-block-rows", type=int, default=20)
    parser.add_argument("--sippy-f", type=int, default=20, help="SIPPY future horizon SS_f")
    parser.add_argument("--sippy-p", type=int, default=20, help="SIPPY past horizon SS_p "
                                                              "(PARSIM-K)")
    parser.add_argument("--variant", action="append",
                        choices=[v for v, _, _ in WASHOUT_VARIANTS],
                        help="only this washout variant (repeatable; default all)")
    parser.add_argument("--json", metavar="OUT", help="write all numbers to this JSON file")
    args = parser.parse_args()

    records = [dict(r) for r in RECORDS if not args.record or r["name"] in args.record]
    for name, orders in parse_orders(args.orders).items():
        for r in records:
            if r["name"] == name:
                r["orders"] = orders
    for spec in args.reference or []:
        name, _, value = spec.partition("=")
        for r in records:
            if r["name"] == name:
                r["reference"] = int(value)

    binary = None if args.no_washout else find_washout(args.washout)
    compare = bool(binary) and has_compare(binary)
    vers = versions(binary)
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vers.items()))
    print(f"settings: split 2/3 estimation, 1/3 validation; nfoursid num_block_rows = "
          f"{args.nfoursid_block_rows}; SIPPY SS_f = {args.sippy_f}, SS_p = {args.sippy_p}; "
          f"no random seeds (every method is deterministic)")
    if binary:
        print(f"washout: {binary}; compare subcommand: "
              + ("yes (cross-check beside the Python fit)" if compare else
                 "no (cross-check skipped)"))

    report = {}
    with tempfile.TemporaryDirectory(prefix="ident_vs_peers_") as work:
        for rec in records:
            report[rec["name"]] = evaluate_record(rec, args, binary, compare, work)
            print_record(rec["name"], report[rec["name"]])
            print_crosscheck(rec["name"], report[rec["name"]], compare)
    summary = targets(report)
    print_targets(summary)

    if args.json:
        payload = {
            "versions": vers,
            "settings": {"split": "first 2/3 estimation, last 1/3 validation",
                         "nfoursid_block_rows": args.nfoursid_block_rows,
                         "sippy_f": args.sippy_f, "sippy_p": args.sippy_p,
                         "washout_binary": binary, "washout_compare": compare,
                         "washout_variants": [{"name": v, "flags": f, "fixed_order": x}
                                              for v, f, x in WASHOUT_VARIANTS]},
            "records": {name: {**rep,
                               "rows": {m: {str(k): v for k, v in res.items()}
                                        for m, res in rep["rows"].items()},
                               "best_peer": {str(k): v for k, v in rep["best_peer"].items()}}
                        for name, rep in report.items()},
            "targets": {name: {"a_simulation_vs_best_peer":
                               {str(k): v for k, v in s["a_simulation_vs_best_peer"].items()},
                               "b_default_within_5": s["b_default_within_5"]}
                        for name, s in summary.items()},
        }
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump(payload, f, indent=1)
        os.replace(tmp, args.json)
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
