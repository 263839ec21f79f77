// The pbjax viewer page: loads a map, takes start and goal clicks, asks the server to plan with
// one or two planners, plays each search trace on its canvas and shows the nine metrics.
"use strict";

const FREE = [255, 255, 255], BLOCKED = [38, 38, 51], EARLY = [41, 89, 179], LATE = [179, 217, 250];
const PATH = "#d62728", START = "#2ca02c", GOAL = "#ff7f0e", TREE = "#1f77b4";
const VIEW = 400; // canvas side in pixels
const UNITS = {time: "ms", max_memory: "MB", path_length: "", distance_left: "", path_deviation: "%",
               search_space: "%", obstacle_clearance: "", smoothness: "deg", success: ""};

const S = {config: null, map: null, start: null, goal: null, panels: [{}, {}], anim: 0};
const $ = (id) => document.getElementById(id);

function message(text, info) {
  const m = $("message");
  m.textContent = text || "";
  m.className = info ? "info" : "";
}

async function api(path, body) {
  const r = await fetch(path, body === undefined ? {} : {method: "POST", headers: {"Content-Type": "application/json"},
                                                         body: JSON.stringify(body)});
  const j = await r.json();
  if (!r.ok) throw new Error(j.error || ("HTTP " + r.status));
  return j;
}

function fillPlanner(k) {
  const name = $("planner-" + k).value;
  const p = S.config.planners.find((q) => q.name === name);
  $("options-" + k).value = JSON.stringify(p ? p.options : {});
}

async function init() {
  S.config = await api("/api/config");
  for (const f of S.config.families) $("family").add(new Option(f, f));
  $("family").value = "house";
  for (const f of S.config.files) $("file").add(new Option(f, f));
  for (const k of [0, 1]) {
    const sel = $("planner-" + k);
    for (const p of S.config.planners) sel.add(new Option(p.name + (p.trace ? "" : " (no trace)"), p.name));
    sel.value = k === 0 ? "astar" : "dijkstra";
    sel.addEventListener("change", () => fillPlanner(k));
    fillPlanner(k);
    $("canvas-" + k).addEventListener("click", (ev) => onClick(ev, k));
  }
  const body = $("metrics").tBodies[0];
  for (const m of S.config.metrics) {
    const tr = body.insertRow();
    tr.insertCell().textContent = m.replace(/_/g, " ") + (UNITS[m] ? " (" + UNITS[m] + ")" : "");
    for (const k of [0, 1]) {
      const td = tr.insertCell();
      td.id = "metric-" + m + "-" + k;
      if (k === 1) { td.className = "col-1"; td.hidden = true; }
    }
  }
  $("source").addEventListener("change", () => {
    const file = $("source").value === "file";
    $("gen-controls").hidden = file;
    $("file-controls").hidden = !file;
  });
  $("compare").addEventListener("change", () => {
    const on = $("compare").checked;
    $("panel-1").hidden = !on;
    for (const el of document.querySelectorAll(".col-1, #metrics-head-1")) el.hidden = !on;
  });
  $("load").addEventListener("click", loadMap);
  $("run").addEventListener("click", run);
  await loadMap();
  document.body.dataset.ready = "1";
}

async function loadMap() {
  message("loading map ...", true);
  const spec = $("source").value === "file" ? {file: $("file").value}
    : {family: $("family").value, seed: Number($("seed").value), size: Number($("size").value)};
  try {
    const m = await api("/api/map", spec);
    const [h, w] = m.shape;
    const occ = new Uint8Array(h * w);
    for (let i = 0; i < h * w; i++) occ[i] = m.occupancy.charCodeAt(i) === 49 ? 1 : 0;
    const scale = Math.min(VIEW / w, VIEW / h);
    S.map = {id: m.id, h, w, occ, scale, name: m.name};
    S.start = m.start; S.goal = m.goal;
    for (const k of [0, 1]) {
      const c = $("canvas-" + k);
      c.width = Math.round(w * scale); c.height = Math.round(h * scale);
      S.panels[k] = {};
      $("status-" + k).textContent = "";
      c.dataset.done = "0";
    }
    clearMetrics();
    showCells();
    redraw();
    message("map " + m.name + ": " + h + " x " + w + " cells; click to set start and goal, then Run", true);
  } catch (e) {
    message(e.message);
  }
}

function showCells() {
  $("start-cell").textContent = S.start ? "(" + S.start.join(", ") + ")" : "-";
  $("goal-cell").textContent = S.goal ? "(" + S.goal.join(", ") + ")" : "-";
}

function onClick(ev, k) {
  if (!S.map) return;
  const c = $("canvas-" + k), rect = c.getBoundingClientRect();
  const col = Math.floor((ev.clientX - rect.left) * (c.width / rect.width) / S.map.scale);
  const row = Math.floor((ev.clientY - rect.top) * (c.height / rect.height) / S.map.scale);
  if (row < 0 || col < 0 || row >= S.map.h || col >= S.map.w) return;
  const which = document.querySelector("input[name=click]:checked").value;
  if (S.map.occ[row * S.map.w + col]) {
    message(which + ": cell (" + row + ", " + col + ") is blocked; pick a free cell");
    return;
  }
  if (which === "start") {
    S.start = [row, col];
    document.querySelector("input[name=click][value=goal]").checked = true;
  } else {
    S.goal = [row, col];
  }
  message(which + " set to (" + row + ", " + col + ")", true);
  for (const j of [0, 1]) { S.panels[j] = {}; $("canvas-" + j).dataset.done = "0"; $("status-" + j).textContent = ""; }
  clearMetrics();
  showCells();
  redraw();
}

function clearMetrics() {
  for (const m of S.config.metrics) for (const k of [0, 1]) $("metric-" + m + "-" + k).textContent = "";
}

function fmt(name, v) {
  if (v === null || v === undefined) return "n/a";
  if (name === "success") return v ? "yes" : "no";
  if (name === "time") return (v * 1000).toFixed(3);
  return Number(v).toFixed(4);
}

async function run() {
  if (!S.map) return;
  const ks = $("compare").checked ? [0, 1] : [0];
  const results = [];
  for (const k of ks) {
    let options;
    try {
      options = JSON.parse($("options-" + k).value || "{}");
    } catch (e) {
      message("options of planner " + (k + 1) + ": not valid JSON (" + e.message + ")");
      return;
    }
    $("status-" + k).textContent = "planning ...";
    $("canvas-" + k).dataset.done = "0";
    try {
      results.push([k, await api("/api/plan", {map: S.map.id, start: S.start, goal: S.goal, planner: $("planner-" + k).value,
                                               options, seed: Number($("seed").value) || 0})]);
    } catch (e) {
      $("status-" + k).textContent = "failed";
      message(e.message);
      return;
    }
  }
  message("");
  for (const [k, r] of results) {
    $("metrics-head-" + k).textContent = r.planner;
    for (const m of S.config.metrics) $("metric-" + m + "-" + k).textContent = fmt(m, r.metrics[m]);
    S.panels[k] = prepare(r);
  }
  animate(results.map(([k]) => k));
}

function prepare(r) {
  // the search in the order it is played: cell indices sorted by step, or the points
  const p = {r, upto: -1, pathShown: 0};
  if (r.trace.kind === "cells") {
    const steps = r.trace.steps, n = r.trace.n_steps;
    const count = new Int32Array(n + 1);
    for (const s of steps) if (s >= 0) count[s + 1]++;
    for (let i = 1; i <= n; i++) count[i] += count[i - 1];
    const order = new Int32Array(count[n]);
    const pos = count.slice(0, n);
    steps.forEach((s, i) => { if (s >= 0) order[pos[s]++] = i; });
    p.order = order; p.bounds = count; // cells of step s: order[count[s] .. count[s + 1])
  }
  p.img = baseImage();
  return p;
}

function baseImage() {
  const {h, w, occ} = S.map;
  const img = new ImageData(w, h);
  for (let i = 0; i < h * w; i++) {
    const c = occ[i] ? BLOCKED : FREE;
    img.data[4 * i] = c[0]; img.data[4 * i + 1] = c[1]; img.data[4 * i + 2] = c[2]; img.data[4 * i + 3] = 255;
  }
  return img;
}

function paintCells(p, upto) {
  // colours the cells settled at steps (p.upto, upto] by step
  if (!p.order || upto <= p.upto) return;
  const n = Math.max(p.r.trace.n_steps - 1, 1);
  const d = p.img.data;
  for (let s = p.upto + 1; s <= upto; s++) {
    const t = s / n;
    const col = [0, 1, 2].map((j) => Math.round(EARLY[j] * (1 - t) + LATE[j] * t));
    for (let q = p.bounds[s]; q < p.bounds[s + 1]; q++) {
      const i = p.order[q];
      if (S.map.occ[i]) continue;
      d[4 * i] = col[0]; d[4 * i + 1] = col[1]; d[4 * i + 2] = col[2];
    }
  }
  p.upto = upto;
}

function draw(k) {
  const c = $("canvas-" + k), ctx = c.getContext("2d"), p = S.panels[k], sc = S.map.scale;
  const img = p.img || baseImage();
  const off = document.createElement("canvas");
  off.width = S.map.w; off.height = S.map.h;
  off.getContext("2d").putImageData(img, 0, 0);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(off, 0, 0, S.map.w * sc, S.map.h * sc);
  const xy = (q) => [(q[1] + 0.5) * sc, (q[0] + 0.5) * sc];
  if (p.r && p.r.trace.kind === "points" && p.upto >= 0) {
    const pts = p.r.trace.points, par = p.r.trace.parent;
    ctx.strokeStyle = TREE; ctx.lineWidth = 1;
    ctx.beginPath();
    for (let j = 0; j <= Math.min(p.upto, pts.length - 1); j++) {
      const [x, y] = xy(pts[j]);
      if (par) {
        if (par[j] >= 0) { const [x0, y0] = xy(pts[par[j]]); ctx.moveTo(x0, y0); ctx.lineTo(x, y); }
      } else if (j === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    }
    ctx.stroke();
  }
  if (p.r && p.pathShown > 1) {
    ctx.strokeStyle = PATH; ctx.lineWidth = Math.max(2, sc / 2); ctx.lineJoin = "round";
    ctx.beginPath();
    p.r.path.slice(0, p.pathShown).forEach((q, j) => { const [x, y] = xy(q); if (j) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
  }
  const rad = Math.max(3, sc * 0.8);
  for (const [q, col] of [[S.start, START], [S.goal, GOAL]]) {
    if (!q) continue;
    const [x, y] = xy(q);
    ctx.fillStyle = col; ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.arc(x, y, rad, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  }
}

function redraw() { for (const k of [0, 1]) draw(k); }

function animate(ks) {
  const token = ++S.anim;
  const total = Math.max(0, Number($("duration").value) || 0) * 1000;
  const searchMs = total * 0.75, pathMs = total - searchMs;
  const t0 = performance.now();
  function frame(now) {
    if (token !== S.anim) return;
    const t = now - t0;
    let done = true;
    for (const k of ks) {
      const p = S.panels[k], n = p.r.trace.n_steps, L = p.r.path.length;
      const fs = searchMs > 0 ? Math.min(1, t / searchMs) : 1;
      const fp = pathMs > 0 ? Math.min(1, Math.max(0, (t - searchMs) / pathMs)) : 1;
      const upto = Math.ceil(fs * n) - 1;
      paintCells(p, upto);
      p.upto = Math.max(p.upto, upto);
      p.pathShown = fs < 1 ? 0 : Math.ceil(fp * L);
      const finished = fs >= 1 && fp >= 1;
      $("status-" + k).textContent = finished
        ? p.r.planner + ": " + n + " steps, " + (L ? "path of " + L + " waypoints" : "no path")
        : p.r.planner + ": step " + Math.max(0, upto + 1) + " / " + n;
      draw(k);
      if (finished) $("canvas-" + k).dataset.done = "1"; else done = false;
    }
    if (!done) requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
}

init().catch((e) => message("viewer failed to start: " + e.message));
