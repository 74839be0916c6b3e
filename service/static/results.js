// A finished result as a designer reads it: the solutions (why one is not buildable, its
// transmission angle, its errors in lengths and degrees), the chosen design as a table.

import { $ } from "./api.js";
import { chains } from "./locations.js";

const num = (v, digits = 4) => (typeof v === "number" ? Number(v.toPrecision(digits)).toString() : String(v));
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

function designClass(design) {
  return design.grashof || design.spherical_grashof || "dyad";
}

// The reasons a design is not buildable: the backend's words when it gives them
// (`why_not_buildable`), else read off its defects (locations numbered from 1).
export function whyNotBuildable(s) {
  if (Array.isArray(s.why_not_buildable)) return s.why_not_buildable;
  const d = s.defects;
  if (!d || d.buildable) return [];
  const why = [];
  if (d.circuit === false) {
    const of = d.circuit_of_location || [];
    const first = of[0];
    const other = of.map((c, i) => (c !== first ? i + 1 : null)).filter((i) => i !== null);
    why.push("circuit: " + (other.length ? `locations ${other.join(", ")} on another circuit` : "a location is nearer another circuit"));
  }
  if (d.branch === false) {
    const at = (d.dead_points_passed_deg || []).map((a) => a.toFixed(1)).join(", ");
    why.push("branch: dead point passed" + (at ? ` at ${at} deg` : ""));
  }
  if (d.order === false) why.push("order: locations reached " + (d.order_reached || []).map((i) => i + 1).join(" "));
  return why;
}

// The largest position and angle error of a solution, when the backend reports them.
export function errorsText(s) {
  const e = s.errors;
  if (!e) return "";
  const pos = e.position_max !== undefined ? num(e.position_max, 3) : e.position_max_deg !== undefined ? num(e.position_max_deg, 3) + "°" : "";
  const ang = e.angle_max_deg !== undefined ? num(e.angle_max_deg, 3) + "°" : "";
  return [pos, ang].filter(Boolean).join(" / ");
}

function statusText(s) {
  if (!s.defects) return "";
  if (s.defects.buildable) return "buildable";
  return "not buildable: " + whyNotBuildable(s).join("; ");
}

// The input the defects are for ("O": the crank at the first ground pivot, as before issue 20
// reported them), with how the other inputs fare when the result lists them.
function drivingText(s) {
  const others = (s.drivings || []).filter((d) => d.driving !== s.driving)
    .map((d) => `${d.driving}: ${d.buildable ? "buildable" : "not buildable"}`);
  return (s.driving || "O") + (others.length ? ` (${others.join(", ")})` : "");
}

function minTransmission(s) {
  const t = s.defects && s.defects.transmission_angle_deg;
  return t && typeof t.min === "number" ? t.min.toFixed(1) + "°" : "–";
}

// The solutions table; degenerate ones are folded away behind a count until asked for.
export function listSolutions(result, onChoose) {
  const closed = chains[result.chain] && chains[result.chain].kind === "closed";
  // A group's solutions (planar_four_bar) each name their own chain.
  const group = result.solutions.some((s) => s.chain && s.chain !== result.chain);
  const head = ["rank", "objective", "max error (position / angle)", "class", closed ? "driving" : null,
    "buildable", closed ? "min transmission" : null, "starts"].filter((h) => h !== null);
  $("solutions").tHead.innerHTML = "<tr>" + head.map((h) => `<th>${h}</th>`).join("") + "</tr>";
  const rows = result.solutions.map((s) => {
    const tr = document.createElement("tr");
    tr.dataset.rank = s.rank;
    if (s.degenerate) tr.classList.add("degenerate");
    const starts = s.starts.length + " (" + s.starts.slice(0, 6).join(", ") + (s.starts.length > 6 ? ", …" : "") + ")";
    const cells = [s.rank, s.objective.toExponential(4), errorsText(s) || "–",
      (group ? s.chain + ": " : "") + designClass(s.design) + (s.degenerate ? " (degenerate)" : ""),
      closed ? drivingText(s) : null, statusText(s), closed ? minTransmission(s) : null, starts];
    tr.innerHTML = cells.filter((c) => c !== null).map((c) => `<td>${esc(c)}</td>`).join("");
    tr.cells[0 + (closed ? 5 : 4)].classList.add("why");
    if (s.degeneracy && s.degeneracy.reasons.length) tr.title = "degenerate: " + s.degeneracy.reasons.join("; ");
    tr.onclick = () => onChoose(s.rank);
    return tr;
  });
  $("solutions").tBodies[0].replaceChildren(...rows);
  const hidden = result.solutions.filter((s) => s.degenerate).length;
  const toggle = $("show-degenerate");
  toggle.hidden = hidden === 0;
  toggle.dataset.count = hidden;
  showDegenerate(false);
}

export function showDegenerate(show) {
  $("solutions").classList.toggle("show-degenerate", show);
  const n = $("show-degenerate").dataset.count;
  $("show-degenerate").textContent = show ? `hide the ${n} degenerate` : `${n} degenerate solution(s) hidden: show`;
  $("show-degenerate").dataset.shown = show ? "1" : "";
}

// The first solution worth showing: the best that is not degenerate, else the best.
export function firstChoice(result) {
  const s = result.solutions.find((x) => !x.degenerate) || result.solutions[0];
  return s ? s.rank : 1;
}

function vector(v) {
  return "(" + v.map((c) => num(c)).join(", ") + ")";
}

function valueText(v) {
  if (Array.isArray(v)) return vector(v);
  if (v && typeof v === "object" && "point" in v && "direction" in v) {
    return "point " + vector(v.point) + ", direction " + vector(v.direction);
  }
  if (v && typeof v === "object") return Object.entries(v).map(([k, x]) => `${k} ${valueText(x)}`).join(", ");
  return num(v, 6);
}

// Planar links are lengths, spherical ones angles (named *_deg), spatial ones a twist and a distance.
function linkMeaning(name, x) {
  if (typeof x !== "number") return "link twist (degrees) and distance";
  return name.endsWith("_deg") ? "link angle, degrees" : "link length";
}

// Rows [name, value, meaning] of a design: its own fields in the order /v1/chains gives, the
// links one row each, then the derived values the solver adds (Grashof class, pivots).
export function designRows(chainName, design) {
  const fields = (chains[chainName] || {}).design_fields || {};
  const rows = [];
  for (const [name, meaning] of Object.entries(fields)) {
    if (name in design) rows.push([name, design[name], meaning]);
  }
  for (const [name, v] of Object.entries(design)) {
    if (name in fields) continue;
    if (name === "links" && v && typeof v === "object") {
      for (const [link, x] of Object.entries(v)) rows.push(["link " + link, x, linkMeaning(link, x)]);
    } else {
      rows.push([name, v, "derived"]);
    }
  }
  return rows;
}

export function showDesign(chainName, sol) {
  const rows = designRows(chainName, sol.design);
  const table = document.createElement("table");
  table.id = "design-table";
  table.innerHTML = "<thead><tr><th>name</th><th>value</th><th>meaning</th></tr></thead><tbody>" +
    rows.map(([n, v, m]) => `<tr data-name="${esc(n)}"><td>${esc(n)}</td><td class="num">${esc(valueText(v))}</td><td class="muted">${esc(m)}</td></tr>`).join("") +
    "</tbody>";
  $("design").replaceChildren(table);
  showLocationErrors(sol);
}

// Per location: the image-space distance, and the position and angle errors when reported.
function showLocationErrors(sol) {
  const locs = sol.locations || [];
  const spherical = locs.some((l) => "position_error_deg" in l);
  const hasErr = locs.some((l) => "position_error" in l || "position_error_deg" in l || "angle_error_deg" in l);
  const head = ["#", "image-space distance"].concat(hasErr ? [spherical ? "position error (deg)" : "position error", "angle error (deg)"] : []);
  const body = locs.map((l, i) => {
    const cells = [i + 1, num(l.distance, 4)];
    if (hasErr) {
      const p = spherical ? l.position_error_deg : l.position_error;
      cells.push(p === undefined ? "–" : num(p, 4), l.angle_error_deg === undefined ? "–" : num(l.angle_error_deg, 4));
    }
    return "<tr>" + cells.map((c) => `<td class="num">${esc(c)}</td>`).join("") + "</tr>";
  });
  const e = sol.errors;
  let summary = "";
  if (e && "position_max" in e) summary = `position error max ${num(e.position_max)}, RMS ${num(e.position_rms)} (length units)`;
  else if (e && "position_max_deg" in e) summary = `position error max ${num(e.position_max_deg)}°, RMS ${num(e.position_rms_deg)}° (on the unit sphere)`;
  if (e && "angle_max_deg" in e) summary += `; angle error max ${num(e.angle_max_deg)}°, RMS ${num(e.angle_rms_deg)}°`;
  $("location-errors").innerHTML = (summary ? `<p class="muted" id="errors-summary">${esc(summary)}</p>` : "") +
    "<table><thead><tr>" + head.map((h) => `<th>${h}</th>`).join("") + "</tr></thead><tbody>" + body.join("") + "</tbody></table>";
}

export function clearResult() {
  $("solutions").tBodies[0].replaceChildren();
  $("show-degenerate").hidden = true;
  $("design").textContent = "none yet";
  $("location-errors").replaceChildren();
}
