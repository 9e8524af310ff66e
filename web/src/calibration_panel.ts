// The calibration panel: the procedure of docs/teleoperation.md "Calibration" in the browser.
// Jog a joint (sliders or keys) until the arm sits at a reference pose you can check, type the
// reference angle, "Record reference": the station reads the servo angle the device drives (an
// explicit servo angle may be typed instead). One reference per joint sets its offset; two or
// more 10 deg apart also fit sign and scale, and a reversed joint is shown. "Save" writes the
// station's calibration file, used from its next start.
import type { Msg, Reply, StateMsg, Welcome } from './types';

interface CalibrationJson {
  pulse_min_us: number; pulse_max_us: number; gripper_channel: number;
  joints: { servo_channel: number; sign: number; scale: number; offset_servo_deg: number; servo_min_deg: number; servo_max_deg: number }[];
}
interface Fit { joint: number; references: number; slope_fitted: boolean; reversed: boolean; sign: number; scale: number; offset_servo_deg: number; residual_deg: number }
interface Procedure { calibration: CalibrationJson; references: { joint: number; ref_deg: number; servo_deg: number }[]; fits: Fit[]; changed: boolean }

export interface CalibrationPanelHooks {
  send(msg: Msg): Promise<Reply>;
  note(text: string, kind?: 'info' | 'error'): void;
  welcome(): Welcome | null;
}

const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;
const f2 = (v: number) => (Number.isFinite(v) ? v.toFixed(2) : '–');

export class CalibrationPanel {
  private running: CalibrationJson | null = null;
  private procedure: Procedure | null = null;
  private savePath: string | null = null;
  private saved = false;  // nothing recorded since the last save
  private readonly details = $('calib-joint').closest('details') as HTMLDetailsElement;

  constructor(private readonly hooks: CalibrationPanelHooks) {
    $('calib-record').onclick = () => void this.record();
    $('calib-clear').onclick = () => void this.clear();
    $('calib-save').onclick = () => void this.save();
    $('calib-joint').onchange = () => this.render();
  }

  /** On every welcome: the joint list and the station's calibration. */
  async onWelcome(w: Welcome): Promise<void> {
    const sel = $<HTMLSelectElement>('calib-joint');
    const keep = sel.value;
    sel.innerHTML = '';
    w.model.joints.forEach((j, i) => {
      const o = document.createElement('option');
      o.value = String(i);
      o.textContent = `${i} ${j.name}`;
      sel.appendChild(o);
    });
    if (keep && Number(keep) < w.model.joints.length) sel.value = keep;
    await this.refresh();
  }

  /** Live read-out: the servo angle the device drives the selected joint's servo to. */
  onState(st: StateMsg): void {
    if (!this.details.open) return;  // a closed panel shows nothing: no DOM work per state
    const el = $('calib-servo-now');
    const c = this.running;
    const j = c?.joints[this.joint()];
    const p = j && j.servo_channel >= 0 ? st.device?.pulses_us?.[j.servo_channel] : undefined;
    const on = st.device?.outputs_on === true;
    el.textContent = c && p !== undefined && p > 0 && on ? `${f2(((p - c.pulse_min_us) * 180) / (c.pulse_max_us - c.pulse_min_us))}°` : 'not driven (arm first)';
  }

  private joint(): number { return Number($<HTMLSelectElement>('calib-joint').value || 0); }

  private async refresh(): Promise<void> {
    const r = await this.hooks.send({ type: 'calibration_get' });
    if (!r.ok) return;
    this.running = r.calibration as CalibrationJson;
    this.procedure = r.procedure as Procedure;
    this.savePath = (r.save_path as string | null) ?? null;
    this.render();
  }

  private async record(): Promise<void> {
    const ref = $<HTMLInputElement>('calib-ref').value.trim();
    const servo = $<HTMLInputElement>('calib-servo').value.trim();
    if (ref === '' || !Number.isFinite(Number(ref))) { this.hooks.note('calibration: type the reference angle (deg) the joint is at now', 'error'); return; }
    const msg: Msg = { type: 'calibration_record', joint: this.joint(), ref_deg: Number(ref) };
    if (servo !== '') msg.servo_deg = Number(servo);
    const r = await this.hooks.send(msg);
    if (!r.ok) return;  // the connection's reply hook already shows the station's message
    this.procedure = r.procedure as Procedure;
    this.saved = false;
    const fit = r.fit as Fit;
    this.hooks.note(`joint ${fit.joint}: servo ${f2(r.servo_deg as number)}° recorded as ${f2(Number(ref))}° (${fit.references} reference${fit.references > 1 ? 's' : ''})`);
    if (fit.reversed) this.hooks.note(String(r.note ?? `joint ${fit.joint} is reversed`), 'error');
    this.render();
  }

  private async clear(): Promise<void> {
    const r = await this.hooks.send({ type: 'calibration_clear', joint: this.joint() });
    if (r.ok) { this.procedure = r.procedure as Procedure; this.saved = false; this.render(); }
  }

  private async save(): Promise<void> {
    const r = await this.hooks.send({ type: 'calibration_save' });
    if (r.ok) { this.saved = true; this.hooks.note(String(r.note ?? `calibration saved to ${r.path}`)); await this.refresh(); }
  }

  private render(): void {
    const p = this.procedure;
    $('calib-path').textContent = this.savePath ?? 'no file (start the station with --calibration-out FILE)';
    $<HTMLButtonElement>('calib-save').disabled = !this.savePath || !p?.changed;
    const body = $('calib-fits');
    body.innerHTML = '';
    const names = this.hooks.welcome()?.model.joints.map((j) => j.name) ?? [];
    const run = this.running;
    p?.fits.forEach((fit, i) => {
      const tr = document.createElement('tr');
      tr.dataset.testid = `calib-fit-${i}`;
      if (i === this.joint()) tr.className = 'selected';
      const was = run?.joints[i];
      const changed = was && (was.sign !== fit.sign || Math.abs(was.scale - fit.scale) > 1e-9 || Math.abs(was.offset_servo_deg - fit.offset_servo_deg) > 1e-9);
      const cells = [`${i} ${names[i] ?? ''}`, String(fit.references), fit.sign > 0 ? '+1' : '−1', fit.scale.toFixed(4), f2(fit.offset_servo_deg),
        fit.reversed ? 'REVERSED' : changed ? 'changed' : ''];
      for (const c of cells) { const td = document.createElement('td'); td.textContent = c; tr.appendChild(td); }
      if (fit.reversed) tr.classList.add('reversed');
      body.appendChild(tr);
    });
    $('calib-status').textContent = !p?.changed ? 'no references recorded'
      : this.saved ? `saved (${p.references.length} reference(s)): the station uses it from its next start`
      : `${p.references.length} reference(s), not saved yet (used from the next start once saved)`;
  }
}
