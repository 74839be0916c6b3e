// What the page lets a designer take away: the request, the result, the design and the
// motion as CSV, the picture and, for planar chains, the DXF.

import { $, blobUrl, nameUrl } from "./api.js";

function link(id, url) { $(id).href = url; }

function jsonUrl(name, data) {
  return nameUrl(name, new Blob([JSON.stringify(data, null, 1) + "\n"], { type: "application/json" }));
}

function csvUrl(name, rows) {
  const text = rows.map((r) => r.map((c) => (/[",\n]/.test(String(c)) ? `"${String(c).replace(/"/g, '""')}"` : c)).join(",")).join("\n") + "\n";
  return nameUrl(name, new Blob([text], { type: "text/csv" }));
}

// A nested value as [name, number] pairs: vectors take _x/_y/_z (a quaternion's _w) suffixes.
function flatten(prefix, v, out) {
  if (Array.isArray(v) && v.every((c) => typeof c === "number") && v.length <= 4) {
    v.forEach((c, i) => out.push([prefix + "_" + "xyzw"[i], c]));
  } else if (Array.isArray(v)) {
    v.forEach((c, i) => flatten(prefix + "_" + i, c, out));
  } else if (v && typeof v === "object") {
    for (const [k, x] of Object.entries(v)) flatten(prefix ? prefix + "." + k : k, x, out);
  } else {
    out.push([prefix, v]);
  }
  return out;
}

export function designCsv(design) {
  return [["name", "value"]].concat(flatten("", design, []));
}

// One row a sample: its index, the joint values, the pose's fields, every joint's place.
export function motionCsv(motion) {
  const rows = motion.samples.map((s, k) => [["sample", k]].concat(flatten("", s.joints, []),
    flatten("pose", s.pose, []), flatten("", s.points, [])));
  return [rows[0].map(([n]) => n)].concat(rows.map((r) => r.map(([, v]) => v)));
}

export function clearDownloads() {
  for (const a of $("downloads").querySelectorAll("a")) a.removeAttribute("href");
  $("download-dxf").hidden = true;
}

// The links for a finished result; the request is the result's own when it carries one.
export function offerResult(result, submitted) {
  link("download-request", jsonUrl("request", result.request || submitted));
  link("download-json", jsonUrl("json", result));
}

export async function offerSolution(run, rank, sol) {
  link("download-design", csvUrl("design-csv", designCsv(sol.design)));
  $("download-design").download = `design-${rank}.csv`;
  const base = run.links.self;
  const planar = run.result.chain.startsWith("planar");
  $("download-dxf").hidden = !planar;
  $("download-dxf").removeAttribute("href");
  if (planar) {
    // Fetched like the pictures, so that it carries the API key as every call does.
    try {
      link("download-dxf", await blobUrl("dxf", `${base}/design.dxf?solution=${rank}`));
      $("download-dxf").download = `design-${rank}.dxf`;
      $("download-dxf").title = "";
    } catch (e) {
      $("download-dxf").title = "the service has no DXF of this design: " + e.message;
    }
  }
}

export function offerMotion(motion, rank) {
  link("download-motion", csvUrl("motion-csv", motionCsv(motion)));
  $("download-motion").download = `motion-${rank}.csv`;
}

// The SVG's URL once it is in; the PNG follows on its own.
export async function offerPicture(base, rank) {
  $("download-png").removeAttribute("href");
  blobUrl("png", `${base}/plot.png?solution=${rank}`).then((png) => link("download-png", png)).catch(() => {});
  const svg = await blobUrl("svg", `${base}/plot.svg?solution=${rank}`);
  link("download-svg", svg);
  return svg;
}
