// The phone's controls (docs/web.md "On a phone"): a hold-to-move deadman, an on-screen joystick
// for the tool's x/y, a spring-back slider for z, a twist pad for the yaw rate and a big E-STOP.
// Nothing here sends motion: JogInput reads axes() at the page's jog rate, and axes() is null
// unless the deadman is held, so releasing the button (or the page losing focus or going to the
// background) stops the stream and JogInput's one zero twist follows.
import { $ } from './ui';

const clamp1 = (v: number) => Math.max(-1, Math.min(1, v));
/** Angle difference a - b wrapped into -π..π. */
const wrapRad = (a: number) => Math.atan2(Math.sin(a), Math.cos(a));
/** The twist (rad) that gives the full yaw rate: fingers turned 60°. */
const FULL_TWIST_RAD = Math.PI / 3;

/** Narrow screens and touch-first pointers get the touch layout (also ?touch=1 / ?touch=0). */
const TOUCH_QUERY = '(max-width: 600px), (pointer: coarse)';

export class TouchJog {
  private held = false;
  private deadmanPointer: number | null = null;
  /** Joystick deflection, -1..1, screen right / up positive. */
  private stick = { x: 0, y: 0, pointer: null as number | null };
  private z = { v: 0, pointer: null as number | null };
  /** Twist pad: the pointers on it (page px) and the angle when the gesture began. */
  private twistPts = new Map<number, { x: number; y: number }>();
  private twistStart: number | null = null;
  private twist = 0;
  onDeadman: (held: boolean) => void = () => {};

  constructor(estop: () => void) {
    const mq = window.matchMedia(TOUCH_QUERY);
    const force = new URLSearchParams(window.location.search).get('touch');
    const apply = () => document.body.classList.toggle('touch', force === '1' || (force !== '0' && mq.matches));
    mq.addEventListener('change', apply);
    apply();

    // The big E-STOP acts on the touch itself, not on its release (a click comes after touchend).
    const big = $('estop-big');
    big.addEventListener('pointerdown', (e) => { e.preventDefault(); estop(); });
    big.addEventListener('click', (e) => { if (e.detail === 0) estop(); });  // keyboard activation

    const dm = $('deadman');
    dm.addEventListener('pointerdown', (e) => {
      e.preventDefault();
      this.deadmanPointer = e.pointerId;
      try { dm.setPointerCapture(e.pointerId); } catch { /* synthetic pointer */ }
      this.setHeld(true);
    });
    const up = (e: PointerEvent) => { if (this.deadmanPointer === e.pointerId) { this.deadmanPointer = null; this.setHeld(false); } };
    dm.addEventListener('pointerup', up);
    dm.addEventListener('pointercancel', up);
    dm.addEventListener('lostpointercapture', up);
    // A long press must not open the context menu (it cancels the pointer) or select text.
    for (const id of ['deadman', 'joystick', 'zslider', 'twist', 'estop-big']) $(id).addEventListener('contextmenu', (e) => e.preventDefault());
    window.addEventListener('blur', () => this.releaseAll());
    document.addEventListener('visibilitychange', () => { if (document.visibilityState !== 'visible') this.releaseAll(); });

    this.wireStick();
    this.wireZ();
    this.wireTwist();
  }

  get deadman(): boolean { return this.held; }
  get touchLayout(): boolean { return document.body.classList.contains('touch'); }

  /** The tool axes -1..1 [x, y, z, roll, pitch, yaw] while the deadman is held, else null. Stick up = +x, left = +y. */
  axes(): number[] | null {
    if (!this.held) return null;
    return [this.stick.y, -this.stick.x, this.z.v, 0, 0, this.twist];
  }

  /** Whether any control is deflected (with or without the deadman): for the "hold the button" note. */
  get deflected(): boolean { return this.stick.x !== 0 || this.stick.y !== 0 || this.z.v !== 0 || this.twist !== 0; }

  /** For tests: the raw control values. */
  get info() { return { deadman: this.held, stick: [this.stick.x, this.stick.y], z: this.z.v, twist: this.twist, touchLayout: this.touchLayout }; }

  private setHeld(h: boolean): void {
    if (this.held === h) return;
    this.held = h;
    $('deadman').classList.toggle('held', h);
    $('deadman').textContent = h ? 'MOVING — release to stop' : 'HOLD TO MOVE';
    this.onDeadman(h);
  }

  private releaseAll(): void {
    this.deadmanPointer = null;
    this.setHeld(false);
    this.stick.x = this.stick.y = 0; this.stick.pointer = null; this.drawStick();
    this.z.v = 0; this.z.pointer = null; this.drawZ();
    this.twistPts.clear(); this.twistStart = null; this.twist = 0; this.drawTwist();
  }

  private wireStick(): void {
    const el = $('joystick');
    const set = (e: PointerEvent) => {
      const r = el.getBoundingClientRect();
      const rad = r.width / 2;
      let x = (e.clientX - (r.left + rad)) / rad, y = -(e.clientY - (r.top + r.height / 2)) / rad;
      const m = Math.hypot(x, y);
      if (m > 1) { x /= m; y /= m; }
      this.stick.x = x; this.stick.y = y;
      this.drawStick();
    };
    el.addEventListener('pointerdown', (e) => {
      e.preventDefault();
      if (this.stick.pointer !== null) return;
      this.stick.pointer = e.pointerId;
      try { el.setPointerCapture(e.pointerId); } catch { /* synthetic pointer */ }
      set(e);
    });
    el.addEventListener('pointermove', (e) => { if (e.pointerId === this.stick.pointer) set(e); });
    const end = (e: PointerEvent) => { if (e.pointerId === this.stick.pointer) { this.stick.pointer = null; this.stick.x = this.stick.y = 0; this.drawStick(); } };
    el.addEventListener('pointerup', end);
    el.addEventListener('pointercancel', end);
    el.addEventListener('lostpointercapture', end);
  }

  private drawStick(): void {
    const knob = $('joystick-knob');
    knob.style.transform = `translate(calc(-50% + ${(this.stick.x * 50).toFixed(1)}%), calc(-50% + ${(-this.stick.y * 50).toFixed(1)}%))`;
  }

  private wireZ(): void {
    const el = $('zslider');
    const set = (e: PointerEvent) => {
      const r = el.getBoundingClientRect();
      this.z.v = clamp1(-(e.clientY - (r.top + r.height / 2)) / (r.height / 2));
      this.drawZ();
    };
    el.addEventListener('pointerdown', (e) => {
      e.preventDefault();
      if (this.z.pointer !== null) return;
      this.z.pointer = e.pointerId;
      try { el.setPointerCapture(e.pointerId); } catch { /* synthetic pointer */ }
      set(e);
    });
    el.addEventListener('pointermove', (e) => { if (e.pointerId === this.z.pointer) set(e); });
    const end = (e: PointerEvent) => { if (e.pointerId === this.z.pointer) { this.z.pointer = null; this.z.v = 0; this.drawZ(); } };
    el.addEventListener('pointerup', end);
    el.addEventListener('pointercancel', end);
    el.addEventListener('lostpointercapture', end);
  }

  private drawZ(): void { $('zslider-knob').style.top = `${(50 - this.z.v * 50).toFixed(1)}%`; }

  /** The pad's angle now (rad, counter-clockwise as seen, y up): two fingers, the line between
   *  them; one finger, its direction from the pad's centre (a rotate ring). */
  private twistAngle(el: HTMLElement): number | null {
    const pts = [...this.twistPts.values()];
    if (pts.length >= 2) return Math.atan2(-(pts[1].y - pts[0].y), pts[1].x - pts[0].x);
    if (pts.length === 1) {
      const r = el.getBoundingClientRect();
      const dx = pts[0].x - (r.left + r.width / 2), dy = pts[0].y - (r.top + r.height / 2);
      return Math.hypot(dx, dy) < 8 ? null : Math.atan2(-dy, dx);
    }
    return null;
  }

  private wireTwist(): void {
    const el = $('twist');
    // A change in the number of fingers starts the gesture again from the new angle (no jump).
    const restart = () => { this.twistStart = this.twistAngle(el); this.twist = 0; this.drawTwist(); };
    el.addEventListener('pointerdown', (e) => {
      e.preventDefault();
      if (this.twistPts.size >= 2) return;
      this.twistPts.set(e.pointerId, { x: e.clientX, y: e.clientY });
      try { el.setPointerCapture(e.pointerId); } catch { /* synthetic pointer */ }
      restart();
    });
    el.addEventListener('pointermove', (e) => {
      if (!this.twistPts.has(e.pointerId)) return;
      this.twistPts.set(e.pointerId, { x: e.clientX, y: e.clientY });
      const a = this.twistAngle(el);
      if (a === null || this.twistStart === null) { this.twistStart = a; return; }
      this.twist = clamp1(wrapRad(a - this.twistStart) / FULL_TWIST_RAD);
      this.drawTwist();
    });
    const end = (e: PointerEvent) => { if (this.twistPts.delete(e.pointerId)) restart(); };
    el.addEventListener('pointerup', end);
    el.addEventListener('pointercancel', end);
    el.addEventListener('lostpointercapture', end);
  }

  private drawTwist(): void {
    const t = $('twist');
    t.style.setProperty('--twist', `${(-this.twist * 60).toFixed(1)}deg`);
    $('twist-val').textContent = this.twist === 0 ? 'twist' : `yaw ${this.twist > 0 ? '+' : ''}${(this.twist * 100).toFixed(0)} %`;
  }
}
