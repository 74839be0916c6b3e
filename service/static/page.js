// motionsynth's page: ES modules over the HTTP API, nothing loaded from elsewhere.
// api.js: the calls; locations.js + rotations.js: the task table; controls.js: options;
// results.js: solutions and design; planar.js, view3d.js + scene3d.js: the motion (planar
// locations dragged and turned on it); downloads.js: what a designer takes away.

import { $, api, apiJson, blobUrl, followEvents } from "./api.js";
import { buildControls, fitControls, loadControls, readOptions } from "./controls.js";
import { clearDownloads, offerMotion, offerPicture, offerResult, offerSolution } from "./downloads.js";
import {
  addRow, cellValue, chains, readLocations, removeRow, setChain, setLocation, setLocations, setRows, switchChain,
  switchFormat,
} from "./locations.js";
import { drawPlanar, editOnCanvas, planarView } from "./planar.js";
import { clearResult, firstChoice, listSolutions, showDegenerate, showDesign } from "./results.js";
import { toCanonical } from "./rotations.js";
import { scene3d, sceneBounds, sceneSpread } from "./scene3d.js";
import { View3D } from "./view3d.js";

// run: the synthesis followed (null once superseded); shown: the one whose result is on the
// page; seq: the number of the latest submission, so that an older answer is dropped.
const state = { examples: {}, extras: {}, run: null, shown: null, seq: 0, timer: null };
const LIVE_DEBOUNCE_MS = 300;
const view = new View3D($("view3d"));

// -- the task ----------------------------------------------------------------------------------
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
  loadControls(body.chain, body.options);
}

function loadPaste() {
  const text = $("paste").value.trim();
  $("paste-error").textContent = "";
  try {
    if (text.startsWith("{") || text.startsWith("[")) {
      const data = JSON.parse(text);
      if (Array.isArray(data)) setLocations(data);
      else if (data.solutions && !data.request) throw new Error("this result does not carry its request");
      else loadRequest(Object.assign({ chain: $("chain").value }, data.request || data));
      return;
    }
    const rows = text.split(/\r?\n/).map((l) => l.split(/[,;\t]/).map((s) => s.trim()))
      .filter((r) => r.length && r.some((s) => s !== ""));
    if (rows.length && rows[0].some((s) => !Number.isFinite(Number(s)))) rows.shift(); // header
    setRows(rows);
  } catch (e) {
    $("paste-error").textContent = "cannot read it: " + e.message;
  }
}

function request() {
  const chain = $("chain").value;
  const body = Object.assign({}, state.extras, {
    chain,
    locations: readLocations(),
    starts: cellValue($("starts").value),
    seed: cellValue($("seed").value),
  });
  const options = readOptions(chain, state.extras.options);
  if (Object.keys(options).length) body.options = options; else delete body.options;
  return body;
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
      const width = tr.closest("table").dataset.matrixWidth;
      // A matrix error names [row, column]; the table holds its cells row after row.
      const component = path[2] === "matrix" && Number.isInteger(path[4]) ? path[3] * Number(width) + path[4] : path[3];
      const exact = cells.find((td) => Number(td.dataset.component) === component) || cells[0];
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
  // Next to the control of the longest part of the path that has one (options.bounds.
  // fixed_pivot.box goes by the fixed pivots' region), the rest of the path before the message.
  for (let k = path.length; k > 0; k--) {
    const field = document.querySelector(`.field-error[data-loc="${path.slice(0, k).join(".")}"]`);
    if (!field) continue;
    const text = (k < path.length ? path.slice(k).join(".") + ": " : "") + msg;
    field.textContent += (field.textContent ? "; " : "") + text;
    return;
  }
  $("error").textContent += path.join(".") + ": " + msg + "\n";
}

function showAnswerError(status, body) {
  if (Array.isArray(body.detail)) body.detail.forEach((e) => showError(e.loc, e.msg));
  else $("error").textContent = status + ": " + (body.detail || JSON.stringify(body));
}

// -- a run -------------------------------------------------------------------------------------
function resetRun() {
  stopAnimation();
  state.shown = null;
  $("progress").value = 0; $("progress").max = 1;
  $("best").textContent = "–"; $("done").textContent = "";
  $("trace").removeAttribute("src"); $("mechanism").removeAttribute("src");
  clearResult();
  clearDownloads();
  $("animation-box").hidden = true;
  $("view3d-box").hidden = true;
}

// The synthesis followed is of an older task: it is canceled (unless it is over), its stream
// is dropped, and nothing it still answers reaches the page.
function supersede() {
  const run = state.run;
  if (!run) return;
  state.run = null;
  run.abort.abort();
  if (!run.over) api(run.links.self, { method: "DELETE" }).catch(() => {});
  $("run").disabled = false; $("cancel").disabled = true;
}

// A rejected request leaves the last result where it is: only an accepted one replaces it.
// A live submission (a location changed) keeps the last result drawn until its own arrives.
async function submit(live = false) {
  clearTimeout(state.timer);
  const seq = ++state.seq;
  clearErrors();
  const body = request();
  $("status").textContent = "submitting";
  const answer = await apiJson("/v1/syntheses", {
    method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body),
  });
  if (seq !== state.seq) { // a newer submission went out meanwhile: this one is stale
    if (answer.status === 202) api(answer.body.links.self, { method: "DELETE" }).catch(() => {});
    return;
  }
  if (answer.status !== 202) { $("status").textContent = "rejected"; showAnswerError(answer.status, answer.body); return; }
  supersede();
  if (!live) resetRun();
  const links = answer.body.links;
  const run = { id: answer.body.id, links, submitted: body, abort: new AbortController(), tracing: false, again: false };
  state.run = run;
  $("output").dataset.synthesis = run.id;
  $("run").disabled = true; $("cancel").disabled = false;
  $("status").textContent = "queued";
  let final = null;
  try {
    await followEvents(links.events, (name, data) => {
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

async function finish(run) {
  run.over = true;
  $("run").disabled = false; $("cancel").disabled = true;
  const { status, body } = await apiJson(run.links.self);
  if (state.run !== run) return;
  if (status !== 200) { showAnswerError(status, body); return; }
  $("status").textContent = body.status;
  showProgress({ status: body.status, done: body.progress.done, total: body.progress.total, best: body.best });
  await refreshTrace(run);
  if (state.run !== run) return;
  if (body.status !== "finished") { if (body.error) $("error").textContent = body.error; return; }
  run.result = body.result;
  if (!body.result.best) resetRun(); // a live run's: the last result is of another task
  else state.shown = run;
  offerResult(body.result, run.submitted);
  if (!body.result.best) { $("error").textContent = (body.result.warnings || []).join("\n") || "no solution"; return; }
  $("best").textContent = body.result.best.objective.toExponential(4);
  listSolutions(run.result, (rank) => choose(run, rank));
  await choose(run, firstChoice(run.result));
}

async function choose(run, rank) {
  for (const tr of $("solutions").tBodies[0].rows) tr.classList.toggle("chosen", Number(tr.dataset.rank) === rank);
  const sol = run.result.solutions[rank - 1];
  showDesign(sol.chain || run.result.chain, sol);  // a group's solution names its own
  // The picture, the motion and the DXF load side by side: none waits for another.
  const picture = offerPicture(run.links.self, rank).then((svg) => {
    if (state.shown !== run) return;
    $("mechanism").src = svg;
    $("mechanism").dataset.solution = rank;
  }).catch((e) => { $("error").textContent = "picture: " + e.message; });
  await Promise.all([picture, offerSolution(run, rank, sol), animate(run, rank)]);
}

// -- the motion: a planar animation, or the 3D view of spherical and spatial chains ------------
// view: the planar picture's fit, kept while a location is dragged; desired: the table's
// locations as the planar picture draws them; active: the location being dragged.
const anim = { frame: null, playing: true, k: 0, motion: null, draw: null, view: null, desired: [], active: null };

function stopAnimation() {
  if (anim.frame) cancelAnimationFrame(anim.frame);
  anim.frame = null; anim.motion = null;
}

// The desired locations as the result's request gave them (else as the table holds them).
function desiredLocations(run) {
  return (run.result.request && run.result.request.locations) || run.submitted.locations;
}

async function animate(run, rank) {
  stopAnimation();
  const { status, body } = await apiJson(`${run.links.self}/motion?solution=${rank}&samples=180`);
  if (status !== 200 || state.shown !== run) return;
  offerMotion(body, rank);
  const family = chains[run.result.chain].family;
  const desired = desiredLocations(run);
  if (family === "planar") {
    $("animation-box").hidden = false; $("view3d-box").hidden = true;
    const cv = $("animation");
    // The picture draws the table's locations (they may have moved since this task went out).
    anim.desired = tableLocations();
    if (anim.active === null) anim.view = planarView(cv, body, anim.desired);
    anim.draw = (k) => drawPlanar(cv, anim.view, body, k, anim.desired, anim.active);
    Object.assign(cv.dataset, { synthesis: run.id, solution: rank, pivots: JSON.stringify(body.samples[0].points) });
  } else {
    $("animation-box").hidden = true; $("view3d-box").hidden = false;
    const frames = desired.map(toCanonical);
    view.frame(sceneBounds(family, body, frames));
    // Frames and axis lines scale with the task, but stay visible by a design much larger.
    const spread = Math.max(sceneSpread(family, frames), family === "spherical" ? 0 : 0.6 * view.radius);
    anim.draw = (k) => view.show(scene3d(family, body, k, frames, spread));
  }
  anim.motion = body; anim.k = 0;
  $("view3d").dataset.solution = rank;
  let last = 0;
  const step = (t) => {
    if (!anim.motion) return;
    if (anim.playing && t - last > 33) { anim.k = (anim.k + 1) % anim.motion.samples.length; last = t; }
    anim.draw(anim.k);
    anim.frame = requestAnimationFrame(step);
  };
  anim.draw(0);
  anim.frame = requestAnimationFrame(step);
}

// -- live editing: the table and the planar picture in step, each change resubmitted ----------
function tableLocations() {
  return $("locations").dataset.format === "pose" ? readLocations() : [];
}

// A location changed (in the table, or dragged on the picture): the picture follows, and once
// a synthesis has been asked for, the running one is canceled and the task resubmitted after
// a pause in the changes.
function locationsChanged() {
  anim.desired = tableLocations();
  if (anim.motion && anim.active === null && chains[$("chain").value].family === "planar") {
    anim.view = planarView($("animation"), anim.motion, anim.desired);
  }
  if (!$("live").checked || state.seq === 0) return;
  supersede();
  clearTimeout(state.timer);
  state.timer = setTimeout(() => submit(true), LIVE_DEBOUNCE_MS);
}

// The picture keeps its fit while a handle is held and until the next result is drawn, so
// that nothing moves under the mouse; a move that changes no cell is no change.
editOnCanvas($("animation"), () => ({ view: anim.motion && anim.view, desired: anim.desired }), (i, loc, dragging) => {
  anim.active = dragging ? i : null;
  const was = anim.desired[i];
  if (!loc || ["x", "y", "theta_deg"].every((k) => was[k] === loc[k])) return;
  setLocation(i, loc);
  locationsChanged();
});

function togglePlay() {
  anim.playing = !anim.playing;
  for (const id of ["play", "play3d"]) $(id).textContent = anim.playing ? "Pause" : "Play";
}

// -- wiring ------------------------------------------------------------------------------------
async function start() {
  $("api-key").value = localStorage.getItem("motionsynth-api-key") || "";
  $("api-key").onchange = () => { localStorage.setItem("motionsynth-api-key", $("api-key").value.trim()); init(); };
  buildControls();
  await init();
}

async function init() {
  const { status, body } = await apiJson("/v1/chains");
  if (status !== 200) { showAnswerError(status, body); return; }
  $("error").textContent = "";
  const chosen = $("chain").value;
  for (const c of body.chains) chains[c.name] = c;
  // A group (planar_four_bar) takes its first member's locations; its solutions name their chain.
  for (const g of body.groups || []) chains[g.name] = Object.assign({}, chains[g.chains[0]], { name: g.name, help: g.description });
  $("chain").replaceChildren(...Object.keys(chains).map((n) => new Option(n, n)));
  state.examples = await (await fetch("/examples")).json().catch(() => ({}));
  $("example").replaceChildren(new Option("(choose)", ""),
    ...Object.keys(state.examples).map((n) => new Option(n + (n === "planar_rr" ? " (the paper's task)" : ""), n)));
  if (chosen) { $("chain").value = chosen; return; }
  if (state.examples.planar_rr) loadRequest(state.examples.planar_rr);
  else { setChain(body.chains[0].name); for (let i = 0; i < 6; i++) addRow(); fitControls(body.chains[0].name); }
}

$("load-example").onclick = () => { const b = state.examples[$("example").value]; if (b) loadRequest(b); };
$("chain").onchange = () => {
  const name = $("chain").value;
  // What still fits the new chain is kept: locations converted, options but chain-specific
  // ones (initial guesses are designs of the old chain).
  delete state.extras.initial_guesses;
  if (state.extras.options) delete state.extras.options.bounds; // the controls keep the planar ones
  switchChain(name);
  fitControls(name);
};
$("format").onchange = () => switchFormat($("format").value);
$("locations").addEventListener("input", locationsChanged);
$("add-row").onclick = () => addRow();
$("remove-row").onclick = removeRow;
$("load-paste").onclick = loadPaste;
$("run").onclick = () => submit();
$("cancel").onclick = async () => { if (state.run) await api(state.run.links.self, { method: "DELETE" }); };
$("play").onclick = togglePlay;
$("play3d").onclick = togglePlay;
$("show-degenerate").onclick = () => showDegenerate(!$("show-degenerate").dataset.shown);
start();
