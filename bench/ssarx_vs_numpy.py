#!/usr/bin/env python3
"""Time `washout identify` (streaming SSARX) against the numpy reference and nfoursid.

For each N (default 1e4, 1e5, 1e6) it simulates seeded closed-loop SISO data (ssarx_sim.PLANT4:
a 4th-order lightly damped plant, one pair slightly unstable, under u = −0.36 y + r with a
white reference r and white innovations), writes it as CSV (header `t,u,y`, 17 significant
digits so that the file holds exactly the arrays in memory) to a temporary folder, and measures,
side by side in one run, with wall clock and the median of --repeats runs each:

* ours     `washout identify DATA.csv --input u --output y --order 4 --past 20 --future 20
             --refine none -o MODEL.json --force` — the whole command: process start, CSV
             parse (once, in parallel chunks), the subspace estimate (refinement is on by
             default; `--refine none` keeps the estimate the numpy reference computes), and
             what the command does besides (the feedback and feedthrough check: two
             validation passes over the parsed samples, side by side on two threads, one of
             which the report reuses when its model is the final one; the report and an SVG
             plot written beside the model);
* numpy    ssarx_reference.ssarx on the arrays in memory (estimator only), and separately the
           time numpy needs to load the same CSV (pandas.read_csv if installed, else
           np.loadtxt), so two ratios are printed: estimator only (favours numpy: our time
           includes parsing the file) and from the CSV file (load + estimate, like ours);
* nfoursid PO-MOESP from the `nfoursid` package (`NFourSID(df, ..., num_block_rows=20)`,
           `.subspace_identification()`, `.system_identification(rank=4)`), estimator only on
           an in-memory DataFrame, for the sizes whose memory estimate fits --nfoursid-gib:
           its system_identification takes a *full* SVD of a 20×N matrix, whose N×N right
           factor alone is 8·N² bytes (75 GiB at N = 1e5), so it is skipped beyond that.

Checks that our poles agree with the numpy reference to --tol (1e-6) on the same data, horizons
and order, and prints the largest difference, and the relative difference of the Markov
parameters C A^i B, C A^i K (i < 20; both are invariant to the state basis). A second table shows
the distance of each estimate's poles to the true plant poles (nfoursid is an open-loop method:
under feedback it is biased).

Threads: `washout identify` parses the CSV chunks and runs its two validation passes on all
available cores (two on the CI machine). numpy's BLAS gets --blas-threads (OPENBLAS_NUM_THREADS
etc., default 1, set before numpy is imported): on this shared 2-core machine two OpenBLAS
threads made the reference 5× slower, not faster, so one thread is the reference's best. Ours, the numpy estimator
and the CSV load get one untimed warm-up call first (file in the page cache, BLAS started);
nfoursid, seconds per call, does not.

Run from the repository root:  python3 bench/ssarx_vs_numpy.py [--sizes 10000 100000 1000000]
The binary: --washout PATH, else $WASHOUT, else $CARGO_TARGET_DIR/release/washout (default
target/), built with `cargo build --release -p washout-cli` if it is missing.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time


def _blas_threads():
    """--blas-threads N (default 1), applied before numpy loads its BLAS."""
    n = "1"
    for i, a in enumerate(sys.argv):
        if a == "--blas-threads" and i + 1 < len(sys.argv):
            n = sys.argv[i + 1]
        elif a.startswith("--blas-threads="):
            n = a.split("=", 1)[1]
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = n
    return int(n)


BLAS_THREADS = _blas_threads()

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import ssarx_reference as ref  # noqa: E402
import ssarx_sim  # noqa: E402

ORDER, PAST, FUTURE = 4, 20, 20
SEED = 2008


def washout_binary(explicit):
    path = explicit or os.environ.get("WASHOUT")
    if not path:
        target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
        path = os.path.join(target, "release", "washout")
        if not os.path.exists(path):
            print(f"building {path} (cargo build --release -p washout-cli)", flush=True)
            subprocess.run(["cargo", "build", "--release", "-p", "washout-cli"], cwd=ROOT, check=True)
    if not os.path.exists(path):
        sys.exit(f"no washout binary at {path}")
    return path


def median_time(fn, repeats, warmup=False):
    """Median wall time of `repeats` calls of fn (after one untimed call if `warmup`), and the
    last result."""
    times, out = [], None
    if warmup:
        fn()
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def run_ours(exe, csv, model, repeats):
    cmd = [exe, "identify", csv, "--input", "u", "--output", "y", "--order", str(ORDER),
           "--past", str(PAST), "--future", str(FUTURE), "--refine", "none", "-o", model, "--force"]

    def call():
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited {res.returncode}: {res.stderr.strip()}")
        return res.stdout

    t, stdout = median_time(call, repeats, warmup=True)
    with open(model) as fh:
        m = json.load(fh)
    mats = {k: np.array(m[k], dtype=float) for k in ("a", "b", "c", "k")}
    return t, mats, stdout


def run_ours_estimator(csv, repeats):
    """Our estimator alone on in-memory data (crates/ident/examples/ssarx_time.rs)."""
    out = subprocess.run(["cargo", "run", "-q", "--release", "-p", "washout-ident", "--example", "ssarx_time", "--",
                          csv, str(ORDER), str(PAST), str(FUTURE), str(repeats)],
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout
    fields = dict(kv.split("=", 1) for kv in out.split())
    poles = [complex(float(re), float(im)) for re, im in (p.split(":") for p in fields["poles"].split(","))]
    return float(fields["seconds"]), np.array(poles)


def load_csv(path):
    try:
        import pandas as pd

        df = pd.read_csv(path, usecols=["u", "y"], dtype=float)
        return df["u"].to_numpy(), df["y"].to_numpy()
    except ImportError:
        data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=(1, 2))
        return data[:, 0], data[:, 1]


def loader_name():
    try:
        import pandas  # noqa: F401

        return "pandas.read_csv"
    except ImportError:
        return "np.loadtxt"


def nfoursid_memory_gib(n):
    """Rough peak of nfoursid: the N×N right factor of its full SVD, twice (LAPACK workspace;
    measured 6.4 GB peak RSS at N = 2e4), plus the Hankel matrices."""
    return (16.0 * n * n + 8.0 * 200 * n) / 2**30


def run_nfoursid(u, y, repeats):
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    df = pd.DataFrame({"u": u, "y": y})

    def call():
        nf = NFourSID(df, output_columns=["y"], input_columns=["u"], num_block_rows=PAST)
        nf.subspace_identification()
        ss, _ = nf.system_identification(rank=ORDER)
        return ss

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ss = call()
        times.append(time.perf_counter() - t0)
        if times[0] > 60:  # over a minute per call: one call is the measurement
            break
    t = statistics.median(times)
    return t, np.linalg.eigvals(np.asarray(ss.a))


def markov_all(a, b, c, k, count=20):
    return np.concatenate([ref.markov(a, b, c, count).ravel(), ref.markov(a, k, c, count).ravel()])


def fmt(t):
    return "-" if t is None else f"{t:.3g}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6], help="samples N")
    ap.add_argument("--repeats", type=int, default=3, help="runs per timing (median)")
    ap.add_argument("--washout", help="path of the washout binary")
    ap.add_argument("--nfoursid-gib", type=float, default=8.0,
                    help="skip nfoursid when its estimated memory exceeds this (GiB)")
    ap.add_argument("--no-nfoursid", action="store_true")
    ap.add_argument("--blas-threads", type=int, default=1, help="BLAS threads of numpy/nfoursid")
    ap.add_argument("--tol", type=float, default=1e-6, help="largest pole difference ours/numpy")
    ap.add_argument("--keep", help="folder for the CSV and model files (default: a temporary one)")
    ap.add_argument("--target", type=float, default=50.0,
                    help="whole-process ratio (numpy load + estimate / ours) the largest N should reach")
    args = ap.parse_args()
    exe = washout_binary(args.washout)
    have_nfoursid = not args.no_nfoursid
    if have_nfoursid:
        try:
            import nfoursid.nfoursid  # noqa: F401
        except ImportError:
            print("nfoursid not installed (pip install nfoursid): its columns stay empty")
            have_nfoursid = False

    work = args.keep or tempfile.mkdtemp(prefix="washout-ssarx-bench-")
    os.makedirs(work, exist_ok=True)
    loop = ssarx_sim.PLANT4
    truth = loop.plant_poles()
    print(f"plant: {loop.name}; true poles {np.array2string(np.sort_complex(truth), precision=4)}")
    print(f"order {ORDER}, past {PAST}, future {FUTURE}; wall clock, median of {args.repeats}; "
          f"binary {exe}; CSV loader {loader_name()}; BLAS threads {BLAS_THREADS}; files in {work}", flush=True)
    rows, failed = [], False
    try:
        for size in args.sizes:
            n = int(size)
            u, y = ssarx_sim.simulate(loop, n, seed=SEED + n)
            csv = os.path.join(work, f"closed_loop_{n}.csv")
            model = os.path.join(work, f"model_{n}.json")
            ssarx_sim.write_csv(csv, u, y)
            row = {"n": n, "mb": os.path.getsize(csv) / 1e6}

            row["ours"], mats, row["report"] = run_ours(exe, csv, model, args.repeats)
            row["ours_est"], p_est = run_ours_estimator(csv, args.repeats)
            row["load"], (u2, y2) = median_time(lambda: load_csv(csv), args.repeats, warmup=True)
            if not (np.array_equal(u, u2) and np.array_equal(y, y2)):
                raise RuntimeError("the CSV does not hold exactly the arrays in memory")
            row["numpy"], est = median_time(lambda: ref.ssarx(y, u, ORDER, PAST, FUTURE), args.repeats,
                                         warmup=True)
            a, b, c, k, _cc = est

            p_ours, p_np = np.linalg.eigvals(mats["a"]), np.linalg.eigvals(a)
            row["dpole"] = max(ref.max_pole_distance(p_ours, p_np), ref.max_pole_distance(p_est, p_np))
            h_np = markov_all(a, b, c, k)
            h_ours = markov_all(mats["a"], mats["b"], mats["c"], mats["k"])
            row["dmarkov"] = float(np.max(np.abs(h_ours - h_np)) / np.max(np.abs(h_np)))
            row["err_ours"] = ref.max_pole_distance(p_ours, truth)
            row["err_numpy"] = ref.max_pole_distance(p_np, truth)

            row["nf"] = row["err_nf"] = None
            row["nf_note"] = ""
            if have_nfoursid:
                gib = nfoursid_memory_gib(n)
                if gib <= args.nfoursid_gib:
                    row["nf"], p_nf = run_nfoursid(u, y, args.repeats)
                    row["err_nf"] = ref.max_pole_distance(p_nf, truth)
                else:
                    row["nf_note"] = f"skipped: needs ~{gib:.0f} GiB"
            failed |= not row["dpole"] <= args.tol
            rows.append(row)
            print(f"  N = {n}: done ({row['mb']:.0f} MB CSV)", flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)

    print()
    print(f"{'N':>9} {'ours est':>9} {'numpy est':>10} {'ratio':>7}")
    for r in rows:
        print(f"{r['n']:>9} {fmt(r['ours_est']):>9} {fmt(r['numpy']):>10} {r['numpy'] / r['ours_est']:>7.1f}")
    print("estimator only, both on in-memory arrays (ours: accumulate + estimate; numpy: the reference).")
    print()
    print(f"{'N':>9} {'ours (s)':>9} {'numpy est':>10} {'ratio':>7} {'np load':>8} "
          f"{'np csv+est':>11} {'ratio':>7} {'nfoursid':>9} {'ratio':>7} {'pole diff':>10} {'markov':>9}")
    for r in rows:
        nf_ratio = "-" if r["nf"] is None else f"{r['nf'] / r['ours']:.1f}"
        print(f"{r['n']:>9} {fmt(r['ours']):>9} {fmt(r['numpy']):>10} {r['numpy'] / r['ours']:>7.1f} "
              f"{fmt(r['load']):>8} {fmt(r['load'] + r['numpy']):>11} "
              f"{(r['load'] + r['numpy']) / r['ours']:>7.1f} {fmt(r['nf']):>9} {nf_ratio:>7} "
              f"{r['dpole']:>10.1e} {r['dmarkov']:>9.1e}  {r['nf_note']}")
    print("ratios = other / ours. ours = the whole `washout identify --refine none` command (parses the")
    print("CSV once; the feedback/feedthrough check is two validation passes over the parsed samples, side by side, reused by the report;")
    print("also writes the report and plot);")
    print("numpy est = the reference estimator on in-memory arrays; np csv+est adds the CSV load;")
    print("nfoursid = PO-MOESP on an in-memory DataFrame (estimator only).")
    print(f"pole diff = largest |pole ours - pole numpy| (matched), must be <= {args.tol:g}; "
          "markov = max |Markov param. difference| / max |Markov param.|, C A^i B and C A^i K, i < 20.")
    print()
    print(f"{'N':>9} {'|ours-true|':>12} {'|numpy-true|':>13} {'|nfoursid-true|':>16}   (largest pole error)")
    for r in rows:
        print(f"{r['n']:>9} {r['err_ours']:>12.2e} {r['err_numpy']:>13.2e} "
              f"{'-' if r['err_nf'] is None else format(r['err_nf'], '.2e'):>16}")
    big = max(rows, key=lambda r: r["n"])
    whole = (big["load"] + big["numpy"]) / big["ours"]
    print()
    print(f"whole-process ratio at N = {big['n']}: numpy CSV load + estimate {big['load'] + big['numpy']:.3g} s "
          f"/ washout identify {big['ours']:.3g} s = {whole:.1f}x (target >= {args.target:g}x)")
    for line in big.get("report", "").splitlines():
        if line.startswith("accumulation:"):
            print(f"  ours: {line}")
    if whole < args.target:
        print(f"BELOW TARGET: {whole:.1f}x < {args.target:g}x")
    if failed:
        print(f"FAILED: pole difference above {args.tol:g}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
