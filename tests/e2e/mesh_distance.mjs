// How far a simplified mesh strays from the original: for every point, the distance to the
// nearest triangle of the other mesh (exact point-to-triangle distance, not to vertices), found
// through a uniform grid of the triangles' boxes grown by the bound. Used by the browser test of
// the SO-101's simplified meshes (run.mjs); plain node, no three.js, so it checks the UI's
// geometry against the STL file independently of the code that simplified it.

/** Squared distance from p to triangle (a, b, c): Ericson, Real-Time Collision Detection, 5.1.5. */
function pointTriangleDist2(px, py, pz, t, o) {
  const ax = t[o], ay = t[o + 1], az = t[o + 2], bx = t[o + 3], by = t[o + 4], bz = t[o + 5], cx = t[o + 6], cy = t[o + 7], cz = t[o + 8];
  const abx = bx - ax, aby = by - ay, abz = bz - az, acx = cx - ax, acy = cy - ay, acz = cz - az;
  const apx = px - ax, apy = py - ay, apz = pz - az;
  const d1 = abx * apx + aby * apy + abz * apz, d2 = acx * apx + acy * apy + acz * apz;
  let qx, qy, qz;
  if (d1 <= 0 && d2 <= 0) { qx = ax; qy = ay; qz = az; } else {
    const bpx = px - bx, bpy = py - by, bpz = pz - bz;
    const d3 = abx * bpx + aby * bpy + abz * bpz, d4 = acx * bpx + acy * bpy + acz * bpz;
    if (d3 >= 0 && d4 <= d3) { qx = bx; qy = by; qz = bz; } else {
      const vc = d1 * d4 - d3 * d2;
      if (vc <= 0 && d1 >= 0 && d3 <= 0) { const v = d1 / (d1 - d3); qx = ax + v * abx; qy = ay + v * aby; qz = az + v * abz; } else {
        const cpx = px - cx, cpy = py - cy, cpz = pz - cz;
        const d5 = abx * cpx + aby * cpy + abz * cpz, d6 = acx * cpx + acy * cpy + acz * cpz;
        if (d6 >= 0 && d5 <= d6) { qx = cx; qy = cy; qz = cz; } else {
          const vb = d5 * d2 - d1 * d6;
          if (vb <= 0 && d2 >= 0 && d6 <= 0) { const w = d2 / (d2 - d6); qx = ax + w * acx; qy = ay + w * acy; qz = az + w * acz; } else {
            const va = d3 * d6 - d5 * d4;
            if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
              const w = (d4 - d3) / (d4 - d3 + (d5 - d6));
              qx = bx + w * (cx - bx); qy = by + w * (cy - by); qz = bz + w * (cz - bz);
            } else {
              const den = 1 / (va + vb + vc), v = vb * den, w = vc * den;
              qx = ax + abx * v + acx * w; qy = ay + aby * v + acy * w; qz = az + abz * v + acz * w;
            }
          }
        }
      }
    }
  }
  return (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2;
}

/**
 * `points`: flat xyz; `tris`: flat triangles (9 numbers each), same units. Returns
 * { max, over: [{ i, d }] (points farther than `bound`, their distance), checked } where
 * max is the largest distance of a point within the bound, or the largest found beyond it.
 */
export function pointsToSurface(points, tris, bound) {
  const nt = tris.length / 9;
  if (nt < 1) throw new Error('pointsToSurface: no triangles');
  let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < tris.length; i++) { lo[i % 3] = Math.min(lo[i % 3], tris[i]); hi[i % 3] = Math.max(hi[i % 3], tris[i]); }
  // Cells of ~1/100 of the mesh (not of the bound: a tiny bound would put a big triangle in millions of cells).
  const cell = Math.max(bound, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 100, 1e-9);
  lo = lo.map((v) => v - bound - cell);
  const key = (x, y, z) => `${x},${y},${z}`;
  const grid = new Map();
  for (let t = 0; t < nt; t++) {
    const o = t * 9;
    const mn = [0, 1, 2].map((k) => Math.floor((Math.min(tris[o + k], tris[o + 3 + k], tris[o + 6 + k]) - bound - lo[k]) / cell));
    const mx = [0, 1, 2].map((k) => Math.floor((Math.max(tris[o + k], tris[o + 3 + k], tris[o + 6 + k]) + bound - lo[k]) / cell));
    for (let x = mn[0]; x <= mx[0]; x++) for (let y = mn[1]; y <= mx[1]; y++) for (let z = mn[2]; z <= mx[2]; z++) {
      const k = key(x, y, z);
      let l = grid.get(k);
      if (!l) { l = []; grid.set(k, l); }
      l.push(o);
    }
  }
  let max = 0;
  const over = [];
  const b2 = bound * bound;
  for (let i = 0; i < points.length; i += 3) {
    const px = points[i], py = points[i + 1], pz = points[i + 2];
    const l = grid.get(key(Math.floor((px - lo[0]) / cell), Math.floor((py - lo[1]) / cell), Math.floor((pz - lo[2]) / cell)));
    let best = Infinity;
    if (l) for (const o of l) { const d = pointTriangleDist2(px, py, pz, tris, o); if (d < best) best = d; if (best === 0) break; }
    if (best <= b2) { max = Math.max(max, Math.sqrt(best)); continue; }
    // Beyond the bound: the true distance, over every triangle (only for the few that fail).
    if (over.length < 20) {
      for (let o = 0; o < tris.length; o += 9) best = Math.min(best, pointTriangleDist2(px, py, pz, tris, o));
      over.push({ i: i / 3, d: Math.sqrt(best) });
      max = Math.max(max, Math.sqrt(best));
    } else over.push({ i: i / 3, d: NaN });
  }
  return { max, over, checked: points.length / 3 };
}
