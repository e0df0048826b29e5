// washout console page: draws what the server simulates and sends the mouse. Plain JS, no build.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const WINDOW_S = 20;          // strip-chart window (s)
  const KEEP = 2000;            // samples kept for drawing
  const PEND = 1.0;             // drawn pendulum length (m): a uniform 1 m rod

  // Everything the page knows; exposed for inspection (and the browser test).
  const st = {
    connected: false, session: null, h: 0.02, rail: 1.0,
    rows: [], received: 0, mouseSent: 0, rejected: 0,
    state: {}, controller: { id: 0 }, metrics: null, stats: null, notices: [],
    draws: 0,
  };
  window.washout = st;

  let ws = null;
  const send = (obj) => { if (ws && ws.readyState === 1) ws.send(JSON.stringify(obj)); };

  function log(level, text) {
    st.notices.push({ level, text });
    const li = document.createElement("li");
    li.className = level;
    li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
    const ul = $("log");
    ul.insertBefore(li, ul.firstChild);
    while (ul.children.length > 30) ul.removeChild(ul.lastChild);
  }

  function fmt(x, d = 3) {
    if (x === null || x === undefined || !isFinite(x)) return "–";
    const a = Math.abs(x);
    return a !== 0 && (a < 1e-3 || a >= 1e4) ? x.toExponential(2) : x.toFixed(d);
  }
  // Poles as text; a conjugate pair is written once as a ± bi, rounding-level imaginary parts dropped.
  const polesText = (ps) => ps
    .filter(([re, im]) => im >= -1e-8 * Math.max(1, Math.hypot(re, im)))
    .map(([re, im]) => Math.abs(im) <= 1e-8 * Math.max(1, Math.hypot(re, im)) ? fmt(re, 4) : `${fmt(re, 4)}±${fmt(im, 4)}i`)
    .join(", ");

  // --- connection ---------------------------------------------------------------------------
  function connect() {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`;
    ws = new WebSocket(url);
    ws.onopen = () => { st.connected = true; setConn("connected", ""); };
    ws.onclose = () => {
      st.connected = false;
      if (!st.refusedReason) setConn("disconnected: the session file is complete; reload for a new session", "bad");
    };
    ws.onerror = () => setConn("connection error", "bad");
    ws.onmessage = (ev) => {
      st.lastMessage = performance.now();
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      on[m.type] && on[m.type](m);
    };
  }
  function setConn(text, cls) { const c = $("conn"); c.textContent = text; c.className = `badge ${cls}`; }

  const on = {
    hello(m) {
      st.session = m.session; st.h = m.h; st.rail = m.rail;
      $("session").textContent = `session ${m.session}`;
      $("download").href = m.csv;
      $("download").setAttribute("download", `${m.session}.csv`);
    },
    samples(m) {
      for (const r of m.rows) st.rows.push(r);
      st.received += m.rows.length;
      if (st.rows.length > KEEP) st.rows.splice(0, st.rows.length - KEEP);
    },
    state(m) { st.state = m; showState(); },
    controller(m) { st.controller = m; showController(); showState(); },
    notice(m) { log(m.level, m.text); },
    stats(m) { st.stats = m; showStats(); },
    metrics(m) { st.metrics = m; showMetrics(); },
    rejected(m) { st.rejected = m.count; log("error", `message rejected by the server: ${m.reason}`); },
    refused(m) {
      st.refusedReason = m.reason;
      $("refused-text").textContent = `Refused: ${m.reason}`;
      $("refused").classList.remove("hidden");
      setConn("refused", "bad");
    },
  };

  // --- panel ----------------------------------------------------------------------------------
  function showState() {
    const s = st.state;
    const sup = $("support");
    sup.setAttribute("aria-pressed", s.support ? "true" : "false");
    sup.textContent = s.support ? "support: on" : "support: off";
    sup.disabled = !st.controller.id;
    sup.title = st.controller.id ? "" : "no controller yet: record, then identify and redesign";
    const rec = $("record");
    rec.setAttribute("aria-pressed", s.recording ? "true" : "false");
    rec.textContent = s.recording ? "■ stop recording" : "● record";
    $("recinfo").textContent = s.recording
      ? `recording: ${fmt(s.recorded_s, 1)} s (at least ${fmt(s.min_record_s, 0)} s usable needed)`
      : (s.recorded_s > 0 ? `recorded: ${fmt(s.recorded_s, 1)} s` : "not recording");
    $("redesign").disabled = !!s.redesign_running;
    $("redesign").textContent = s.redesign_running ? "identifying…" : "identify and redesign";
    for (const d of ["human", "simulated"]) $(`driver-${d}`).checked = s.driver === d;
    for (const a of ["servo", "force"]) {
      $(`actuator-${a}`).checked = s.actuator === a;
      $(`actuator-${a}`).disabled = s.driver === "simulated" && a !== "force";
    }
    $("alpha-shown").textContent = s.alpha_hidden ? "α hidden (drawn at random)" : "";
    $("waiting").classList.toggle("hidden", !(s.waiting && !s.fallen));
    const f = $("fallen");
    if (s.fallen) { $("fallen-text").textContent = `${s.fallen}.`; f.classList.remove("hidden"); }
    else f.classList.add("hidden");
    const units = s.actuator === "servo" ? ["m", "m"] : ["N", "N"];
    $("v-label").textContent = s.driver === "simulated"
      ? `v: simulated operator's force (N)` : `v: your command (${units[0]})`;
    $("u-label").textContent = `u: support input (${units[1]})`;
    $("hint").textContent = s.driver === "simulated"
      ? "The simulated operator of docs/operator.md is balancing. Switch support on, record, then identify and redesign."
      : (s.actuator === "servo" ? "Move the mouse over the rail: the cart follows it. Keep the pendulum upright."
        : "Mouse left/right of the centre pushes the cart with a force (2 N per metre). Keep the pendulum upright.");
  }

  function showController() {
    const c = st.controller;
    $("controller-id").textContent = c.id ? `#${c.id}` : "";
    $("controller-id").dataset.id = String(c.id || 0);
    if (!c.id) {
      $("controller").textContent = "none yet for this actuator: press record, balance for 20 s or more, then identify and redesign";
      return;
    }
    const rows = [
      ["source", c.label],
      ["order", c.order],
      ["poles", polesText(c.poles)],
      ["|K(1)|", fmt(c.k1_residual)],
      ["slowest |1 − p|", fmt(c.slowest_distance)],
    ];
    if (c.modulus_margin !== null && c.modulus_margin !== undefined) rows.push(["modulus margin", fmt(c.modulus_margin)]);
    if (c.peak_gain !== null && c.peak_gain !== undefined) rows.push(["peak |K|", fmt(c.peak_gain)]);
    if (c.model_poles && c.model_poles.length) rows.push(["model poles", polesText(c.model_poles)]);
    if (c.closed_loop_poles && c.closed_loop_poles.length) rows.push(["closed loop", polesText(c.closed_loop_poles)]);
    for (const n of c.notes || []) rows.push(["note", n]);
    const dl = document.createElement("dl");
    for (const [k, v] of rows) {
      const dt = document.createElement("dt"); dt.textContent = k;
      const dd = document.createElement("dd"); dd.textContent = v;
      dl.append(dt, dd);
    }
    $("controller").replaceChildren(dl);
  }

  function showStats() {
    const s = st.stats;
    const el = $("loop");
    el.textContent = `loop ${fmt(st.h * 1000, 0)} ms · late p99 ${fmt(s.late_p99_ms, 2)} ms · max ${fmt(s.late_max_ms, 1)} ms` +
      (s.caught_up || s.lost ? ` · caught up ${s.caught_up} · lost ${s.lost}` : "") +
      (s.dropped_frames ? ` · display dropped ${s.dropped_frames}` : "");
    el.className = `badge ${s.degraded ? "bad" : (s.lost || s.caught_up ? "warn" : "")}`;
    el.title = s.degraded
      ? `the real-time loop is late right now: ${fmt(s.window_late_max_ms, 1)} ms, ${s.window_missed} samples missed in the last 0.5 s`
      : "";
    if (s.degraded) el.textContent = `REAL-TIME DEGRADED (${fmt(s.window_late_max_ms, 1)} ms late) · ` + el.textContent;
    $("clock").textContent = `t = ${fmt(st.state.t || 0, 1)} s · trial ${st.state.trial || 0}`;
  }

  function showMetrics() {
    const tb = $("metrics").querySelector("tbody");
    const rows = (st.metrics.conditions || []).map((c) => {
      const tr = document.createElement("tr");
      const ratio = c.rms_theta_ratio === null ? "" : `${fmt(c.rms_theta_ratio, 2)} / ${fmt(c.std_v_ratio, 2)}`;
      for (const v of [c.condition, fmt(c.seconds, 1), fmt(c.rms_theta, 4), fmt(c.std_v, 4), fmt(c.mean_u, 4), ratio]) {
        const td = document.createElement("td"); td.textContent = v; tr.append(td);
      }
      return tr;
    });
    tb.replaceChildren(...rows);
  }

  // --- input ------------------------------------------------------------------------------------
  const scene = $("scene");
  let view = { cx: 380, cy: 330, scale: 300 };
  let lastMouse = null, lastSent = 0, mouseX = null;
  scene.addEventListener("pointermove", (ev) => {
    const r = scene.getBoundingClientRect();
    const px = (ev.clientX - r.left) * (scene.width / r.width);
    lastMouse = (px - view.cx) / view.scale;
    mouseX = lastMouse;
    const now = performance.now();
    if (now - lastSent >= 10) { flushMouse(); lastSent = now; }
  });
  function flushMouse() {
    if (lastMouse === null) return;
    send({ type: "mouse", x: lastMouse });
    st.mouseSent += 1;
    lastMouse = null;
  }
  setInterval(flushMouse, 20);
  // A silent server is shown, not hidden: no message for a second turns the loop badge red.
  setInterval(() => {
    if (st.connected && st.lastMessage && performance.now() - st.lastMessage > 1000) {
      const el = $("loop");
      el.textContent = `no data from the server for ${fmt((performance.now() - st.lastMessage) / 1000, 1)} s`;
      el.className = "badge bad";
    }
  }, 250);

  $("support").onclick = () => send({ type: "support", on: !st.state.support });
  $("record").onclick = () => send({ type: "record", on: !st.state.recording });
  $("redesign").onclick = () => send({ type: "redesign" });
  $("reset").onclick = () => send({ type: "reset" });
  $("reset-overlay").onclick = () => send({ type: "reset" });
  $("alpha-random").onclick = () => send({ type: "alpha" });
  $("alpha-set").onclick = () => {
    const v = parseFloat($("alpha-value").value);
    if (isFinite(v)) send({ type: "alpha", value: v });
  };
  // Keyboard: s support, r record, i identify and redesign, Enter reset (not while typing).
  document.addEventListener("keydown", (ev) => {
    if (ev.target instanceof HTMLInputElement || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const act = { s: "support", r: "record", i: "redesign", Enter: "reset" }[ev.key];
    if (act && !$(act).disabled) { $(act).click(); ev.preventDefault(); }
  });
  for (const d of ["human", "simulated"]) $(`driver-${d}`).onchange = () => send({ type: "driver", value: d });
  for (const a of ["servo", "force"]) $(`actuator-${a}`).onchange = () => send({ type: "actuator", value: a });

  // --- drawing ----------------------------------------------------------------------------------
  function drawScene() {
    const ctx = scene.getContext("2d");
    const W = scene.width, H = scene.height;
    view.scale = Math.min(W / 2.4, H / 1.55);
    view.cx = W / 2; view.cy = H - 0.25 * view.scale;
    // While a trial waits for the mouse, draw its upright start; otherwise the latest sample.
    const last = st.state.waiting ? null : st.rows[st.rows.length - 1];
    const a0 = st.state.alpha !== undefined ? st.state.alpha : 0.18;
    const alpha = last ? last[6] : a0, x = last ? last[4] : 0, theta = last ? last[5] : a0 + 0.01;
    const gain = last ? last[7] : 0;
    const S = view.scale;
    const P = (wx, wy) => [view.cx + wx * S, view.cy - wy * S];
    ctx.clearRect(0, 0, W, H);
    // ground reference (horizontal) and the rail
    ctx.strokeStyle = "#e1e4e8"; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.moveTo(0, view.cy); ctx.lineTo(W, view.cy); ctx.stroke();
    const ca = Math.cos(alpha), sa = Math.sin(alpha), R = st.rail;
    ctx.strokeStyle = "#59636e"; ctx.lineWidth = 5;
    ctx.beginPath(); ctx.moveTo(...P(-R * ca, -R * sa)); ctx.lineTo(...P(R * ca, R * sa)); ctx.stroke();
    for (const e of [-1, 1]) {   // end stops
      const [ex, ey] = P(e * R * ca, e * R * sa);
      ctx.fillStyle = "#59636e"; ctx.fillRect(ex - 4, ey - 14, 8, 14);
    }
    // cart (a box on the rail, rotated with it)
    const [cx, cy] = P(x * ca, x * sa);
    ctx.save(); ctx.translate(cx, cy); ctx.rotate(-alpha);
    ctx.fillStyle = gain > 0 ? "#2e6b3f" : "#2b4c6f";
    ctx.fillRect(-0.09 * S, -0.07 * S, 0.18 * S, 0.07 * S);
    ctx.restore();
    // pendulum: centre of gravity at cart + l (sin θ r̂ + cos θ n̂), r̂ along the rail, n̂ its normal
    const jx = x * ca - 0.07 * (-sa), jy = x * sa + 0.07 * ca;   // joint above the cart
    const dx = Math.sin(theta) * ca + Math.cos(theta) * (-sa);
    const dy = Math.sin(theta) * sa + Math.cos(theta) * ca;
    ctx.strokeStyle = "#b5482d"; ctx.lineWidth = 6; ctx.lineCap = "round";
    ctx.beginPath(); ctx.moveTo(...P(jx, jy)); ctx.lineTo(...P(jx + PEND * dx, jy + PEND * dy)); ctx.stroke();
    ctx.fillStyle = "#1d232a"; ctx.beginPath(); ctx.arc(...P(jx, jy), 5, 0, 2 * Math.PI); ctx.fill();
    // the true vertical through the joint, faint
    ctx.strokeStyle = "rgba(0,0,0,0.12)"; ctx.lineWidth = 1; ctx.setLineDash([4, 4]);
    ctx.beginPath(); ctx.moveTo(...P(jx, jy)); ctx.lineTo(...P(jx, jy + PEND)); ctx.stroke(); ctx.setLineDash([]);
    // where the mouse is (the cart's command, servo)
    if (mouseX !== null && st.state.driver !== "simulated") {
      ctx.strokeStyle = "rgba(43,76,111,0.5)"; ctx.lineWidth = 2;
      const mx = view.cx + mouseX * S;
      ctx.beginPath(); ctx.moveTo(mx, view.cy + 0.12 * S); ctx.lineTo(mx, view.cy + 0.2 * S); ctx.stroke();
    }
    // status text
    ctx.fillStyle = "#4a5560"; ctx.font = "13px system-ui, sans-serif";
    const s = st.state;
    ctx.fillText(`${s.driver === "simulated" ? "simulated operator" : "you"} · ${s.actuator || ""} · support ${gain > 0 ? (gain < 1 ? "fading" : "on") : "off"}${s.recording ? " · ● recording" : ""}`, 10, 20);
  }

  function drawChart(id, col, color) {
    const cv = $(id), ctx = cv.getContext("2d");
    const W = cv.width, H = cv.height;
    ctx.clearRect(0, 0, W, H);
    const rows = st.rows;
    if (!rows.length) return;
    const tEnd = rows[rows.length - 1][0], t0 = tEnd - WINDOW_S;
    let lo = Infinity, hi = -Infinity;
    for (const r of rows) if (r[0] >= t0) { lo = Math.min(lo, r[col]); hi = Math.max(hi, r[col]); }
    const mid = (hi + lo) / 2, half = Math.max((hi - lo) / 2 * 1.15, 1e-3);
    const X = (t) => (t - t0) / WINDOW_S * W, Y = (v) => H / 2 - (v - mid) / half * (H / 2 - 4);
    // support shading
    ctx.fillStyle = "rgba(46,107,63,0.10)";
    for (const r of rows) if (r[0] >= t0 && r[7] > 0) ctx.fillRect(X(r[0]), 0, Math.max(1, W / (WINDOW_S / st.h)), H);
    // zero line
    if (lo < 0 && hi > 0) { ctx.strokeStyle = "#d5d9de"; ctx.beginPath(); ctx.moveTo(0, Y(0)); ctx.lineTo(W, Y(0)); ctx.stroke(); }
    ctx.strokeStyle = color; ctx.lineWidth = 1.3; ctx.beginPath();
    let first = true;
    for (const r of rows) {
      if (r[0] < t0) continue;
      const p = [X(r[0]), Y(r[col])];
      if (first) { ctx.moveTo(...p); first = false; } else ctx.lineTo(...p);
    }
    ctx.stroke();
    ctx.fillStyle = "#6b7580"; ctx.font = "11px system-ui, sans-serif";
    ctx.fillText(fmt(mid + half, 3), W - 60, 12); ctx.fillText(fmt(mid - half, 3), W - 60, H - 4);
  }

  function frame() {
    drawScene();
    drawChart("chart-phi", 1, "#b5482d");
    drawChart("chart-v", 2, "#2b4c6f");
    drawChart("chart-u", 3, "#2e6b3f");
    st.draws += 1;
    requestAnimationFrame(frame);
  }

  showState();
  showController();
  connect();
  requestAnimationFrame(frame);
})();
