// telearm UI: wires the connection, the 3D view, the controls and the plots. Rendering runs on
// requestAnimationFrame from the latest state only; inputs are throttled (~30 Hz) and jog inputs
// repeat at 25 Hz while held (the station treats inputs older than 100 ms as stale).
import './style.css';
import { Connection, stationUrl, type ConnStatus } from './conn';
import { View3D, itemPosition } from './view3d';
import type { ShapeBox, VisualsStatus } from './robot_visuals';
import { Plots } from './plots';
import { CalibrationPanel } from './calibration_panel';
import type { Msg, Reply, SceneDoc, SceneItem, StateMsg, Welcome } from './types';

const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;
const fmt = (v: number | undefined | null, d = 1) => (v === undefined || v === null || !Number.isFinite(v) ? '–' : v.toFixed(d));
const vec = (a: number[] | undefined, d = 1) => (a ? a.map((x) => fmt(x, d)).join(', ') : '–');

// ---------------------------------------------------------------- connection and globals
const conn = new Connection(stationUrl());
const view = new View3D($('view'));
const plots = new Plots($('plots'));
let scene: SceneDoc = { version: 1, items: [] };
let fps = 0;
let statesPerS = 0;
let modelFrames = -1;
let autoTakeDone = false;
let userReleased = false;
let selectedJoint = 0;
let selectedItem: string | null = null;

interface TelearmGlobal { readonly lastState: StateMsg | null; readonly welcome: Welcome | null; readonly fps: number; readonly drawsPerS: number; readonly frameMs: number; readonly statesPerS: number; readonly stateCount: number;
  readonly scene: SceneDoc; readonly log: unknown[]; readonly notes: Note[]; readonly connected: boolean; send(msg: Msg): Promise<Reply>; toScreen(p: number[]): number[];
  drawnItemPosition(id: string): number[] | null;
  readonly visuals: VisualsStatus & { capsules: number; balls: number }; visualBox(i: number, arm?: 'measured' | 'commanded'): ShapeBox | null }
const api: TelearmGlobal = {
  get lastState() { return conn.lastState; },
  get welcome() { return conn.welcome; },
  get fps() { return fps; },
  get drawsPerS() { return drawsPerS; },
  get frameMs() { return frameMs; },
  get statesPerS() { return statesPerS; },
  get stateCount() { return conn.stateCount; },
  get scene() { return scene; },
  get log() { return conn.log; },
  /** Every note the messages panel showed (it keeps only the latest 8): for tests failing on any error. */
  get notes() { return notes; },
  /** Where the 3D view draws a scene item (mm): a grasped object follows the tool. */
  drawnItemPosition: (id: string) => view.drawnItemPosition(id),
  get connected() { return conn.connected; },
  send: (msg: Msg) => conn.send(msg),
  /** Screen position (CSS px, page coordinates) of a model-frame point (mm): for tests driving the gizmo. */
  toScreen: (p: number[]) => view.toScreen(p),
  /** URDF mesh loading: {shapes, meshes, loaded, pending, failed: [{url, path, link, reason}], fetches, capsules, balls}. */
  get visuals() { return view.visualsStatus; },
  /** welcome.model.visuals[i]'s drawn box in the model frame (mm): for tests checking placement. */
  visualBox: (i: number, arm: 'measured' | 'commanded' = 'measured') => view.visualBox(i, arm),
};
(window as unknown as { telearm: TelearmGlobal }).telearm = api;

// ---------------------------------------------------------------- messages (replies, errors)
interface Note { t: number; kind: 'info' | 'error'; text: string }
const notes: Note[] = [];
function note(text: string, kind: 'info' | 'error' = 'info'): void {
  notes.push({ t: performance.now(), kind, text });
  if (notes.length > 500) notes.splice(0, notes.length - 500);
  const box = $('messages');
  const el = document.createElement('div');
  el.className = `msg ${kind}`;
  el.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  box.prepend(el);
  while (box.childElementCount > 8) box.lastElementChild!.remove();
}
view.onMeshFailure = (f) => note(`mesh ${f.path || '(no filename)'} of link ${f.link}${f.url ? ` (${f.url})` : ''}: ${f.reason}; drawn as a capsule`, 'error');
conn.onReply = (msg, r) => {
  if (!r.ok && msg.type !== 'heartbeat') note(`${msg.type}: ${r.code ?? 'error'}${r.error ? ' — ' + r.error : ''}`, 'error');
};

/** Sends and reports failures; resolves with the reply. */
const send = (msg: Msg) => conn.send(msg);

class Throttle {
  private last = 0;
  private pending: Msg | null = null;
  private timer = 0;
  constructor(private readonly ms: number, private readonly out: (m: Msg) => void) {}
  push(m: Msg): void {
    const now = performance.now();
    if (now - this.last >= this.ms) { this.last = now; this.pending = null; this.out(m); return; }
    this.pending = m;
    if (!this.timer) this.timer = window.setTimeout(() => this.flush(), this.ms - (now - this.last));
  }
  flush(): void {
    window.clearTimeout(this.timer); this.timer = 0;
    if (this.pending) { const m = this.pending; this.pending = null; this.last = performance.now(); this.out(m); }
  }
}
const motionThrottle = new Throttle(33, (m) => void send(m));
const sceneThrottle = new Throttle(50, (m) => void send(m));

// Mode switching for inputs: joint inputs need `direct`; tool inputs from `direct` go to `inverse`.
let modeRequest: { mode: string; at: number } | null = null;
function currentMode(): string { return conn.lastState?.mode ?? ''; }
function ensureMode(kind: 'joint' | 'tool'): void {
  const m = currentMode();
  const want = kind === 'joint' ? (m !== 'direct' ? 'direct' : null) : (m === 'direct' || m === '' ? 'inverse' : null);
  if (!want) return;
  if (modeRequest && modeRequest.mode === want && performance.now() - modeRequest.at < 500) return;
  modeRequest = { mode: want, at: performance.now() };
  note(`mode → ${want} (for ${kind} input)`);
  void send({ type: 'mode', mode: want });
}

// ---------------------------------------------------------------- status bar
function setConnStatus(s: ConnStatus): void {
  const el = $('conn');
  const text = { connecting: 'connecting…', open: 'connected', disconnected: 'DISCONNECTED', 'no-token': 'no token' }[s];
  el.textContent = text;
  el.className = `pill conn-${s}`;
  const banner = $('banner');
  if (s === 'open') { banner.hidden = true; autoTakeDone = false; }
  else {
    banner.hidden = false;
    banner.textContent = s === 'no-token'
      ? 'No token in this address: open the exact URL that `telearm run` printed (…/?token=…).'
      : s === 'disconnected' ? 'Disconnected from the station — reconnecting…' : 'Connecting to the station…';
    banner.className = `banner-${s}`;
  }
}
conn.onStatus = setConnStatus;
setConnStatus(conn.status);

function leaseText(): string {
  const h = conn.lastState?.lease?.holder ?? conn.leaseHolder;
  const you = conn.welcome && h === conn.welcome.client;
  return h === null || h === undefined ? 'nobody' : you ? 'you' : `someone else (client ${h})`;
}
function updateLease(): void {
  const el = $('lease-status');
  const t = leaseText();
  el.textContent = t;
  el.className = t === 'you' ? 'lease-you' : t === 'nobody' ? 'lease-nobody' : 'lease-other';
  document.body.classList.toggle('viewonly', t !== 'you');
  $('lease-status').title = t === 'you' ? 'You have control' : t === 'nobody' ? 'Nobody has control: press Take' : 'Another client has control: you can watch and press E-STOP';
  $('lease-take').toggleAttribute('disabled', t === 'you');
  $('lease-release').toggleAttribute('disabled', t !== 'you');
}
conn.onLease = () => updateLease();
$('lease-take').onclick = async () => {
  userReleased = false;
  const r = await send({ type: 'lease', action: 'take' });
  if (!r.ok) note('someone else holds the control lease', 'error');
};
$('lease-release').onclick = () => { userReleased = true; void send({ type: 'lease', action: 'release' }); };

$('record-toggle').onclick = () => {
  const active = !!conn.lastState?.recording?.active;
  void send({ type: 'record', action: active ? 'stop' : 'start', note: 'ui' });
};

// E-STOP (button, Space, Esc) and the deliberate reset.
function estop(): void { void send({ type: 'estop' }); }
$('estop').onclick = estop;
$('reset').onclick = () => { $('reset-confirm').hidden = false; $('reset-cancel').hidden = false; $('reset').hidden = true; };
$('reset-cancel').onclick = () => { $('reset-confirm').hidden = true; $('reset-cancel').hidden = true; };
$('reset-confirm').onclick = async () => {
  $('reset-confirm').hidden = true; $('reset-cancel').hidden = true;
  const r = await send({ type: 'reset' });
  if (r.ok) note('reset: station is IDLE (arm again to move)');
};

// ---------------------------------------------------------------- mode and arming
document.querySelectorAll<HTMLButtonElement>('#mode-buttons button').forEach((b) => {
  b.onclick = () => void send({ type: 'mode', mode: b.dataset.mode! });
});
$('arm').onclick = () => void send({ type: 'arm' });
$('disarm').onclick = () => void send({ type: 'disarm' });
$('stop').onclick = () => void send({ type: 'stop' });

// ---------------------------------------------------------------- joints
let sliders: HTMLInputElement[] = [];
let sliderActive = -1;
function buildJoints(w: Welcome): void {
  const box = $('joints');
  box.innerHTML = '';
  sliders = [];
  w.model.joints.forEach((j, i) => {
    const row = document.createElement('div');
    row.className = 'joint';
    row.dataset.testid = `joint-row-${i}`;
    row.title = `${j.name}: ${j.min_deg}° … ${j.max_deg}° (key ${i + 1} selects it in direct mode, arrows jog it)`;
    const label = document.createElement('span');
    label.className = 'jname';
    label.textContent = `${i + 1} ${j.name}`;
    const s = document.createElement('input');
    s.type = 'range'; s.min = String(j.min_deg); s.max = String(j.max_deg); s.step = '0.5';
    s.value = String(j.home_deg);
    s.dataset.testid = `joint-slider-${i}`;
    s.id = `joint-slider-${i}`;
    const val = document.createElement('span');
    val.className = 'jval';
    val.dataset.testid = `joint-value-${i}`;
    s.addEventListener('pointerdown', () => { sliderActive = i; });
    s.addEventListener('focus', () => { sliderActive = i; });
    s.addEventListener('blur', () => { if (sliderActive === i) sliderActive = -1; });
    s.addEventListener('pointerup', () => { motionThrottle.flush(); });
    s.addEventListener('input', () => {
      sliderActive = i;
      selectedJoint = i;
      ensureMode('joint');
      const deg = sliders.map((x, k) => (k === i ? Number(s.value) : conn.lastState?.q_commanded_deg?.[k] ?? Number(x.value)));
      motionThrottle.push({ type: 'joint_target', deg });
    });
    s.addEventListener('change', () => { motionThrottle.flush(); });
    row.append(label, s, val);
    row.onclick = () => { selectedJoint = i; };
    box.appendChild(row);
    sliders.push(s);
  });
  $('gripper-row').hidden = !w.model.gripper;
}
$<HTMLInputElement>('gripper').addEventListener('input', (e) => {
  motionThrottle.push({ type: 'gripper', open: Number((e.target as HTMLInputElement).value) });
});

// ---------------------------------------------------------------- tool pose
const poseIds = ['pose-x', 'pose-y', 'pose-z', 'pose-yaw', 'pose-pitch', 'pose-roll'];
function fillPose(): void {
  const t = conn.lastState?.tool;
  if (!t) return;
  const v = [...t.position_mm, ...t.zyx_deg];
  poseIds.forEach((id, i) => { $<HTMLInputElement>(id).value = v[i].toFixed(1); });
}
$('pose-fill').onclick = fillPose;
$('pose-apply').onclick = () => {
  const v = poseIds.map((id) => Number($<HTMLInputElement>(id).value));
  if (v.some((x) => !Number.isFinite(x)) || poseIds.some((id) => $<HTMLInputElement>(id).value.trim() === '')) {
    note('pose: fill all six fields (or press "From current")', 'error');
    return;
  }
  ensureMode('tool');
  void send({ type: 'tool_pose', position_mm: v.slice(0, 3), zyx_deg: v.slice(3) });
};
for (const id of poseIds) $(id).addEventListener('keydown', (e) => { if ((e as KeyboardEvent).key === 'Enter') $('pose-apply').click(); });

view.onToolDrag = (p, zyx) => {
  ensureMode('tool');
  motionThrottle.push({ type: 'tool_pose', position_mm: p.map((x) => Math.round(x * 10) / 10), zyx_deg: zyx.map((x) => Math.round(x * 100) / 100) });
};
view.onToolDragEnd = () => motionThrottle.flush();
$('gizmo-tool').onclick = () => { selectedItem = null; view.attachTool(conn.lastState); renderSceneList(); };
$('gizmo-translate').onclick = () => view.setGizmoMode('translate');
$('gizmo-rotate').onclick = () => { if (view.attachedTo !== 'tool') view.attachTool(conn.lastState); view.setGizmoMode('rotate'); };
$('gizmo-off').onclick = () => { selectedItem = null; view.detach(); renderSceneList(); };

// ---------------------------------------------------------------- overlays
const ov = (id: string, f: (on: boolean) => void) => {
  const el = $<HTMLInputElement>(id);
  el.addEventListener('change', () => { f(el.checked); view.dirty = true; });
  f(el.checked);
};
ov('ov-frames', (on) => { view.overlays.frames = on; });
ov('ov-vectors', (on) => { view.overlays.toolVectors = on; });
ov('ov-sectors', (on) => { view.overlays.sectors = on; if (!on) $('labels').innerHTML = ''; });
ov('ov-ghost', (on) => { view.overlays.ghost = on; });
ov('ov-readout', (on) => { $('readout').hidden = !on; });

// ---------------------------------------------------------------- scene (keep-out, fixtures, objects)
function toolPos(): number[] { return conn.lastState?.tool?.position_mm?.slice() ?? [200, 0, 150]; }
// The item gets its id here (in the item), so the page can select it before the scene push.
let itemSeq = 0;
const itemPrefix = { keep_out_sphere: 'sphere', keep_out_box: 'box', keep_in_box: 'keepin', plane: 'plane', line: 'line', object: 'obj' };
async function addItem(item: SceneItem): Promise<void> {
  const id = `${itemPrefix[item.kind]}-${Date.now().toString(36).slice(-4)}${(++itemSeq).toString(36)}`;
  pendingSelect = id;
  const r = await send({ type: 'scene_add', item: { ...item, id } });
  if (r.ok) selectedItem = id; else if (pendingSelect === id) pendingSelect = null;
}
let pendingSelect: string | null = null;
$('add-sphere').onclick = () => { const p = toolPos(); void addItem({ kind: 'keep_out_sphere', center_mm: [p[0], p[1] + 120, p[2]], radius_mm: 40 }); };
$('add-box').onclick = () => { const p = toolPos(); void addItem({ kind: 'keep_out_box', min_mm: [p[0] - 30, p[1] - 150, p[2] - 30], max_mm: [p[0] + 30, p[1] - 90, p[2] + 30] }); };
$('add-plane').onclick = () => { const p = toolPos(); void addItem({ kind: 'plane', point_mm: p, normal: [0, 0, 1] }); };
const addObj = (shape: 'box' | 'sphere' | 'cylinder') => () => {
  const p = toolPos();
  const base = { kind: 'object' as const, shape, position_mm: p, zyx_deg: [0, 0, 0] };
  void addItem(shape === 'box' ? { ...base, size_mm: [40, 40, 40] } : shape === 'sphere' ? { ...base, radius_mm: 20 } : { ...base, radius_mm: 15, height_mm: 60 });
};
$('add-obj-box').onclick = addObj('box');
$('add-obj-sphere').onclick = addObj('sphere');
$('add-obj-cylinder').onclick = addObj('cylinder');
let grasped: string | null = null;
function setGrasped(id: string | null): void { grasped = id; $('grasped').textContent = id ?? 'none'; view.setGrasped(id); }
$('grasp').onclick = async () => { const r = await send({ type: 'grasp' }); if (r.ok) setGrasped(typeof r.grasped === 'string' ? r.grasped : null); };
$('release').onclick = async () => { const r = await send({ type: 'release' }); if (r.ok) setGrasped(null); };

view.onItemDrag = (id, item) => {
  const { id: _omit, ...body } = item as SceneItem & { id?: string };
  void _omit;
  sceneThrottle.push({ type: 'scene_update', item_id: id, item: body });
  updateItemFields(id, item);
};
view.onPick = (id) => { if (id) selectItem(id); };

function selectItem(id: string): void {
  selectedItem = id;
  view.attachItem(id);
  renderSceneList();
}

function itemLabel(it: SceneItem): string {
  switch (it.kind) {
    case 'keep_out_sphere': return `keep-out sphere r ${fmt(it.radius_mm, 0)}`;
    case 'keep_out_box': return 'keep-out box';
    case 'keep_in_box': return 'keep-in box';
    case 'plane': return `plane n (${vec(it.normal, 2)})`;
    case 'line': return 'line';
    case 'object': return `object ${it.shape}`;
  }
}

function numberInput(testid: string, value: number, title: string, onChange: (v: number) => void): HTMLInputElement {
  const el = document.createElement('input');
  el.type = 'number'; el.step = '1'; el.value = value.toFixed(1); el.title = title;
  el.dataset.testid = testid;
  el.addEventListener('change', () => { const v = Number(el.value); if (Number.isFinite(v)) onChange(v); });
  return el;
}

/** The item as the station last pushed it (edits build on that, not on a stale copy). */
const localEdits = new Map<string, SceneItem>(); // sent, not yet confirmed by a scene push
function latestItem(id: string, fallback: SceneItem): SceneItem {
  return localEdits.get(id) ?? scene.items.find((i) => i.id === id) ?? fallback;
}

function updateItem(id: string, item: SceneItem): void {
  const { id: _omit, ...body } = item as SceneItem & { id?: string };
  void _omit;
  localEdits.set(id, { ...item, id } as SceneItem);
  void send({ type: 'scene_update', item_id: id, item: body });
}

function updateItemFields(id: string, item: SceneItem): void {
  const p = itemPosition(item);
  if (!p) return;
  ['x', 'y', 'z'].forEach((a, i) => {
    const el = document.querySelector<HTMLInputElement>(`[data-testid="scene-${a}-${id}"]`);
    if (el && document.activeElement !== el) el.value = p[i].toFixed(1);
  });
  const r = document.querySelector<HTMLInputElement>(`[data-testid="scene-radius-${id}"]`);
  if (r && item.kind === 'keep_out_sphere' && document.activeElement !== r) r.value = item.radius_mm.toFixed(1);
}

function renderSceneList(): void {
  const box = $('scene-list');
  box.innerHTML = '';
  for (const it of scene.items) {
    const id = it.id ?? '?';
    const row = document.createElement('div');
    row.className = 'scene-item' + (id === selectedItem ? ' selected' : '');
    row.dataset.testid = `scene-item-${id}`;
    const head = document.createElement('div');
    head.className = 'row';
    const name = document.createElement('span');
    name.textContent = `${id}: ${itemLabel(it)}`;
    name.className = 'grow';
    const sel = document.createElement('button');
    sel.textContent = id === selectedItem ? 'dragging' : 'drag';
    sel.title = 'Attach the 3D gizmo to this item';
    sel.dataset.testid = `scene-select-${id}`;
    sel.onclick = () => selectItem(id);
    const del = document.createElement('button');
    del.textContent = '✕';
    del.title = 'Delete this item';
    del.dataset.testid = `scene-delete-${id}`;
    del.onclick = () => void send({ type: 'scene_remove', item_id: id });
    head.append(name, sel, del);
    row.appendChild(head);
    const p = itemPosition(it);
    if (p && it.kind !== 'keep_out_box' && it.kind !== 'keep_in_box') {
      const fields = document.createElement('div');
      fields.className = 'row';
      ['x', 'y', 'z'].forEach((a, i) => {
        fields.append(numberInput(`scene-${a}-${id}`, p[i], `${a} (mm)`, (v) => {
          const cur = latestItem(id, it);
          const q = itemPosition(cur)!; q[i] = v;
          if (cur.kind === 'keep_out_sphere') updateItem(id, { ...cur, center_mm: q });
          else if (cur.kind === 'plane' || cur.kind === 'line') updateItem(id, { ...cur, point_mm: q });
          else if (cur.kind === 'object') updateItem(id, { ...cur, position_mm: q });
        }));
      });
      if (it.kind === 'keep_out_sphere') {
        const r = numberInput(`scene-radius-${id}`, it.radius_mm, 'radius (mm)', (v) => { const cur = latestItem(id, it); if (v > 0 && cur.kind === 'keep_out_sphere') updateItem(id, { ...cur, radius_mm: v }); });
        r.classList.add('radius');
        fields.append(r);
      }
      row.appendChild(fields);
    }
    box.appendChild(row);
  }
  if (!scene.items.length) box.innerHTML = '<div class="small">no items — “+ sphere” puts one beside the tool; drag it with the gizmo</div>';
}

conn.onScene = (doc) => {
  scene = { version: doc.version ?? 1, items: doc.items ?? [] };
  localEdits.clear();
  view.setScene(scene);
  if (pendingSelect && scene.items.some((i) => i.id === pendingSelect)) { const id = pendingSelect; pendingSelect = null; selectItem(id); return; }
  if (selectedItem && !scene.items.some((i) => i.id === selectedItem)) selectedItem = null;
  // Don't rebuild the list under the user's cursor while they type in it.
  const active = document.activeElement;
  if (active && $('scene-list').contains(active) && active.tagName === 'INPUT') {
    for (const it of scene.items) if (it.id) updateItemFields(it.id, it);
    return;
  }
  renderSceneList();
};

// ---------------------------------------------------------------- waypoints
// The list as the station's reply has it (docs/api.md: waypoint_add answers with every waypoint).
type WaypointJson = { deg?: number[]; position_mm?: number[]; zyx_deg?: number[] };
function renderWaypoints(list: WaypointJson[]): void {
  const ol = $('wp-list');
  ol.innerHTML = '';
  list.forEach((w, i) => {
    const li = document.createElement('li');
    li.textContent = w.deg ? `q (${vec(w.deg, 0)})°` : `p (${vec(w.position_mm, 0)}) mm, zyx (${vec(w.zyx_deg, 0)})°`;
    li.dataset.testid = `wp-${i}`;
    ol.appendChild(li);
  });
}
$('wp-add').onclick = async () => {
  const r = await send({ type: 'waypoint_add', space: $<HTMLSelectElement>('wp-space').value });
  if (r.ok) renderWaypoints((r.waypoints as WaypointJson[] | undefined) ?? []);
};
$('wp-clear').onclick = async () => { const r = await send({ type: 'waypoints_clear' }); if (r.ok) renderWaypoints([]); };
$('wp-play').onclick = () => void send({ type: 'play', speed: Number($<HTMLInputElement>('wp-speed').value), space: $<HTMLSelectElement>('wp-space').value });
$('wp-pause').onclick = () => void send({ type: 'pause' });
$('wp-resume').onclick = () => void send({ type: 'resume' });
$('wp-stop').onclick = () => void send({ type: 'stop' });
$('wp-speed').addEventListener('input', () => { $('wp-speed-val').textContent = Number($<HTMLInputElement>('wp-speed').value).toFixed(2); });

// Scene files: the document the station holds, as `telearm run --scene FILE` loads it.
$('scene-save').onclick = () => {
  const blob = new Blob([JSON.stringify(scene, null, 1) + '\n'], { type: 'application/json' });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = `telearm-scene-${new Date().toISOString().slice(0, 19).replace(/[:T]/g, '-')}.json`;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
};
$<HTMLInputElement>('scene-load').onchange = async (ev) => {
  const input = ev.target as HTMLInputElement;
  const file = input.files?.[0];
  input.value = '';
  if (!file) return;
  let doc: unknown;
  try { doc = JSON.parse(await file.text()); } catch (e) { note(`${file.name}: not JSON (${(e as Error).message}); the scene is unchanged`, 'error'); return; }
  // The station validates every item and names the bad one; a refused file changes nothing.
  const r = await send({ type: 'scene_set', scene: doc });
  if (r.ok) note(`scene loaded from ${file.name}`);
};

// ---------------------------------------------------------------- calibration and recordings
const calibration = new CalibrationPanel({ send, note, welcome: () => conn.welcome });
$('sessions').onclick = async () => {
  const r = await send({ type: 'sessions' });
  const ul = $('session-list');
  ul.innerHTML = '';
  const list = (r.sessions as { id: number | string; started_utc?: string; samples?: number; duration_s?: number; note?: string }[] | undefined) ?? [];
  for (const s of list) {
    const li = document.createElement('li');
    li.textContent = `#${s.id} ${s.started_utc ?? ''} ${fmt(s.duration_s, 1)} s ${s.samples ?? ''} samples ${s.note ?? ''} `;
    const b = document.createElement('button');
    b.textContent = 'replay';
    b.dataset.testid = `session-replay-${s.id}`;
    b.onclick = () => void send({ type: 'replay', session: s.id, speed: 1 });
    li.appendChild(b);
    ul.appendChild(li);
  }
  if (!list.length) ul.innerHTML = `<li class="small">${r.ok ? 'no sessions yet' : 'error: ' + (r.error ?? r.code)}</li>`;
};

// ---------------------------------------------------------------- keyboard and gamepad jog
const TOOL_KEYS: Record<string, [number, number]> = { // key → [axis 0..5 (x,y,z,yaw-rate about z, …), sign]
  w: [0, 1], s: [0, -1], a: [1, 1], d: [1, -1], r: [2, 1], f: [2, -1], q: [5, 1], e: [5, -1], i: [4, 1], k: [4, -1], j: [3, 1], l: [3, -1],
};
const held = new Set<string>();
let jogWasActive = false;
function isTyping(t: EventTarget | null): boolean {
  const el = t as HTMLElement | null;
  if (!el || !el.tagName) return false;
  if (el.tagName === 'TEXTAREA' || el.tagName === 'SELECT') return true;
  if (el.tagName === 'INPUT') { const ty = (el as HTMLInputElement).type; return ty !== 'checkbox' && ty !== 'button' && ty !== 'range'; }
  return el.isContentEditable;
}
window.addEventListener('keydown', (e) => {
  if (e.key === 'Escape') { e.preventDefault(); estop(); return; }
  if (isTyping(e.target)) return;
  if (e.key === ' ' || e.code === 'Space') { e.preventDefault(); estop(); return; }
  const k = e.key.toLowerCase();
  if (/^[1-9]$/.test(k) && Number(k) <= sliders.length) { selectedJoint = Number(k) - 1; return; }
  if (k in TOOL_KEYS || ['arrowup', 'arrowdown', 'arrowleft', 'arrowright'].includes(k)) {
    if ((e.target as HTMLElement)?.tagName === 'INPUT') (e.target as HTMLElement).blur();
    e.preventDefault();
    held.add(k);
  }
});
window.addEventListener('keyup', (e) => { held.delete(e.key.toLowerCase()); });
window.addEventListener('blur', () => held.clear());

function gamepadAxes(): number[] | null {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) {
    if (!p || !p.connected) continue;
    const dz = (v: number) => (Math.abs(v) < 0.15 ? 0 : v);
    const a = p.axes.map(dz);
    $('gamepad').textContent = `gamepad: ${p.id.slice(0, 40)}`;
    // left stick x/y → tool y/x, right stick y → z, right stick x → yaw; in direct mode the left stick jogs the selected joint.
    return [-(a[1] ?? 0), -(a[0] ?? 0), -(a[3] ?? 0), 0, 0, -(a[2] ?? 0)];
  }
  return null;
}

/** Why jog input would be refused now (the station answers each of 25 inputs a second), or null. */
function jogBlocked(st: StateMsg): string | null {
  if (!st.lease?.you) return 'jog: you do not hold the control lease (press Take)';
  if (!['ARMED', 'MOVING', 'HOLD'].includes(st.state)) return `jog: the station is ${st.state}; arm it first`;
  if (st.mode === 'trajectory') return 'jog: the trajectory mode drives the arm; press Stop or pick another mode to jog';
  return null;
}
let jogBlockedNoted = false;

function jogTick(): void {
  const st = conn.lastState;
  if (!st) return;
  const lin = Number($<HTMLInputElement>('jog-lin').value), ang = Number($<HTMLInputElement>('jog-ang').value);
  const direct = currentMode() === 'direct';
  const pad = gamepadAxes();
  // Held back, not sent to be refused: one note per press instead of an error 25 times a second.
  const blocked = jogBlocked(st);
  if (blocked) {
    const wants = held.size > 0 || (pad !== null && pad.some((v) => v !== 0));
    if (wants && !jogBlockedNoted) note(blocked);
    jogBlockedNoted = wants;
    jogWasActive = false;
    return;
  }
  jogBlockedNoted = false;
  const arrows = ['arrowup', 'arrowright'].filter((k) => held.has(k)).length - ['arrowdown', 'arrowleft'].filter((k) => held.has(k)).length;
  if (direct) {
    const padJ = pad ? pad[0] : 0;
    const v = arrows !== 0 ? arrows : padJ;
    if (v !== 0) {
      const deg_s = sliders.map((_, i) => (i === selectedJoint ? v * ang : 0));
      void send({ type: 'joint_jog', deg_s });
      jogWasActive = true;
      return;
    }
  }
  const t = [0, 0, 0, 0, 0, 0];
  for (const k of held) { const m = TOOL_KEYS[k]; if (m) t[m[0]] += m[1]; }
  if (pad && !direct) pad.forEach((v, i) => { t[i] += v; });
  const active = t.some((x) => x !== 0);
  if (active) {
    ensureMode('tool');
    void send({ type: 'tool_twist', linear_mm_s: t.slice(0, 3).map((x) => x * lin), angular_deg_s: t.slice(3).map((x) => x * ang), frame: 'base' });
    jogWasActive = true;
  } else if (jogWasActive) {
    jogWasActive = false;
    void send(direct ? { type: 'joint_jog', deg_s: sliders.map(() => 0) } : { type: 'tool_twist', linear_mm_s: [0, 0, 0], angular_deg_s: [0, 0, 0], frame: 'base' });
  }
}
window.setInterval(jogTick, 40); // 25 Hz: inputs go stale after 100 ms
$('jog-lin').addEventListener('input', () => { $('jog-lin-val').textContent = $<HTMLInputElement>('jog-lin').value; });
$('jog-ang').addEventListener('input', () => { $('jog-ang-val').textContent = $<HTMLInputElement>('jog-ang').value; });

$('keys').innerHTML = `<b>Keys</b>
<div><kbd>Space</kbd>/<kbd>Esc</kbd> E-STOP</div>
<div><kbd>W</kbd>/<kbd>S</kbd> x± · <kbd>A</kbd>/<kbd>D</kbd> y± · <kbd>R</kbd>/<kbd>F</kbd> z±</div>
<div><kbd>Q</kbd>/<kbd>E</kbd> yaw± · <kbd>I</kbd>/<kbd>K</kbd> pitch± · <kbd>J</kbd>/<kbd>L</kbd> roll±</div>
<div>direct: <kbd>1</kbd>–<kbd>6</kbd> joint · <kbd>↑</kbd>/<kbd>↓</kbd> jog it</div>
<div>mouse: drag orbit · right-drag pan · wheel zoom</div>`;

// ---------------------------------------------------------------- welcome and state → DOM
conn.onWelcome = (w) => {
  $('firmware').textContent = w.firmware ?? '–';
  $('firmware').title = w.robot ?? '';
  document.title = `telearm — ${w.model?.name ?? ''}`;
  buildJoints(w);
  plots.setJoints(w.model.joints.map((j) => j.name));
  modelFrames = -1;
  setGrasped(typeof (w as unknown as { grasped?: unknown }).grasped === 'string' ? (w as unknown as { grasped: string }).grasped : null);
  updateLease();
  void calibration.onWelcome(w);
};
conn.onState = (st) => { plots.add(st); calibration.onState(st); };

function stateClass(s: string): string { return `pill st-${s.replace(/[^A-Z_]/gi, '')}`; }

const labelPool: HTMLDivElement[] = [];
function placeLabels(): void {
  const box = $('labels');
  const labels = view.overlays.sectors ? view.jointLabels : [];
  while (labelPool.length < labels.length) { const d = document.createElement('div'); d.className = 'jlabel'; box.appendChild(d); labelPool.push(d); }
  const w = view.renderer.domElement.clientWidth, h = view.renderer.domElement.clientHeight;
  const placed: [number, number][] = [];
  labelPool.forEach((d, i) => {
    const l = labels[i];
    if (!l) { d.style.display = 'none'; return; }
    const p = view.root.localToWorld(l.pos.clone()).project(view.camera);
    d.style.display = p.z < 1 ? '' : 'none';
    const x = ((p.x + 1) / 2) * w + 8;
    let y = ((1 - p.y) / 2) * h - 8;
    // Frames that share an origin (the spherical wrist) get their labels stacked, not overlaid.
    while (placed.some(([px, py]) => Math.abs(px - x) < 90 && Math.abs(py - y) < 15)) y += 15;
    placed.push([x, y]);
    d.style.transform = `translate(${x}px, ${y}px)`;
    if (d.textContent !== l.text) d.textContent = l.text;
  });
}

let lastDomUpdate = 0;
let lastDomKey = '';
const htmlCache = new Map<string, string>();
/** Sets innerHTML only when it changed (no layout work for identical read-outs). */
function setHtml(id: string, html: string): void {
  if (htmlCache.get(id) === html) return;
  htmlCache.set(id, html);
  $(id).innerHTML = html;
}
function updateDom(st: StateMsg): void {
  const ss = $('station-state');
  if (ss.textContent !== st.state) { ss.textContent = st.state; ss.className = stateClass(st.state); }
  $('device-status').textContent = st.device?.status ?? '–';
  $('mode').textContent = st.mode;
  $('step').textContent = st.step ?? '–';
  document.querySelectorAll<HTMLButtonElement>('#mode-buttons button').forEach((b) => b.classList.toggle('active', b.dataset.mode === st.mode));
  const inEstop = st.state === 'ESTOP' || st.state === 'LINK_LOST';
  const confirming = !$('reset-confirm').hidden;
  $('reset').hidden = !inEstop || confirming;
  if (!inEstop) { $('reset-confirm').hidden = true; $('reset-cancel').hidden = true; }
  document.body.classList.toggle('estopped', st.state === 'ESTOP');
  updateLease();
  const rec = !!st.recording?.active;
  $('record-toggle').textContent = rec ? `■ Stop rec (${st.recording?.session ?? ''})` : '● Record';
  $('record-toggle').classList.toggle('recording', rec);
  sliders.forEach((s, i) => {
    const qc = st.q_commanded_deg?.[i], qm = st.q_measured_deg?.[i];
    if (i !== sliderActive && qc !== undefined) s.value = String(qc);
    const row = s.parentElement!;
    row.classList.toggle('selected', i === selectedJoint && st.mode === 'direct');
    (row.lastElementChild as HTMLElement).textContent = `${fmt(qc)} / ${fmt(qm)}`;
  });
  if (st.gripper_open !== undefined) $('gripper-val').textContent = st.gripper_open.toFixed(2);
  const t = st.tool;
  const reach = st.reachability ?? '–';
  setHtml('readout', t ? `
    <div><b>tool from frame 0</b> p (${vec(t.position_mm)}) mm</div>
    <div>Z-Y'-X'' (${vec(t.zyx_deg)})°</div>
    <div>approach yaw, pitch (${vec(t.approach_deg)})°</div>
    <div>measured p (${vec(st.tool_measured?.position_mm)}) mm</div>
    <div><b>tool from frame 3</b> p (${vec(t.frame3?.position_mm)}) mm</div>
    <div>Z-Y'-X'' (${vec(t.frame3?.zyx_deg)})°</div>
    <div>reach <b class="reach-${reach}" data-testid="reachability">${reach}</b> residual ${fmt(st.residual_mm, 2)} mm, ${fmt(st.residual_deg, 2)}°</div>
    <div>manipulability ${fmt(st.manipulability, 3)} · speed ×${fmt(st.speed_scale, 2)}</div>` : 'no tool pose yet');
  const tr = st.trajectory;
  $('wp-state').textContent = tr ? `player ${tr.state} · ${tr.index}/${tr.count} · ×${fmt(tr.speed, 2)}` : '–';
  if (st.grasped !== undefined && st.grasped !== grasped) setGrasped(st.grasped);
  const l = st.link ?? {}, c = st.control ?? {};
  const rows: [string, string][] = [
    ['link RTT p50 / p99', `${fmt(l.rtt_p50_ms, 1)} / ${fmt(l.rtt_p99_ms, 1)} ms`],
    ['frames sent / received', `${l.frames_sent ?? '–'} / ${l.frames_received ?? '–'}`],
    ['retransmits · timeouts', `${l.retransmits ?? '–'} · ${l.timeouts ?? '–'}`],
    ['CRC errors host / device', `${l.crc_errors ?? '–'} / ${l.device_crc_errors ?? '–'}`],
    ['telemetry age', `${fmt((st.device?.telemetry_age_s ?? NaN) * 1000, 0)} ms`],
    ['control', `${c.rate_hz ?? '–'} Hz · overruns ${c.overruns ?? '–'} · p99 ${c.cycle_p99_us ?? '–'} µs`],
    ['pulses µs', vec(st.device?.pulses_us, 0)],
    ['states/s · seq', `${statesPerS} · ${st.seq}`],
  ];
  setHtml('counters', rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join(''));
}

// ---------------------------------------------------------------- render loop (latest state only)
let rendered = -1;
let poseFilled = false;
let frames = 0, fpsT0 = performance.now(), states0 = 0, draws = 0, drawsPerS = 0;
let jsMs = 0, jsN = 0, frameMs = 0;
function frame(now: number): void {
  requestAnimationFrame(frame);
  const tJs = performance.now();
  frames++;
  if (now - fpsT0 >= 1000) {
    fps = Math.round((frames * 1000) / (now - fpsT0));
    statesPerS = Math.round(((conn.stateCount - states0) * 1000) / (now - fpsT0));
    drawsPerS = Math.round((draws * 1000) / (now - fpsT0));
    frames = 0; fpsT0 = now; states0 = conn.stateCount; draws = 0;
    $('fps').textContent = `${fps} fps · ${statesPerS} st/s`;
    view.adaptResolution(fps, drawsPerS);
    $('fps').title = `${fps} frames/s, ${drawsPerS} 3D draws/s, ${statesPerS} states/s; 3D pixel ratio ${view.renderer.getPixelRatio().toFixed(2)}`;
  }
  const st = conn.lastState;
  if (st && conn.welcome && conn.stateCount !== rendered) {
    rendered = conn.stateCount;
    const n = st.frames_measured?.length ?? st.frames_commanded?.length ?? 0;
    if (n !== modelFrames) {
      modelFrames = n;
      view.setModel(conn.welcome.model, n);
      if (!view.attachedTo) view.attachTool(st);
    }
    view.update(st, conn.welcome.model.joints.map((j) => j.name));
    if (!autoTakeDone && conn.connected) {
      autoTakeDone = true;
      if ((st.lease?.holder ?? null) === null && !userReleased) {
        void send({ type: 'lease', action: 'take' }).then((r) => { if (r.ok) note('took the control lease (nobody held it)'); });
      }
    }
    if (!poseFilled && st.tool && poseIds.every((id) => $<HTMLInputElement>(id).value === '')) { poseFilled = true; fillPose(); }
    // Read-outs at 10 Hz, but a change of station or device state (ESTOP!) shows at once.
    const key = `${st.state}|${st.device?.status}|${st.mode}`;
    if (now - lastDomUpdate > 100 || key !== lastDomKey) { lastDomUpdate = now; lastDomKey = key; updateDom(st); }
  }
  if (view.overlays.sectors) placeLabels();
  plots.draw(now, 200);
  if (view.dirty) {
    view.dirty = false;
    draws++;
    view.renderer.render(view.scene, view.camera);
  }
  jsMs += performance.now() - tJs; jsN++;
  if (jsN >= 60) { frameMs = jsMs / jsN; jsMs = 0; jsN = 0; }
}
requestAnimationFrame(frame);
window.addEventListener('resize', () => plots.resize());
conn.start();
