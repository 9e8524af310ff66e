// The phone's orientation sensor as an input source (docs/web.md "On a phone"): the phone-tilt
// toggle asks for the DeviceOrientation permission where the browser wants one (iOS Safari's
// DeviceOrientationEvent.requestPermission, which must come from the tap itself), selects the
// station's "phone" source and streams input_sample at the sensor's rate with deadman = the
// hold-to-move button. For the phone the deadman IS the clutch: pressing it makes the station take
// the phone's pose as the reference, releasing it lets go.
import type { App } from './app';

const D2R = Math.PI / 180;
type Quat = [number, number, number, number];  // w, x, y, z
const qmul = (a: Quat, b: Quat): Quat => [
  a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
  a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
  a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
  a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
];

/**
 * The device's orientation as a unit quaternion [w, x, y, z] from DeviceOrientation's angles
 * (deg), in the W3C DeviceOrientation convention (https://www.w3.org/TR/orientation-event/):
 * intrinsic Z-X'-Y' — alpha about z, then beta about the new x', then gamma about the new y'' —
 * so R = Rz(alpha) · Rx(beta) · Ry(gamma), the device frame in the earth frame (z up). Sent as it
 * is: the station's clutch uses only rotations relative to the pose at engaging.
 */
export function orientationQuaternion(alphaDeg: number, betaDeg: number, gammaDeg: number): Quat {
  const axis = (angle: number, i: 1 | 2 | 3): Quat => {
    const q: Quat = [Math.cos(angle / 2), 0, 0, 0];
    q[i] = Math.sin(angle / 2);
    return q;
  };
  const q = qmul(qmul(axis(alphaDeg * D2R, 3), axis(betaDeg * D2R, 1)), axis(gammaDeg * D2R, 2));
  return q[0] < 0 ? [-q[0], -q[1], -q[2], -q[3]] : q;  // one of the two signs, w ≥ 0
}

interface PermissionApi { requestPermission?: () => Promise<'granted' | 'denied' | string> }

export class PhoneTilt {
  private on = false;
  private last: Quat | null = null;
  private samples = 0;
  private noAnglesNoted = false;
  private readonly listener = (e: DeviceOrientationEvent) => this.onOrientation(e);

  constructor(private readonly app: App, private readonly deadman: () => boolean, private readonly button: HTMLButtonElement) {
    button.onclick = () => void (this.on ? this.stop(true) : this.start());
  }

  get info() { return { on: this.on, samples: this.samples, last: this.last }; }

  private async start(): Promise<void> {
    // iOS 13+: permission from the tap's own handler, before anything is awaited.
    const api = (window as unknown as { DeviceOrientationEvent?: PermissionApi }).DeviceOrientationEvent;
    if (!api) { this.app.note('phone tilt: this browser has no DeviceOrientationEvent (no orientation sensor API)', 'error'); return; }
    if (typeof api.requestPermission === 'function') {
      let answer: string;
      try { answer = await api.requestPermission(); } catch (e) { answer = `refused (${(e as Error).message})`; }
      if (answer !== 'granted') { this.app.note(`phone tilt: orientation permission ${answer}; expected granted`, 'error'); return; }
    }
    const r = await this.app.send({ type: 'input_select', source: 'phone' });
    if (!r.ok) return;  // the refusal is a note already (Connection.onReply)
    this.on = true;
    this.samples = 0;
    this.noAnglesNoted = false;
    window.addEventListener('deviceorientation', this.listener);
    this.render();
    this.app.note('phone tilt on: hold HOLD TO MOVE and turn the phone; the arm follows relative to where you pressed');
  }

  /** Off: stop streaming and, when the operator asked, give the arm back to the page (source browser). */
  stop(selectBrowser: boolean): void {
    if (!this.on) return;
    this.on = false;
    window.removeEventListener('deviceorientation', this.listener);
    this.render();
    if (selectBrowser) void this.app.send({ type: 'input_select', source: 'browser' });
  }

  /** The deadman changed: one sample now, so the clutch follows the button, not the next sensor event. */
  onDeadman(): void { if (this.on && this.last) this.send(this.last); }

  /** Another source was selected (the Input panel): the toggle goes off without selecting browser. */
  onSourceChanged(source: string): void { if (this.on && source !== 'phone') this.stop(false); }

  private onOrientation(e: DeviceOrientationEvent): void {
    if (e.alpha === null || e.beta === null || e.gamma === null) {
      // A browser without the sensor sends one event with no angles when the listener is added;
      // only when no real sample follows within a second is that the answer.
      if (!this.noAnglesNoted) {
        this.noAnglesNoted = true;
        const before = this.samples;
        window.setTimeout(() => {
          if (this.on && this.samples === before) this.app.note('phone tilt: the orientation events carry no angles (alpha, beta, gamma null): this device has no orientation sensor', 'error');
        }, 1000);
      }
      return;
    }
    this.last = orientationQuaternion(e.alpha, e.beta, e.gamma);
    this.send(this.last);
  }

  private send(q: Quat): void {
    this.samples++;
    void this.app.send({ type: 'input_sample', source: 'phone', orientation_wxyz: [...q], deadman: this.deadman() });
  }

  private render(): void {
    this.button.classList.toggle('active', this.on);
    this.button.textContent = this.on ? 'Phone tilt: on' : 'Phone tilt: off';
  }
}
