// What the 3D view draws for a spherical or spatial motion sample: the joint axes (spherical:
// through the centre; spatial: each joint's line), the links, the moving body (the moving
// joints and the moving frame joined as one piece) with its frame, and the desired frames.

import { toCanonical } from "./rotations.js";

const add = (a, b) => a.map((v, i) => v + b[i]);
const scale = (a, s) => a.map((v) => v * s);
const col = (R, j) => [R[0][j], R[1][j], R[2][j]];
const AXES = ["#c92a2a", "#2b8a3e", "#1f5fbf"];

// Points along the great circle from unit vector a to b (a spherical link is an arc).
function arc(a, b, n = 12) {
  const dot = Math.max(-1, Math.min(1, a[0] * b[0] + a[1] * b[1] + a[2] * b[2]));
  const w = Math.acos(dot), s = Math.sin(w);
  return Array.from({ length: n + 1 }, (_, i) => {
    const t = i / n;
    if (s < 1e-9) return add(scale(a, 1 - t), scale(b, t));
    return add(scale(a, Math.sin((1 - t) * w) / s), scale(b, Math.sin(t * w) / s));
  });
}

function polyline(points, style) {
  return points.slice(1).map((p, i) => Object.assign({ a: points[i], b: p }, style));
}

const fixedName = (n) => n.startsWith("fixed");

// The size of the scene, to scale frames and axis lines: the spread of the desired origins.
export function sceneSpread(family, desired) {
  const pts = desired.map((d) => d && d.t).filter(Boolean);
  if (family === "spherical" || !pts.length) return 1;
  const lo = [0, 1, 2].map((i) => Math.min(...pts.map((p) => p[i])));
  const hi = [0, 1, 2].map((i) => Math.max(...pts.map((p) => p[i])));
  return Math.max(1e-9, Math.hypot(...hi.map((h, i) => h - lo[i])));
}

export function sceneBounds(family, motion, desired) {
  if (family === "spherical") return [0, 1, 2].flatMap((i) => [-1, 1].map((s) => [0, 1, 2].map((j) => (i === j ? s : 0))));
  return motion.samples.flatMap((s) => Object.values(s.points).concat([toCanonical(s.pose).t]))
    .concat(desired.map((d) => d && d.t).filter(Boolean));
}

function triad(origin, R, size, width, dash) {
  return [0, 1, 2].map((j) => ({ a: origin, b: add(origin, scale(col(R, j), size)), color: AXES[j], width, dash }));
}

export function scene3d(family, motion, k, desired, spread) {
  const s = motion.samples[k];
  const pose = toCanonical(s.pose);
  const segments = [], dots = [];
  const spherical = family === "spherical";
  const frameSize = spherical ? 0.35 : 0.12 * spread;
  if (spherical) {
    // The unit sphere, faintly: the equator and two meridians.
    const ring = (f) => Array.from({ length: 49 }, (_, i) => f(2 * Math.PI * i / 48));
    for (const f of [(t) => [Math.cos(t), Math.sin(t), 0], (t) => [Math.cos(t), 0, Math.sin(t)], (t) => [0, Math.cos(t), Math.sin(t)]]) {
      segments.push(...polyline(ring(f), { color: "#e3e3e3", width: 1 }));
    }
  }
  // The motion's trace: the moving frame's origin (spherical: its z axis on the sphere).
  const tip = (p) => (spherical ? col(p.R, 2) : p.t);
  segments.push(...polyline(motion.samples.map((x) => tip(toCanonical(x.pose))), { color: "rgba(217, 72, 15, .45)", width: 1 }));
  // Joint axes: spherical ones through the centre, spatial ones along their lines.
  for (const [name, p] of Object.entries(s.points)) {
    const color = fixedName(name) ? "#2b8a3e" : "#555";
    if (spherical) segments.push({ a: [0, 0, 0], b: scale(p, 1.15), color, width: 2 });
    else {
      const d = (s.directions || {})[name];
      if (d) segments.push({ a: add(p, scale(d, -0.25 * spread)), b: add(p, scale(d, 0.25 * spread)), color, width: 2 });
    }
    dots.push({ p, color: fixedName(name) ? "#2b8a3e" : "#fff", r: fixedName(name) ? 5 : 4 });
  }
  for (const [a, b] of motion.links) {
    const pa = s.points[a], pb = s.points[b];
    segments.push(...(spherical ? polyline(arc(pa, pb), { color: "#333", width: 3 }) : [{ a: pa, b: pb, color: "#333", width: 3 }]));
  }
  // The moving body: the moving joints and the frame's origin (spherical: its z axis on the
  // sphere), joined as one rigid piece.
  const moving = Object.entries(s.points).filter(([n]) => !fixedName(n)).map(([, p]) => p);
  const body = moving.concat([tip(pose)]);
  body.forEach((p, i) => {
    const q = body[(i + 1) % body.length];
    segments.push(...(spherical ? polyline(arc(p, q), { color: "#d9480f", width: 2 }) : [{ a: p, b: q, color: "#d9480f", width: 2 }]));
  });
  const origin = spherical ? [0, 0, 0] : pose.t;
  segments.push(...triad(origin, pose.R, frameSize, 2.5));
  dots.push({ p: tip(pose), color: "#d9480f", r: 3 });
  // The desired locations: thin frames, numbered from 1.
  desired.forEach((d, i) => {
    if (!d) return;
    const o = spherical ? col(d.R, 2) : d.t;
    if (!o) return;
    segments.push(...triad(spherical ? o : d.t, d.R, frameSize * (spherical ? 0.4 : 0.6), 1));
    dots.push({ p: o, color: "#1f5fbf", r: 2.5, label: String(i + 1) });
  });
  return { segments, dots };
}
