// The locations table: its columns follow the chain's location format; switching format or
// chain converts what is in it (rotations.js) instead of emptying it.

import { $ } from "./api.js";
import { fromCanonical, toCanonical } from "./rotations.js";

export const chains = {};

// Components of each location field typed in the table. A homogeneous matrix is typed as
// its three top rows: the fourth, 0 0 0 1, is implied and filled in when the page sends it.
function fieldSize(field, format) {
  if (field === "matrix") return format === "homogeneous" ? 12 : 9;
  return { axis: 3, quaternion: 4, translation: 3 }[field] || 1;
}

const matrixWidth = (format) => (format === "homogeneous" ? 4 : 3);

// The table's columns: those of the chain and format it was drawn for (the selects may
// already show the next ones while a switch converts the rows).
export function columns(chainName, format) {
  const table = $("locations").dataset;
  const chain = chains[chainName || table.chain || $("chain").value];
  format = format || table.format || $("format").value;
  const cols = [];
  for (const field of Object.keys(chain.location_formats[format])) {
    const n = fieldSize(field, format), w = matrixWidth(format);
    for (let j = 0; j < n; j++) {
      const label = n === 1 ? field : field === "matrix"
        ? `m${Math.floor(j / w) + 1}${(j % w) + 1}`
        : field + "_" + ("xyzw"[j]);
      cols.push({ field, index: n === 1 ? null : j, label });
    }
  }
  return cols;
}

function drawHeader() {
  Object.assign($("locations").dataset, { chain: $("chain").value, format: $("format").value });
  const tr = document.createElement("tr");
  tr.innerHTML = "<th>#</th>" + columns().map((c) => `<th>${c.label}</th>`).join("");
  $("locations").tHead.replaceChildren(tr);
  $("locations").dataset.matrixWidth = matrixWidth($("format").value);
}

const body = () => $("locations").tBodies[0];

export function addRow(values) {
  const tr = document.createElement("tr");
  const index = document.createElement("td");
  index.className = "index";
  tr.appendChild(index);
  columns().forEach((c, k) => {
    const td = document.createElement("td");
    td.dataset.field = c.field;
    if (c.index !== null) td.dataset.component = c.index;
    const input = document.createElement("input");
    const v = values ? values[k] : undefined;
    input.value = v === undefined || v === null ? "" : v;
    input.setAttribute("aria-label", c.label);
    td.appendChild(input);
    tr.appendChild(td);
  });
  body().appendChild(tr);
  renumber();
}

export function removeRow() {
  if (body().rows.length) body().deleteRow(-1);
  renumber();
}

function renumber() {
  const rows = [...body().rows];
  rows.forEach((tr, i) => { tr.dataset.row = i; tr.cells[0].textContent = i + 1; });
  $("count").textContent = rows.length + " locations (at least 5; 6 or more make the problem approximate)";
}

// A cell's text as a number, or as it was typed: the API then names the bad field.
export function cellValue(text) {
  const t = text.trim();
  const n = Number(t);
  return t !== "" && Number.isFinite(n) ? n : t;
}

// The table's locations in the request's shape (a homogeneous matrix gets its 0 0 0 1 row).
export function readLocations() {
  const cols = columns();
  const format = $("locations").dataset.format;
  return [...body().rows].map((tr) => {
    const loc = {};
    cols.forEach((c, k) => {
      const v = cellValue(tr.cells[k + 1].firstChild.value);
      if (c.index === null) { loc[c.field] = v; return; }
      (loc[c.field] = loc[c.field] || []).push(v);
    });
    if (loc.matrix) {
      const w = matrixWidth(format);
      loc.matrix = Array.from({ length: 3 }, (_, i) => loc.matrix.slice(i * w, i * w + w));
      if (format === "homogeneous") loc.matrix.push([0, 0, 0, 1]);
    }
    return loc;
  });
}

export function formatOf(loc) {
  if ("x" in loc) return "pose";
  if ("matrix" in loc) return loc.matrix.length === 4 || (loc.matrix[0] || []).length === 4 ? "homogeneous" : "matrix";
  return "quaternion" in loc ? "quaternion" : "axis_angle";
}

// A location's cell values in the table's columns (a 4x4 matrix gives its top three rows).
function valuesOf(loc) {
  const w = matrixWidth($("locations").dataset.format);
  return columns().map((c) => {
    const v = loc[c.field];
    if (v === undefined || v === null) return undefined;
    if (c.index === null) return v;
    return c.field === "matrix" ? (v[Math.floor(c.index / w)] || [])[c.index % w] : v[c.index];
  });
}

// One row's cells rewritten from a location in the table's format (a drag on the picture).
export function setLocation(i, loc) {
  const tr = body().rows[i];
  valuesOf(loc).forEach((v, k) => { if (v !== undefined) tr.cells[k + 1].firstChild.value = v; });
}

export function setLocations(locations) {
  if (locations.length && formatOf(locations[0]) in chains[$("chain").value].location_formats) {
    setFormat(formatOf(locations[0]));
  }
  body().replaceChildren();
  locations.forEach((loc) => addRow(valuesOf(loc)));
}

// Rows of CSV text (a header line skipped); a homogeneous row of 16 drops its 0 0 0 1.
export function setRows(rows) {
  const n = columns().length;
  body().replaceChildren();
  rows.forEach((r) => addRow(r.length === n + 4 && $("locations").dataset.format === "homogeneous" ? r.slice(0, n) : r));
}

function fillFormats(name) {
  const chain = chains[name];
  $("format").replaceChildren(...Object.keys(chain.location_formats).map((f) => new Option(f, f)));
  const implied = "homogeneous" in chain.location_formats
    ? "; a homogeneous matrix is typed as its top three rows (the fourth, 0 0 0 1, is implied)" : "";
  $("chain-help").textContent = chain.help || `${chain.family} ${chain.kind} chain, ${chain.design_parameters} design parameters${implied}`;
}

export function setChain(name) {
  $("chain").value = name;
  fillFormats(name);
  drawHeader();
}

export function setFormat(format) {
  if ($("format").value !== format) { $("format").value = format; drawHeader(); }
}

// Each row converted from how it reads now into the chain and format chosen next: what
// converts is kept (a rotation, a translation, a pose in the plane), the rest left empty.
function convertRows(toFormat) {
  const from = readLocations();
  return from.map((loc) => {
    const c = toCanonical(loc);
    if (c) return fromCanonical(c, toFormat) || {};
    // Not all numbers: keep the fields that read the same in the new format.
    return formatOf(loc) === toFormat ? loc : Object.fromEntries(
      Object.entries(loc).filter(([k]) => k === "translation" && toFormat !== "homogeneous"));
  });
}

function redraw(format, rows) {
  $("format").value = format;
  drawHeader();
  body().replaceChildren();
  rows.forEach((loc) => addRow(valuesOf(loc)));
}

export function switchFormat(toFormat) {
  redraw(toFormat, convertRows(toFormat));
}

export function switchChain(name) {
  const fromFormat = $("locations").dataset.format;
  const formats = Object.keys(chains[name].location_formats);
  const toFormat = formats.includes(fromFormat) ? fromFormat : formats[0];
  const rows = convertRows(toFormat);
  $("chain").value = name;
  fillFormats(name);
  redraw(toFormat, rows);
  for (let i = rows.length; i < 6; i++) addRow();
}
