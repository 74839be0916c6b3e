// Rotations between the location formats GET /v1/chains lists (solver/rotations.py):
// axis_angle {axis, angle_deg}, quaternion [x, y, z, w] (scalar last), matrix 3x3 rows
// first; spatial formats add a translation, or are a 4x4 homogeneous matrix [[A, d], [0 0 0 1]].
// A location is carried between formats (and chains) as {R, t}: t is null without one.

const DEG = Math.PI / 180;

function unit(v) {
  const n = Math.hypot(...v);
  if (!(n > 0)) throw new Error("zero vector");
  return v.map((c) => c / n);
}

export function axisAngleToMatrix(axis, angleDeg) {
  const [x, y, z] = unit(axis), t = angleDeg * DEG, c = Math.cos(t), s = Math.sin(t), C = 1 - c;
  return [
    [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
    [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
    [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
  ];
}

export function quaternionToMatrix(q) {
  const [x, y, z, w] = unit(q);
  return [
    [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
  ];
}

// Shepperd's method: the largest of w, x, y, z is found first, so no division is small.
export function matrixToQuaternion(R) {
  const tr = R[0][0] + R[1][1] + R[2][2];
  let q;
  if (tr > Math.max(R[0][0], R[1][1], R[2][2])) {
    const s = 2 * Math.sqrt(1 + tr);
    q = [(R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s, s / 4];
  } else if (R[0][0] >= R[1][1] && R[0][0] >= R[2][2]) {
    const s = 2 * Math.sqrt(1 + R[0][0] - R[1][1] - R[2][2]);
    q = [s / 4, (R[0][1] + R[1][0]) / s, (R[0][2] + R[2][0]) / s, (R[2][1] - R[1][2]) / s];
  } else if (R[1][1] >= R[2][2]) {
    const s = 2 * Math.sqrt(1 + R[1][1] - R[0][0] - R[2][2]);
    q = [(R[0][1] + R[1][0]) / s, s / 4, (R[1][2] + R[2][1]) / s, (R[0][2] - R[2][0]) / s];
  } else {
    const s = 2 * Math.sqrt(1 + R[2][2] - R[0][0] - R[1][1]);
    q = [(R[0][2] + R[2][0]) / s, (R[1][2] + R[2][1]) / s, s / 4, (R[1][0] - R[0][1]) / s];
  }
  q = unit(q);
  return q[3] < 0 ? q.map((c) => -c) : q;
}

export function matrixToAxisAngle(R) {
  const q = matrixToQuaternion(R), s = Math.hypot(q[0], q[1], q[2]);
  if (s < 1e-15) return { axis: [0, 0, 1], angle_deg: 0 };
  return { axis: q.slice(0, 3).map((c) => c / s), angle_deg: 2 * Math.atan2(s, q[3]) / DEG };
}

const finite = (v) => typeof v === "number" && Number.isFinite(v);
const allFinite = (a) => Array.isArray(a) && a.flat().every(finite);

// A location of any format as {R, t}; null where its numbers do not make one.
export function toCanonical(loc) {
  try {
    if ("x" in loc) {
      if (![loc.x, loc.y, loc.theta_deg].every(finite)) return null;
      return { R: axisAngleToMatrix([0, 0, 1], loc.theta_deg), t: [loc.x, loc.y, 0] };
    }
    let R = null, t = loc.translation === undefined ? null : loc.translation;
    if (t !== null && !allFinite(t)) t = null; // half typed: the rotation still converts
    if ("axis" in loc && allFinite(loc.axis) && finite(loc.angle_deg)) R = axisAngleToMatrix(loc.axis, loc.angle_deg);
    else if ("quaternion" in loc && allFinite(loc.quaternion)) R = quaternionToMatrix(loc.quaternion);
    else if ("matrix" in loc && allFinite(loc.matrix)) {
      R = loc.matrix.slice(0, 3).map((row) => row.slice(0, 3));
      if (loc.matrix.length === 4) t = loc.matrix.slice(0, 3).map((row) => row[3]);
    }
    if (!R || t === undefined) return null;
    return { R, t };
  } catch (e) {
    return null;
  }
}

const tidy = (v) => Number(v.toPrecision(12)) + 0; // + 0: no "-0" in a cell

// {R, t} in a format of a family: an object of the location's fields, or null where it does
// not fit (a planar pose needs a rotation about z and a translation in the plane).
export function fromCanonical(c, format) {
  if (format === "pose") {
    const t = c.t || [0, 0, 0];
    const inPlane = Math.abs(c.R[2][2] - 1) < 1e-9 && Math.abs(t[2]) < 1e-12;
    if (!inPlane) return null;
    return { x: tidy(t[0]), y: tidy(t[1]), theta_deg: tidy(Math.atan2(c.R[1][0], c.R[0][0]) / DEG) };
  }
  const out = {};
  if (format === "axis_angle") {
    const aa = matrixToAxisAngle(c.R);
    out.axis = aa.axis.map(tidy); out.angle_deg = tidy(aa.angle_deg);
  } else if (format === "quaternion") {
    out.quaternion = matrixToQuaternion(c.R).map(tidy);
  } else if (format === "matrix") {
    out.matrix = c.R.map((row) => row.map(tidy));
  } else if (format === "homogeneous") {
    const t = c.t || [null, null, null];
    out.matrix = c.R.map((row, i) => row.map(tidy).concat([t[i] === null ? null : tidy(t[i])]))
      .concat([[0, 0, 0, 1]]);
    return out;
  }
  if (format !== "homogeneous" && c.t !== undefined) out.translation = c.t ? c.t.map(tidy) : null;
  return out;
}
