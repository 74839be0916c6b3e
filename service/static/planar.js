// The planar animation: links, pivots, the coupler body (the moving frame's origin joined to
// the moving pivots, filled) and its frame, over the desired locations.

const FIXED = ["O", "C", "fixed_pivot"];

export function drawPlanar(cv, motion, k, desired) {
  const g = cv.getContext("2d");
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
    if (![d.x, d.y, d.theta_deg].every(Number.isFinite)) return;
    frame(d.x, d.y, d.theta_deg, "#1f5fbf", []);
    g.fillStyle = "#1f5fbf"; g.fillText(String(i + 1), X([d.x, d.y]) - 12, Y([d.x, d.y]) - 4);
  });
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
