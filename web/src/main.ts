// telearm UI: wires the connection, the 3D view, the plots and the panels (one module each).
// Rendering runs on requestAnimationFrame from the latest state only; inputs are throttled
// (~30 Hz) and jog inputs repeat at 25 Hz while held (the station treats inputs older than
// 100 ms as stale).
import './style.css';
import { App } from './app';
import { CalibrationPanel } from './calibration_panel';
import { CameraPanel, type CameraInfoView } from './camera_panel';
import { CspacePanel } from './cspace_panel';
import { Connection, stationUrl } from './conn';
import { ControlBar } from './control_bar';
import { InputPanel } from './input_panel';
import { JogInput } from './jog_input';
import { JointsPanel } from './joints_panel';
import { LinkPanel, type LinkView } from './link_panel';
import { MessagesPanel, type Note } from './messages_panel';
import { ModePanel } from './mode_panel';
import { ObjectsPanel } from './objects_panel';
import { OverlaysPanel } from './overlays_panel';
import { PhoneTilt } from './phone_tilt';
import { PlanView, type PlanViewInfo } from './plan_view';
import { PlanningPanel } from './planning_panel';
import { Plots } from './plots';
import { PosePanel } from './pose_panel';
import { RecordingPanel } from './recording_panel';
import type { MeshGeometryInfo, ShapeBox, VisualsStatus } from './robot_visuals';
import { ScenePanel } from './scene_panel';
import { StatusPanel } from './status_panel';
import { TouchJog } from './touch_jog';
import type { CspaceSlice, IkBranch, LinkReport, Msg, Plan, Reply, SceneDoc, StateMsg, Welcome } from './types';
import { $ } from './ui';
import { View3D } from './view3d';
import { WaypointsPanel } from './waypoints_panel';

// ---------------------------------------------------------------- connection, view, panels
const conn = new Connection(stationUrl());
let lastSampleRefusal = '';
const view = new View3D($('view'));
const planView = new PlanView(view);
const plots = new Plots($('plots'));
const messages = new MessagesPanel();
const note = (text: string, kind: 'info' | 'error' = 'info') => messages.note(text, kind);
view.onMeshFailure = (f) => note(`mesh ${f.path || '(no filename)'} of link ${f.link}${f.url ? ` (${f.url})` : ''}: ${f.reason}; drawn as a capsule`, 'error');
conn.onReply = (msg, r) => {
  // A stale motion input is counted in the link badge (conn.staleInputs), not one note per jog.
  if (!r.ok && r.code === 'stale_input') return;
  // The phone's samples stream at the sensor's rate: a refusal is noted when its reason changes, not 60 times a second.
  if (msg.type === 'input_sample') {
    const why = r.ok ? '' : `${r.code ?? 'error'}${r.error ? ' — ' + r.error : ''}`;
    if (why && why !== lastSampleRefusal) note(`input_sample: ${why}`, 'error');
    lastSampleRefusal = why;
    return;
  }
  if (!r.ok && msg.type !== 'heartbeat') note(`${msg.type}: ${r.code ?? 'error'}${r.error ? ' — ' + r.error : ''}`, 'error');
  // Mode planned: a tool pose or joint target planned a path and runs it; the panel shows it.
  if (r.ok && r.plan && (msg.type === 'tool_pose' || msg.type === 'joint_target' || msg.type === 'play')) planning.setPlan(r.plan as Plan, true);
};
const app = new App(conn, view, note);

const bar = new ControlBar(app);
const status = new StatusPanel();
const modes = new ModePanel(app);
const joints = new JointsPanel(app);
const scene = new ScenePanel(app);
const pose = new PosePanel(app, () => scene.deselect());
const overlays = new OverlaysPanel(view, planView);
const cspace = new CspacePanel(app);
const planning = new PlanningPanel(app, planView, cspace);
const objects = new ObjectsPanel(app, scene);
const waypoints = new WaypointsPanel(app);
const recording = new RecordingPanel(app);
const calibration = new CalibrationPanel({ send: (m) => app.send(m), note, welcome: () => conn.welcome });
const touch = new TouchJog(() => bar.estop());
const jog = new JogInput(app, joints, () => bar.estop(), touch);
const input = new InputPanel(app);
const tilt = new PhoneTilt(app, () => touch.deadman, $<HTMLButtonElement>('phone-tilt'));
touch.onDeadman = () => tilt.onDeadman();
input.onSource = (s) => tilt.onSourceChanged(s);
const link = new LinkPanel(conn);
let camera: CameraPanel | null = null;
conn.onLink = (l) => {
  if (overlays.onRtt(l.rtt_ms)) note(`round trip ${l.rtt_ms?.toFixed(0)} ms: the commanded ghost is on (where the arm is going)`);
};

// ---------------------------------------------------------------- window.telearm (for tests and benchmarks)
let fps = 0, statesPerS = 0, drawsPerS = 0, frameMs = 0;
interface TelearmGlobal { readonly lastState: StateMsg | null; readonly welcome: Welcome | null; readonly fps: number; readonly drawsPerS: number; readonly frameMs: number; readonly statesPerS: number; readonly stateCount: number;
  readonly scene: SceneDoc; readonly log: unknown[]; readonly notes: Note[]; readonly connected: boolean; send(msg: Msg): Promise<Reply>; toScreen(p: number[]): number[];
  drawnItemPosition(id: string): number[] | null; drawnItemBox(id: string): { min: number[]; max: number[] } | null;
  readonly visuals: VisualsStatus & { capsules: number; balls: number }; visualBox(i: number, arm?: 'measured' | 'commanded'): ShapeBox | null;
  meshGeometry(i: number): MeshGeometryInfo | null; readonly renderInfo: { triangles: number; calls: number; pixelRatio: number };
  readonly planView: PlanViewInfo; ghostFrames(q_deg: number[]): number[][] | null; readonly plan: Plan | null; readonly branches: IkBranch[]; readonly slice: CspaceSlice | null;
  readonly link: LinkReport | null; readonly linkView: LinkView; readonly stateAgeMs: number | null; readonly staleInputs: number; readonly camera: CameraInfoView | null;
  readonly ghostOn: boolean; onLinkReport(l: LinkReport): void;
  readonly input: { touch: TouchJog['info']; tilt: PhoneTilt['info']; jogTicks: number; pad: JogInput['pad'] } }
const api: TelearmGlobal = {
  get lastState() { return conn.lastState; },
  get welcome() { return conn.welcome; },
  get fps() { return fps; },
  get drawsPerS() { return drawsPerS; },
  get frameMs() { return frameMs; },
  get statesPerS() { return statesPerS; },
  get stateCount() { return conn.stateCount; },
  get scene() { return scene.scene; },
  get log() { return conn.log; },
  /** Every note the messages panel showed (it keeps only the latest 8): for tests failing on any error. */
  get notes() { return messages.notes; },
  /** Where the 3D view draws a scene item (mm): a grasped object follows the tool. */
  drawnItemPosition: (id: string) => view.drawnItemPosition(id),
  /** The box (mm) of the meshes the 3D view draws for a scene item, as placed. */
  drawnItemBox: (id: string) => view.drawnItemBox(id),
  get connected() { return conn.connected; },
  send: (msg: Msg) => conn.send(msg),
  /** Screen position (CSS px, page coordinates) of a model-frame point (mm): for tests driving the gizmo. */
  toScreen: (p: number[]) => view.toScreen(p),
  /** URDF mesh loading: {shapes, meshes, loaded, pending, failed: [{url, path, link, reason}], fetches, capsules, balls}. */
  get visuals() { return view.visualsStatus; },
  /** welcome.model.visuals[i]'s drawn box in the model frame (mm): for tests checking placement. */
  visualBox: (i: number, arm: 'measured' | 'commanded' = 'measured') => view.visualBox(i, arm),
  /** welcome.model.visuals[i]'s mesh as drawn: triangles in the file and drawn, the drawn vertices (docs/web.md). */
  meshGeometry: (i: number) => view.meshGeometry(i),
  /** The planning overlays as drawn now: tool path points, preview ghost, branch ghosts, clearance pair, ellipsoid. */
  get planView() { return planView.info(); },
  /** The frames the ghosts draw the arm with at q_deg (ghost_fk.ts, from the latest state's commanded frames). */
  ghostFrames: (q_deg: number[]) => planView.framesAt(q_deg, conn.lastState)?.frames ?? null,
  /** The Planning panel's plan and IK branches, the C-space panel's slice (the station's replies). */
  get plan() { return planning.plan; },
  get branches() { return planning.branches; },
  get slice() { return cspace.slice; },
  /** The station's last link report, the badge's computed age and alarm (link_panel.ts), the stale_input replies counted. */
  get link() { return conn.link; },
  get linkView() { link.tick(); return link.view; },
  get stateAgeMs() { link.tick(); return link.view.stateAgeMs; },
  get staleInputs() { return conn.staleInputs; },
  /** The camera panel's state, frames drawn, fps, frame age and image size; null without welcome.camera. */
  get camera() { return camera?.info ?? null; },
  /** Whether the 3D view draws the commanded ghost now. */
  get ghostOn() { return view.overlays.ghost; },
  /** Feeds a link report through the page's rules as if the station had sent it (tests of the ghost default). */
  onLinkReport: (l: LinkReport) => conn.onLink(l),
  /** The operator inputs as the page reads them: touch controls, phone tilt, jog ticks run, the gamepad after its dead zones. */
  get input() { return { touch: touch.info, tilt: tilt.info, jogTicks: jog.ticks, pad: jog.pad }; },
  /** The last 3D render's triangles and draw calls (three's renderer.info), and the canvas's pixel ratio. */
  get renderInfo() {
    const r = view.renderer.info.render;
    return { triangles: r.triangles, calls: r.calls, pixelRatio: view.renderer.getPixelRatio() };
  },
};
(window as unknown as { telearm: TelearmGlobal }).telearm = api;

// ---------------------------------------------------------------- welcome and state → panels
let modelFrames = -1;
conn.onWelcome = (w) => {
  status.onWelcome(w);
  joints.onWelcome(w);
  plots.setJoints(w.model.joints.map((j) => j.name));
  modelFrames = -1;
  objects.onWelcome(w);
  modes.onWelcome(w);
  input.onWelcome(w);
  planning.onWelcome(w);
  cspace.onWelcome(w);
  planView.setModel(w.model.joints.map((j, i) => j.frame ?? i), w.model.gripper_joint?.frame ?? -1,
    w.model.joints.map((j) => (j.T_frame_axis?.length === 12 ? j.T_frame_axis : undefined)), w.planning ?? undefined);
  bar.updateLease();
  void calibration.onWelcome(w);
  // The camera view exists only while the welcome names a relay (telearm run --camera).
  const cam = w.camera ?? null;
  if (camera && (!cam || cam.url !== camera.camera.url)) { camera.destroy(); camera = null; }
  if (cam && !camera) camera = new CameraPanel(cam, () => conn.link?.rtt_min_ms ?? null);
};
conn.onState = (st) => { plots.add(st); calibration.onState(st); };

function updateDom(st: StateMsg): void {
  status.render(st, statesPerS);
  modes.render(st);
  input.render(st);
  bar.render(st);
  recording.render(st);
  joints.render(st);
  waypoints.render(st);
  objects.render(st);
  planning.render(st);
  cspace.render(st);
}

// ---------------------------------------------------------------- render loop (latest state only)
let rendered = -1;
let lastDomUpdate = 0;
let lastDomKey = '';
let frames = 0, fpsT0 = performance.now(), states0 = 0, draws = 0;
let jsMs = 0, jsN = 0;
function frame(now: number): void {
  requestAnimationFrame(frame);
  const tJs = performance.now();
  frames++;
  if (now - fpsT0 >= 1000) {
    fps = Math.round((frames * 1000) / (now - fpsT0));
    statesPerS = Math.round(((conn.stateCount - states0) * 1000) / (now - fpsT0));
    drawsPerS = Math.round((draws * 1000) / (now - fpsT0));
    frames = 0; fpsT0 = now; states0 = conn.stateCount; draws = 0;
    view.adaptResolution(fps, drawsPerS);
    status.showRates(fps, statesPerS, `${fps} frames/s, ${drawsPerS} 3D draws/s, ${statesPerS} states/s; 3D pixel ratio ${view.renderer.getPixelRatio().toFixed(2)}`);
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
    planView.update(st);
    bar.onState(st);
    pose.onState(st);
    // Read-outs at 10 Hz, but a change of station or device state (ESTOP!) or of the input source's clutch shows at once.
    const inp = st.input;
    const key = `${st.state}|${st.device?.status}|${st.mode}|${inp?.source}|${inp?.engaged}`;
    if (now - lastDomUpdate > 100 || key !== lastDomKey) { lastDomUpdate = now; lastDomKey = key; updateDom(st); }
  }
  planView.tick(now, conn.lastState);
  overlays.placeLabels();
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
