# Model files and pole lists: design, inspect, console --controller.
json_case() { printf '%b' "$1" > m.json; expect_fail inspect m.json; }
while IFS='|' read -r name json; do
  [ -z "$name" ] && continue
  check "inspect: $name" json_case "$json"
done <<'CASES'
unknown key Ts|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"Ts":0.02}
unknown key A|{"A":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02}
unknown margin key|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02,"margins":{"gm":1}}
unknown kind|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02,"kind":"pid"}
no inputs|{"a":[[0.9]],"b":[[]],"c":[[1]],"d":[[]],"dt":0.02}
no outputs|{"a":[[0.9]],"b":[[1]],"c":[],"d":[],"dt":0.02}
empty object|{}
array|[1,2,3]
string|"a"
null|null
truncated|{"a":[[0.9]],"b":[[1]
NaN literal|{"a":[[NaN]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02}
huge number|{"a":[[1e999]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02}
ragged a|{"a":[[0.9,0.1],[0.2]],"b":[[1],[1]],"c":[[1,0]],"d":[[0]],"dt":0.02}
b rows mismatch|{"a":[[0.9]],"b":[[1],[2]],"c":[[1]],"d":[[0]],"dt":0.02}
dt zero|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0}
dt negative|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":-0.02}
dt string|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":"0.02"}
matrix of strings|{"a":[["x"]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02}
k wrong shape|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02,"k":[[1,2]]}
noise_cov wrong shape|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02,"noise_cov":[[1,0],[0,1]]}
deep nesting|[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[
not UTF-8|{"a":[[0.9]],"b":[[1]],"c":[[1]],"d":[[0]],"dt":0.02,"x\xff":1}
CASES

big_plant() { # n states: a diagonal stable plant
  awk -v n="$1" 'BEGIN { printf "{\"dt\":0.02,\"a\":["; for (i = 0; i < n; i++) { printf "%s[", (i ? "," : "");
    for (j = 0; j < n; j++) printf "%s%s", (j ? "," : ""), (i == j ? 0.5 : 0); printf "]" }
    printf "],\"b\":["; for (i = 0; i < n; i++) printf "%s[1]", (i ? "," : ""); printf "],\"c\":[[";
    for (i = 0; i < n; i++) printf "%s1", (i ? "," : ""); printf "]],\"d\":[[0]]}" }' > big.json
}
check "inspect: n = 3000 plant refused at once" eval 'big_plant 3000; expect_fail inspect big.json'
check "design: n = 3000 plant refused at once" eval 'big_plant 3000; expect_fail design big.json -o k2.json'
check "design: n = 201 plant refused at once" eval 'big_plant 201; expect_fail design big.json -o k2.json'
check "inspect: n = 400 plant is read and shown" eval 'big_plant 400; limited "$WASHOUT" inspect big.json'
check "inspect: a 65 MiB model file" eval 'head -c 68157440 /dev/zero | tr "\0" " " > pad.json; expect_fail inspect pad.json'
cli "design /dev/zero" 2 design /dev/zero -o x.json
cli "inspect /dev/zero" 2 inspect /dev/zero
cli "inspect a folder" 2 inspect .
cli "inspect a missing file" 2 inspect nothere.json
check "inspect a FIFO" eval 'mkfifo f.json; expect_fail inspect f.json; rc=$?; rm -f f.json; exit $rc'
cli "console --controller /dev/zero" 2 console --controller /dev/zero --port 0
cli "design: no inputs (B with zero columns)" 2 design m0.json -o x.json
# pole lists
for poles in "NaN,0.5" "inf,0.5" "0.5,,0.2" "0.5+" "0.5+0.2" "0.5+0.2i" "1e999,0.5" "x" "" "0.5;0.2" "0.5+0.2i+0.1i" "--" "0x10,0.5" "1.5,0.5"; do
  cli "design --state-poles '$poles'" 2 design pendulum.json "--state-poles=$poles" --observer-poles=0.8,0.75 -o x.json
done
cli "design: three poles for two states" 2 design pendulum.json --state-poles=0.9,0.85,0.8 --observer-poles=0.8,0.75 -o x.json
# numbers that must be positive or finite
for flag in "--max-damping NaN" "--max-damping -1" "--keep NaN" "--keep -0.1" "--zeta 0" "--zeta 1.5" "--zeta NaN" \
    "--state-weight inf" "--input-weight NaN" "--effort-weight -1" "--process-noise NaN" "--measurement-noise -inf"; do
  # shellcheck disable=SC2086
  cli "design $flag" 2 design pendulum.json --method modal $flag -o x.json
done
cli "design: a valid design still works" 0 design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o x.json
