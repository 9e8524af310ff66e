// Frames of the arm at any joint vector, from the frames the station sent for another one (the
// latest state's frames_commanded at q_commanded_deg): the page has no kinematic model, yet the
// plan preview and the IK branch ghosts need the arm at configurations the station never pushed.
//
// A joint turns about the z axis of T_prev * T_before (src/telearm/model/robot_model.hpp:
// T_link = T_prev * T_before * Motion(q) * T_after). So with rel_r = F[r]^-1 F[r+1] at the
// reference, joint row r at a new angle is
//   rel_r' = B Rz(q' - q_ref) B^-1 * rel_r,  F'[r+1] = F'[r] * rel_r'   (B = T_before)
// and rows that are no joint (the thesis's locked q4, the flange-to-tool step) keep rel_r.
// B is the identity for standard DH rows and for every URDF row but the first (urdf_import.cpp
// folds it into the previous T_after, but the first joint's is its origin in the base link: the
// SO-101's turns about -z, 39 mm off the base's). A welcome joint's T_frame_axis gives B; else
// B is learnt from the states (observe): two states whose joint j differs by LEARN_DEG or more
// give W = rel_a rel_b^-1 = B Rz(qa - qb) B^-1, a turn about B's z through B's origin, which is
// all that is needed. Until then B = I is assumed (exact for the thesis arms).

/** A row-major 3x4 rigid transform [R | p] (mm), as the state's frames. */
export type Frame = number[];

function mul(a: Frame, b: Frame): Frame {
  const o = new Array<number>(12);
  for (let r = 0; r < 3; r++) {
    for (let c = 0; c < 4; c++) {
      let v = a[r * 4] * b[c] + a[r * 4 + 1] * b[4 + c] + a[r * 4 + 2] * b[8 + c];
      if (c === 3) v += a[r * 4 + 3];
      o[r * 4 + c] = v;
    }
  }
  return o;
}

/** The inverse of a rigid transform: [R^T | -R^T p]. */
function inv(a: Frame): Frame {
  const o = new Array<number>(12);
  for (let r = 0; r < 3; r++) {
    for (let c = 0; c < 3; c++) o[r * 4 + c] = a[c * 4 + r];
    o[r * 4 + 3] = -(a[r] * a[3] + a[4 + r] * a[7] + a[8 + r] * a[11]);
  }
  return o;
}

/** Joint j's angle must differ this much between two states before its axis is taken from them (deg). */
const LEARN_DEG = 5;

/**
 * The frame of the axis that W (a rotation by delta_rad about some axis, 3x4) turns about: z along
 * the axis (signed so that the turn is +delta_rad), origin the point of the axis nearest the frame's.
 */
export function axisFrameOf(W: Frame, delta_rad: number): Frame | null {
  const R = (r: number, c: number) => W[r * 4 + c];
  let d = [R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1)];
  const n = Math.hypot(d[0], d[1], d[2]);
  if (n < 1e-6) return null;
  d = d.map((x) => (x / n) * Math.sign(delta_rad));
  // The fixed points p: (I - R) p = t; in the plane through the origin normal to d it has one solution.
  // Least squares over three rows plus d.p = 0 (normal equations of a 4x3 system).
  const t = [W[3], W[7], W[11]];
  const A = [[1 - R(0, 0), -R(0, 1), -R(0, 2)], [-R(1, 0), 1 - R(1, 1), -R(1, 2)], [-R(2, 0), -R(2, 1), 1 - R(2, 2)], d];
  const b = [...t, 0];
  const N = [0, 1, 2].map((i) => [0, 1, 2].map((k) => A.reduce((acc, row) => acc + row[i] * row[k], 0)));
  const v = [0, 1, 2].map((i) => A.reduce((acc, row, r) => acc + row[i] * b[r], 0));
  const det = (m: number[][]) => m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
  const D = det(N);
  if (Math.abs(D) < 1e-12) return null;
  const p = [0, 1, 2].map((c) => det(N.map((row, r) => row.map((x, k) => (k === c ? v[r] : x)))) / D);
  // x: any unit vector normal to d; y = z × x.
  const a = Math.abs(d[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
  const dot = a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
  let x = [a[0] - dot * d[0], a[1] - dot * d[1], a[2] - dot * d[2]];
  const xn = Math.hypot(x[0], x[1], x[2]);
  x = x.map((e) => e / xn);
  const y = [d[1] * x[2] - d[2] * x[1], d[2] * x[0] - d[0] * x[2], d[0] * x[1] - d[1] * x[0]];
  return [x[0], y[0], d[0], p[0], x[1], y[1], d[1], p[1], x[2], y[2], d[2], p[2]];
}

function rotZ(rad: number): Frame {
  const c = Math.cos(rad), s = Math.sin(rad);
  return [c, -s, 0, 0, s, c, 0, 0, 0, 0, 1, 0];
}

export interface Reference {
  /** The joint vector the frames are at (deg). */
  q_deg: number[];
  /** The state's frames at q_deg: base, one per chain row, the tool (frames_commanded). */
  frames: Frame[];
  /** The jaw link's frame at q_deg (gripper_joint.frame_commanded), if the model has a jaw. */
  jaw?: Frame;
}

export class GhostKinematics {
  /**
   * `jointRows[j]`: the chain row joint j turns (welcome.model.joints[j].frame; without it, j).
   * `jawFrame`: the frame the jaw hangs off (welcome.model.gripper_joint.frame), or -1.
   */
  private readonly axisFrames: (Frame | undefined)[];
  /** Per joint without a known axis: the first state's angle and rel_r, until a state far enough from it. */
  private readonly firstSeen: ({ q_deg: number; rel: Frame } | undefined)[] = [];
  private readonly learnt: boolean[];

  /** `axisFrames[j]`: joint j's T_frame_axis from the welcome, if it has one. */
  constructor(private readonly jointRows: number[], private readonly jawFrame = -1, axisFrames: (Frame | undefined)[] = []) {
    this.axisFrames = jointRows.map((_, j) => axisFrames[j]);
    this.learnt = jointRows.map((_, j) => !!axisFrames[j]);
  }

  /** A state's commanded joints and frames: joint axes not known yet are learnt from two of them. */
  observe(q_deg: number[], frames: Frame[]): void {
    this.jointRows.forEach((r, j) => {
      if (this.learnt[j] || !frames[r] || !frames[r + 1] || !Number.isFinite(q_deg[j])) return;
      const rel = mul(inv(frames[r]), frames[r + 1]);
      const first = this.firstSeen[j];
      if (!first) { this.firstSeen[j] = { q_deg: q_deg[j], rel }; return; }
      const delta = q_deg[j] - first.q_deg;
      if (Math.abs(delta) < LEARN_DEG) return;
      const B = axisFrameOf(mul(rel, inv(first.rel)), (delta * Math.PI) / 180);
      if (!B) return;
      this.axisFrames[j] = B;
      this.learnt[j] = true;
    });
  }

  /** The frames (and the jaw frame) at q_deg. */
  at(q_deg: number[], ref: Reference): { frames: Frame[]; jaw?: Frame } {
    const F = ref.frames;
    const out: Frame[] = [F[0].slice()];
    const rowJoint = new Map<number, number>();
    this.jointRows.forEach((row, j) => rowJoint.set(row, j));
    for (let r = 0; r + 1 < F.length; r++) {
      let rel = mul(inv(F[r]), F[r + 1]);
      const j = rowJoint.get(r);
      if (j !== undefined && Number.isFinite(q_deg[j]) && Number.isFinite(ref.q_deg[j])) {
        const turn = rotZ(((q_deg[j] - ref.q_deg[j]) * Math.PI) / 180);
        const B = this.axisFrames[j];
        rel = mul(B ? mul(mul(B, turn), inv(B)) : turn, rel);
      }
      out.push(mul(out[r], rel));
    }
    let jaw: Frame | undefined;
    if (ref.jaw && this.jawFrame >= 0 && this.jawFrame < F.length) jaw = mul(out[this.jawFrame], mul(inv(F[this.jawFrame]), ref.jaw));
    return { frames: out, jaw };
  }
}

/** The tool point (mm) of a frame list: the last frame's origin. */
export function toolPoint(frames: Frame[]): number[] {
  const f = frames[frames.length - 1];
  return [f[3], f[7], f[11]];
}
