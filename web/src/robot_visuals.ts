// The shapes of a URDF model (welcome.model.visuals, docs/api.md): boxes, cylinders, spheres
// and meshes (STL, Collada) on the state's frames, for the measured (solid) and the commanded
// (ghost) arm. Each mesh URL is fetched and parsed once per page and simplified once (welded,
// then meshoptimizer within a bounded error: see simplifyGeometry); the two arms share the
// geometry and only their matrices change per state. A mesh that cannot be drawn (no URL, HTTP
// error, parse error, no triangles) is reported once and its frame falls back to the capsule
// that ArmDrawing draws for DH models, so the arm is never blank.
import * as THREE from 'three';
import { STLLoader } from 'three/examples/jsm/loaders/STLLoader.js';
import { ColladaLoader } from 'three/examples/jsm/loaders/ColladaLoader.js';
import { toCreasedNormals } from 'three/examples/jsm/utils/BufferGeometryUtils.js';
import { MeshoptSimplifier } from 'meshoptimizer/simplifier';
import type { VisualInfo } from './types';

/** A ghost arm drawn in one colour (robot_visuals tintedGhost, view3d ghostArm). */
export interface GhostTint { color: number; opacity: number }
export interface MeshFailure { url: string | null; path: string; link: string; reason: string }
/** What the page exposes on window.telearm.visuals: mesh visuals, how many are drawn, which failed. */
export interface VisualsStatus { shapes: number; meshes: number; loaded: number; pending: number; failed: MeshFailure[]; fetches: number;
  /** Triangles of the loaded mesh visuals (one arm): in their files, and as drawn after simplification. */
  triangles_file: number; triangles: number }
/**
 * A shape's axis-aligned box in the model frame (mm, z up), from its transformed vertices.
 * visible: placed and loaded; drawn: also not skipped as a ghost lying on the solid arm.
 */
export interface ShapeBox { min: number[]; max: number[]; visible: boolean; drawn: boolean }
/**
 * A loaded mesh visual as drawn, for tests: its triangles (flat xyz, 9 numbers each, in the
 * geometry's units: the file's, or metres for Collada; times 1000 * scale they are mm), how many
 * the file had, and meshoptimizer's own error estimate (mm) if it was simplified.
 */
export interface MeshGeometryInfo { url: string; link: string; scale: number[]; triangles_file: number; triangles: number;
  simplified: boolean; estimated_error_mm: number | null; note: string | null; positions: number[] }

/**
 * Simplification: a simplified mesh stays within MESH_TOLERANCE_MM (model frame) of its file: every
 * vertex of the file lies that close to the drawn surface (tests/e2e checks it for the SO-101
 * against its STL files). The SO-101 spans ~400 mm in a view of ~400 px at pixel ratio 1 (and
 * headless, software-rendered pages draw at 0.4-1), so ~1 mm or more a pixel: the difference does
 * not show. meshoptimizer's target is an error estimate from quadrics, not a distance bound: on
 * the SO-101's 13 meshes a target of 0.4 mm keeps the file's vertices within 0.82 mm of the
 * result (0.5 mm: 1.12 mm), hence the two figures. Software WebGL pays ~1 ms of CPU per 1000
 * triangles a frame on a 2-core machine, so the bound is what buys the frame rate (docs/web.md
 * has the figures).
 */
export const MESH_TOLERANCE_MM = 1.0;
const SIMPLIFY_TARGET_MM = 0.4;
/** Faces meeting at more than this keep a hard edge; below it the normals are shared (round parts shade round). */
const CREASE_DEG = 35;
/** `?simplify=0` draws the files' own triangles (to compare, e.g. bench/ui_fps.mjs --query simplify=0). */
const SIMPLIFY = new URLSearchParams(globalThis.location?.search ?? '').get('simplify') !== '0';
/** A ghost shape is not drawn where it lies on the solid one (frames this close: mm, and rotation entries). */
const SAME_PLACE_MM = 0.05, SAME_TURN = 1e-4;

type MeshResult = { ok: true; geometry: THREE.BufferGeometry } | { ok: false; reason: string };
interface Simplified { geometry: THREE.BufferGeometry; trianglesFile: number; triangles: number; simplified: boolean;
  estimatedErrorMm: number | null; note: string | null }
type SimplifiedResult = ({ ok: true } & Simplified) | { ok: false; reason: string };

const errText = (e: unknown) => (e instanceof Error ? e.message : String(e));

/**
 * The triangles of a Collada file as one geometry in metres on the link's axes: every mesh's
 * vertices times its world matrix in the scene (node transforms and <unit meter>). One flat
 * geometry lets the arms share it like an STL's.
 *
 * <up_axis>: ColladaLoader turns the scene root by -90° about x for a Z_UP file (to three's y
 * up) and leaves a Y_UP one. URDF tools do not turn meshes at all: RViz and MoveIt clear the
 * root transform Assimp adds for it, and published arms rely on that (UR's and Kinova's meshes
 * were re-tagged Y_UP to get past Assimp while their vertices are z-up). So the root's turn is
 * undone and the vertices stay the link's coordinates whatever the tag says. <unit meter> is
 * honoured (the loader scales the root by it; RViz rescales by it too).
 */
function colladaGeometry(text: string, url: string): THREE.BufferGeometry {
  const dae = new ColladaLoader().parse(text, THREE.LoaderUtils.extractUrlBase(url));
  if (!dae || !dae.scene) throw new Error('not a Collada document (XML parse error or no <COLLADA>)');
  dae.scene.rotation.set(0, 0, 0);
  dae.scene.updateMatrixWorld(true);
  const parts: Float32Array[] = [];
  let total = 0;
  dae.scene.traverse((o) => {
    const mesh = o as THREE.Mesh;
    if (!mesh.isMesh || !mesh.geometry?.getAttribute('position')) return;
    const g = mesh.geometry.index ? mesh.geometry.toNonIndexed() : mesh.geometry.clone();
    g.applyMatrix4(mesh.matrixWorld);
    const p = g.getAttribute('position') as THREE.BufferAttribute;
    const a = new Float32Array(p.count * 3);
    for (let i = 0; i < p.count; i++) { a[i * 3] = p.getX(i); a[i * 3 + 1] = p.getY(i); a[i * 3 + 2] = p.getZ(i); }
    parts.push(a);
    total += a.length;
    g.dispose();
  });
  const all = new Float32Array(total);
  let at = 0;
  for (const a of parts) { all.set(a, at); at += a.length; }
  const out = new THREE.BufferGeometry();
  out.setAttribute('position', new THREE.BufferAttribute(all, 3));
  return out;
}

async function loadMesh(url: string): Promise<MeshResult> {
  let res: Response;
  try {
    res = await fetch(url, { credentials: 'same-origin' });
  } catch (e) {
    return { ok: false, reason: `fetch failed: ${errText(e)}` };
  }
  if (!res.ok) return { ok: false, reason: `HTTP ${res.status}${res.statusText ? ' ' + res.statusText : ''}` };
  const ext = (/\.([a-z0-9]+)$/i.exec(url.split(/[?#]/)[0])?.[1] ?? '').toLowerCase();
  let geometry: THREE.BufferGeometry;
  try {
    if (ext === 'stl') {
      const buf = await res.arrayBuffer();
      // STLLoader reads the triangle count at byte 80 to tell binary from ASCII.
      if (buf.byteLength < 84 && !new TextDecoder().decode(buf).includes('facet')) throw new Error(`${buf.byteLength} bytes: too short for an STL`);
      geometry = new STLLoader().parse(buf);
    } else if (ext === 'dae') {
      geometry = colladaGeometry(await res.text(), url);
    } else {
      return { ok: false, reason: `unsupported mesh format "${ext ? '.' + ext : url}" (the UI reads .stl and .dae)` };
    }
  } catch (e) {
    return { ok: false, reason: `parse error: ${errText(e)}` };
  }
  const pos = geometry.getAttribute('position');
  if (!pos || pos.count < 3) return { ok: false, reason: 'no triangles in the file' };
  geometry.computeBoundingBox();
  const bb = geometry.boundingBox!;
  if (![bb.min.x, bb.min.y, bb.min.z, bb.max.x, bb.max.y, bb.max.z].every(Number.isFinite)) return { ok: false, reason: 'vertices are not finite numbers' };
  // Files' own normals are often zero or wrong (and Collada ones are dropped above): normals come
  // from the triangles once simplified (simplifyGeometry, finish).
  geometry.deleteAttribute('normal');
  geometry.deleteAttribute('color');
  return { ok: true, geometry };
}

/**
 * Flat triangles → fewer triangles within SIMPLIFY_TARGET_MM (`mmPerUnit`: mm per geometry unit,
 * 1000 * the visual's scale). An STL shares no vertices, so first weld the corners that sit at the
 * same position (meshoptimizer's position remap) into an indexed mesh of only the used vertices: a
 * duplicate left in the vertex array would count as a seam and lock its vertex, and nothing would
 * collapse. Then meshoptimizer's simplify with an absolute error and no triangle target (as far as
 * the error allows). Normals: creased at CREASE_DEG, so that a cylinder left with a few wide
 * facets still shades round while a CAD part's edges stay hard (the file's thousands of small flat
 * facets looked smooth; a few large flat ones would not). Software WebGL's cost here is per
 * triangle, not per vertex (indexed drawing measured no faster), so the creased copy is unindexed.
 */
function simplifyGeometry(raw: THREE.BufferGeometry, mmPerUnit: number): Simplified {
  const src = raw.getAttribute('position') as THREE.BufferAttribute;
  const n = src.count - (src.count % 3);
  const flat = new Float32Array(n * 3);
  for (let i = 0; i < n; i++) { flat[i * 3] = src.getX(i); flat[i * 3 + 1] = src.getY(i); flat[i * 3 + 2] = src.getZ(i); }
  const trianglesFile = n / 3;
  const unsimplified = (note: string): Simplified => {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(flat, 3));
    return finish(g, { trianglesFile, simplified: false, estimatedErrorMm: null, note });
  };
  if (!SIMPLIFY) return unsimplified('not simplified: ?simplify=0');
  if (!MeshoptSimplifier.supported) return unsimplified('not simplified: no WebAssembly');
  const remap = MeshoptSimplifier.generatePositionRemap(flat, 3);
  const welded = new Uint32Array(n);
  const verts = compactVertices(remap, flat, welded);
  const [out, err] = MeshoptSimplifier.simplify(welded, verts, 3, 0, SIMPLIFY_TARGET_MM / mmPerUnit, ['ErrorAbsolute']);
  // Everything collapsed (a part smaller than the error): keep the file's triangles.
  if (out.length < 3) return unsimplified('not simplified: nothing would be left');
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(verts, 3));
  g.setIndex(new THREE.BufferAttribute(out, 1));
  const creased = toCreasedNormals(g, THREE.MathUtils.degToRad(CREASE_DEG));
  g.dispose();
  return finish(creased, { trianglesFile, simplified: true, estimatedErrorMm: err * mmPerUnit, note: null });
}

/** `refs` (vertex numbers into `from`, xyz) → `into` (the same, renumbered in first-use order); returns only the vertices used. */
function compactVertices(refs: ArrayLike<number>, from: Float32Array, into: Uint32Array): Float32Array {
  const slot = new Int32Array(from.length / 3).fill(-1);
  let used = 0;
  for (let i = 0; i < refs.length; i++) {
    const r = refs[i];
    if (slot[r] < 0) slot[r] = used++;
    into[i] = slot[r];
  }
  const out = new Float32Array(used * 3);
  for (let r = 0; r < slot.length; r++) {
    const j = slot[r];
    if (j >= 0) { out[j * 3] = from[r * 3]; out[j * 3 + 1] = from[r * 3 + 1]; out[j * 3 + 2] = from[r * 3 + 2]; }
  }
  return out;
}

function finish(g: THREE.BufferGeometry, rest: Omit<Simplified, 'geometry' | 'triangles'>): Simplified {
  // Unindexed without normals (the file drawn as it is): flat, one normal per face.
  if (!g.getAttribute('normal')) g.computeVertexNormals();
  g.computeBoundingBox();
  g.computeBoundingSphere();
  return { geometry: g, triangles: (g.index ? g.index.count : g.getAttribute('position').count) / 3, ...rest };
}

/**
 * Loads each mesh URL once for the page's lifetime (a reconnect or a new welcome reuses it), and
 * simplifies it once per scale (one per URL unless visuals scale the same file differently).
 */
export class MeshCache {
  private entries = new Map<string, Promise<MeshResult>>();
  private simplified = new Map<string, Promise<SimplifiedResult>>();
  get fetches(): number { return this.entries.size; }
  get(url: string): Promise<MeshResult> {
    let p = this.entries.get(url);
    if (!p) { p = loadMesh(url); this.entries.set(url, p); }
    return p;
  }
  /** The mesh as drawn: simplified for a visual at `mmPerUnit` mm per geometry unit. */
  getSimplified(url: string, mmPerUnit: number): Promise<SimplifiedResult> {
    const key = `${mmPerUnit}|${url}`;
    let p = this.simplified.get(key);
    if (!p) {
      p = (async (): Promise<SimplifiedResult> => {
        const r = await this.get(url);
        if (!r.ok) return r;
        try {
          await MeshoptSimplifier.ready;
          return { ok: true, ...simplifyGeometry(r.geometry, mmPerUnit) };
        } catch (e) {
          // The simplifier failed (its WebAssembly did not load?): draw the file as it is.
          const t = r.geometry.getAttribute('position').count / 3;
          return { ok: true, ...finish(r.geometry.clone(), { trianglesFile: t, simplified: false, estimatedErrorMm: null, note: `not simplified: ${errText(e)}` }) };
        }
      })();
      this.simplified.set(key, p);
    }
    return p;
  }
}

const COLORS = [0x8d99ae, 0xef476f, 0xffb703, 0x06d6a0, 0x118ab2, 0x9b5de5, 0xf15bb5, 0x3a86ff];
const BOX = new THREE.BoxGeometry(1, 1, 1);
// three's cylinder runs along y, a URDF cylinder along the shape's z.
const CYLINDER = new THREE.CylinderGeometry(1, 1, 1, 24, 1).rotateX(Math.PI / 2);
const SPHERE = new THREE.SphereGeometry(1, 24, 16);
const EMPTY = new THREE.BufferGeometry();

interface Slot {
  info: VisualInfo;
  /** T_frame_shape times the shape's size (primitives: unit geometry) or 1000 * scale (meshes: metres → mm). */
  local: THREE.Matrix4;
  ready: boolean;
  failed: boolean;
  /** Once loaded: the mesh as drawn (shared with the other arm and any visual of the same file and scale). */
  mesh?: Simplified;
}

/** One arm's shapes (solid or ghost): a Mesh per visual, placed from the state's frames. */
export class VisualArm {
  readonly group = new THREE.Group();
  readonly meshes: THREE.Mesh[] = [];
  /** The frame each shape was placed at by the last update (null: not placed). */
  readonly placedAt: (number[] | null)[] = [];
  private tmp = new THREE.Matrix4();

  /**
   * `solid`: for the ghost, the measured arm. A ghost shape whose frame equals the solid one's
   * (holding still, the usual case) is not drawn: it would only tint the solid shape, and with
   * heavy meshes it would double the triangles of every frame.
   */
  constructor(private readonly owner: RobotVisuals, ghost: boolean, private readonly solid: VisualArm | null = null, tint: GhostTint | null = null) {
    const mats = new Map<number, THREE.Material>();
    const mat = (frame: number) => {
      let m = mats.get(frame);
      if (!m) {
        const c = tint ? tint.color : COLORS[frame % COLORS.length];
        m = ghost ? new THREE.MeshBasicMaterial({ color: c, transparent: true, opacity: tint ? tint.opacity : 0.22, depthWrite: false })
          : new THREE.MeshStandardMaterial({ color: c, roughness: 0.55, metalness: 0.15 });
        mats.set(frame, m);
      }
      return m;
    };
    for (const s of owner.slots) {
      const k = s.info.kind;
      const geo = k === 'box' ? BOX : k === 'cylinder' ? CYLINDER : k === 'sphere' ? SPHERE : EMPTY;
      const mesh = new THREE.Mesh(geo, mat(s.info.frame));
      mesh.matrixAutoUpdate = false;
      mesh.visible = false;
      mesh.userData.link = s.info.link;
      this.meshes.push(mesh);
      this.placedAt.push(null);
      this.group.add(mesh);
    }
    if (ghost) this.group.renderOrder = 2;
  }

  /** Called when a slot's mesh arrived: the geometry is the cache's, shared with the other arm. */
  setGeometry(i: number, g: THREE.BufferGeometry): void { this.meshes[i].geometry = g; }

  /** Places every shape at frames[f] * local (jaw shapes at the jaw link's frame); no allocation (runs per state). */
  update(frames: number[][], jaw?: number[]): void {
    const slots = this.owner.slots;
    for (let i = 0; i < slots.length; i++) {
      const s = slots[i], mesh = this.meshes[i], f = s.info.jaw ? jaw : frames[s.info.frame];
      const placed = s.ready && !!f;
      this.placedAt[i] = placed ? f! : null;
      mesh.visible = placed;
      if (!f || !placed) continue;
      const under = this.solid?.placedAt[i];
      if (under && samePlace(f, under)) mesh.visible = false;
      this.tmp.set(f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8], f[9], f[10], f[11], 0, 0, 0, 1);
      mesh.matrix.multiplyMatrices(this.tmp, s.local);
      mesh.matrixWorldNeedsUpdate = true;
    }
  }

  /** The shape's box in the arm group's frame (the model frame), from every vertex: exact for rotated shapes. */
  box(i: number): ShapeBox | null {
    const mesh = this.meshes[i];
    if (!mesh) return null;
    const p = mesh.geometry.getAttribute('position');
    const b = new THREE.Box3();
    const v = new THREE.Vector3();
    if (p) for (let k = 0; k < p.count; k++) b.expandByPoint(v.fromBufferAttribute(p, k).applyMatrix4(mesh.matrix));
    return { min: b.min.toArray(), max: b.max.toArray(), visible: this.placedAt[i] !== null, drawn: mesh.visible };
  }
}

/** The visuals of one model: slots, the two arms, the load status and the fallback frames. */
export class RobotVisuals {
  readonly slots: Slot[];
  readonly failed: MeshFailure[] = [];
  private arms: VisualArm[] = [];
  private disposed = false;

  constructor(visuals: VisualInfo[], private readonly cache: MeshCache,
              private readonly onFailure: (f: MeshFailure) => void, private readonly onChange: () => void) {
    this.slots = visuals.map((info) => ({ info, local: localMatrix(info), ready: info.kind !== 'mesh', failed: false }));
    this.slots.forEach((s, i) => { if (s.info.kind === 'mesh') void this.load(s, i); });
  }

  private async load(s: Slot, i: number): Promise<void> {
    const url = s.info.mesh_url ?? null;
    // Geometry units times 1000 * scale are mm (the largest scale: the error is bounded along every axis).
    const k = 1000 * Math.max(...[0, 1, 2].map((a) => Math.abs(Number.isFinite(s.info.scale?.[a]) ? s.info.scale![a] : 1)));
    const r: SimplifiedResult = url ? await this.cache.getSimplified(url, k > 0 ? k : 1000)
      : { ok: false, reason: 'not served by the station (absolute path, file:// or other URL, or "..": keep meshes below the URDF\'s directory)' };
    if (this.disposed) return;
    if (r.ok) {
      s.ready = true;
      s.mesh = r;
      for (const a of this.arms) a.setGeometry(i, r.geometry);
    } else {
      s.failed = true;
      const f: MeshFailure = { url, path: s.info.mesh_path ?? '', link: s.info.link, reason: r.reason };
      this.failed.push(f);
      this.onFailure(f);
    }
    this.onChange();
  }

  /** A drawing for one arm, the solid (measured) one first; make both before the first load can finish (same tick as the constructor). */
  arm(ghost: boolean): VisualArm {
    const a = new VisualArm(this, ghost, ghost ? this.arms[0] ?? null : null);
    this.arms.push(a);
    return a;
  }

  /**
   * A ghost in one colour at configurations of its own (the plan preview, an IK branch): never
   * hidden where it lies on the solid arm, and it gets the meshes already loaded (and later ones).
   */
  tintedGhost(tint: GhostTint): VisualArm {
    const a = new VisualArm(this, true, null, tint);
    this.slots.forEach((s, i) => { if (s.mesh) a.setGeometry(i, s.mesh.geometry); });
    this.arms.push(a);
    return a;
  }

  /** Stops updating a ghost's geometry (it was removed from the view). */
  dropArm(a: VisualArm): void { this.arms = this.arms.filter((x) => x !== a); }

  /** True when a shape on this frame could not be drawn: ArmDrawing shows the capsule from it. */
  fallback(frame: number): boolean {
    for (const s of this.slots) if (s.failed && s.info.frame === frame) return true;
    return false;
  }

  status(): VisualsStatus {
    const meshes = this.slots.filter((s) => s.info.kind === 'mesh');
    return { shapes: this.slots.length, meshes: meshes.length, loaded: meshes.filter((s) => s.ready).length,
             pending: meshes.filter((s) => !s.ready && !s.failed).length, failed: this.failed.slice(), fetches: this.cache.fetches,
             triangles_file: meshes.reduce((t, s) => t + (s.mesh?.trianglesFile ?? 0), 0),
             triangles: meshes.reduce((t, s) => t + (s.mesh?.triangles ?? 0), 0) };
  }

  /** Visual i as drawn (a loaded mesh), or null. */
  meshGeometry(i: number): MeshGeometryInfo | null {
    const s = this.slots[i];
    if (!s?.mesh || !s.info.mesh_url) return null;
    const m = s.mesh;
    return { url: s.info.mesh_url, link: s.info.link, scale: s.info.scale ?? [1, 1, 1], triangles_file: m.trianglesFile, triangles: m.triangles,
             simplified: m.simplified, estimated_error_mm: m.estimatedErrorMm, note: m.note,
             positions: trianglePositions(m.geometry) };
  }

  dispose(): void { this.disposed = true; }
}

/** Two 3×4 frames (mm) within SAME_PLACE_MM and SAME_TURN of each other. */
function samePlace(a: number[], b: number[]): boolean {
  for (let k = 0; k < 12; k++) if (Math.abs(a[k] - b[k]) > (k % 4 === 3 ? SAME_PLACE_MM : SAME_TURN)) return false;
  return true;
}

/** A geometry's triangles as flat xyz (9 numbers each), indexed or not. */
function trianglePositions(g: THREE.BufferGeometry): number[] {
  const p = g.getAttribute('position') as THREE.BufferAttribute;
  const idx = g.index;
  const n = idx ? idx.count : p.count;
  const out = new Array<number>(n * 3);
  for (let i = 0; i < n; i++) {
    const v = idx ? idx.getX(i) : i;
    out[i * 3] = p.getX(v); out[i * 3 + 1] = p.getY(v); out[i * 3 + 2] = p.getZ(v);
  }
  return out;
}

function localMatrix(v: VisualInfo): THREE.Matrix4 {
  const t = v.T_frame_shape;
  const m = new THREE.Matrix4().set(t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10], t[11], 0, 0, 0, 1);
  const pos = (x: number | undefined, d = 1) => (Number.isFinite(x) && (x as number) > 0 ? (x as number) : d);
  const s = new THREE.Vector3(1, 1, 1);
  switch (v.kind) {
    case 'box': s.set(pos(v.size_mm?.[0]), pos(v.size_mm?.[1]), pos(v.size_mm?.[2])); break;
    case 'cylinder': s.set(pos(v.radius_mm), pos(v.radius_mm), pos(v.length_mm)); break;
    case 'sphere': s.setScalar(pos(v.radius_mm)); break;
    case 'mesh': {
      // URDF: file units times scale are metres; our frames are mm. A negative scale mirrors (three.js
      // flips the front face for a negative determinant, so the faces stay outward).
      const k = (i: number) => 1000 * (Number.isFinite(v.scale?.[i]) ? v.scale![i] : 1);
      s.set(k(0), k(1), k(2));
      break;
    }
  }
  return m.multiply(new THREE.Matrix4().makeScale(s.x, s.y, s.z));
}
