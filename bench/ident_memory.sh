#!/usr/bin/env bash
# Peak memory and wall time of `washout identify` on a long record: N = 1e7 SISO closed-loop
# samples (bench/ssarx_sim.py, 4th-order plant), order 4, past = future = 20. The CSV is parsed
# once into a record that keeps at most 16 MiB of samples in memory (the rest in an anonymous
# temporary file, read back by each pass), and the estimators keep O((p+f)²) numbers (the window
# Gram matrix or triangular factor, lagged sums, a few blocks of samples), so the peak RSS should
# not grow with N beyond the 16 MiB.
#
# Run from the repository root:  bash bench/ident_memory.sh
# Environment: N (samples, default 10000000), DIGITS (significant digits in the CSV, default 8),
# DATA_DIR (default /tmp/washout-ident-memory; the CSV is kept there and reused if N, DIGITS
# and the generator are unchanged), WASHOUT (binary; default $CARGO_TARGET_DIR/release/washout,
# built if missing), PYTHON (default python3). Needs /usr/bin/time (Debian package `time`) and a
# python with numpy, scipy.
set -euo pipefail
cd "$(dirname "$0")/.."

N=${N:-10000000}
DIGITS=${DIGITS:-8}
DATA_DIR=${DATA_DIR:-/tmp/washout-ident-memory}
PYTHON=${PYTHON:-python3}
TARGET=${CARGO_TARGET_DIR:-target}
WASHOUT=${WASHOUT:-$TARGET/release/washout}

if [ ! -x /usr/bin/time ]; then
    echo "/usr/bin/time is missing: apt-get install -y time" >&2
    exit 2
fi
if [ ! -x "$WASHOUT" ]; then
    echo "building $WASHOUT"
    cargo build --release -p washout-cli
fi

mkdir -p "$DATA_DIR"
CSV=$DATA_DIR/closed_loop_$N.csv
STAMP="$N $DIGITS $(sha256sum bench/ssarx_sim.py | cut -c1-16)"
if [ ! -f "$CSV" ] || [ "$(cat "$CSV.stamp" 2>/dev/null)" != "$STAMP" ]; then
    "$PYTHON" bench/ssarx_sim.py --samples "$N" --seed 7 --digits "$DIGITS" --out "$CSV"
    echo "$STAMP" > "$CSV.stamp"
fi
echo "data: $CSV, $(du -m "$CSV" | cut -f1) MB, $N samples"

MODEL=$DATA_DIR/model_$N.json
LOG=$DATA_DIR/time_$N.txt
/usr/bin/time -v "$WASHOUT" identify "$CSV" --input u --output y --order 4 --past 20 --future 20 \
    -o "$MODEL" --force 2> "$LOG" > "$DATA_DIR/stdout_$N.txt" || { cat "$LOG" >&2; exit 1; }

rss_kb=$(sed -n 's/.*Maximum resident set size (kbytes): *//p' "$LOG")
wall=$(sed -n 's/.*Elapsed (wall clock) time (h:mm:ss or m:ss): *//p' "$LOG")
user=$(sed -n 's/.*User time (seconds): *//p' "$LOG")
echo "washout identify, N = $N, order 4, past 20, future 20:"
echo "  peak RSS  $((rss_kb / 1024)) MiB ($rss_kb kB)"
echo "  wall time $wall (user $user s)"
"$PYTHON" - "$MODEL" <<'EOF'
import json, sys
import numpy as np
sys.path.insert(0, "bench")
import ssarx_reference as ref, ssarx_sim
a = np.array(json.load(open(sys.argv[1]))["a"])
p = np.linalg.eigvals(a)
print(f"  poles {np.array2string(np.sort_complex(p), precision=5)}, largest error to the true "
      f"plant poles {ref.max_pole_distance(p, ssarx_sim.PLANT4.plant_poles()):.1e}")
EOF
