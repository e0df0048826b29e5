# The experiment's settings and operator files.
op_case() { printf '%s' "$1" > op.json; expect_fail experiment --operator op.json --out o; }
while IFS='|' read -r name json; do
  [ -z "$name" ] && continue
  check "experiment --operator: $name" op_case "$json"
done <<'CASES'
delay 1e300|{"delay": 1e300}
negative delay|{"delay": -0.1}
delay longer than the run|{"delay": 25}
negative muscle lag|{"muscle_lag": -0.08}
negative remnant|{"remnant_std": -0.03}
negative observation noise|{"obs_std": [0.005, -0.01, 0.002, 0.02, 0.2]}
reversed tremor band|{"tremor_band": [12, 8]}
tremor above Nyquist|{"tremor_band": [8, 40]}
trim error 1|{"trim_err": 1}
unknown key|{"dealy": 0.2}
string value|{"delay": "0.2"}
null value|{"delay": null}
wrong array length|{"obs_std": [0.1]}
not an object|[0.2]
truncated|{"delay": 0.2
empty|
CASES
cli "experiment --operator /dev/zero" 2 experiment --operator /dev/zero
cli "experiment --operator a folder" 2 experiment --operator .
for flag in "--runs 0" "--runs -1" "--runs 100000" "--runs 1e3" "--scatter NaN" "--scatter 1" "--scatter -0.1" \
    "--effort-weight NaN" "--effort-weight -1" "--effort-weight inf" "--seed -1" "--seed 1e3"; do
  # shellcheck disable=SC2086
  cli "experiment $flag" 2 experiment $flag
done
# --runs 10000 runs for longer than the case limit: under 300 MB until it is stopped, and
# nothing is left behind.
signalled "experiment --runs 10000: bounded memory, stopped at 8 s" TERM 8 experiment --runs 10000 --out o
