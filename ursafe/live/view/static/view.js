// ursafe monitor: live view. The page's state, fed by the server-sent event stream
// (/events: a full snapshot, then deltas a few times a second), and a small canvas
// plotter: per joint, each detector's estimate (its minimum and maximum per time bin)
// against its band, over the last `window` seconds of the controller's clock.
"use strict";

const COLOURS = ["#1565c0", "#ef6c00", "#2e7d32", "#6a1b9a", "#00838f", "#5d4037"];
const HIT = "#d32f2f";
const KEEP = 200; // onsets, events, status lines kept

const S = {
  gen: null, labels: [], joints: 6, window: 10, bin: 0.025,
  b: [], data: {}, onsets: new Map(), events: new Map(), status: new Map(),
  spans: [], stream: {}, payload: null, drift: [], t: null, tLast: null, samples: 0,
};
const plots = [];
let pending = false;

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  return e;
}

function fmt(x, d) {
  return x === null || x === undefined ? "–" : Number(x).toFixed(d);
}

// ------------------------------------------------------------------ state
function resetSeries(labels) {
  S.labels = labels.slice();
  S.b = [];
  S.data = {};
  for (const lab of S.labels) S.data[lab] = { min: [], max: [], lower: [], upper: [], out: [] };
}

function keepLast(map) {
  while (map.size > KEEP) map.delete(map.keys().next().value);
}

function apply(doc) {
  const relabel = doc.labels.join("\u0000") !== S.labels.join("\u0000");
  if (doc.type === "full" || doc.gen !== S.gen || relabel) {
    resetSeries(doc.labels);
    if (doc.type === "full") { S.onsets.clear(); S.events.clear(); S.status.clear(); }
  }
  S.gen = doc.gen; S.joints = doc.joints; S.window = doc.window; S.bin = doc.bin;
  const ser = doc.series;
  for (let k = 0; k < doc.bins.length; k++) {
    const id = doc.bins[k];
    const last = S.b.length ? S.b[S.b.length - 1] : null;
    if (last !== null && id < last) continue;
    const replace = last !== null && id === last;
    if (!replace) S.b.push(id);
    for (const lab of S.labels) {
      const src = ser[lab], dst = S.data[lab];
      for (const key of ["min", "max", "lower", "upper", "out"]) {
        if (replace) dst[key][dst[key].length - 1] = src[key][k];
        else dst[key].push(src[key][k]);
      }
    }
  }
  const nb = Math.round(S.window / S.bin);
  let drop = 0;
  const lastId = S.b.length ? S.b[S.b.length - 1] : 0;
  while (drop < S.b.length && S.b[drop] <= lastId - nb) drop++;
  if (drop) {
    S.b.splice(0, drop);
    for (const lab of S.labels) for (const key in S.data[lab]) S.data[lab][key].splice(0, drop);
  }
  for (const o of doc.onsets) S.onsets.set(o.i, o);
  for (const e of doc.events) S.events.set(e.i, e);
  for (const s of doc.status) S.status.set(s.i, s);
  keepLast(S.onsets); keepLast(S.events); keepLast(S.status);
  S.spans = doc.spans; S.stream = doc.stream; S.payload = doc.payload; S.drift = doc.drift;
  S.t = doc.t; S.tLast = doc.t_last; S.samples = doc.samples;
  if (!pending) { pending = true; requestAnimationFrame(render); }
}

// ------------------------------------------------------------------ the plotter
function niceStep(span, target) {
  const raw = span / Math.max(1, target);
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function makePlot(j) {
  const box = el("div", "plot");
  box.dataset.joint = String(j + 1);
  const canvas = el("canvas");
  box.appendChild(canvas);
  document.getElementById("plots").appendChild(box);
  return { j, box, canvas, lo: null, hi: null };
}

function visibleRange(j) {
  let lo = Infinity, hi = -Infinity;
  for (const lab of S.labels) {
    const d = S.data[lab];
    for (let k = 0; k < S.b.length; k++) {
      for (const key of ["min", "max", "lower", "upper"]) {
        const v = d[key][k] === null ? null : d[key][k][j];
        if (v === null || v === undefined) continue;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    }
  }
  if (!isFinite(lo)) { lo = -1; hi = 1; }
  lo = Math.min(lo, 0); hi = Math.max(hi, 0);
  const pad = 0.08 * Math.max(hi - lo, 1e-3);
  return [lo - pad, hi + pad];
}

function drawPlot(p) {
  const c = p.canvas, j = p.j;
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (w < 10 || h < 10) return;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const L = 48, R = 8, T = 20, B = 18, pw = w - L - R, ph = h - T - B;
  // the window fills from the left, then scrolls
  const tFirst = S.b.length ? S.b[0] * S.bin : 0;
  const tEnd = Math.max(S.tLast === null ? 0 : S.tLast, tFirst + S.window);
  const t0 = tEnd - S.window;
  const X = (t) => L + ((t - t0) / S.window) * pw;
  // y range: grows at once, shrinks smoothly (no jumping axis)
  const [lo, hi] = visibleRange(j);
  if (p.lo === null || lo < p.lo || hi > p.hi) { p.lo = lo; p.hi = hi; }
  else { p.lo += 0.15 * (lo - p.lo); p.hi += 0.15 * (hi - p.hi); }
  const Y = (v) => T + ((p.hi - v) / (p.hi - p.lo)) * ph;
  // grid and axes
  g.font = "11px system-ui, sans-serif";
  g.strokeStyle = "#e6e9ef"; g.fillStyle = "#6b7686"; g.lineWidth = 1;
  const ys = niceStep(p.hi - p.lo, 5);
  g.textAlign = "right"; g.textBaseline = "middle";
  for (let v = Math.ceil(p.lo / ys) * ys; v <= p.hi; v += ys) {
    const y = Math.round(Y(v)) + 0.5;
    g.beginPath(); g.moveTo(L, y); g.lineTo(L + pw, y); g.stroke();
    g.fillText(Math.abs(v) < 1e-9 ? "0" : String(+v.toPrecision(4)), L - 4, y);
  }
  const xs = niceStep(S.window, 5);
  g.textAlign = "center"; g.textBaseline = "top";
  for (let t = Math.ceil(t0 / xs) * xs; t <= tEnd + 1e-9; t += xs) {
    const x = Math.round(X(t)) + 0.5, text = String(+t.toFixed(3)) + " s";
    g.beginPath(); g.moveTo(x, T); g.lineTo(x, T + ph); g.stroke();
    const half = g.measureText(text).width / 2;  // kept inside the canvas
    g.fillText(text, Math.min(Math.max(x, half + 1), w - half - 1), T + ph + 3);
  }
  g.strokeStyle = "#9aa3b2";
  g.beginPath(); g.moveTo(L, Y(0)); g.lineTo(L + pw, Y(0)); g.stroke();
  g.strokeRect(L + 0.5, T + 0.5, pw - 1, ph - 1);
  g.save();
  g.beginPath(); g.rect(L, T, pw, ph); g.clip();
  const bw = Math.max(1, (S.bin / S.window) * pw);
  S.labels.forEach((lab, i) => {
    const col = COLOURS[i % COLOURS.length], d = S.data[lab];
    // the band: between the lower and the upper bound, broken at gaps
    const runs = [];
    let run = [];
    for (let k = 0; k < S.b.length; k++) {
      const a = d.lower[k] && d.lower[k][j], z = d.upper[k] && d.upper[k][j];
      const gap = k > 0 && S.b[k] - S.b[k - 1] > 3;
      if (a === null || z === null || a === undefined || z === undefined || gap) {
        if (run.length) runs.push(run);
        run = [];
        if (gap && a !== null && z !== null && a !== undefined && z !== undefined) run.push(k);
        continue;
      }
      run.push(k);
    }
    if (run.length) runs.push(run);
    for (const r of runs) {
      const xk = (k) => X(S.b[k] * S.bin + 0.5 * S.bin);
      g.beginPath();
      r.forEach((k, n) => (n ? g.lineTo(xk(k), Y(d.upper[k][j])) : g.moveTo(xk(k), Y(d.upper[k][j]))));
      for (let n = r.length - 1; n >= 0; n--) g.lineTo(xk(r[n]), Y(d.lower[r[n]][j]));
      g.closePath();
      g.globalAlpha = 0.12; g.fillStyle = col; g.fill();
      g.globalAlpha = 0.7; g.strokeStyle = col; g.lineWidth = 1; g.setLineDash([4, 3]);
      g.beginPath(); r.forEach((k, n) => (n ? g.lineTo(xk(k), Y(d.upper[k][j])) : g.moveTo(xk(k), Y(d.upper[k][j])))); g.stroke();
      g.beginPath(); r.forEach((k, n) => (n ? g.lineTo(xk(k), Y(d.lower[k][j])) : g.moveTo(xk(k), Y(d.lower[k][j])))); g.stroke();
      g.setLineDash([]); g.globalAlpha = 1;
    }
    // the estimate: its extremes in each bin; red where a sample left the band
    for (let k = 0; k < S.b.length; k++) {
      const mn = d.min[k] && d.min[k][j], mx = d.max[k] && d.max[k][j];
      if (mn === null || mx === null || mn === undefined || mx === undefined) continue;
      const out = d.out[k] && d.out[k][j];
      const x = X(S.b[k] * S.bin), y1 = Y(mx), y2 = Y(mn);
      g.fillStyle = out ? HIT : col;
      g.fillRect(x, y1 - 0.75, out ? Math.max(bw, 2) : bw, Math.max(1.5, y2 - y1 + 0.75));
    }
  });
  // the collisions declared on this joint
  g.strokeStyle = HIT; g.fillStyle = HIT; g.lineWidth = 1.5; g.setLineDash([5, 3]);
  g.textAlign = "left"; g.textBaseline = "top";
  for (const o of S.onsets.values()) {
    if (o.t === null || o.t < t0 || o.t > tEnd || !o.joints.includes(j + 1)) continue;
    const x = Math.round(X(o.t)) + 0.5;
    g.beginPath(); g.moveTo(x, T); g.lineTo(x, T + ph); g.stroke();
    const wide = g.measureText(o.observer).width;
    g.fillText(o.observer, x + 4 + wide > L + pw ? x - 4 - wide : x + 4, T + 2);
  }
  g.setLineDash([]);
  g.restore();
  // title and legend
  g.fillStyle = "#1d2430"; g.font = "600 12px system-ui, sans-serif";
  g.textAlign = "left"; g.textBaseline = "alphabetic";
  g.fillText("joint " + (j + 1) + "  [N m]", L, T - 6);
  g.font = "11px system-ui, sans-serif"; g.textAlign = "right";
  let xr = L + pw;
  for (let i = S.labels.length - 1; i >= 0; i--) {
    const lab = S.labels[i];
    g.fillStyle = "#1d2430"; g.fillText(lab, xr, T - 6);
    xr -= g.measureText(lab).width + 4;
    g.fillStyle = COLOURS[i % COLOURS.length]; g.fillRect(xr - 9, T - 15, 9, 9);
    xr -= 18;
  }
}

// ------------------------------------------------------------------ the panels
function joints(list) { return list.join(","); }

const shown = {}; // list id -> what it shows (rebuilt only when that changes)

function fill(id, items, make, none) {
  const lis = items.map(make);
  const key = lis.map((li) => li.className + "|" + li.textContent).join("\n") || none || "";
  if (shown[id] === key) return;
  shown[id] = key;
  const ul = document.getElementById(id);
  ul.replaceChildren(...lis);
  if (!lis.length && none) ul.appendChild(el("li", "none", none));
}

function onsetItem(o) {
  const li = el("li", "onset",
    `t = ${fmt(o.t, 3)} s · ${o.observer} · joints ${joints(o.joints)} · peak ` +
    `${fmt(o.peak, 1)} N m (joint ${o.peak_joint}) · latency ${fmt(o.latency_ms, 2)} ms`);
  li.dataset.joints = joints(o.joints); li.dataset.observer = o.observer; li.dataset.t = String(o.t);
  return li;
}

function eventItem(e) {
  let link = "link " + (e.link === null ? "?" : e.link);
  if (e.alternatives && e.alternatives.length) link += " (or " + e.alternatives.join("/") + ")";
  const force = e.force === null ? "" : ` · |F| ${fmt(e.force, 0)} N`;
  const li = el("li", "event",
    `t = ${fmt(e.t_start, 3)} .. ${fmt(e.t_end, 3)} s · ${e.observer} · joints ` +
    `${joints(e.joints)} · ${link}${force} · peak ${fmt(e.peak, 1)} N m (joint ${e.peak_joint})`);
  li.dataset.joints = joints(e.joints); li.dataset.observer = e.observer;
  li.dataset.link = e.link === null ? "" : String(e.link);
  return li;
}

function openOnsets() {
  const closed = new Set();
  for (const e of S.events.values()) closed.add(e.observer + "@" + e.t_start);
  return [...S.onsets.values()].filter((o) => !closed.has(o.observer + "@" + o.t));
}

function render() {
  pending = false;
  while (plots.length < S.joints) plots.push(makePlot(plots.length));
  for (const p of plots) drawPlot(p);
  document.getElementById("clock").textContent =
    S.t === null ? "t = –" : `t = ${fmt(S.t, 3)} s`;
  // the banner: an open collision; else the last event for a window's time (a hit of
  // a few milliseconds must not flash by unseen); else how many so far
  const open = openOnsets(), banner = document.getElementById("collision");
  const events = [...S.events.values()].sort((a, b) => b.i - a.i);
  const last = events.length ? events[0] : null;
  if (open.length) {
    const js = [...new Set(open.flatMap((o) => o.joints))].sort((a, b) => a - b);
    const who = [...new Set(open.map((o) => o.observer))].join(", ");
    banner.textContent = `COLLISION · joints ${joints(js)} · ${who}`;
    banner.className = "hit";
  } else if (last && S.t !== null && last.t_end !== null && S.t - last.t_end <= S.window) {
    banner.textContent =
      `collision at t = ${fmt(last.t_start, 3)} s · joints ${joints(last.joints)} · ${last.observer}`;
    banner.className = "recent";
  } else {
    const n = S.onsets.size;
    banner.textContent = n ? `no collision now (${n} so far)` : "no collision";
    banner.className = "clear";
  }
  for (const [key, value] of Object.entries(S.stream)) {
    const td = document.getElementById(key);
    if (!td) continue;
    td.textContent = String(value);
    td.classList.toggle("bad", key !== "received" && value > 0);
  }
  const newest = (m) => [...m.values()].sort((a, b) => b.i - a.i);
  fill("onsets", newest(S.onsets), onsetItem, "none");
  fill("events", newest(S.events), eventItem, "none");
  fill("spans", [...S.spans].reverse(), (s) => {
    const li = el("li", s.fault ? "span fault" : "span", s.text);
    li.dataset.reason = s.reason;
    return li;
  }, "none");
  document.getElementById("payload").textContent =
    "payload: " + (S.payload === null ? "the model's own" : S.payload);
  const findings = [];
  for (const d of S.drift) {
    for (const f of d.findings || []) findings.push({ d, f });
  }
  fill("drift", findings, ({ d, f }) => el("li", "drift",
    `${d.detector}: ${f.cause} (${f.size}), joint(s) ${joints(f.joints || [])}` +
    (f.t === null || f.t === undefined ? "" : ` from t = ${fmt(f.t, 1)} s`)),
    S.drift.length ? "no drift found" : "drift: not estimated yet");
  fill("status", newest(S.status).slice(0, 12), (s) => el("li", "", s.message), null);
}

// ------------------------------------------------------------------ the stream
function connect() {
  const state = document.getElementById("connection");
  const es = new EventSource("events");
  es.onopen = () => { state.textContent = "live"; state.className = "state on"; };
  es.onmessage = (ev) => apply(JSON.parse(ev.data));
  es.onerror = () => { state.textContent = "disconnected (monitor stopped?)"; state.className = "state off"; };
}

window.addEventListener("resize", () => { if (!pending) { pending = true; requestAnimationFrame(render); } });
connect();
