// The 3D view: the arm from the state's frames (measured solid, commanded as a ghost), floor grid,
// base axes, overlays (DH frames, tool vectors n/s/a and node lines, joint-angle sectors), the
// scene (keep-out volumes, planes, lines, objects) and a TransformControls gizmo on the tool or on
// a scene item. The model is z-up in mm; one root group turns it into three.js's y-up.
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { TransformControls } from 'three/examples/jsm/controls/TransformControls.js';
import { MeshCache, RobotVisuals, type GhostTint, type MeshFailure, type MeshGeometryInfo, type ShapeBox, type VisualArm, type VisualsStatus } from './robot_visuals';
import type { ModelInfo, SceneDoc, SceneItem, StateMsg } from './types';

export const LINK_COLORS = [0x8d99ae, 0xef476f, 0xffb703, 0x06d6a0, 0x118ab2, 0x9b5de5, 0xf15bb5, 0x3a86ff];

export interface Overlays { frames: boolean; toolVectors: boolean; sectors: boolean; ghost: boolean }

/** A 3×4 row-major frame (mm) as a Matrix4. */
export function frameMatrix(f: number[], m = new THREE.Matrix4()): THREE.Matrix4 {
  return m.set(f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11], 0, 0, 0, 1);
}

/** Intrinsic Z-Y'-X'' angles [yaw, pitch, roll] in degrees from a rotation. */
export function zyxDeg(q: THREE.Quaternion): number[] {
  const e = new THREE.Euler().setFromQuaternion(q, 'ZYX');
  return [THREE.MathUtils.radToDeg(e.z), THREE.MathUtils.radToDeg(e.y), THREE.MathUtils.radToDeg(e.x)];
}

export function quatFromZyxDeg(zyx: number[]): THREE.Quaternion {
  const d = THREE.MathUtils.degToRad;
  return new THREE.Quaternion().setFromEuler(new THREE.Euler(d(zyx[2]), d(zyx[1]), d(zyx[0]), 'ZYX'));
}

const Y_UP = new THREE.Vector3(0, 1, 0);
const Z_AXIS = new THREE.Vector3(0, 0, 1);
const SECTOR_SEGMENTS = 32;

export class ArmDrawing {
  readonly group = new THREE.Group();
  private links: { mesh: THREE.Mesh; from: number; to: number }[] = [];
  private joints: THREE.Mesh[] = [];
  private tmpA = new THREE.Vector3();
  private tmpB = new THREE.Vector3();

  /** With URDF visuals the shapes are the arm; a capsule shows only where a shape failed (robot_visuals.ts). */
  constructor(model: ModelInfo, frameCount: number, ghost: boolean, readonly shapes: VisualArm | null = null,
              private readonly visuals: RobotVisuals | null = null, tint: GhostTint | null = null) {
    const cyl = new THREE.CylinderGeometry(1, 1, 1, 16, 1);
    const sph = new THREE.SphereGeometry(1, 16, 10);
    const mat = (c: number) => ghost
      ? new THREE.MeshBasicMaterial({ color: tint ? tint.color : c, transparent: true, opacity: tint ? tint.opacity : 0.22, depthWrite: false })
      : new THREE.MeshStandardMaterial({ color: c, roughness: 0.55, metalness: 0.15 });
    model.links.forEach((l, i) => {
      const mesh = new THREE.Mesh(cyl, mat(LINK_COLORS[i % LINK_COLORS.length]));
      mesh.scale.set(l.radius_mm, 1, l.radius_mm);
      mesh.userData.radius = l.radius_mm;
      this.group.add(mesh);
      this.links.push({ mesh, from: l.from, to: l.to });
    });
    const maxR = Math.max(8, ...model.links.map((l) => l.radius_mm));
    const jmat = ghost ? mat(0xcccccc) : new THREE.MeshStandardMaterial({ color: 0x2b2d42, roughness: 0.4 });
    for (let i = 0; i < frameCount; i++) {
      const s = new THREE.Mesh(sph, jmat);
      const r = i === frameCount - 1 ? maxR * 0.6 : maxR * 1.25;
      s.scale.setScalar(r);
      this.group.add(s);
      this.joints.push(s);
    }
    if (shapes) this.group.add(shapes.group);
    if (ghost) this.group.renderOrder = 2;
  }

  /** Link capsules drawn now (with URDF visuals: the fallbacks for shapes that failed). */
  get capsulesShown(): number { return this.links.filter((l) => l.mesh.visible).length; }
  get ballsShown(): number { return this.joints.filter((j) => j.visible).length; }

  /**
   * The URDF link (state frame) a capsule moves with: frame f sits on joint f+1's axis and moves
   * with link f, so the capsule from origin f-1 (on joint f's axis) to origin f is link f's body;
   * the last capsule, to the tool point, is fixed to the last link frame.
   */
  private owner(l: { from: number; to: number }): number { return l.to === this.joints.length - 1 ? l.from : l.to; }

  update(frames: number[][], jaw?: number[]): void {
    this.shapes?.update(frames, jaw);
    for (const l of this.links) {
      const fa = frames[l.from], fb = frames[l.to];
      if (!fa || !fb || (this.visuals && !this.visuals.fallback(this.owner(l)))) { l.mesh.visible = false; continue; }
      this.tmpA.set(fa[3], fa[7], fa[11]);
      this.tmpB.set(fb[3], fb[7], fb[11]);
      const len = this.tmpA.distanceTo(this.tmpB);
      if (len < 1e-3) { l.mesh.visible = false; continue; }
      l.mesh.visible = true;
      l.mesh.position.copy(this.tmpA).add(this.tmpB).multiplyScalar(0.5);
      this.tmpB.sub(this.tmpA).divideScalar(len);
      l.mesh.quaternion.setFromUnitVectors(Y_UP, this.tmpB);
      l.mesh.scale.y = len;
    }
    this.joints.forEach((j, i) => {
      const f = frames[i];
      // With URDF shapes, a ball only marks a frame whose shape failed (the base has no capsule).
      j.visible = !!f && (!this.visuals || this.visuals.fallback(i));
      if (f) j.position.set(f[3], f[7], f[11]);
    });
  }
}

function axesLines(size: number): THREE.LineSegments {
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute([0, 0, 0, size, 0, 0, 0, 0, 0, 0, size, 0, 0, 0, 0, 0, 0, size], 3));
  g.setAttribute('color', new THREE.Float32BufferAttribute([1, 0.2, 0.2, 1, 0.2, 0.2, 0.2, 0.8, 0.2, 0.2, 0.8, 0.2, 0.3, 0.5, 1, 0.3, 0.5, 1], 3));
  const l = new THREE.LineSegments(g, new THREE.LineBasicMaterial({ vertexColors: true, depthTest: false, transparent: true }));
  l.renderOrder = 5;
  l.matrixAutoUpdate = false;
  return l;
}

function sectorMesh(color: number): THREE.Mesh {
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(new Float32Array((SECTOR_SEGMENTS + 2) * 3), 3));
  const idx: number[] = [];
  for (let k = 1; k <= SECTOR_SEGMENTS; k++) idx.push(0, k, k + 1);
  g.setIndex(idx);
  const m = new THREE.Mesh(g, new THREE.MeshBasicMaterial({ color, transparent: true, opacity: 0.4, side: THREE.DoubleSide, depthWrite: false }));
  m.matrixAutoUpdate = false;
  m.frustumCulled = false;
  m.renderOrder = 4;
  return m;
}

function setSector(m: THREE.Mesh, angle: number, r: number): void {
  const p = (m.geometry.getAttribute('position') as THREE.BufferAttribute);
  const a = p.array as Float32Array;
  a[0] = a[1] = a[2] = 0;
  for (let k = 0; k <= SECTOR_SEGMENTS; k++) {
    const t = (angle * k) / SECTOR_SEGMENTS;
    a[(k + 1) * 3] = r * Math.cos(t); a[(k + 1) * 3 + 1] = r * Math.sin(t); a[(k + 1) * 3 + 2] = 0;
  }
  p.needsUpdate = true;
}

export interface JointLabel { text: string; pos: THREE.Vector3 }

export class View3D {
  readonly renderer: THREE.WebGLRenderer;
  readonly scene = new THREE.Scene();
  readonly camera: THREE.PerspectiveCamera;
  readonly orbit: OrbitControls;
  readonly gizmo: TransformControls;
  readonly root = new THREE.Group();
  overlays: Overlays = { frames: true, toolVectors: true, sectors: false, ghost: true };
  /** After setModel: ghosts made with ghostArm belong to the old model and must be made again. */
  onModel: () => void = () => {};
  /** Called while the tool gizmo is dragged: model-frame position (mm) and Z-Y'-X'' (deg). */
  onToolDrag: (position_mm: number[], zyx_deg: number[]) => void = () => {};
  onToolDragEnd: () => void = () => {};
  onItemDrag: (id: string, item: SceneItem) => void = () => {};
  onPick: (id: string | null) => void = () => {};

  private measured: ArmDrawing | null = null;
  private commanded: ArmDrawing | null = null;
  private frameAxes: THREE.LineSegments[] = [];
  private sectors: THREE.Mesh[] = [];
  private sectorJoint: (number | undefined)[] = [];  // sector k -> actuated joint index, -1: none
  private toolArrows: THREE.ArrowHelper[] = [];
  private nodeLines: THREE.LineSegments;
  private toolTarget = new THREE.Object3D();
  private itemProxy = new THREE.Object3D();
  private sceneGroup = new THREE.Group();
  private items = new Map<string, { item: SceneItem; obj: THREE.Object3D }>();
  private attached: 'tool' | string | null = null;
  private dragging = false;
  private labels: JointLabel[] = [];
  private tmpM = new THREE.Matrix4();
  private grasped: string | null = null;
  // The grasped object's pose in the commanded tool frame: the station pushes no scene while it
  // carries an object (only on grasp and release), so the view carries it with the tool itself.
  private graspOffset: THREE.Matrix4 | null = null;
  private meshCache = new MeshCache();
  private visuals: RobotVisuals | null = null;
  /** A URDF mesh could not be drawn (its frame shows a capsule instead): main.ts puts up a note. */
  onMeshFailure: (f: MeshFailure) => void = () => {};
  dirty = true;

  constructor(private readonly host: HTMLElement) {
    const qp = new URLSearchParams(location.search);
    this.renderer = new THREE.WebGLRenderer({ antialias: qp.get('aa') === '1', powerPreference: 'high-performance', preserveDrawingBuffer: true });
    this.maxPixelRatio = Math.min(window.devicePixelRatio || 1, 2);
    this.fixedPixelRatio = qp.has('pr') ? Number(qp.get('pr')) : null;
    this.renderer.setPixelRatio(this.fixedPixelRatio ?? this.maxPixelRatio);
    this.renderer.setClearColor(0x1b1e27);
    host.appendChild(this.renderer.domElement);
    this.renderer.domElement.dataset.testid = 'view3d';

    this.camera = new THREE.PerspectiveCamera(45, 1, 5, 20000);
    this.camera.position.set(620, 480, 620);
    this.orbit = new OrbitControls(this.camera, this.renderer.domElement);
    this.orbit.target.set(0, 180, 0);
    this.orbit.update();
    this.orbit.addEventListener('change', () => { this.dirty = true; });

    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(400, 900, 300);
    this.scene.add(sun);

    const grid = new THREE.GridHelper(1000, 20, 0x5a6072, 0x343947);
    this.scene.add(grid);
    this.root.rotation.x = -Math.PI / 2; // model z up → three.js y up
    this.scene.add(this.root);
    const baseAxes = new THREE.AxesHelper(150);
    this.root.add(baseAxes);
    this.root.add(this.sceneGroup);

    const ng = new THREE.BufferGeometry();
    ng.setAttribute('position', new THREE.BufferAttribute(new Float32Array(12), 3));
    ng.setAttribute('color', new THREE.Float32BufferAttribute([1, 0.3, 1, 1, 0.3, 1, 1, 0.65, 0.1, 1, 0.65, 0.1], 3));
    this.nodeLines = new THREE.LineSegments(ng, new THREE.LineBasicMaterial({ vertexColors: true, depthTest: false, transparent: true }));
    this.nodeLines.frustumCulled = false;
    this.nodeLines.renderOrder = 6;
    this.root.add(this.nodeLines);
    const colors = [0xff4444, 0x44dd44, 0x4488ff];
    for (const c of colors) {
      const a = new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(), 90, c, 16, 9);
      (a.line.material as THREE.Material).depthTest = false;
      (a.cone.material as THREE.Material).depthTest = false;
      a.renderOrder = 6;
      this.toolArrows.push(a);
      this.root.add(a);
    }

    this.root.add(this.toolTarget);
    this.root.add(this.itemProxy);
    this.gizmo = new TransformControls(this.camera, this.renderer.domElement);
    this.gizmo.setSpace('local');
    this.gizmo.setSize(0.8);
    this.scene.add(this.gizmo.getHelper());
    this.gizmo.addEventListener('dragging-changed', (e) => {
      this.dragging = !!(e as unknown as { value: boolean }).value;
      this.orbit.enabled = !this.dragging;
      if (!this.dragging && this.attached === 'tool') this.onToolDragEnd();
    });
    this.gizmo.addEventListener('objectChange', () => this.gizmoMoved());
    this.gizmo.addEventListener('change', () => { this.dirty = true; });

    this.renderer.domElement.addEventListener('pointerdown', (e) => this.pointerDown(e));
    this.renderer.domElement.addEventListener('pointerup', (e) => this.pointerUp(e));
    new ResizeObserver(() => this.resize()).observe(host);
    this.resize();
  }

  readonly maxPixelRatio: number;
  readonly fixedPixelRatio: number | null;
  private ceilingRatio = Infinity;
  private goodSeconds = 0;

  /**
   * Dynamic resolution, once a second: a software-rendered WebGL (headless, no GPU) is fill-rate
   * bound, so below 50 fps the canvas renders at a lower pixel ratio (down to 0.4, CSS-scaled);
   * after 5 s at >= 58 fps it steps back up, never above a ratio that was too slow. "Drawing"
   * means more than 5 draws a second, or half the frames when the page is slower than 10 fps
   * (a page at 4 fps draws 4 times a second and needs the lower ratio most).
   */
  adaptResolution(fps: number, drawsPerS: number): void {
    if (this.fixedPixelRatio !== null) return;
    const pr = this.renderer.getPixelRatio();
    if (fps < 50 && drawsPerS > Math.min(5, fps / 2) && pr > 0.4) {
      this.ceilingRatio = pr - 0.05;
      this.renderer.setPixelRatio(Math.max(0.4, pr * 0.75));
      this.goodSeconds = 0;
      this.resize();
    } else if (fps >= 58) {
      if (++this.goodSeconds >= 5 && pr < Math.min(this.maxPixelRatio, this.ceilingRatio)) {
        this.renderer.setPixelRatio(Math.min(this.maxPixelRatio, this.ceilingRatio, pr + 0.1));
        this.goodSeconds = 0;
        this.resize();
      }
      if (this.goodSeconds >= 30) { this.ceilingRatio = Infinity; this.goodSeconds = 0; }
    } else this.goodSeconds = 0;
  }

  toScreen(p: number[]): number[] {
    const v = this.root.localToWorld(new THREE.Vector3(p[0], p[1], p[2])).project(this.camera);
    const r = this.renderer.domElement.getBoundingClientRect();
    return [r.left + ((v.x + 1) / 2) * r.width, r.top + ((1 - v.y) / 2) * r.height];
  }

  get isDragging(): boolean { return this.dragging; }
  get attachedTo(): string | null { return this.attached; }

  resize(): void {
    const w = Math.max(1, this.host.clientWidth), h = Math.max(1, this.host.clientHeight);
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = '100%';
    this.renderer.domElement.style.height = '100%';
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  setModel(model: ModelInfo, frameCount: number): void {
    for (const a of [this.measured, this.commanded]) if (a) this.root.remove(a.group);
    for (const f of this.frameAxes) this.root.remove(f);
    for (const s of this.sectors) this.root.remove(s);
    this.visuals?.dispose();
    this.visuals = model.visuals?.length
      ? new RobotVisuals(model.visuals, this.meshCache, (f) => this.onMeshFailure(f), () => { this.dirty = true; this.redrawShapes(); })
      : null;
    const v = this.visuals;
    this.measured = new ArmDrawing(model, frameCount, false, v?.arm(false) ?? null, v);
    this.commanded = new ArmDrawing(model, frameCount, true, v?.arm(true) ?? null, v);
    this.root.add(this.measured.group, this.commanded.group);
    this.frameAxes = [];
    this.sectors = [];
    for (let i = 0; i < frameCount; i++) {
      const ax = axesLines(i === 0 ? 0 : 55);
      this.frameAxes.push(ax);
      this.root.add(ax);
    }
    const hasFrames = model.joints.every((j) => j.frame !== undefined);
    this.sectorJoint = [];
    for (let i = 1; i < frameCount; i++) {
      this.sectorJoint.push(hasFrames ? model.joints.findIndex((j) => j.frame === i - 1) : undefined);
      const s = sectorMesh(LINK_COLORS[(i - 1) % LINK_COLORS.length]);
      this.sectors.push(s);
      this.root.add(s);
    }
    this.model = model;
    this.dirty = true;
    this.onModel();
  }

  private model: ModelInfo | null = null;

  /**
   * A ghost of the arm in one colour, placed by its own update(frames, jaw) (the plan preview, IK
   * branches); added to the view, hidden until placed. Null before the first model.
   */
  ghostArm(tint: GhostTint): ArmDrawing | null {
    if (!this.model) return null;
    const shapes = this.visuals?.tintedGhost(tint) ?? null;
    const a = new ArmDrawing(this.model, this.frameCount, true, shapes, this.visuals, tint);
    a.group.visible = false;
    this.root.add(a.group);
    this.dirty = true;
    return a;
  }

  /** Removes a ghost made by ghostArm. */
  dropGhost(a: ArmDrawing): void {
    this.root.remove(a.group);
    if (a.shapes) this.visuals?.dropArm(a.shapes);
    this.dirty = true;
  }

  get frameCount(): number { return this.frameAxes.length; }

  /** Mesh load status of the URDF visuals (zeros for a DH model) and the capsules and joint balls the solid arm shows. */
  get visualsStatus(): VisualsStatus & { capsules: number; balls: number } {
    const s = this.visuals?.status() ?? { shapes: 0, meshes: 0, loaded: 0, pending: 0, failed: [], fetches: 0, triangles_file: 0, triangles: 0 };
    return { ...s, capsules: this.measured?.capsulesShown ?? 0, balls: this.measured?.ballsShown ?? 0 };
  }

  /** Visual i's mesh as drawn (triangles before and after simplification, its vertices), for tests. */
  meshGeometry(i: number): MeshGeometryInfo | null { return this.visuals?.meshGeometry(i) ?? null; }

  /** Visual i's box in the model frame (mm) on the measured or the commanded arm, for tests. */
  visualBox(i: number, arm: 'measured' | 'commanded' = 'measured'): ShapeBox | null {
    return (arm === 'measured' ? this.measured : this.commanded)?.shapes?.box(i) ?? null;
  }

  private lastState: StateMsg | null = null;
  /** A mesh arrived or failed between states: place it (or its fallback capsule) from the last state now. */
  private redrawShapes(): void { if (this.lastState) this.update(this.lastState, this.lastJointNames); }
  private lastJointNames: string[] = [];

  /** Joint-angle labels (model frame positions) for the DOM overlay, valid after update(). */
  get jointLabels(): JointLabel[] { return this.labels; }

  update(st: StateMsg, jointNames: string[]): void {
    this.lastState = st;
    this.lastJointNames = jointNames;
    if (this.grasped) this.carryGrasped();
    const fm = st.frames_measured, fc = st.frames_commanded;
    const jaw = st.gripper_joint;
    if (this.measured && fm) this.measured.update(fm, jaw?.frame_measured);
    if (this.commanded && fc) { this.commanded.group.visible = this.overlays.ghost; this.commanded.update(fc, jaw?.frame_commanded); }
    const frames = fm ?? fc;
    this.labels = [];
    if (frames) {
      this.frameAxes.forEach((ax, i) => {
        ax.visible = this.overlays.frames && i > 0 && !!frames[i];
        if (frames[i]) frameMatrix(frames[i], ax.matrix);
        ax.matrixWorldNeedsUpdate = true;
      });
      this.sectors.forEach((s, k) => {
        const prev = frames[k], cur = frames[k + 1];
        s.visible = this.overlays.sectors && !!prev && !!cur;
        if (!s.visible) return;
        // θ about z_{k}: angle from x_k to x_{k+1} projected on the x_k-y_k plane.
        const cx = cur[0] * prev[0] + cur[4] * prev[4] + cur[8] * prev[8];
        const cy = cur[0] * prev[1] + cur[4] * prev[5] + cur[8] * prev[9];
        const ang = Math.atan2(cy, cx);
        setSector(s, ang, 45 + 6 * k);
        frameMatrix(prev, s.matrix);
        s.matrixWorldNeedsUpdate = true;
        // Sector k turns about z_k: the actuated joint whose chain row is k (welcome joints'
        // "frame"); a locked row (the thesis's q4) or the flange-to-tool step is no joint.
        const j = this.sectorJoint[k] ?? (jointNames.length === this.sectors.length ? k : -1);
        if (j < 0) { s.visible = false; return; }
        const q = st.q_measured_deg?.[j];
        const val = q ?? THREE.MathUtils.radToDeg(ang);
        this.labels.push({ text: `${jointNames[j] ?? `q${j + 1}`} ${val.toFixed(1)}°`, pos: new THREE.Vector3(prev[3], prev[7], prev[11]) });
      });
    }
    this.updateToolVectors(st);
    if (this.attached === 'tool' && !this.dragging) this.placeToolTarget(st);
    this.dirty = true;
  }

  private updateToolVectors(st: StateMsg): void {
    const t = st.tool;
    const show = this.overlays.toolVectors && !!t && !!t.n && !!t.s && !!t.a;
    for (const a of this.toolArrows) a.visible = show;
    this.nodeLines.visible = show;
    if (!show || !t) return;
    const p = new THREE.Vector3().fromArray(t.position_mm);
    const vecs = [t.n!, t.s!, t.a!].map((v) => new THREE.Vector3().fromArray(v).normalize());
    this.toolArrows.forEach((a, i) => { a.position.copy(p); a.setDirection(vecs[i]); });
    // Node line N = z0 × a (the thesis treats a as the homologue of x), L = a × N.
    // The station sends them (tool.node_N, node_L); otherwise compute them here.
    const N = new THREE.Vector3(), L = new THREE.Vector3();
    if (t.node_N && t.node_L) { N.fromArray(t.node_N); L.fromArray(t.node_L); }
    else {
      N.crossVectors(Z_AXIS, vecs[2]);
      if (N.lengthSq() > 1e-9) { N.normalize(); L.crossVectors(vecs[2], N).normalize(); }
    }
    const pa = this.nodeLines.geometry.getAttribute('position') as THREE.BufferAttribute;
    const arr = pa.array as Float32Array;
    const put = (i: number, v: THREE.Vector3, s: number) => { arr[i * 3] = p.x + v.x * s; arr[i * 3 + 1] = p.y + v.y * s; arr[i * 3 + 2] = p.z + v.z * s; };
    put(0, N, -70); put(1, N, 70); put(2, L, 0); put(3, L, 70);
    pa.needsUpdate = true;
  }

  private placeToolTarget(st: StateMsg): void {
    const fc = st.frames_commanded;
    const last = fc && fc.length ? fc[fc.length - 1] : null;
    if (last) {
      frameMatrix(last, this.tmpM);
      this.tmpM.decompose(this.toolTarget.position, this.toolTarget.quaternion, this.toolTarget.scale);
      this.toolTarget.scale.set(1, 1, 1);
    } else if (st.tool) {
      this.toolTarget.position.fromArray(st.tool.position_mm);
      this.toolTarget.quaternion.copy(quatFromZyxDeg(st.tool.zyx_deg));
    }
  }

  attachTool(st: StateMsg | null, mode: 'translate' | 'rotate' = 'translate'): void {
    if (st) this.placeToolTarget(st);
    this.attached = 'tool';
    this.gizmo.setMode(mode);
    this.gizmo.attach(this.toolTarget);
    this.dirty = true;
  }

  attachItem(id: string): void {
    const e = this.items.get(id);
    if (!e) return;
    const pos = itemPosition(e.item);
    if (!pos) return;
    this.itemProxy.position.fromArray(pos);
    this.itemProxy.quaternion.identity();
    this.attached = id;
    this.gizmo.setMode('translate');
    this.gizmo.attach(this.itemProxy);
    this.dirty = true;
  }

  setGizmoMode(mode: 'translate' | 'rotate'): void { this.gizmo.setMode(mode); this.dirty = true; }

  detach(): void { this.gizmo.detach(); this.attached = null; this.dirty = true; }

  private gizmoMoved(): void {
    if (this.attached === 'tool') {
      this.onToolDrag(this.toolTarget.position.toArray(), zyxDeg(this.toolTarget.quaternion));
    } else if (this.attached) {
      const e = this.items.get(this.attached);
      if (!e) return;
      const moved = moveItem(e.item, this.itemProxy.position.toArray());
      e.item = moved;
      this.applyItem(e.obj, moved);
      this.onItemDrag(this.attached, moved);
    }
  }

  private downAt: { x: number; y: number } | null = null;
  private pointerDown(e: PointerEvent): void { this.downAt = { x: e.clientX, y: e.clientY }; }
  private pointerUp(e: PointerEvent): void {
    if (!this.downAt || this.dragging) return;
    const moved = Math.hypot(e.clientX - this.downAt.x, e.clientY - this.downAt.y);
    this.downAt = null;
    if (moved > 4) return;
    const r = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
    const ray = new THREE.Raycaster();
    ray.setFromCamera(ndc, this.camera);
    const hits = ray.intersectObjects(this.sceneGroup.children, true);
    const hit = hits.find((h) => findItemId(h.object) !== null);
    this.onPick(hit ? findItemId(hit.object) : null);
  }

  setGrasped(id: string | null): void {
    if (id === this.grasped) return;
    this.grasped = id;
    this.graspOffset = null;
    for (const [iid, e] of this.items) this.applyItem(e.obj, e.item, iid === id);
    this.carryGrasped();
    this.dirty = true;
  }

  /** Where the view draws a scene item now (model frame, mm): a carried object follows the tool. */
  drawnItemPosition(id: string): number[] | null {
    const e = this.items.get(id);
    return e ? e.obj.position.toArray() : null;
  }

  /** The box (model frame, mm) of what the view draws for a scene item: its meshes' vertices as placed. */
  drawnItemBox(id: string): { min: number[]; max: number[] } | null {
    const e = this.items.get(id);
    if (!e) return null;
    this.root.updateMatrixWorld(true);
    const toRoot = this.root.matrixWorld.clone().invert();
    const b = new THREE.Box3(), v = new THREE.Vector3(), m = new THREE.Matrix4();
    e.obj.traverse((o) => {
      const mesh = o as THREE.Mesh;
      if (!mesh.isMesh) return;
      m.multiplyMatrices(toRoot, mesh.matrixWorld);
      const p = mesh.geometry.getAttribute('position');
      for (let k = 0; k < p.count; k++) b.expandByPoint(v.fromBufferAttribute(p, k).applyMatrix4(m));
    });
    return b.isEmpty() ? null : { min: b.min.toArray(), max: b.max.toArray() };
  }

  /** Puts the grasped object at the commanded tool frame times its grasp offset. */
  private carryGrasped(): void {
    const e = this.grasped ? this.items.get(this.grasped) : undefined;
    const fc = this.lastState?.frames_commanded;
    const tool = fc && fc.length ? fc[fc.length - 1] : null;
    if (!e || !tool) return;
    const T = frameMatrix(tool, new THREE.Matrix4());
    if (!this.graspOffset) { e.obj.updateMatrix(); this.graspOffset = T.clone().invert().multiply(e.obj.matrix); }
    T.multiply(this.graspOffset);
    const s = e.obj.scale.clone();
    T.decompose(e.obj.position, e.obj.quaternion, new THREE.Vector3());
    e.obj.scale.copy(s);
    e.obj.updateMatrix();
  }

  setScene(doc: SceneDoc): void {
    const seen = new Set<string>();
    for (const item of doc.items ?? []) {
      const id = item.id ?? '';
      seen.add(id);
      const cur = this.items.get(id);
      const same = cur && cur.item.kind === item.kind && (item.kind !== 'object' || (cur.item as { shape?: string }).shape === item.shape)
        && (item.kind !== 'keep_out_mesh' || cur.obj.userData.shapeKey === meshShapeKey(item));
      if (cur && same) {
        if (this.dragging && this.attached === id) continue; // the drag owns it until release
        cur.item = item;
        this.applyItem(cur.obj, item, id === this.grasped);
        if (this.attached === id) { const p = itemPosition(item); if (p) this.itemProxy.position.fromArray(p); }
      } else {
        if (cur) this.sceneGroup.remove(cur.obj);
        const obj = makeItemObject(item);
        obj.userData.itemId = id;
        this.applyItem(obj, item, id === this.grasped);
        this.sceneGroup.add(obj);
        this.items.set(id, { item, obj });
      }
    }
    for (const [id, e] of this.items) {
      if (!seen.has(id)) {
        this.sceneGroup.remove(e.obj);
        this.items.delete(id);
        if (this.attached === id) this.detach();
      }
    }
    this.dirty = true;
  }

  private applyItem(obj: THREE.Object3D, item: SceneItem, grasped = false): void {
    const v = (a: number[] | undefined, i: number, d = 0) => (a && Number.isFinite(a[i]) ? a[i] : d);
    switch (item.kind) {
      case 'keep_out_sphere':
        obj.position.fromArray(item.center_mm);
        obj.scale.setScalar(Math.max(1e-3, item.radius_mm));
        break;
      case 'keep_out_cylinder':
        obj.position.fromArray(item.center_mm);
        obj.quaternion.setFromUnitVectors(Z_AXIS, new THREE.Vector3().fromArray(item.axis).normalize());
        obj.scale.set(Math.max(1e-3, item.radius_mm), Math.max(1e-3, item.radius_mm), Math.max(1e-3, item.length_mm));
        break;
      case 'keep_out_mesh':
        // The geometry is the vertices about their centroid (makeItemObject): a moved mesh moves the object.
        obj.position.fromArray(meshCentroid(item.vertices_mm));
        break;
      case 'keep_out_box': case 'keep_in_box':
        obj.position.set((v(item.min_mm, 0) + v(item.max_mm, 0)) / 2, (v(item.min_mm, 1) + v(item.max_mm, 1)) / 2, (v(item.min_mm, 2) + v(item.max_mm, 2)) / 2);
        obj.scale.set(Math.max(1e-3, v(item.max_mm, 0) - v(item.min_mm, 0)), Math.max(1e-3, v(item.max_mm, 1) - v(item.min_mm, 1)), Math.max(1e-3, v(item.max_mm, 2) - v(item.min_mm, 2)));
        break;
      case 'plane':
        obj.position.fromArray(item.point_mm);
        obj.quaternion.setFromUnitVectors(Z_AXIS, new THREE.Vector3().fromArray(item.normal).normalize());
        break;
      case 'line':
        obj.position.fromArray(item.point_mm);
        obj.quaternion.setFromUnitVectors(new THREE.Vector3(1, 0, 0), new THREE.Vector3().fromArray(item.direction).normalize());
        break;
      case 'object': {
        obj.position.fromArray(item.position_mm);
        obj.quaternion.copy(quatFromZyxDeg(item.zyx_deg ?? [0, 0, 0]));
        if (item.shape === 'box') obj.scale.set(v(item.size_mm, 0, 40), v(item.size_mm, 1, 40), v(item.size_mm, 2, 40));
        else if (item.shape === 'sphere') obj.scale.setScalar(item.radius_mm ?? 20);
        else obj.scale.set(item.radius_mm ?? 15, item.radius_mm ?? 15, item.height_mm ?? 60);
        const m = (obj as THREE.Mesh).material as THREE.MeshStandardMaterial;
        if (m && m.emissive) m.emissive.setHex(grasped ? 0x335500 : 0x000000);
        break;
      }
    }
    obj.updateMatrix();
  }
}

function findItemId(o: THREE.Object3D | null): string | null {
  while (o) { if (typeof o.userData.itemId === 'string') return o.userData.itemId; o = o.parent; }
  return null;
}

export function itemPosition(item: SceneItem): number[] | null {
  switch (item.kind) {
    case 'keep_out_sphere': case 'keep_out_cylinder': return item.center_mm.slice();
    case 'keep_out_mesh': return meshCentroid(item.vertices_mm);
    case 'keep_out_box': case 'keep_in_box': return item.min_mm.map((m, i) => (m + item.max_mm[i]) / 2);
    case 'plane': case 'line': return item.point_mm.slice();
    case 'object': return item.position_mm.slice();
  }
}

export function moveItem(item: SceneItem, p: number[]): SceneItem {
  const r = (x: number) => Math.round(x * 10) / 10;
  const q = p.map(r);
  switch (item.kind) {
    case 'keep_out_sphere': case 'keep_out_cylinder': return { ...item, center_mm: q };
    case 'keep_out_mesh': {
      const c = meshCentroid(item.vertices_mm);
      return { ...item, vertices_mm: item.vertices_mm.map((v) => v.map((x, i) => r(x + q[i] - c[i]))) };
    }
    case 'keep_out_box': case 'keep_in_box': {
      const c = itemPosition(item)!;
      return { ...item, min_mm: item.min_mm.map((m, i) => r(m + q[i] - c[i])), max_mm: item.max_mm.map((m, i) => r(m + q[i] - c[i])) };
    }
    case 'plane': case 'line': return { ...item, point_mm: q };
    case 'object': return { ...item, position_mm: q };
  }
}

function makeItemObject(item: SceneItem): THREE.Object3D {
  const keepOut = new THREE.MeshStandardMaterial({ color: 0xff3b30, transparent: true, opacity: 0.28, depthWrite: false, roughness: 0.8 });
  switch (item.kind) {
    case 'keep_out_sphere': {
      const g = new THREE.Group();
      g.add(new THREE.Mesh(new THREE.SphereGeometry(1, 28, 18), keepOut));
      g.add(new THREE.LineSegments(new THREE.WireframeGeometry(new THREE.SphereGeometry(1, 12, 8)), new THREE.LineBasicMaterial({ color: 0xff6b60, transparent: true, opacity: 0.5 })));
      return g;
    }
    case 'keep_out_cylinder': {
      const g = new THREE.Group();
      const cyl = new THREE.CylinderGeometry(1, 1, 1, 28).rotateX(Math.PI / 2); // axis along the item's z
      g.add(new THREE.Mesh(cyl, keepOut));
      g.add(new THREE.LineSegments(new THREE.EdgesGeometry(cyl, 30), new THREE.LineBasicMaterial({ color: 0xff6b60, transparent: true, opacity: 0.6 })));
      return g;
    }
    case 'keep_out_mesh': {
      const g = new THREE.Group();
      const c = meshCentroid(item.vertices_mm);
      const n = item.vertices_mm.length;
      const pos = new Float32Array(n * 3);
      item.vertices_mm.forEach((v, k) => { for (let i = 0; i < 3; i++) pos[k * 3 + i] = (v[i] ?? 0) - c[i]; });
      // Triangles that name a vertex the list does not have are left out (the station refuses them anyway).
      const idx = item.triangles.filter((t) => t.length === 3 && t.every((k) => Number.isInteger(k) && k >= 0 && k < n)).flat();
      const geo = new THREE.BufferGeometry();
      geo.setAttribute('position', new THREE.BufferAttribute(pos, 3));
      geo.setIndex(idx);
      geo.computeVertexNormals();
      g.add(new THREE.Mesh(geo, new THREE.MeshStandardMaterial({ color: 0xff3b30, transparent: true, opacity: 0.28, depthWrite: false, roughness: 0.8, side: THREE.DoubleSide })));
      g.add(new THREE.LineSegments(new THREE.EdgesGeometry(geo, 20), new THREE.LineBasicMaterial({ color: 0xff6b60, transparent: true, opacity: 0.6 })));
      g.userData.shapeKey = meshShapeKey(item);
      return g;
    }
    case 'keep_out_box': {
      const g = new THREE.Group();
      g.add(new THREE.Mesh(new THREE.BoxGeometry(1, 1, 1), keepOut));
      g.add(new THREE.LineSegments(new THREE.EdgesGeometry(new THREE.BoxGeometry(1, 1, 1)), new THREE.LineBasicMaterial({ color: 0xff6b60 })));
      return g;
    }
    case 'keep_in_box':
      return new THREE.LineSegments(new THREE.EdgesGeometry(new THREE.BoxGeometry(1, 1, 1)), new THREE.LineBasicMaterial({ color: 0x34c759 }));
    case 'plane': {
      const g = new THREE.Group();
      g.add(new THREE.Mesh(new THREE.PlaneGeometry(500, 500), new THREE.MeshBasicMaterial({ color: 0x5ac8fa, transparent: true, opacity: 0.15, side: THREE.DoubleSide, depthWrite: false })));
      g.add(new THREE.LineSegments(new THREE.EdgesGeometry(new THREE.PlaneGeometry(500, 500)), new THREE.LineBasicMaterial({ color: 0x5ac8fa })));
      const n = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), 60, 0x5ac8fa);
      g.add(n);
      return g;
    }
    case 'line': {
      const geo = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(-600, 0, 0), new THREE.Vector3(600, 0, 0)]);
      return new THREE.Line(geo, new THREE.LineBasicMaterial({ color: 0x5ac8fa }));
    }
    case 'object': {
      const mat = new THREE.MeshStandardMaterial({ color: 0xe9c46a, roughness: 0.6 });
      if (item.shape === 'box') return new THREE.Mesh(new THREE.BoxGeometry(1, 1, 1), mat);
      if (item.shape === 'sphere') return new THREE.Mesh(new THREE.SphereGeometry(1, 24, 16), mat);
      const cyl = new THREE.CylinderGeometry(1, 1, 1, 24);
      cyl.rotateX(Math.PI / 2); // axis along the object's z
      return new THREE.Mesh(cyl, mat);
    }
  }
}

/** A keep-out mesh's centroid (mean of its vertices, mm): where the view places it and the gizmo holds it. */
function meshCentroid(vertices: number[][]): number[] {
  const c = [0, 0, 0];
  for (const v of vertices) for (let i = 0; i < 3; i++) c[i] += Number.isFinite(v[i]) ? v[i] : 0;
  return vertices.length ? c.map((x) => x / vertices.length) : c;
}

/** A keep-out mesh's shape whatever its place: its triangles and its vertices about the centroid (0.01 mm). */
function meshShapeKey(item: { vertices_mm: number[][]; triangles: number[][] }): string {
  const c = meshCentroid(item.vertices_mm);
  return JSON.stringify([item.triangles, item.vertices_mm.map((v) => v.map((x, i) => Math.round((x - c[i]) * 100)))]);
}
