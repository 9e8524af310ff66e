// Keyboard, gamepad and touch jog, and the E-STOP keys. Jog inputs repeat at 25 Hz while held (the
// station treats inputs older than 100 ms as stale); when they stop, one zero input follows.
// Tool keys jog the tool in the base frame; in direct mode the arrows (and the left stick) jog
// the selected joint. The gamepad (gamepad.ts) and the touch controls (touch_jog.ts) jog only
// while their deadman is held. Where the station would refuse a jog (no lease, not armed,
// trajectory mode, another input source selected) it is held back with one note per press.
import type { App } from './app';
import { readGamepad, type PadReading } from './gamepad';
import type { JointsPanel } from './joints_panel';
import type { TouchJog } from './touch_jog';
import { $ } from './ui';
import type { StateMsg } from './types';

const TOOL_KEYS: Record<string, [number, number]> = { // key → [axis 0..5 (x,y,z, roll, pitch, yaw rate: angular x,y,z), sign]
  w: [0, 1], s: [0, -1], a: [1, 1], d: [1, -1], r: [2, 1], f: [2, -1], q: [5, 1], e: [5, -1], i: [4, 1], k: [4, -1], j: [3, 1], l: [3, -1],
};
/** Gripper travel per jog tick at full trigger: 0.04 × 25 Hz = closed to open in 1 s. */
const GRIPPER_PER_TICK = 0.04;

function isTyping(t: EventTarget | null): boolean {
  const el = t as HTMLElement | null;
  if (!el || !el.tagName) return false;
  if (el.tagName === 'TEXTAREA' || el.tagName === 'SELECT') return true;
  if (el.tagName === 'INPUT') { const ty = (el as HTMLInputElement).type; return ty !== 'checkbox' && ty !== 'button' && ty !== 'range'; }
  return el.isContentEditable;
}

/** Why jog input would be refused now (the station answers each of 25 inputs a second), or null. */
function jogBlocked(st: StateMsg): string | null {
  if (!st.lease?.you) return 'jog: you do not hold the control lease (press Take)';
  if (!['ARMED', 'MOVING', 'HOLD'].includes(st.state)) return `jog: the station is ${st.state}; arm it first`;
  if (st.mode === 'trajectory') return 'jog: the trajectory mode drives the arm; press Stop or pick another mode to jog';
  const source = st.input?.source;
  if (source && source !== 'browser') return `jog: the ${source} source drives the arm; select browser in the Input panel to jog from the page`;
  return null;
}

export class JogInput {
  private readonly held = new Set<string>();
  private wasActive = false;
  private blockedNoted = false;
  private deadmanNoted = false;
  private gripperCmd: number | null = null;
  /** Jog ticks run (tests wait on these to know the page has looked at its inputs). */
  ticks = 0;
  pad: PadReading | null = null;

  constructor(private readonly app: App, private readonly joints: JointsPanel, estop: () => void, private readonly touch: TouchJog) {
    window.addEventListener('keydown', (e) => {
      if (e.key === 'Escape') { e.preventDefault(); estop(); return; }
      if (isTyping(e.target)) return;
      if (e.key === ' ' || e.code === 'Space') { e.preventDefault(); estop(); return; }
      const k = e.key.toLowerCase();
      if (/^[1-9]$/.test(k) && Number(k) <= joints.count) { joints.selected = Number(k) - 1; return; }
      if (k in TOOL_KEYS || ['arrowup', 'arrowdown', 'arrowleft', 'arrowright'].includes(k)) {
        if ((e.target as HTMLElement)?.tagName === 'INPUT') (e.target as HTMLElement).blur();
        e.preventDefault();
        this.held.add(k);
      }
    });
    window.addEventListener('keyup', (e) => { this.held.delete(e.key.toLowerCase()); });
    window.addEventListener('blur', () => this.held.clear());
    window.setInterval(() => this.tick(), 40); // 25 Hz: inputs go stale after 100 ms
    $('jog-lin').addEventListener('input', () => { $('jog-lin-val').textContent = $<HTMLInputElement>('jog-lin').value; });
    $('jog-ang').addEventListener('input', () => { $('jog-ang-val').textContent = $<HTMLInputElement>('jog-ang').value; });
    $('keys').innerHTML = `<b>Keys</b>
<div><kbd>Space</kbd>/<kbd>Esc</kbd> E-STOP</div>
<div><kbd>W</kbd>/<kbd>S</kbd> x± · <kbd>A</kbd>/<kbd>D</kbd> y± · <kbd>R</kbd>/<kbd>F</kbd> z±</div>
<div><kbd>Q</kbd>/<kbd>E</kbd> yaw± · <kbd>I</kbd>/<kbd>K</kbd> pitch± · <kbd>J</kbd>/<kbd>L</kbd> roll±</div>
<div>direct: <kbd>1</kbd>–<kbd>6</kbd> joint · <kbd>↑</kbd>/<kbd>↓</kbd> jog it</div>
<div>gamepad: hold <kbd>LB</kbd> · left stick x/y · right stick z/yaw · <kbd>RT</kbd>/<kbd>LT</kbd> gripper</div>
<div>mouse: drag orbit · right-drag pan · wheel zoom</div>`;
  }

  private showPad(p: PadReading | null): void {
    $('gamepad-name').textContent = p ? p.id.slice(0, 40) : 'none';
    const s = $('gamepad-status');
    s.textContent = !p ? 'not connected' : p.deadman ? 'connected · deadman held (LB)' : 'connected · hold LB to jog';
    s.className = p?.deadman ? 'pad-held' : '';
  }

  private tick(): void {
    const { app } = this;
    this.ticks++;
    const pad = readGamepad();
    this.pad = pad;
    this.showPad(pad);
    const st = app.conn.lastState;
    if (!st) return;
    const lin = Number($<HTMLInputElement>('jog-lin').value), ang = Number($<HTMLInputElement>('jog-ang').value);
    const direct = app.currentMode() === 'direct';
    const padDeflected = pad !== null && (pad.axes.some((v) => v !== 0) || pad.gripper !== 0);
    const touchAxes = this.touch.axes();
    // A stick or the joystick off centre without its deadman: one note per press, nothing sent.
    const noDeadman = (padDeflected && !pad!.deadman) || (this.touch.deflected && !this.touch.deadman);
    if (noDeadman && !this.deadmanNoted) app.note(padDeflected && !pad!.deadman ? 'gamepad: hold LB (button 4, the deadman) to jog' : 'touch: hold the HOLD TO MOVE button to jog');
    this.deadmanNoted = noDeadman;
    const padLive = pad !== null && pad.deadman ? pad : null;
    // Held back, not sent to be refused: one note per press instead of an error 25 times a second.
    const blocked = jogBlocked(st);
    if (blocked) {
      const wants = this.held.size > 0 || (padLive !== null && padDeflected) || (touchAxes !== null && this.touch.deflected);
      if (wants && !this.blockedNoted) app.note(blocked);
      this.blockedNoted = wants;
      this.wasActive = false;
      return;
    }
    this.blockedNoted = false;
    this.gripper(st, padLive);
    const n = this.joints.count;
    const arrows = ['arrowup', 'arrowright'].filter((k) => this.held.has(k)).length - ['arrowdown', 'arrowleft'].filter((k) => this.held.has(k)).length;
    if (direct) {
      const padJ = padLive ? padLive.joint : 0;
      const v = arrows !== 0 ? arrows : padJ;
      if (v !== 0) {
        const deg_s = Array.from({ length: n }, (_, i) => (i === this.joints.selected ? v * ang : 0));
        void app.send({ type: 'joint_jog', deg_s });
        this.wasActive = true;
        return;
      }
    }
    const t = [0, 0, 0, 0, 0, 0];
    for (const k of this.held) { const m = TOOL_KEYS[k]; if (m) t[m[0]] += m[1]; }
    if (padLive && !direct) padLive.axes.forEach((v, i) => { t[i] += v; });
    if (touchAxes) touchAxes.forEach((v, i) => { t[i] += v; });
    const active = t.some((x) => x !== 0);
    if (active) {
      app.ensureMode('tool');
      void app.send({ type: 'tool_twist', linear_mm_s: t.slice(0, 3).map((x) => x * lin), angular_deg_s: t.slice(3).map((x) => x * ang), frame: 'base' });
      this.wasActive = true;
    } else if (this.wasActive) {
      this.wasActive = false;
      void app.send(direct ? { type: 'joint_jog', deg_s: Array.from({ length: n }, () => 0) } : { type: 'tool_twist', linear_mm_s: [0, 0, 0], angular_deg_s: [0, 0, 0], frame: 'base' });
    }
  }

  /** The triggers move the gripper at a rate (RT opens, LT closes) while the deadman is held. */
  private gripper(st: StateMsg, pad: PadReading | null): void {
    if (!pad || pad.gripper === 0 || !this.app.conn.welcome?.model.gripper) { this.gripperCmd = null; return; }
    const from = this.gripperCmd ?? st.gripper_open ?? 0.5;
    const open = Math.max(0, Math.min(1, from + pad.gripper * GRIPPER_PER_TICK));
    if (open === this.gripperCmd) return;
    this.gripperCmd = open;
    void this.app.send({ type: 'gripper', open });
  }
}
