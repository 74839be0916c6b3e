// The planar animation: links, pivots, the coupler body (the moving frame's origin joined to
// the moving pivots, filled) and its frame, over the desired locations. Each desired location
// has two handles (issue 23): its origin, dragged to move it, and its x-axis tip, dragged to
// turn it (or the origin dragged with shift held, sideways).

const FIXED = ["O", "C", "fixed_pivot"];
const DEG = Math.PI / 180;
const REACH = 10; // canvas pixels: how near a handle a press must be to take it
const finite = (d) => [d.x, d.y, d.theta_deg].every(Number.isFinite);

// World <-> canvas pixels, fitted to a motion (or none yet) and the desired locations.
export function planarView(cv, motion, desired) {
  const pts = (motion ? motion.samples.flatMap((s) => Object.values(s.points).concat([[s.pose.x, s.pose.y]])) : [])
    .concat(desired.filter(finite).map((d) => [d.x, d.y]));
  if (!pts.length) pts.push([0, 0]);
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const lo = [Math.min(...xs), Math.min(...ys)], hi = [Math.max(...xs), Math.max(...ys)];
  const scale = 0.9 * Math.min(cv.width / (hi[0] - lo[0] || 1), cv.height / (hi[1] - lo[1] || 1));
  const cx = (lo[0] + hi[0]) / 2, cy = (lo[1] + hi[1]) / 2;
  return {
    scale,
    size: 0.06 * Math.max(hi[0] - lo[0], hi[1] - lo[1]) || 1, // a frame's axis length
    X: (p) => cv.width / 2 + scale * (p[0] - cx),
    Y: (p) => cv.height / 2 - scale * (p[1] - cy),
    world: (u, v) => [cx + (u - cv.width / 2) / scale, cy - (v - cv.height / 2) / scale],
  };
}

const axisTip = (view, d) => {
  const t = d.theta_deg * DEG;
  return [d.x + view.size * Math.cos(t), d.y + view.size * Math.sin(t)];
};

// Per desired location, its handles in canvas pixels (null where the row is not numbers yet).
export function handlesOf(view, desired) {
  return desired.map((d) => {
    if (!finite(d)) return null;
    const tip = axisTip(view, d);
    return { origin: [view.X([d.x, d.y]), view.Y([d.x, d.y])], tip: [view.X(tip), view.Y(tip)] };
  });
}

export function drawPlanar(cv, view, motion, k, desired, active) {
  const g = cv.getContext("2d");
  const { X, Y, size } = view;
  const frame = (x, y, deg, color, dash) => {
    const t = deg * DEG, c = Math.cos(t), s = Math.sin(t);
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
  const handles = handlesOf(view, desired);
  desired.forEach((d, i) => {
    const h = handles[i];
    if (!h) return;
    frame(d.x, d.y, d.theta_deg, "#1f5fbf", []);
    g.fillStyle = "#1f5fbf"; g.fillText(String(i + 1), h.origin[0] - 12, h.origin[1] - 4);
    // The handles: a ring at the origin, a square at the x-axis tip; the one held is filled.
    g.strokeStyle = "#1f5fbf"; g.lineWidth = 1.5; g.fillStyle = i === active ? "#1f5fbf" : "#fff";
    g.beginPath(); g.arc(h.origin[0], h.origin[1], 4, 0, 2 * Math.PI); g.fill(); g.stroke();
    g.beginPath(); g.rect(h.tip[0] - 3.5, h.tip[1] - 3.5, 7, 7); g.fill(); g.stroke();
  });
  // Where the handles are, for a test (or a tool) driving the page from outside.
  cv.dataset.handles = JSON.stringify(handles.map((h) => h && [h.origin, h.tip].map((p) => p.map(Math.round))));
  const s = motion.samples[k];
  // The coupler body: one rigid piece through the moving pivots and the frame's origin.
  const body = Object.entries(s.points).filter(([n]) => !FIXED.includes(n)).map(([, p]) => p)
    .concat([[s.pose.x, s.pose.y]]);
  g.fillStyle = "rgba(217, 72, 15, .18)"; g.strokeStyle = "#d9480f"; g.lineWidth = 1.5;
  g.beginPath(); body.forEach((p, i) => (i ? g.lineTo : g.moveTo).call(g, X(p), Y(p))); g.closePath();
  g.fill(); g.stroke();
  g.strokeStyle = "#333"; g.lineWidth = 3;
  for (const [a, b] of motion.links) {
    g.beginPath(); g.moveTo(X(s.points[a]), Y(s.points[a])); g.lineTo(X(s.points[b]), Y(s.points[b])); g.stroke();
  }
  frame(s.pose.x, s.pose.y, s.pose.theta_deg, "#d9480f", [4, 3]);
  for (const [name, p] of Object.entries(s.points)) {
    const fixed = FIXED.includes(name);
    g.fillStyle = fixed ? "#2b8a3e" : "#fff"; g.strokeStyle = "#333"; g.lineWidth = 1.5;
    g.beginPath(); g.arc(X(p), Y(p), fixed ? 6 : 4.5, 0, 2 * Math.PI); g.fill(); g.stroke();
  }
}

// A number to the nearest step (a power of ten), written without binary noise.
function snap(v, step) {
  const digits = Math.max(0, -Math.floor(Math.log10(step)));
  return Number((Math.round(v / step) * step).toFixed(digits)) + 0; // + 0: no "-0"
}

const wrapDeg = (a) => a - 360 * Math.floor((a + 180) / 360); // into [-180, 180)

// Dragging the handles. current() gives {view, desired} as drawn; onEdit(i, location,
// dragging) gets each new place of location i (positions to the nearest power of ten below
// a pixel, angles to 0.1 degree), then onEdit(i, null, false) once the handle is let go.
export function editOnCanvas(cv, current, onEdit) {
  let drag = null;
  const at = (e) => { // canvas pixels of a mouse event, inside the canvas's border
    const r = cv.getBoundingClientRect();
    return [(e.clientX - r.left - cv.clientLeft) * cv.width / cv.clientWidth,
      (e.clientY - r.top - cv.clientTop) * cv.height / cv.clientHeight];
  };
  const nearest = (p) => {
    const { view, desired } = current();
    if (!view) return null;
    let best = null;
    handlesOf(view, desired).forEach((h, i) => {
      if (!h) return;
      for (const [kind, q] of [["turn", h.tip], ["move", h.origin]]) {
        const d = Math.hypot(q[0] - p[0], q[1] - p[1]);
        if (d <= REACH && (!best || d < best.d)) best = { i, kind, d };
      }
    });
    return best;
  };
  cv.addEventListener("pointerdown", (e) => {
    const p = at(e), hit = nearest(p);
    if (!hit) return;
    const kind = hit.kind === "move" && e.shiftKey ? "spin" : hit.kind;
    drag = { i: hit.i, kind, from: p, start: Object.assign({}, current().desired[hit.i]) };
    cv.setPointerCapture(e.pointerId);
    e.preventDefault();
  });
  cv.addEventListener("pointermove", (e) => {
    const p = at(e);
    if (!drag) { cv.style.cursor = nearest(p) ? "grab" : ""; return; }
    const { view } = current(), s = drag.start;
    const step = 10 ** Math.floor(Math.log10(1 / view.scale));
    const loc = { x: s.x, y: s.y, theta_deg: s.theta_deg };
    if (drag.kind === "move") {
      const w0 = view.world(...drag.from), w = view.world(...p);
      loc.x = snap(s.x + w[0] - w0[0], step); loc.y = snap(s.y + w[1] - w0[1], step);
    } else if (drag.kind === "turn") { // the x axis points at the mouse
      const w = view.world(...p);
      loc.theta_deg = snap(Math.atan2(w[1] - s.y, w[0] - s.x) / DEG, 0.1);
    } else { // shift on the origin: a degree a pixel, anticlockwise to the right
      loc.theta_deg = snap(wrapDeg(s.theta_deg + (p[0] - drag.from[0])), 0.1);
    }
    onEdit(drag.i, loc, true);
  });
  const end = () => { if (drag) { const i = drag.i; drag = null; onEdit(i, null, false); } };
  cv.addEventListener("pointerup", end);
  cv.addEventListener("pointercancel", end);
}
