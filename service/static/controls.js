// Controls for options.require, options.frame and the planar pivot bounds
// (solver/synthesis/schema.py, docs/bounds.md). They read from and write into a request's
// options; whatever else the options hold is kept as it came.

import { $ } from "./api.js";
import { cellValue, chains } from "./locations.js";

const REQUIRE = ["circuit", "branch", "order", "crank", "grashof", "not_degenerate"];
const OPEN_REQUIRE = ["order", "not_degenerate"];
const PIVOTS = ["fixed_pivot", "moving_pivot"];
const PIVOT_TEXT = { fixed_pivot: ["Fixed pivots", "world frame"], moving_pivot: ["Moving pivots", "moving frame"] };
const SHAPE_FIELDS = { box: ["xmin", "ymin", "xmax", "ymax"], circle: ["cx", "cy", "r"] };

export function buildControls() {
  $("require").replaceChildren(...REQUIRE.map((r) => {
    const label = document.createElement("label");
    label.innerHTML = `<input type="checkbox" value="${r}"> ${r}`;
    return label;
  }));
  $("pivot-bounds").replaceChildren(...PIVOTS.map((pivot) => {
    const [name, frame] = PIVOT_TEXT[pivot];
    const row = document.createElement("div");
    row.className = "row";
    row.innerHTML = `<label>${name} in <select id="${pivot}-shape"><option value="">anywhere</option>` +
      `<option value="box">a box</option><option value="circle">a circle</option></select></label>` +
      `<span id="${pivot}-values" class="row"></span><span class="muted">(${frame})</span>` +
      `<span class="field-error" data-loc="options.bounds.${pivot}"></span>`;
    return row;
  }));
  for (const pivot of PIVOTS) {
    $(pivot + "-shape").onchange = () => drawRegion(pivot);
    drawRegion(pivot);
  }
}

function drawRegion(pivot, values) {
  const shape = $(pivot + "-shape").value;
  const box = $(pivot + "-values");
  box.replaceChildren(...(SHAPE_FIELDS[shape] || []).map((f, i) => {
    const label = document.createElement("label");
    label.textContent = f + " ";
    const input = document.createElement("input");
    input.type = "text"; input.dataset.part = f; input.className = "short";
    input.value = values && values[i] !== undefined ? values[i] : "";
    label.appendChild(input);
    return label;
  }));
}

// Which controls the chain has: require entries of a dyad, the bounds of planar chains.
export function fitControls(chainName) {
  const chain = chains[chainName];
  const open = chain.kind === "open";
  for (const input of $("require").querySelectorAll("input")) {
    const allowed = !open || OPEN_REQUIRE.includes(input.value);
    input.disabled = !allowed;
    if (!allowed) input.checked = false;
  }
  $("planar-bounds").hidden = chain.family !== "planar";
}

// Set the controls from a request's options; returns the options left for the controls
// to merge into again (bounds they do not show stay as they came).
export function loadControls(chainName, options) {
  const opts = options || {};
  for (const input of $("require").querySelectorAll("input")) input.checked = (opts.require || []).includes(input.value);
  $("frame").value = opts.frame || "as_given";
  const bounds = opts.bounds || {};
  for (const pivot of PIVOTS) {
    const region = bounds[pivot];
    if (region && region.box) { $(pivot + "-shape").value = "box"; drawRegion(pivot, region.box.flat()); }
    else if (region && region.circle) { $(pivot + "-shape").value = "circle"; drawRegion(pivot, region.circle.centre.concat([region.circle.radius])); }
    else { $(pivot + "-shape").value = ""; drawRegion(pivot); }
  }
  const length = bounds.link_length || ["", ""];
  $("link-min").value = length[0]; $("link-max").value = length[1];
  fitControls(chainName);
}

// The options of a request: those it came with, the controls' values over them.
export function readOptions(chainName, base) {
  const options = JSON.parse(JSON.stringify(base || {}));
  const require = [...$("require").querySelectorAll("input:checked:not(:disabled)")].map((i) => i.value);
  if (require.length) options.require = require; else delete options.require;
  if ($("frame").value !== "as_given") options.frame = $("frame").value; else delete options.frame;
  const bounds = Object.assign({}, options.bounds || {});
  if (chains[chainName].family === "planar") {
    for (const pivot of PIVOTS) {
      const shape = $(pivot + "-shape").value;
      const v = [...$(pivot + "-values").querySelectorAll("input")].map((i) => cellValue(i.value));
      if (shape === "box") bounds[pivot] = { box: [[v[0], v[1]], [v[2], v[3]]] };
      else if (shape === "circle") bounds[pivot] = { circle: { centre: [v[0], v[1]], radius: v[2] } };
      else delete bounds[pivot];
    }
    const lo = $("link-min").value.trim(), hi = $("link-max").value.trim();
    if (lo || hi) bounds.link_length = [cellValue(lo), cellValue(hi)]; else delete bounds.link_length;
  }
  if (Object.keys(bounds).length) options.bounds = bounds; else delete options.bounds;
  return options;
}
