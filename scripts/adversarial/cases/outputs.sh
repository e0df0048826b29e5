# Outputs: collisions, extensions, folders, --force on special files, signals.
ID="identify base.csv --input u --output y --order 2"
# shellcheck disable=SC2086
{
cli "identify: -o and --report the same file" 2 $ID -o same.json --report same.json
cli "identify: --report over -o by another name" 2 $ID -o m.json --report ./m.json
cli "identify: --report over --plot via .." 2 $ID -o m.json --plot m.svg --report sub/../m.svg
cli "identify: --plot with a bad extension" 2 $ID -o m.json --plot m.txt
cli "identify: --plot under a file" 2 $ID -o m.json --plot base.csv/p.svg
cli "identify: --report in an unwritable folder" 2 $ID -o m.json --report /proc/washout-report.txt
cli "identify: -o over the data" 2 $ID -o base.csv --force
cli "identify: -o is a folder" 2 $ID -o .
cli "identify: -o ends with a slash" 2 $ID -o m/
cli "compare: --plot over the model" 2 compare k.json base.csv --input u --output y --plot k.json
cli "design: -o over the plant" 2 design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o pendulum.json --force
cli "design: -o exists without --force" 2 design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o k.json
cli "design: --force over /dev/null" 2 design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o /dev/null --force
cli "design: the plant has a pole at 1 and -o needs new folders" 2 design m0.json -o new/deeper/k.json
}
fifo_force() { mkfifo f.json; expect_fail design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o f.json --force; local rc=$?; [ -p f.json ] || { echo "the FIFO was replaced"; rc=1; }; rm -f f.json; return $rc; }
check "design: --force over a FIFO" fifo_force
link_force() { echo keep > t.json; ln -s t.json l.json; expect_fail design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o l.json --force && [ "$(cat t.json)" = keep ]; }
check "design: --force over a symbolic link" link_force
busy_out() { mkdir o && echo mine > o/notes.txt && expect_fail experiment --out o && [ "$(ls -A o)" = notes.txt ]; }
check "experiment: a non-empty --out without --force" busy_out
taken_name() { mkdir -p o/fig5.png && expect_fail experiment --out o --force; }
check "experiment: --force but fig5.png is a folder" taken_name
cli "experiment: --out is a file" 2 experiment --out base.csv
# A signal at any time leaves nothing: early (computing), and during the write phase.
signalled "experiment: SIGINT while computing" INT 1 experiment --runs 1 --out o
signalled "experiment: SIGTERM while computing" TERM 1.5 experiment --runs 1 --out o
signalled "identify: SIGINT at once" INT 0.05 $ID -o m.json
write_phase() { # SIG: waits for a staged file, then signals
  "$WASHOUT" experiment --runs 1 --out o > /dev/null 2>&1 & local pid=$! i
  for i in $(seq 4000); do
    if compgen -G "o/.washout-staging-*/*" > /dev/null || compgen -G "o/.washout-staging-*/.*tmp*" > /dev/null; then break; fi
    sleep 0.005
  done
  kill -s "$1" $pid; wait $pid; local rc=$?
  [ $rc -eq $((128 + $(kill -l "$1"))) ] || { echo "exit $rc"; return 1; }
  [ ! -e o ] || { echo "left: $(ls -A o)"; return 1; }
}
check "experiment: SIGINT in the write phase" write_phase INT
check "experiment: SIGTERM in the write phase" write_phase TERM
check "experiment: SIGHUP in the write phase" write_phase HUP
# A reader that closes the pipe early cannot stop a command between its staging and its commit.
closed_pipe() {
  "$WASHOUT" identify base.csv --input u --output y --order 2 -o m.json > /dev/null 2>&1 || { echo "identify failed"; return 1; }
  "$WASHOUT" compare m.json base.csv --input u --output y --plot p.svg --horizon 1,5,10 2>/dev/null | true
  [ -s p.svg ] || { echo "no plot"; return 1; }
  ! compgen -G ".washout-staging-*" > /dev/null || { echo "a staging folder was left"; return 1; }
}
check "compare --plot into a pipe closed at once" closed_pipe
# Paths that are unusual but fine.
dotdot() { "$WASHOUT" design pendulum.json --state-poles=0.9,0.85 --observer-poles=0.8,0.75 -o new/../x.json > /dev/null 2>&1 && [ -s x.json ] && [ ! -e new ]; }
check "design: -o through a missing folder and .." dotdot
linked_out() { mkdir real && ln -s real o && limited "$WASHOUT" experiment --runs 1 --out o && [ -s real/metrics.json ] && [ -L o ]; }
check "experiment: --out is a symbolic link to an empty folder" linked_out
