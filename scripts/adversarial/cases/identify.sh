# `washout identify` and `washout compare` on numbers too large for the data or for memory,
# settings of 0 / NaN / infinity, data files that are not CSV tables (devices, FIFOs, folders,
# endless lines, duplicate names, bad cells), and data in extreme units (1e160, 1e-300), which
# must be identified like the data in their own units. (Output-file cases: outputs.sh.)
IDN="identify base.csv --input u --output y -o m.json"
# shellcheck disable=SC2086
{
# Sizes: refused from the window limit or the row count, before anything is allocated.
cli "identify --past 1e9" 2 $IDN --past 1000000000
cli "identify --past + --future overflows" 2 $IDN --past 4611686018427387904 --future 4611686018427387904
cli "identify --past usize::MAX --future usize::MAX" 2 $IDN --past 18446744073709551615 --future 18446744073709551615
cli "identify --past beyond u64" 2 $IDN --past 99999999999999999999999
cli "identify --past 20000 on 3000 rows" 2 $IDN --past 20000
cli "identify --future 100000" 2 $IDN --future 100000
cli "identify --past 900: too few rows, at once" 2 $IDN --past 900 --future 10
cli "identify --order 1e9" 2 $IDN --order 1000000000
cli "identify --max-order usize::MAX" 2 $IDN --max-order 18446744073709551615
cli "identify --order 50 > possible" 2 $IDN --order 50 --past 10 --future 5
cli "identify --future > --past + 1" 2 $IDN --past 5 --future 10
cli "identify --lags 1e9" 2 $IDN --lags 1000000000
cli "identify --validate --horizon 1e9" 2 $IDN --validate base.csv --horizon 1000000000
# Zero, negative, NaN and infinite settings.
for flag in "--order 0" "--past 0" "--future 0" "--max-order 0" "--lags 0" "--lags -1" "--past -1" \
    "--past 1.5" "--dt 0" "--dt -1" "--dt=-1" "--dt NaN" "--dt inf" "--dt 1e-400" "--holdout 0" \
    "--holdout 1" "--holdout NaN" "--ridge -1" "--ridge=-1" "--ridge NaN" "--ridge inf" \
    "--validate base.csv --horizon 0"; do
  cli "identify $flag" 2 $IDN $flag
done
# Files that are not CSV tables.
cli "identify /dev/zero" 2 identify /dev/zero --input u --output y -o m.json
cli "identify a folder" 2 identify . --input u --output y -o m.json
cli "identify a missing file" 2 identify nothing.csv --input u --output y -o m.json
cli "identify --validate /dev/zero" 2 $IDN --order 2 --validate /dev/zero
cli "identify: a missing column" 2 identify base.csv --input v --output y -o m.json
cli "identify: the same column as input and output" 2 identify base.csv --input y --output y -o m.json
cli "identify: an empty column name" 2 identify base.csv --input "" --output y -o m.json
}
fifo_data() { mkfifo f.csv; expect_fail identify f.csv --input u --output y -o m.json; local rc=$?; rm -f f.csv; return $rc; }
check "identify a FIFO (refused without opening it)" fifo_data
fifo_validate() { mkfifo f.csv; expect_fail identify base.csv --input u --output y --order 2 -o m.json --validate f.csv; local rc=$?; rm -f f.csv; return $rc; }
check "identify --validate a FIFO" fifo_validate
# data_case NAME TEXT: a data file of TEXT (printf %b) must be refused.
data_case() { printf '%b' "$1" > d.csv; expect_fail identify d.csv --input u --output y -o m.json; }
while IFS='|' read -r name text; do
  [ -z "$name" ] && continue
  check "identify: $name" data_case "$text"
done <<'CASES'
empty file|
header only|t,u,y\n
header only, no newline|t,u,y
blank lines only|t,u,y\n\n\n\n
NaN cell|t,u,y\n0,1,2\n1,NaN,3\n2,1,2\n
inf cell|t,u,y\n0,1,2\n1,inf,3\n
1e400 cell|t,u,y\n0,1,2\n1,1e400,3\n
text cell|t,u,y\n0,1,2\n1,one,3\n
empty cell|t,u,y\n0,1,2\n1,,3\n
ragged row|t,u,y\n0,1,2\n1,2\n
row with an extra field|t,u,y\n0,1,2\n1,2,3,4\n
duplicate selected column|t,u,y,y\n0,1,2,3\n1,2,3,4\n
duplicate quoted column|t,u,y,"y"\n0,1,2,3\n1,2,3,4\n
duplicate t|t,u,y,t\n0,1,2,0\n1,2,3,1\n
time not increasing|t,u,y\n0,1,2\n1,2,3\n1,3,4\n
time not uniform|t,u,y\n0,1,2\n1,2,3\n3,3,4\n
NUL bytes|\0\0\0\0\n\0\0\n
escape sequence in a cell|t,u,y\n0,1,2\n1,\033[2J,3\n
CASES
endless_header() { head -c 5000000 /dev/zero | tr '\0' '7' > d.csv; expect_fail identify d.csv --input u --output y -o m.json; }
check "identify: a file of one endless line" endless_header
endless_row() { { echo "t,u,y"; echo "0,1,2"; head -c 5000000 /dev/zero | tr '\0' '7'; } > d.csv; expect_fail identify d.csv --input u --output y -o m.json; }
check "identify: an endless data row" endless_row
constant_y() { awk -F, 'NR == 1 { print; next } { print $1 "," $2 ",1e160" }' base.csv > d.csv; expect_fail identify d.csv --input u --output y -o m.json; }
check "identify: a constant output of 1e160" constant_y

# scaled F NAME: base.csv with u and y multiplied by F (full precision), in NAME.
scaled() { awk -F, -v f="$1" 'NR == 1 { print; next } { printf "%s,%.17g,%.17g\n", $1, $2 * f, $3 * f }' base.csv > "$2"; }
# same_poles FILE: identify base.csv and FILE; both succeed and report the same poles.
same_poles() {
  limited "$WASHOUT" identify base.csv --input u --output y -o id0.json || { echo "base: exit $?: $(head -c 300 "$work/stderr")"; return 1; }
  local p0 p
  p0="$(grep '^poles:' "$work/stdout")"
  limited "$WASHOUT" identify "$1" --input u --output y -o id1.json || { echo "$1: exit $?: $(head -c 300 "$work/stderr")"; return 1; }
  p="$(grep '^poles:' "$work/stdout")"
  [ -n "$p0" ] && [ "$p" = "$p0" ] || { echo "poles differ: '$p' vs '$p0'"; return 1; }
}
big_data() { scaled 1e160 big.csv && same_poles big.csv; }
check "identify: data x 1e160 give the poles of the data" big_data
tiny_data() { scaled 1e-300 tiny.csv && same_poles tiny.csv; }
check "identify: data x 1e-300 give the poles of the data" tiny_data
bom_data() { { printf '\357\273\277'; cat base.csv; } > bom.csv && same_poles bom.csv; }
check "identify: a byte-order mark before the header" bom_data
crlf_data() { sed 's/$/\r/' base.csv > crlf.csv && same_poles crlf.csv; }
check "identify: CRLF line ends" crlf_data

# compare: the model of base.csv (order 2) on bad settings and files; scaled data succeed.
model() { "$WASHOUT" identify base.csv --input u --output y --order 2 --past 10 --future 5 --no-feedthrough -o m.json > /dev/null 2>&1; }
CMP="compare m.json base.csv --input u --output y"
# shellcheck disable=SC2086
{
for flag in "--lags 0" "--lags 1000000000" "--horizon 0" "--horizon 1,0" "--horizon 1000000000" "--horizon -1" \
    "--dt 0" "--dt NaN" "--dt=-1" "--dt inf"; do
  check "compare $flag" eval "model && expect_fail $CMP $flag"
done
check "compare /dev/zero" eval 'model && expect_fail compare m.json /dev/zero --input u --output y'
check "compare a folder" eval 'model && expect_fail compare m.json . --input u --output y'
check "compare: the model is a folder" eval 'expect_fail compare . base.csv --input u --output y'
check "compare: the model is /dev/zero" eval 'expect_fail compare /dev/zero base.csv --input u --output y'
check "compare a FIFO" eval 'model && mkfifo f.csv && expect_fail compare m.json f.csv --input u --output y'
check "compare: duplicate selected column" eval 'model && printf "t,u,y,u\n0,1,2,3\n" > d.csv && expect_fail compare m.json d.csv --input u --output y'
check "compare: an endless line" eval 'model && head -c 3000000 /dev/zero > d.csv && expect_fail compare m.json d.csv --input u --output y'
}
# same_fits FILE: compare the model with base.csv and FILE; both succeed with the same fits.
same_fits() {
  model || { echo "no model"; return 1; }
  limited "$WASHOUT" compare m.json base.csv --input u --output y || { echo "base: exit $?"; return 1; }
  local f0 f
  f0="$(grep '^fit of' "$work/stdout")"
  limited "$WASHOUT" compare m.json "$1" --input u --output y || { echo "$1: exit $?: $(head -c 300 "$work/stderr")"; return 1; }
  f="$(grep '^fit of' "$work/stdout")"
  [ -n "$f0" ] && [ "$f" = "$f0" ] || { echo "fits differ: '$f' vs '$f0'"; return 1; }
}
check "compare: data x 1e160 give the fits of the data" eval 'scaled 1e160 big.csv && same_fits big.csv'
check "compare: data x 1e-300 give the fits of the data" eval 'scaled 1e-300 tiny.csv && same_fits tiny.csv'
