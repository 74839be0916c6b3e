// motionsynth's page: a plain script over the HTTP API, nothing loaded from elsewhere.
// Every /v1 call goes through api(), which adds the X-API-Key header when a key is set;
// progress is read from /events with fetch (EventSource cannot send headers).
"use strict";

const $ = (id) => document.getElementById(id);
const state = { chains: {}, examples: {}, extras: {}, run: null, urls: {} };

// -- the API ---------------------------------------------------------------------------------
function headers(extra) {
  const h = Object.assign({}, extra || {});
  const key = $("api-key").value.trim();
  if (key) h["X-API-Key"] = key;
  return h;
}

async function api(path, options) {
  const opts = Object.assign({}, options || {});
  opts.headers = headers(opts.headers);
  return fetch(path, opts);
}

async function apiJson(path, options) {
  const r = await api(path, options);
  const body = await r.json().catch(() => ({ detail: r.status + " " + r.statusText }));
  return { status: r.status, body };
}

// A picture (or any blob) as an object URL under a name, the previous one of that name freed.
async function blobUrl(name, path) {
  const r = await api(path);
  if (!r.ok) throw new Error(path + ": " + r.status);
  const url = URL.createObjectURL(await r.blob());
  if (state.urls[name]) URL.revokeObjectURL(state.urls[name]);
  state.urls[name] = url;
  return url;
}

// Server-sent events over fetch: calls onEvent(name, data) per event until the stream ends.
async function followEvents(path, onEvent, signal) {
  const r = await api(path, { signal, headers: { Accept: "text/event-stream" } });
  if (!r.ok) throw new Error("events: " + r.status);
  const reader = r.body.getReader();
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer = (buffer + decoder.decode(value, { stream: true })).replace(/\r\n/g, "\n");
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      let name = "message", data = "";
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) name = line.slice(6).trim();
        else if (line.startsWith("data:")) data += line.slice(5).trim();
      }
      if (data) onEvent(name, JSON.parse(data));
    }
  }
}

// -- the locations table ---------------------------------------------------------------------
// Components of each location field; a matrix is 3x3, or 4x4 in the homogeneous format.
function fieldSize(field, format) {
  if (field === "matrix") return format === "homogeneous" ? 16 : 9;
  return { axis: 3, quaternion: 4, translation: 3 }[field] || 1;
}

function columns() {
  const chain = state.chains[$("chain").value];
  const format = $("format").value;
  const cols = [];
  for (const field of Object.keys(chain.location_formats[format])) {
    const n = fieldSize(field, format);
    for (let j = 0; j < n; j++) {
      const label = n === 1 ? field : field === "matrix"
        ? `m${Math.floor(j / Math.sqrt(n)) + 1}${(j % Math.sqrt(n)) + 1}`
        : field + "_" + ("xyzw"[j]);
      cols.push({ field, index: n === 1 ? null : j, label });
    }
  }
  return cols;
}

function drawHeader() {
  const tr = document.createElement("tr");
  tr.innerHTML = "<th>#</th>" + columns().map((c) => `<th>${c.label}</th>`).join("");
  $("locations").tHead.replaceChildren(tr);
}

function addRow(values) {
  const tr = document.createElement("tr");
  const index = document.createElement("td");
  index.className = "index";
  tr.appendChild(index);
  columns().forEach((c, k) => {
    const td = document.createElement("td");
    td.dataset.field = c.field;
    if (c.index !== null) td.dataset.component = c.index;
    const input = document.createElement("input");
    input.value = values && values[k] !== undefined ? values[k] : "";
    input.setAttribute("aria-label", c.label);
    td.appendChild(input);
    tr.appendChild(td);
  });
  $("locations").tBodies[0].appendChild(tr);
  renumber();
}

function renumber() {
  const rows = [...$("locations").tBodies[0].rows];
  rows.forEach((tr, i) => { tr.dataset.row = i; tr.cells[0].textContent = i + 1; });
  $("count").textContent = rows.length + " locations (at least 5; 6 or more make the problem approximate)";
}

// A cell's text as a number, or as it was typed: the API then names the bad field.
function cellValue(text) {
  const t = text.trim();
  const n = Number(t);
  return t !== "" && Number.isFinite(n) ? n : t;
}

function readLocations() {
  const cols = columns();
  const format = $("format").value;
  return [...$("locations").tBodies[0].rows].map((tr) => {
    const loc = {};
    cols.forEach((c, k) => {
      const v = cellValue(tr.cells[k + 1].firstChild.value);
      if (c.index === null) { loc[c.field] = v; return; }
      (loc[c.field] = loc[c.field] || []).push(v);
    });
    if (loc.matrix) {
      const n = Math.sqrt(fieldSize("matrix", format));
      loc.matrix = Array.from({ length: n }, (_, i) => loc.matrix.slice(i * n, i * n + n));
    }
    return loc;
  });
}

function formatOf(loc) {
  if ("x" in loc) return "pose";
  if ("matrix" in loc) return loc.matrix.length === 4 ? "homogeneous" : "matrix";
  return "quaternion" in loc ? "quaternion" : "axis_angle";
}

function valuesOf(loc) {
  return columns().map((c) => {
    const v = loc[c.field];
    if (c.index === null) return v;
    return c.field === "matrix" ? v.flat()[c.index] : v[c.index];
  });
}

function setLocations(locations) {
  if (locations.length) setFormat(formatOf(locations[0]));
  $("locations").tBodies[0].replaceChildren();
  locations.forEach((loc) => addRow(valuesOf(loc)));
}

function setChain(name) {
  $("chain").value = name;
  const chain = state.chains[name];
  $("format").replaceChildren(...Object.keys(chain.location_formats).map((f) => new Option(f, f)));
  $("chain-help").textContent = chain.help || `${chain.family} ${chain.kind} chain, ${chain.design_parameters} design parameters`;
  drawHeader();
}

function setFormat(format) {
  if ($("format").value !== format) { $("format").value = format; drawHeader(); }
}

function loadRequest(body) {
  clearErrors();
  setChain(body.chain);
  setLocations(body.locations || []);
  $("starts").value = body.starts || 32;
  $("seed").value = body.seed || 0;
  state.extras = {};
  for (const [k, v] of Object.entries(body)) {
    if (!["chain", "locations", "starts", "seed"].includes(k)) state.extras[k] = v;
  }
}

function loadPaste() {
  const text = $("paste").value.trim();
  $("paste-error").textContent = "";
  try {
    if (text.startsWith("{") || text.startsWith("[")) {
      const data = JSON.parse(text);
      if (Array.isArray(data)) setLocations(data);
      else loadRequest(Object.assign({ chain: $("chain").value }, data));
      return;
    }
    const rows = text.split(/\r?\n/).map((l) => l.split(/[,;\t]/).map((s) => s.trim()))
      .filter((r) => r.length && r.some((s) => s !== ""));
    if (rows.length && rows[0].some((s) => !Number.isFinite(Number(s)))) rows.shift(); // header
    $("locations").tBodies[0].replaceChildren();
    rows.forEach((r) => addRow(r));
  } catch (e) {
    $("paste-error").textContent = "cannot read it: " + e.message;
  }
}

// -- errors next to what they name -------------------------------------------------------------
function clearErrors() {
  $("error").textContent = "";
  document.querySelectorAll(".cell-error").forEach((e) => e.remove());
  document.querySelectorAll(".bad").forEach((e) => e.classList.remove("bad"));
  document.querySelectorAll(".field-error").forEach((e) => { e.textContent = ""; });
}

function showError(loc, msg) {
  const path = loc[0] === "body" ? loc.slice(1) : loc;
  if (path[0] === "locations" && Number.isInteger(path[1])) {
    const tr = $("locations").tBodies[0].rows[path[1]];
    if (tr) {
      const cells = [...tr.cells].slice(1).filter((td) => td.dataset.field === path[2]);
      const exact = cells.find((td) => Number(td.dataset.component) === path[3]) || cells[0];
      const where = exact || tr.cells[0];
      (exact ? cells : [tr]).forEach((e) => e.classList.add("bad"));
      const note = document.createElement("span");
      note.className = "cell-error";
      note.dataset.loc = path.join(".");
      note.textContent = msg;
      where.appendChild(note);
      return;
    }
  }
  const field = document.querySelector(`.field-error[data-loc="${path[0]}"]`);
  if (field && path.length <= 2) { field.textContent += (field.textContent ? "; " : "") + msg; return; }
  $("error").textContent += path.join(".") + ": " + msg + "\n";
}

function showAnswerError(status, body) {
  if (Array.isArray(body.detail)) body.detail.forEach((e) => showError(e.loc, e.msg));
  else $("error").textContent = status + ": " + (body.detail || JSON.stringify(body));
}

// -- a run -------------------------------------------------------------------------------------
function resetRun() {
  if (state.run && state.run.abort) state.run.abort.abort();
  stopAnimation();
  state.run = null;
  clearErrors();
  $("progress").value = 0; $("progress").max = 1;
  $("best").textContent = "–"; $("done").textContent = "";
  $("trace").removeAttribute("src"); $("mechanism").removeAttribute("src");
  $("solutions").tBodies[0].replaceChildren();
  $("design").textContent = "none yet";
  $("animation-box").hidden = true;
  for (const id of ["download-json", "download-svg", "download-png"]) $(id).removeAttribute("href");
}

function request() {
  return Object.assign({}, state.extras, {
    chain: $("chain").value,
    locations: readLocations(),
    starts: cellValue($("starts").value),
    seed: cellValue($("seed").value),
  });
}

async function submit() {
  resetRun();
  $("status").textContent = "submitting";
  const { status, body } = await apiJson("/v1/syntheses", {
    method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(request()),
  });
  if (status !== 202) { $("status").textContent = "rejected"; showAnswerError(status, body); return; }
  const run = { id: body.id, links: body.links, abort: new AbortController(), tracing: false, again: false };
  state.run = run;
  $("run").disabled = true; $("cancel").disabled = false;
  $("status").textContent = "queued";
  let final = null;
  try {
    await followEvents(body.links.events, (name, data) => {
      if (name === "progress") { showProgress(data); refreshTrace(run); } else final = name;
    }, run.abort.signal);
  } catch (e) {
    if (state.run !== run) return; // a newer run took over
    $("error").textContent = "lost the progress stream: " + e.message;
  }
  if (state.run === run) await finish(run, final);
}

function showProgress(p) {
  $("status").textContent = p.status;
  $("progress").max = Math.max(p.total, 1); $("progress").value = p.done;
  $("done").textContent = `(${p.done} of ${p.total} starts)`;
  if (p.best) $("best").textContent = p.best.objective.toExponential(4);
}

// The convergence picture follows the run: one request at a time, the last one wins.
async function refreshTrace(run) {
  if (run.tracing) { run.again = true; return; }
  run.tracing = true;
  try {
    const url = await blobUrl("trace", run.links.self + "/trace.svg");
    if (state.run === run) $("trace").src = url;
  } catch (e) { /* the next progress event tries again */ }
  run.tracing = false;
  if (run.again) { run.again = false; refreshTrace(run); }
}

async function finish(run, final) {
  $("run").disabled = false; $("cancel").disabled = true;
  const { status, body } = await apiJson(run.links.self);
  if (status !== 200) { showAnswerError(status, body); return; }
  $("status").textContent = body.status;
  showProgress({ status: body.status, done: body.progress.done, total: body.progress.total, best: body.best });
  await refreshTrace(run);
  if (body.status !== "finished") { if (body.error) $("error").textContent = body.error; return; }
  run.result = body.result;
  const json = new Blob([JSON.stringify(body.result, null, 1)], { type: "application/json" });
  if (state.urls.json) URL.revokeObjectURL(state.urls.json);
  $("download-json").href = state.urls.json = URL.createObjectURL(json);
  $("best").textContent = body.result.best.objective.toExponential(4);
  listSolutions(run);
  await choose(run, 1);
}

function designClass(design) {
  return design.grashof || design.spherical_grashof || "dyad";
}

function listSolutions(run) {
  const rows = run.result.solutions.map((s) => {
    const tr = document.createElement("tr");
    tr.dataset.rank = s.rank;
    const starts = s.starts.length + " (" + s.starts.slice(0, 6).join(", ") + (s.starts.length > 6 ? ", …" : "") + ")";
    tr.innerHTML = `<td>${s.rank}</td><td>${s.objective.toExponential(4)}</td>` +
      `<td>${designClass(s.design)}${s.defects ? (s.defects.buildable ? ", buildable" : ", not buildable") : ""}` +
      `${s.degenerate ? " (degenerate)" : ""}</td><td>${starts}</td>`;
    if (s.degeneracy && s.degeneracy.reasons.length) tr.title = "degenerate: " + s.degeneracy.reasons.join("; ");
    tr.onclick = () => choose(run, s.rank);
    return tr;
  });
  $("solutions").tBodies[0].replaceChildren(...rows);
}

async function choose(run, rank) {
  for (const tr of $("solutions").tBodies[0].rows) tr.classList.toggle("chosen", Number(tr.dataset.rank) === rank);
  const sol = run.result.solutions[rank - 1];
  $("design").textContent = JSON.stringify(sol.design, null, 1);
  const base = run.links.self + "/plot";
  try {
    const svg = await blobUrl("svg", `${base}.svg?solution=${rank}`);
    if (state.run !== run) return;
    $("mechanism").src = svg;
    $("mechanism").dataset.solution = rank;
    $("download-svg").href = svg;
    $("download-png").href = await blobUrl("png", `${base}.png?solution=${rank}`);
  } catch (e) {
    $("error").textContent = "picture: " + e.message;
  }
  if (run.result.chain.startsWith("planar")) animate(run, rank);
}

// -- the animation (planar chains) -------------------------------------------------------------
const anim = { frame: null, playing: true, k: 0, motion: null };

function stopAnimation() {
  if (anim.frame) cancelAnimationFrame(anim.frame);
  anim.frame = null; anim.motion = null;
}

async function animate(run, rank) {
  stopAnimation();
  const { status, body } = await apiJson(`${run.links.self}/motion?solution=${rank}&samples=180`);
  if (status !== 200 || state.run !== run) return;
  anim.motion = body; anim.k = 0;
  $("animation-box").hidden = false;
  let last = 0;
  const step = (t) => {
    if (!anim.motion) return;
    if (anim.playing && t - last > 33) { anim.k = (anim.k + 1) % anim.motion.samples.length; last = t; }
    drawMotion(anim.motion, anim.k);
    anim.frame = requestAnimationFrame(step);
  };
  anim.frame = requestAnimationFrame(step);
}

function drawMotion(motion, k) {
  const cv = $("animation"), g = cv.getContext("2d");
  const desired = readLocations();
  const pts = motion.samples.flatMap((s) => Object.values(s.points).concat([[s.pose.x, s.pose.y]]))
    .concat(desired.map((d) => [d.x, d.y]));
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const lo = [Math.min(...xs), Math.min(...ys)], hi = [Math.max(...xs), Math.max(...ys)];
  const scale = 0.9 * Math.min(cv.width / (hi[0] - lo[0] || 1), cv.height / (hi[1] - lo[1] || 1));
  const X = (p) => cv.width / 2 + scale * (p[0] - (lo[0] + hi[0]) / 2);
  const Y = (p) => cv.height / 2 - scale * (p[1] - (lo[1] + hi[1]) / 2);
  const size = 0.06 * Math.max(hi[0] - lo[0], hi[1] - lo[1]);
  const frame = (x, y, deg, color, dash) => {
    const t = deg * Math.PI / 180, c = Math.cos(t), s = Math.sin(t);
    g.strokeStyle = color; g.setLineDash(dash); g.lineWidth = 2; g.beginPath();
    g.moveTo(X([x + size * c, y + size * s]), Y([x + size * c, y + size * s]));
    g.lineTo(X([x, y]), Y([x, y]));
    g.lineTo(X([x - size * s, y + size * c]), Y([x - size * s, y + size * c]));
    g.stroke(); g.setLineDash([]);
  };
  g.clearRect(0, 0, cv.width, cv.height);
  g.strokeStyle = "rgba(217, 72, 15, .5)"; g.lineWidth = 1; g.beginPath();
  motion.samples.forEach((s, i) => (i ? g.lineTo : g.moveTo).call(g, X([s.pose.x, s.pose.y]), Y([s.pose.x, s.pose.y])));
  g.stroke();
  g.font = "11px sans-serif";
  desired.forEach((d, i) => {
    frame(d.x, d.y, d.theta_deg, "#1f5fbf", []);
    g.fillStyle = "#1f5fbf"; g.fillText(String(i + 1), X([d.x, d.y]) - 12, Y([d.x, d.y]) - 4);
  });
  const s = motion.samples[k];
  g.strokeStyle = "#333"; g.lineWidth = 3;
  for (const [a, b] of motion.links) {
    g.beginPath(); g.moveTo(X(s.points[a]), Y(s.points[a])); g.lineTo(X(s.points[b]), Y(s.points[b])); g.stroke();
  }
  frame(s.pose.x, s.pose.y, s.pose.theta_deg, "#d9480f", [4, 3]);
  for (const [name, p] of Object.entries(s.points)) {
    const fixed = ["O", "C", "fixed_pivot"].includes(name);
    g.fillStyle = fixed ? "#2b8a3e" : "#fff"; g.strokeStyle = "#333"; g.lineWidth = 1.5;
    g.beginPath(); g.arc(X(p), Y(p), fixed ? 6 : 4.5, 0, 2 * Math.PI); g.fill(); g.stroke();
  }
}

// -- wiring ------------------------------------------------------------------------------------
async function start() {
  $("api-key").value = localStorage.getItem("motionsynth-api-key") || "";
  $("api-key").onchange = () => { localStorage.setItem("motionsynth-api-key", $("api-key").value.trim()); init(); };
  await init();
}

async function init() {
  const { status, body } = await apiJson("/v1/chains");
  if (status !== 200) { showAnswerError(status, body); return; }
  $("error").textContent = "";
  const chosen = $("chain").value;
  for (const c of body.chains) state.chains[c.name] = c;
  // A group (planar_four_bar) takes its members' locations; its solutions name their chain.
  for (const g of body.groups || []) {
    state.chains[g.name] = Object.assign({}, state.chains[g.chains[0]], { name: g.name, help: g.description });
  }
  $("chain").replaceChildren(...Object.keys(state.chains).map((n) => new Option(n, n)));
  state.examples = await (await fetch("/examples")).json().catch(() => ({}));
  $("example").replaceChildren(new Option("(choose)", ""),
    ...Object.keys(state.examples).map((n) => new Option(n + (n === "planar_rr" ? " (the paper's task)" : ""), n)));
  if (chosen) return;
  if (state.examples.planar_rr) loadRequest(state.examples.planar_rr);
  else { setChain(body.chains[0].name); for (let i = 0; i < 6; i++) addRow(); }
}

$("load-example").onclick = () => { const b = state.examples[$("example").value]; if (b) loadRequest(b); };
$("chain").onchange = () => {
  setChain($("chain").value); state.extras = {};
  $("locations").tBodies[0].replaceChildren(); for (let i = 0; i < 6; i++) addRow();
};
$("format").onchange = () => {
  drawHeader(); const n = $("locations").tBodies[0].rows.length;
  $("locations").tBodies[0].replaceChildren(); for (let i = 0; i < n; i++) addRow();
};
$("add-row").onclick = () => addRow();
$("remove-row").onclick = () => { const b = $("locations").tBodies[0]; if (b.rows.length) b.deleteRow(-1); renumber(); };
$("load-paste").onclick = loadPaste;
$("run").onclick = submit;
$("cancel").onclick = async () => { if (state.run) await api(state.run.links.self, { method: "DELETE" }); };
$("play").onclick = () => { anim.playing = !anim.playing; $("play").textContent = anim.playing ? "Pause" : "Play"; };
start();
