# The console's doors (sourced by scripts/adversarial/run): a foreign Host is refused on every
# route, a WebSocket upgrade from another page's origin opens no session while the page's own
# opens one, a half-sent request is closed after the header timeout while others are served,
# a --sessions that is a file stops the start in one line, pages that come and go leave no
# files and a bounded /api/status, and SIGTERM or kill -9 leaves complete CSV rows. Each case
# starts `washout console --port 0` in its case folder and reads the bound address from its
# first line; needs curl.

# console_start [ARGS…]: starts the console with a sessions folder in the case folder; sets
# console_pid, console_addr (ip:port) and console_port.
console_start() {
  command -v curl > /dev/null || { echo "curl is needed"; return 1; }
  "$WASHOUT" console --port 0 --sessions sessions "$@" > console.out 2> console.err &
  console_pid=$!
  local _
  for _ in $(seq 100); do
    console_addr="$(grep -o 'http://[0-9.:]*' console.out 2> /dev/null | head -1 | sed 's|http://||')"
    if [ -n "$console_addr" ]; then
      console_port="${console_addr##*:}"
      return 0
    fi
    kill -0 "$console_pid" 2> /dev/null || { echo "the console exited: $(head -c 300 console.err)"; return 1; }
    sleep 0.05
  done
  kill -9 "$console_pid" 2> /dev/null
  echo "no address printed within 5 s"
  return 1
}

# console_rows_complete: every CSV in sessions/ has whole rows (as many fields as its header,
# a final newline) and no temporary file is left.
console_rows_complete() {
  local f
  for f in sessions/*.csv; do
    [ -e "$f" ] || continue
    awk -F, 'NR == 1 { n = NF } NF != n { bad = 1 } END { exit bad }' "$f" || { echo "$f: a partial row"; return 1; }
    [ -z "$(tail -c 1 "$f")" ] || { echo "$f: no final newline"; return 1; }
  done
  if find sessions -name '*.tmp' | grep -q .; then echo "a temporary file was left"; return 1; fi
  return 0
}

# console_stop: SIGTERM; the console must exit 0 within 3 s and leave complete files.
console_stop() {
  local _ rc
  kill -TERM "$console_pid" 2> /dev/null
  for _ in $(seq 60); do kill -0 "$console_pid" 2> /dev/null || break; sleep 0.05; done
  if kill -0 "$console_pid" 2> /dev/null; then
    kill -9 "$console_pid"
    wait "$console_pid" 2> /dev/null
    echo "still running 3 s after SIGTERM"
    return 1
  fi
  wait "$console_pid"
  rc=$?
  [ "$rc" -eq 0 ] || { echo "exit $rc after SIGTERM: $(head -c 300 console.err)"; return 1; }
  console_rows_complete
}

# console_code HOST PATH [CURL ARGS…]: the status code of GET PATH with that Host header.
console_code() {
  local host="$1" path="$2"
  shift 2
  curl -s -o /dev/null --max-time 3 -w '%{http_code}' -H "Host: $host" "$@" "http://$console_addr$path"
}

# console_ws_open FD ORIGIN: a WebSocket handshake by hand on file descriptor FD (3 or 4), with
# that Origin ("" for none); sets ws_code to the status code of the answer and leaves FD open
# (call it in this shell, not in $(…): a subshell's descriptors close with it).
console_ws_open() {
  local fd="$1" origin="$2" head
  ws_code=""
  eval "exec $fd<>/dev/tcp/${console_addr%:*}/$console_port" || return 1
  {
    printf 'GET /ws HTTP/1.1\r\nHost: %s\r\n' "$console_addr"
    [ -n "$origin" ] && printf 'Origin: %s\r\n' "$origin"
    printf 'Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n'
    printf 'Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n'
  } >&"$fd"
  head="$(timeout 3 head -c 12 <&"$fd")"
  ws_code="${head#HTTP/1.1 }"
}

console_ws_close() { eval "exec $1<&-"; }

# console_status: /api/status into status.json.
console_status() { curl -s --max-time 3 -o status.json "http://$console_addr/api/status"; }

# console_status_field NAME: a top-level number of /api/status.
console_status_field() {
  console_status
  grep -o "\"$1\":[0-9]*" status.json | head -1 | cut -d: -f2
}

console_foreign_host() {
  console_start || return 1
  local path code
  printf 't\n0.00\n' > sessions/20260101-000000-1.csv
  for path in / /console.js /api/status /sessions/20260101-000000-1.csv /ws; do
    code="$(console_code "evil.example:$console_port" "$path")"
    [ "$code" = 403 ] || { echo "GET $path with a foreign Host: $code"; console_stop; return 1; }
  done
  code="$(console_code "localhost:$((console_port + 1))" /api/status)"
  [ "$code" = 403 ] || { echo "another port in Host: $code"; console_stop; return 1; }
  for path in / /api/status /sessions/20260101-000000-1.csv; do
    code="$(console_code "localhost:$console_port" "$path")"
    [ "$code" = 200 ] || { echo "GET $path from localhost: $code"; console_stop; return 1; }
  done
  console_stop
}

console_foreign_origin() {
  console_start || return 1
  local code origin
  for origin in http://evil.example null "http://localhost:$((console_port + 1))" "https://$console_addr"; do
    console_ws_open 3 "$origin"
    code="$ws_code"
    console_ws_close 3
    [ "$code" = 403 ] || { echo "upgrade from $origin: $code"; console_stop; return 1; }
  done
  code="$(console_status_field sessions_started)"
  [ "$code" = 0 ] || { echo "sessions started by other origins: $code"; console_stop; return 1; }
  console_stop
}

console_same_origin() {
  console_start --allow-origin http://tools.example:3000 || return 1
  local code origin
  for origin in "http://$console_addr" "http://localhost:$console_port" http://tools.example:3000 ""; do
    console_ws_open 3 "$origin"
    code="$ws_code"
    console_ws_close 3
    [ "$code" = 101 ] || { echo "upgrade from '${origin}': $code"; console_stop; return 1; }
  done
  console_stop
}

console_half_open() {
  console_start --header-timeout 1 || return 1
  local t0 t1 code
  exec 3<> "/dev/tcp/${console_addr%:*}/$console_port"
  exec 4<> "/dev/tcp/${console_addr%:*}/$console_port"
  printf 'GET /api/status HTTP/1.1\r\nHost: %s\r\n' "$console_addr" >&3
  t0="$(date +%s%N)"
  code="$(console_code "$console_addr" /api/status)"
  [ "$code" = 200 ] || { echo "a normal request beside the half-open ones: $code"; console_stop; return 1; }
  timeout 4 cat <&3 > /dev/null
  timeout 4 cat <&4 > /dev/null
  t1="$(date +%s%N)"
  exec 3<&- 4<&-
  if [ $(((t1 - t0) / 1000000)) -gt 3000 ]; then
    echo "half-open and idle connections still open after $(((t1 - t0) / 1000000)) ms"
    console_stop
    return 1
  fi
  console_stop
}

console_sessions_is_a_file() {
  printf 'mine\n' > notadir
  timeout 8 "$WASHOUT" console --port 0 --sessions notadir > out.txt 2> err.txt
  local rc=$?
  [ "$rc" -eq 2 ] || { echo "exit $rc"; return 1; }
  [ "$(wc -l < err.txt)" -eq 1 ] && grep -q '^error: --sessions notadir: not a folder' err.txt ||
    { echo "stderr: $(head -c 300 err.txt)"; return 1; }
  [ "$(cat notadir)" = mine ] || { echo "the file changed"; return 1; }
  [ ! -s out.txt ] || { echo "it served: $(head -c 200 out.txt)"; return 1; }
}

console_many_connects() {
  console_start || return 1
  local k code size listed
  for k in $(seq 60); do
    console_ws_open 3 "http://$console_addr"
    code="$ws_code"
    console_ws_close 3
    [ "$code" = 101 ] || { echo "connect $k: $code"; console_stop; return 1; }
    curl -s -o /dev/null --max-time 2 "http://$console_addr/" || { echo "GET / $k failed"; console_stop; return 1; }
  done
  sleep 0.3
  console_status
  size="$(wc -c < status.json)"
  listed="$(grep -o '"running":' status.json | wc -l)"
  if [ "$size" -gt 20000 ] || [ "$listed" -gt 36 ]; then
    echo "/api/status is $size bytes with $listed sessions after 60 connects"
    console_stop
    return 1
  fi
  if [ -n "$(ls -A sessions)" ]; then echo "files of sessions that did nothing: $(ls sessions | head -5)"; console_stop; return 1; fi
  console_stop
}

console_kill_9() {
  console_start --operator simulated || return 1
  local code
  console_ws_open 3 "http://$console_addr"
  [ "$ws_code" = 101 ] || { echo "upgrade: $ws_code"; console_stop; return 1; }
  sleep 1
  kill -9 "$console_pid"
  wait "$console_pid" 2> /dev/null
  console_ws_close 3
  ls sessions/*.csv > /dev/null 2>&1 || { echo "no session file after 1 s of balancing"; return 1; }
  [ "$(tail -n +2 sessions/*.csv | wc -l)" -ge 25 ] || { echo "fewer than 25 rows in 1 s"; return 1; }
  console_rows_complete
}

check console-foreign-host-refused console_foreign_host
check console-foreign-origin-opens-no-session console_foreign_origin
check console-own-origin-upgrades console_same_origin
check console-half-open-closed-after-header-timeout console_half_open
check console-sessions-a-file-one-line console_sessions_is_a_file
check console-many-connects-no-files-bounded-status console_many_connects
check console-kill-9-complete-rows console_kill_9
