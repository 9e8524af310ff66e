// The planning overlays of the 3D view: a plan's tool path and the ghost arm running along its
// samples (looped until Execute or Clear), the IK branches of a pose as faint ghosts (free ones
// green, colliding ones red), the clearance pair (the closest points of the arm and the scene,
// joined, coloured by distance), and the tool's manipulability ellipsoid. Ghost frames come from
// GhostKinematics (ghost_fk.ts) on the latest state's commanded frames. All in the model frame (mm).
import * as THREE from 'three';
import { GhostKinematics, toolPoint, type Frame } from './ghost_fk';
import type { ArmDrawing, View3D } from './view3d';
import type { IkBranch, Plan, PlanningInfo, StateMsg } from './types';

const PATH_COLOR = 0x4cc9f0;
const PREVIEW_TINT = { color: PATH_COLOR, opacity: 0.38 };
const FREE_TINT = { color: 0x57cc99, opacity: 0.16 }, BLOCKED_TINT = { color: 0xff4d4d, opacity: 0.16 };
const PICKED_OPACITY = 0.45;
/** Clearance colours: at or below stop_at_mm, inside slow_within_mm, beyond (style.css's --red, --amber, --green). */
export const CLEARANCE_COLORS = { stop: 0xe5383b, slow: 0xffb703, clear: 0x2dc653 };
/**
 * The ellipsoid's display scale (mm drawn per mm/s of tool speed, i.e. seconds): radii are the
 * tool speed for 1 rad/s of joint speed, a few hundred mm/s on arms of this size, so 0.25 s
 * draws them at a quarter of the arm's reach.
 */
export const ELLIPSOID_SCALE_S = 0.25;
/** The clearance pair's rod radius and dot radius (mm). */
const CLEARANCE_ROD_MM = 1.5, CLEARANCE_DOT_MM = 5;
const Y_UP = new THREE.Vector3(0, 1, 0);
/** The preview holds the last sample this long before it starts again (s). */
const PREVIEW_HOLD_S = 0.6;

export type ClearanceBand = 'stop' | 'slow' | 'clear';
export function clearanceBand(distance_mm: number, p: PlanningInfo): ClearanceBand {
  return distance_mm <= p.stop_at_mm ? 'stop' : distance_mm < p.slow_within_mm ? 'slow' : 'clear';
}

/** What the overlays draw now, for tests (window.telearm.planView). */
export interface PlanViewInfo {
  toolPathPoints: number; preview: boolean; previewSample: number; previewTool: number[] | null;
  ghosts: number; ghostsFree: number; ghostTools: number[][]; picked: number;
  clearance: { shown: boolean; band: ClearanceBand | null; a: number[]; b: number[] };
  ellipsoid: { shown: boolean; radii_mm: number[] };
}

export class PlanView {
  planning: PlanningInfo = { algorithms: [], slow_within_mm: 40, stop_at_mm: 2 };
  ellipsoidOn = true;
  private kin = new GhostKinematics([]);
  private readonly toolPath: THREE.Line;
  // The pair as a thin rod and two dots (a WebGL line is one pixel wide: too faint to read a colour from).
  private readonly clearanceLine: THREE.Mesh;
  private readonly clearanceDots: THREE.Mesh[] = [];
  private readonly dotMat = new THREE.MeshBasicMaterial({ color: CLEARANCE_COLORS.clear, depthTest: false, transparent: true, opacity: 0.9 });
  private readonly ellipsoid: THREE.Mesh;
  private band: ClearanceBand | null = null;
  private plan: Plan | null = null;
  private previewing = false;
  private previewT0 = 0;
  private previewSample = -1;
  private previewTool: number[] | null = null;
  private preview: ArmDrawing | null = null;
  private branches: IkBranch[] = [];
  private picked = -1;
  private ghosts: ArmDrawing[] = [];
  private ghostTools: number[][] = [];
  private ghostFree: boolean[] = [];
  private branchesPlaced = false;

  constructor(private readonly view: View3D) {
    const pg = new THREE.BufferGeometry();
    pg.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3), 3));
    this.toolPath = new THREE.Line(pg, new THREE.LineBasicMaterial({ color: PATH_COLOR, depthTest: false, transparent: true }));
    this.toolPath.frustumCulled = false;
    this.toolPath.renderOrder = 7;
    this.toolPath.visible = false;
    this.clearanceLine = new THREE.Mesh(new THREE.CylinderGeometry(1, 1, 1, 8, 1), this.dotMat);
    this.clearanceLine.frustumCulled = false;
    this.clearanceLine.renderOrder = 7;
    this.clearanceLine.visible = false;
    const dot = new THREE.SphereGeometry(CLEARANCE_DOT_MM, 12, 8);
    for (let i = 0; i < 2; i++) {
      const d = new THREE.Mesh(dot, this.dotMat);
      d.renderOrder = 7;
      d.visible = false;
      this.clearanceDots.push(d);
    }
    this.ellipsoid = new THREE.Mesh(new THREE.SphereGeometry(1, 28, 18),
      new THREE.MeshStandardMaterial({ color: 0xc77dff, transparent: true, opacity: 0.28, depthWrite: false, roughness: 0.7, side: THREE.DoubleSide }));
    this.ellipsoid.matrixAutoUpdate = false;
    this.ellipsoid.renderOrder = 3;
    this.ellipsoid.visible = false;
    view.root.add(this.toolPath, this.clearanceLine, ...this.clearanceDots, this.ellipsoid);
    // A new model makes new ghosts (the old ones were the old model's shapes).
    view.onModel = () => {
      if (this.preview) { view.dropGhost(this.preview); this.preview = null; }
      for (const g of this.ghosts) view.dropGhost(g);
      this.ghosts = [];
      this.ghostTools = [];
      this.ghostFree = [];
      this.branchesPlaced = false;
    };
  }

  /** From the welcome: which chain row each joint turns, the jaw's frame, the clearance thresholds. */
  setModel(jointRows: number[], jawFrame: number, axisFrames: (number[] | undefined)[], planning: PlanningInfo | undefined): void {
    this.kin = new GhostKinematics(jointRows, jawFrame, axisFrames);
    if (planning) this.planning = planning;
  }

  /** Frames of the arm at q (deg), from the state's commanded frames; null without a state. */
  framesAt(q_deg: number[], st: StateMsg | null): { frames: Frame[]; jaw?: Frame } | null {
    if (!st?.frames_commanded?.length || !st.q_commanded_deg) return null;
    return this.kin.at(q_deg, { q_deg: st.q_commanded_deg, frames: st.frames_commanded, jaw: st.gripper_joint?.frame_commanded });
  }

  /** A plan: its tool path drawn, and the preview running (null clears both). */
  showPlan(plan: Plan | null): void {
    this.plan = plan;
    const pts = plan?.tool_path_mm ?? [];
    const g = this.toolPath.geometry;
    g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(pts.flat()), 3));
    g.setDrawRange(0, pts.length);
    this.toolPath.visible = pts.length >= 2;
    this.previewing = !!plan && plan.samples_deg.length > 0;
    this.previewT0 = performance.now();
    this.previewSample = -1;
    if (!this.previewing && this.preview) this.preview.group.visible = false;
    this.view.dirty = true;
  }

  /** The preview ghost stops (Execute): the tool path stays until Clear. */
  stopPreview(): void {
    this.previewing = false;
    if (this.preview) this.preview.group.visible = false;
    this.previewSample = -1;
    this.view.dirty = true;
  }

  /** IK branches as ghosts (null or [] clears them); `picked` is drawn stronger. */
  setBranches(branches: IkBranch[] | null, picked = -1): void {
    this.branches = branches ?? [];
    this.picked = picked;
    for (const g of this.ghosts) this.view.dropGhost(g);
    this.ghosts = [];
    this.ghostTools = [];
    this.ghostFree = [];
    this.branchesPlaced = false;
    this.view.dirty = true;
  }

  /** Every frame: the preview ghost steps along the plan's samples; branch ghosts get placed once a state is there. */
  tick(now: number, st: StateMsg | null): void {
    if (this.branches.length && !this.branchesPlaced && st) this.placeBranches(st);
    if (!this.previewing || !this.plan || !st) return;
    const p = this.plan;
    const dur = Math.max(p.duration_s, p.samples_t_s[p.samples_t_s.length - 1] ?? 0);
    const t = Math.min(dur, ((now - this.previewT0) / 1000) % (dur + PREVIEW_HOLD_S));
    // The last sample at or before t (samples_t_s rises): the ghost shows exactly the station's samples.
    let lo = 0, hi = p.samples_t_s.length - 1;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (p.samples_t_s[mid] <= t) lo = mid; else hi = mid - 1; }
    if (lo === this.previewSample && this.preview?.group.visible) return;
    const f = this.framesAt(p.samples_deg[lo], st);
    if (!f) return;
    if (!this.preview) this.preview = this.view.ghostArm(PREVIEW_TINT);
    if (!this.preview) return;
    this.preview.update(f.frames, f.jaw);
    this.preview.group.visible = true;
    this.previewSample = lo;
    this.previewTool = toolPoint(f.frames);
    this.view.dirty = true;
  }

  private placeBranches(st: StateMsg): void {
    this.branchesPlaced = true;
    this.branches.forEach((b, i) => {
      const f = this.framesAt(b.joints_deg, st);
      const tint = { ...(b.free ? FREE_TINT : BLOCKED_TINT) };
      if (i === this.picked) tint.opacity = PICKED_OPACITY;
      const g = f ? this.view.ghostArm(tint) : null;
      if (!f || !g) return;
      g.update(f.frames, f.jaw);
      g.group.visible = true;
      this.ghosts.push(g);
      this.ghostTools.push(toolPoint(f.frames));
      this.ghostFree.push(b.free);
    });
    this.view.dirty = true;
  }

  lastState: StateMsg | null = null;

  /** On each state: the clearance pair and the ellipsoid. */
  update(st: StateMsg): void {
    this.lastState = st;
    if (st.q_commanded_deg && st.frames_commanded) this.kin.observe(st.q_commanded_deg, st.frames_commanded);
    const c = st.clearance;
    const show = !!c && Array.isArray(c.point_a_mm) && Array.isArray(c.point_b_mm);
    this.clearanceLine.visible = show;
    for (const d of this.clearanceDots) d.visible = show;
    // One colour for the rod and the dots, by distance band.
    if (show && c) {
      const a = new THREE.Vector3().fromArray(c.point_a_mm), b = new THREE.Vector3().fromArray(c.point_b_mm);
      const len = a.distanceTo(b);
      this.clearanceLine.visible = len > 1e-3;
      if (len > 1e-3) {
        this.clearanceLine.position.copy(a).add(b).multiplyScalar(0.5);
        this.clearanceLine.quaternion.setFromUnitVectors(Y_UP, b.clone().sub(a).divideScalar(len));
        this.clearanceLine.scale.set(CLEARANCE_ROD_MM, len, CLEARANCE_ROD_MM);
      }
      this.clearanceDots[0].position.copy(a);
      this.clearanceDots[1].position.copy(b);
      const band = c.contact ? 'stop' : clearanceBand(c.distance_mm, this.planning);
      if (band !== this.band) { this.band = band; this.dotMat.color.setHex(CLEARANCE_COLORS[band]); }
    } else this.band = null;
    const e = st.ellipsoid;
    const t = st.tool?.position_mm;
    const showE = this.ellipsoidOn && !!e && !!t && e.radii_mm_s?.length === 3 && e.axes?.length === 3;
    this.ellipsoid.visible = showE;
    this.view.dirty = true;
    if (showE && e && t) {
      const ax = e.axes.map((v) => new THREE.Vector3().fromArray(v));
      // A flat ellipsoid (a radius near 0 at a singularity) still draws: a disc, not nothing.
      const r = e.radii_mm_s.map((x) => Math.max(0.5, x * ELLIPSOID_SCALE_S));
      const m = this.ellipsoid.matrix.makeBasis(ax[0].multiplyScalar(r[0]), ax[1].multiplyScalar(r[1]), ax[2].multiplyScalar(r[2]));
      m.setPosition(t[0], t[1], t[2]);
      this.ellipsoid.matrixWorldNeedsUpdate = true;
    }
  }

  info(): PlanViewInfo {
    const s = new THREE.Vector3();
    this.ellipsoid.matrix.decompose(new THREE.Vector3(), new THREE.Quaternion(), s);
    return {
      toolPathPoints: this.toolPath.visible ? this.toolPath.geometry.drawRange.count : 0,
      preview: this.previewing && !!this.preview?.group.visible, previewSample: this.previewSample, previewTool: this.previewTool,
      ghosts: this.ghosts.filter((g) => g.group.visible).length, ghostsFree: this.ghostFree.filter((f) => f).length,
      ghostTools: this.ghostTools, picked: this.picked,
      clearance: { shown: this.clearanceDots[0].visible, band: this.band, a: this.clearanceDots[0].position.toArray(), b: this.clearanceDots[1].position.toArray() },
      ellipsoid: { shown: this.ellipsoid.visible, radii_mm: this.ellipsoid.visible ? s.toArray() : [] },
    };
  }
}
