// Keyboard and gamepad jog, and the E-STOP keys. Jog inputs repeat at 25 Hz while held (the
// station treats inputs older than 100 ms as stale); when they stop, one zero input follows.
// Tool keys jog the tool in the base frame; in direct mode the arrows (and the left stick) jog
// the selected joint. Where the station would refuse a jog (no lease, not armed, trajectory
// mode) it is held back with one note per press.
import type { App } from './app';
import type { JointsPanel } from './joints_panel';
import { $ } from './ui';
import type { StateMsg } from './types';

const TOOL_KEYS: Record<string, [number, number]> = { // key → [axis 0..5 (x,y,z,yaw-rate about z, …), sign]
  w: [0, 1], s: [0, -1], a: [1, 1], d: [1, -1], r: [2, 1], f: [2, -1], q: [5, 1], e: [5, -1], i: [4, 1], k: [4, -1], j: [3, 1], l: [3, -1],
};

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
  return null;
}

export class JogInput {
  private readonly held = new Set<string>();
  private wasActive = false;
  private blockedNoted = false;

  constructor(private readonly app: App, private readonly joints: JointsPanel, estop: () => void) {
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
<div>mouse: drag orbit · right-drag pan · wheel zoom</div>`;
  }

  private gamepadAxes(): number[] | null {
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

  private tick(): void {
    const { app } = this;
    const st = app.conn.lastState;
    if (!st) return;
    const lin = Number($<HTMLInputElement>('jog-lin').value), ang = Number($<HTMLInputElement>('jog-ang').value);
    const direct = app.currentMode() === 'direct';
    const pad = this.gamepadAxes();
    // Held back, not sent to be refused: one note per press instead of an error 25 times a second.
    const blocked = jogBlocked(st);
    if (blocked) {
      const wants = this.held.size > 0 || (pad !== null && pad.some((v) => v !== 0));
      if (wants && !this.blockedNoted) app.note(blocked);
      this.blockedNoted = wants;
      this.wasActive = false;
      return;
    }
    this.blockedNoted = false;
    const n = this.joints.count;
    const arrows = ['arrowup', 'arrowright'].filter((k) => this.held.has(k)).length - ['arrowdown', 'arrowleft'].filter((k) => this.held.has(k)).length;
    if (direct) {
      const padJ = pad ? pad[0] : 0;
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
    if (pad && !direct) pad.forEach((v, i) => { t[i] += v; });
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
}
