// A small 3D view on a 2D canvas: line segments and dots under a perspective projection,
// turned by dragging with the mouse. No library: the scenes are a few dozen segments.

export class View3D {
  // canvas: the <canvas>; the scene is set later with show().
  constructor(canvas) {
    this.canvas = canvas;
    this.yaw = -0.6; this.pitch = 0.45; // radians: about the world z axis, then about the view's x
    this.centre = [0, 0, 0]; this.radius = 1;
    this.scene = { segments: [], dots: [] };
    let drag = null;
    canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.turn((e.clientX - drag[0]) * 0.01, (e.clientY - drag[1]) * 0.01);
      drag = [e.clientX, e.clientY];
    });
    const end = () => { drag = null; };
    canvas.addEventListener("pointerup", end);
    canvas.addEventListener("pointercancel", end);
  }

  turn(dYaw, dPitch) {
    this.yaw += dYaw;
    this.pitch = Math.max(-1.5, Math.min(1.5, this.pitch + dPitch));
    this.draw();
  }

  // The region a motion stays in, so that the view does not jump: the median place and the
  // distance that holds 90% of the points (a sample near a singular pose may fly far off).
  frame(points) {
    const median = (a) => { const b = a.slice().sort((x, y) => x - y); return b[Math.floor(b.length / 2)]; };
    this.centre = [0, 1, 2].map((i) => median(points.map((p) => p[i])));
    const far = points.map((p) => Math.hypot(...p.map((v, i) => v - this.centre[i]))).sort((x, y) => x - y);
    this.radius = Math.max(1e-9, 1.1 * far[Math.min(far.length - 1, Math.floor(0.9 * far.length))]);
  }

  // World (z up) to canvas: [x, y, depth], depth growing away from the eye (at -4 radii).
  project(p) {
    const q = p.map((v, i) => (v - this.centre[i]) / this.radius);
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw), cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const x = cy * q[0] - sy * q[1], y = sy * q[0] + cy * q[1], z = q[2];
    const depth = cp * y + sp * z, up = -sp * y + cp * z; // y is into the screen before pitching
    const eye = 4;
    if (eye + depth < 0.5) return null; // at or behind the eye: not drawn
    const f = Math.min(this.canvas.width, this.canvas.height) * 1.6 / (eye + depth);
    return [this.canvas.width / 2 + f * x, this.canvas.height / 2 - f * up, depth];
  }

  show(scene) { this.scene = scene; this.draw(); }

  draw() {
    const g = this.canvas.getContext("2d"), { segments, dots } = this.scene;
    g.clearRect(0, 0, this.canvas.width, this.canvas.height);
    g.fillStyle = "#fff"; g.fillRect(0, 0, this.canvas.width, this.canvas.height);
    // Far things first (painter's order), by the depth of a segment's middle.
    const items = segments.map((s) => ({ s, a: this.project(s.a), b: this.project(s.b) }))
      .filter((it) => it.a && it.b).map((it) => Object.assign(it, { depth: (it.a[2] + it.b[2]) / 2 }))
      .concat(dots.map((d) => ({ d, p: this.project(d.p) })).filter((it) => it.p).map((it) => Object.assign(it, { depth: it.p[2] })))
      .sort((u, v) => v.depth - u.depth);
    for (const it of items) {
      if (it.s) {
        g.strokeStyle = it.s.color; g.lineWidth = it.s.width || 1.5; g.setLineDash(it.s.dash || []);
        g.beginPath(); g.moveTo(it.a[0], it.a[1]); g.lineTo(it.b[0], it.b[1]); g.stroke();
      } else {
        g.setLineDash([]); g.fillStyle = it.d.color; g.strokeStyle = "#333"; g.lineWidth = 1;
        g.beginPath(); g.arc(it.p[0], it.p[1], it.d.r || 4, 0, 2 * Math.PI); g.fill(); g.stroke();
        if (it.d.label) { g.fillStyle = "#333"; g.font = "11px sans-serif"; g.fillText(it.d.label, it.p[0] + 6, it.p[1] - 6); }
      }
    }
    g.setLineDash([]);
  }
}
