// The ground station page: reads /telemetry (Server-Sent Events, FORMATS.md "Ground station
// telemetry"), plots it with uPlot, and sends command-port lines to POST /command with the
// session token from the address (#token=...). Without a token the page is read-only.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const hash = new URLSearchParams(location.hash.slice(1));
  const token = hash.get("token") || new URLSearchParams(location.search).get("token") || "";
  const KEEP_S = 600 + 30;             // the longest window, and a margin
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                  "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

  // what a test (or a curious user, in the console) can read
  const stats = window.liveStats = {
    received: 0, steps: 0, renders: 0, drawn: 0, latencies: [], last: null, meta: null,
    ended: null, authorized: false, replies: []
  };

  let meta = null, session = null, lastSeq = 0, edge = 0;
  let paused = false, dirty = false, windowS = 120;
  let plots = null, profile = null, units = [];
  let pendingWalls = [];
  const buf = newBuffers(0);

  function newBuffers(n) {
    return { t: [], h_ref: [], h_true: [], altitude: [], radar: [], u: [], servo: [], duty: [],
             lateness: [], period: [], ctrl: Array.from({ length: n }, () => []), spikes: [] };
  }

  function resetBuffers(n) {
    const b = newBuffers(n);
    for (const k of Object.keys(b)) buf[k] = b[k];
  }

  // -- plots -------------------------------------------------------------------------------

  function width(el) { return Math.max(el.clientWidth, 240); }

  function makePlot(el, height, series, axes, extra) {
    const opts = Object.assign({
      width: width(el), height: height, series: series, axes: axes,
      scales: { x: { time: false } }, legend: { live: false },
      cursor: { drag: { x: false, y: false } }
    }, extra || {});
    const data = series.map(() => []);
    return new uPlot(opts, data, el);
  }

  function line(label, color, opts) {
    return Object.assign({ label: label, stroke: color, width: 1.5, spanGaps: false,
                           points: { show: false } }, opts || {});
  }

  function createPlots() {
    const kind = meta.kind;
    const t = { label: "t [s]" };
    units = meta.units || [];
    resetBuffers(units.length);
    for (const el of document.querySelectorAll(".plot")) el.textContent = "";
    const p = {};
    p.alt = makePlot($("plot-alt"), 230, [
      t,
      line("h_ref", "#222", { dash: [6, 4] }),
      line("true (sim)", "#2ca02c"),
      line("filtered", "#1f77b4", { width: 2 }),
      line("radar", "#ff7f0e", { paths: () => null, points: { show: true, size: 3, fill: "#ff7f0e" } })
    ], [{}, { label: "m" }]);
    p.cmd = makePlot($("plot-cmd"), 190, [
      t,
      line("u [V]", "#d62728", { width: 2 }),
      line("duty", "#9467bd", { scale: "duty" }),
      line("servo [deg]", "#7f7f7f", { scale: "deg", dash: [2, 3] })
    ], [{}, { label: "V" }, { scale: "deg", side: 1, grid: { show: false } }],
    { scales: { x: { time: false }, deg: { range: [-10, 190] }, duty: { range: [0, 1] } } });
    const title = { snn: "SNN: hidden spikes and traces", ann: "ANN: hidden activations",
                    pid: "PID: P, I and D terms [V]" }[kind] || "Controller";
    $("ctrl-title").textContent = units.length ? title : "Controller: not in this stream";
    $("raster").hidden = kind !== "snn" || !units.length;
    const cs = [t].concat(units.map((u, i) => line(kind === "pid" ? u.toUpperCase() : "n" + u,
                                                   COLORS[i % COLORS.length])));
    p.ctrl = makePlot($("plot-ctrl"), 170, cs, [{}, {}]);
    const floorHook = (u) => {
      if (!profile) return;
      const ctx = u.ctx;
      ctx.save();
      const top = u.bbox.top, h = u.bbox.height;
      const vline = (x, color, dash) => {
        const px = u.valToPos(x, "x", true);
        ctx.strokeStyle = color; ctx.setLineDash(dash); ctx.lineWidth = 1.5;
        ctx.beginPath(); ctx.moveTo(px, top); ctx.lineTo(px, top + h); ctx.stroke();
      };
      if (profile.gate) { vline(profile.gate[0], "#aaa", [3, 3]); vline(profile.gate[1], "#aaa", [3, 3]); }
      if (profile.range !== null && profile.range !== undefined) vline(profile.range, profile.valid ? "#2ca02c" : "#c77c00", []);
      ctx.restore();
    };
    p.radar = makePlot($("plot-radar"), 170, [
      { label: "range [m]" },
      line("power", "#1f77b4", { width: 2 }),
      line("CFAR threshold", "#d62728", { dash: [5, 4] })
    ], [{}, {}], { hooks: { draw: [floorHook] } });
    p.timing = makePlot($("plot-timing"), 170, [
      t,
      line("lateness", "#d62728"),
      line("period", "#1f77b4", { scale: "period" })
    ], [{}, { label: "late" }, { scale: "period", side: 1, grid: { show: false } }]);
    plots = p;
    resize();
  }

  function resize() {
    if (!plots) return;
    for (const [name, el] of [["alt", "plot-alt"], ["cmd", "plot-cmd"], ["ctrl", "plot-ctrl"],
                              ["radar", "plot-radar"], ["timing", "plot-timing"]]) {
      const p = plots[name];
      p.setSize({ width: width($(el)), height: p.height });
    }
    const c = $("raster");
    c.width = Math.max(c.clientWidth, 240);
    dirty = true;
  }

  function lowerBound(a, x) {
    let lo = 0, hi = a.length;
    while (lo < hi) { const m = (lo + hi) >> 1; if (a[m] < x) lo = m + 1; else hi = m; }
    return lo;
  }

  function render() {
    if (!plots || buf.t.length === 0) return;
    const tEnd = buf.t[buf.t.length - 1];
    const t0 = tEnd - windowS;
    const i0 = lowerBound(buf.t, t0);
    const s = (a) => a.slice(i0);
    const ts = s(buf.t);
    plots.alt.setData([ts, s(buf.h_ref), s(buf.h_true), s(buf.altitude), s(buf.radar)]);
    plots.cmd.setData([ts, s(buf.u), s(buf.duty), s(buf.servo)]);
    plots.ctrl.setData([ts].concat(buf.ctrl.map(s)));
    plots.timing.setData([ts, s(buf.lateness), s(buf.period)]);
    if (profile) {
      plots.radar.setData([profile.x, profile.power, profile.thr]);
    }
    if (meta && meta.kind === "snn" && units.length) drawRaster();
    stats.renders += 1;
    stats.drawn = ts.length;
    const now = Date.now() / 1000;
    for (const w of pendingWalls) {
      stats.latencies.push(now - w);
    }
    if (stats.latencies.length > 2000) stats.latencies.splice(0, stats.latencies.length - 2000);
    pendingWalls = [];
  }

  // the raster shares the trace plot's time axis: same scale, same left edge
  function drawRaster() {
    const c = $("raster"), ctx = c.getContext("2d"), u = plots.ctrl;
    const dpr = window.devicePixelRatio || 1;
    const left = u.bbox.left / dpr, w = u.bbox.width / dpr;
    const t0 = u.scales.x.min, t1 = u.scales.x.max;
    const n = Math.max(units.length, 1), rowH = (c.height - 6) / n;
    ctx.clearRect(0, 0, c.width, c.height);
    ctx.font = "10px sans-serif";
    for (let i = 0; i < n; i++) {
      ctx.fillStyle = i % 2 ? "#f4f6f9" : "#fbfcfd";
      ctx.fillRect(left, 3 + rowH * i, w, rowH);
      ctx.fillStyle = "#6a7385";
      ctx.fillText("n" + i, Math.max(left - 22, 0), 3 + rowH * (i + 0.75));
    }
    if (!(t1 > t0)) return;
    const span = t1 - t0;
    const j0 = lowerBound(buf.spikes.map((sp) => sp[0]), t0);
    for (let j = j0; j < buf.spikes.length; j++) {
      const [ts, i] = buf.spikes[j];
      if (ts > t1) break;
      ctx.fillStyle = COLORS[i % COLORS.length];
      ctx.fillRect(left + (ts - t0) / span * w - 1, 3 + rowH * i + 1, 2, Math.max(rowH - 2, 1));
    }
  }

  function frame() {
    if (dirty && !paused) { dirty = false; render(); }
    requestAnimationFrame(frame);
  }

  // -- the stream --------------------------------------------------------------------------

  function onMeta(m) {
    edge = m.edge || 0;                    // messages up to here are history, not live
    if (session !== m.session) {           // a new flight (or the first): start over
      session = m.session;
      lastSeq = 0;
      meta = m;
      stats.meta = m;
      profile = null;
      createPlots();
      $("events").textContent = "";
      $("banner").hidden = true;
      $("source").textContent = m.source + (m.sim ? " (sim, " + m.clock + " clock)" : "") +
        (m.kind ? " \u00b7 " + m.kind.toUpperCase() : "");
      if (m.envelope) { $("sp").min = m.envelope[0]; $("sp").max = m.envelope[1]; }
      checkAccess();
    }
  }

  function push(a, v) { a.push(v === undefined ? null : v); }

  function onStep(m) {
    stats.steps += 1;
    stats.last = m;
    const t = m.t;
    if (buf.t.length && t < buf.t[buf.t.length - 1]) return;   // time only goes forward
    push(buf.t, t); push(buf.h_ref, m.h_ref); push(buf.h_true, m.h_true);
    push(buf.altitude, m.altitude);
    push(buf.radar, m.radar && m.radar.valid ? m.radar.range : null);
    push(buf.u, m.u); push(buf.servo, m.servo_deg); push(buf.duty, m.duty);
    push(buf.lateness, m.lateness_ms); push(buf.period, m.period_ms);
    const c = m.controller || {};
    const vals = c.trace || c.hidden || (c.p !== undefined ? [c.p, c.i, c.d] : null);
    for (let i = 0; i < buf.ctrl.length; i++) push(buf.ctrl[i], vals ? vals[i] : null);
    if (c.spikes) c.spikes.forEach((z, i) => { if (z) buf.spikes.push([t, i]); });
    if (m.radar && m.radar.profile_db && meta && meta.radar) {
      const bm = meta.radar.bin_m;
      const x = m.radar.profile_db.map((_, k) => k * bm);
      profile = { x: x, power: m.radar.profile_db, thr: x.map(() => m.radar.threshold_db),
                  range: m.radar.range, valid: m.radar.valid, gate: meta.radar.gate };
    } else if (profile && m.radar) {
      profile.range = m.radar.range; profile.valid = m.radar.valid;
    }
    trim(t - KEEP_S);
    header(m);
    if (typeof m.wall === "number" && m.seq > edge) pendingWalls.push(m.wall);
    dirty = true;
  }

  function trim(tMin) {
    if (buf.t.length < 64 || buf.t[0] >= tMin) return;
    const k = lowerBound(buf.t, tMin);
    for (const key of ["t", "h_ref", "h_true", "altitude", "radar", "u", "servo", "duty",
                       "lateness", "period"]) buf[key].splice(0, k);
    for (const a of buf.ctrl) a.splice(0, k);
    const ks = lowerBound(buf.spikes.map((sp) => sp[0]), tMin);
    buf.spikes.splice(0, ks);
  }

  function badge(el, text, cls) { el.textContent = text; el.className = "badge " + (cls || ""); }

  function header(m) {
    $("clock").textContent = "t = " + m.t.toFixed(1) + " s";
    const mode = m.mode || "";
    badge($("mode"), mode + (m.reference && m.reference !== "schedule" ? " \u00b7 " + m.reference : ""),
          mode === "fly" || mode === "teleop" ? "ok" : mode === "envelope" ? "warn" : "bad");
    badge($("valid"), m.valid ? "radar valid" : "radar stale", m.valid ? "ok" : "bad");
    const r = m.radar;
    if (r) {
      $("radar-info").textContent = r.valid
        ? "floor " + r.range.toFixed(3) + " m, SNR " + (r.snr_db === null ? "-" : r.snr_db.toFixed(1)) + " dB, frame " + r.frame
        : "no valid floor (" + r.reason + "), frame " + r.frame;
    }
    $("timing-info").textContent = "deadline misses " + (m.deadline_misses ?? "-") +
      ", skipped ticks " + (m.skipped ?? "-") + ", ticks " + (m.ticks ?? "-") +
      (m.lateness_ms !== null && m.lateness_ms !== undefined ? ", lateness " + m.lateness_ms.toFixed(2) + " ms" : "");
    $("power").textContent = "battery " + (m.battery_v === null || m.battery_v === undefined ? "\u2013 (not measured)" : m.battery_v.toFixed(2) + " V") +
      ", motor duty " + (m.duty === null ? "-" : (100 * m.duty).toFixed(1) + " %") +
      ", servo " + (m.servo_deg === null ? "-" : m.servo_deg.toFixed(0) + " deg");
  }

  function onEvent(m) {
    const li = document.createElement("li");
    const text = m.text || "";
    li.textContent = (m.t === null ? "" : m.t.toFixed(1) + " s  ") + text;
    if (/^mode |deadline|radar|watchdog|exit/.test(text)) li.className = "safety";
    else if (/^command/.test(text)) li.className = "command";
    const ol = $("events");
    ol.insertBefore(li, ol.firstChild);
    while (ol.children.length > 200) ol.removeChild(ol.lastChild);
  }

  function onEnd(m) {
    stats.ended = m.summary || {};
    const s = stats.ended;
    const b = $("banner");
    b.textContent = "flight over: " + (s.reason || "ended") + (s.exit_code !== undefined ? " (exit " + s.exit_code + ")" : "") +
      (s.deadline_misses !== undefined ? ", " + s.deadline_misses + " deadline misses" : "");
    b.hidden = false;
    setControls(false);
    if (es) es.close();
    badge($("conn"), "ended", "");
  }

  let es = null;
  function connect() {
    es = new EventSource("/telemetry?backlog=1");
    es.onopen = () => badge($("conn"), "live", "ok");
    es.onerror = () => { if (!stats.ended) badge($("conn"), "reconnecting", "warn"); };
    es.onmessage = (ev) => {
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      stats.received += 1;
      if (m.type === "meta") { onMeta(m); return; }
      if (m.seq !== undefined) {
        if (m.seq <= lastSeq) return;        // already have it (a resumed stream)
        lastSeq = m.seq;
      }
      if (m.type === "step") onStep(m);
      else if (m.type === "event") onEvent(m);
      else if (m.type === "end") onEnd(m);
    };
  }

  // -- controls ----------------------------------------------------------------------------

  const BUTTONS = { setpoint: "btn-setpoint", schedule: "btn-schedule", land: "btn-land",
                    stop: "btn-stop" };

  function setControls(on) {
    const allowed = (meta && meta.controls) || [];
    for (const [name, id] of Object.entries(BUTTONS)) {
      $(id).disabled = !(on && allowed.includes(name));
    }
    $("sp").disabled = !(on && allowed.includes("setpoint"));
  }

  function checkAccess() {
    setControls(false);
    const allowed = (meta && meta.controls) || [];
    if (!allowed.length) {
      $("access").textContent = "read-only: " + (meta ? meta.source : "this") + " takes no commands";
      return;
    }
    if (!token) {
      $("access").textContent = "read-only: open the address printed at start (with #token=...) to steer";
      return;
    }
    fetch("/auth", { headers: { Authorization: "Bearer " + token }, cache: "no-store" })
      .then((r) => {
        stats.authorized = r.ok;
        setControls(r.ok && !stats.ended);
        $("access").textContent = r.ok ? "controls enabled" : "read-only: the token was refused";
      })
      .catch(() => { $("access").textContent = "read-only: cannot check the token"; });
  }

  function send(line) {
    const rep = $("reply");
    rep.textContent = "\u2026 " + line;
    rep.className = "reply";
    return fetch("/command", {
      method: "POST", cache: "no-store",
      headers: { Authorization: "Bearer " + token, "Content-Type": "text/plain" },
      body: line
    }).then((r) => r.json().then((j) => {
      stats.replies.push(j.reply);
      rep.textContent = j.reply;
      rep.className = "reply" + (j.ok ? "" : " err");
      return j;
    })).catch((e) => { rep.textContent = "error " + e; rep.className = "reply err"; });
  }

  $("btn-setpoint").addEventListener("click", () => {
    const v = Number($("sp").value);
    if (!Number.isFinite(v)) { $("reply").textContent = "error not a number"; return; }
    send("setpoint " + v);
  });
  $("btn-schedule").addEventListener("click", () => send("schedule"));
  $("btn-land").addEventListener("click", () => send("land"));
  $("btn-stop").addEventListener("click", () => send("stop"));
  $("btn-pause").addEventListener("click", () => {
    paused = !paused;
    $("btn-pause").textContent = paused ? "Resume" : "Pause";
    $("btn-pause").className = paused ? "on" : "";
    dirty = true;
  });
  $("window").addEventListener("change", () => { windowS = Number($("window").value); dirty = true; });
  window.addEventListener("resize", resize);

  connect();
  requestAnimationFrame(frame);
})();
