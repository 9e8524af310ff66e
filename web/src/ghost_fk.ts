// Frames of the arm at any joint vector, from the frames the station sent for another one (the
// latest state's frames_commanded at q_commanded_deg): the page has no kinematic model, yet the
// plan preview and the IK branch ghosts need the arm at configurations the station never pushed.
//
// Every joint of the station's models moves about the z axis of the frame before it
// (src/telearm/model/robot_model.hpp: T_link = T_prev * T_before * Motion(q) * T_after with
// T_before = I for standard DH rows and for URDF chains, urdf_import.cpp folds it into the previous
// T_after). So with rel_r = F[r]^-1 F[r+1] at the reference, joint row r at a new angle is
//   rel_r' = Rz(q' - q_ref) * rel_r,  F'[r+1] = F'[r] * rel_r'
// and rows that are no joint (the thesis's locked q4, the flange-to-tool step) keep rel_r.
// A modified-DH model (T_before != I) would need T_before itself: the station sends none of them.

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
  constructor(private readonly jointRows: number[], private readonly jawFrame = -1) {}

  /** The frames (and the jaw frame) at q_deg. */
  at(q_deg: number[], ref: Reference): { frames: Frame[]; jaw?: Frame } {
    const F = ref.frames;
    const out: Frame[] = [F[0].slice()];
    const rowJoint = new Map<number, number>();
    this.jointRows.forEach((row, j) => rowJoint.set(row, j));
    for (let r = 0; r + 1 < F.length; r++) {
      let rel = mul(inv(F[r]), F[r + 1]);
      const j = rowJoint.get(r);
      if (j !== undefined && Number.isFinite(q_deg[j]) && Number.isFinite(ref.q_deg[j])) rel = mul(rotZ(((q_deg[j] - ref.q_deg[j]) * Math.PI) / 180), rel);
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
