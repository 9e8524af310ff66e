// "Joints": one slider per joint (joint_target, direct mode) with commanded / measured read-outs,
// and the gripper. The selected joint is the one the arrow keys and the gamepad jog.
import type { App } from './app';
import { $, fmt } from './ui';
import type { ServoHealth, StateMsg, Welcome } from './types';

export class JointsPanel {
  /** The joint the arrows and the gamepad jog in direct mode (keys 1–9 or a click select it). */
  selected = 0;
  private sliders: HTMLInputElement[] = [];
  private sliderActive = -1;
  /** Per joint, the servo channel that drives it (welcome.model.joints[].servo_channel). */
  private channels: number[] = [];
  private gripperChannel = -1;

  constructor(private readonly app: App) {
    $<HTMLInputElement>('gripper').addEventListener('input', (e) => {
      app.motion.push({ type: 'gripper', open: Number((e.target as HTMLInputElement).value) });
    });
  }

  get count(): number { return this.sliders.length; }

  /** On every welcome: one row per joint of the model. */
  onWelcome(w: Welcome): void {
    const { app } = this;
    const box = $('joints');
    box.innerHTML = '';
    this.sliders = [];
    this.channels = w.model.joints.map((j) => j.servo_channel ?? -1);
    this.gripperChannel = w.model.gripper_channel ?? -1;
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
      s.addEventListener('pointerdown', () => { this.sliderActive = i; });
      s.addEventListener('focus', () => { this.sliderActive = i; });
      s.addEventListener('blur', () => { if (this.sliderActive === i) this.sliderActive = -1; });
      s.addEventListener('pointerup', () => { app.motion.flush(); });
      s.addEventListener('input', () => {
        this.sliderActive = i;
        this.selected = i;
        app.ensureMode('joint');
        const deg = this.sliders.map((x, k) => (k === i ? Number(s.value) : app.conn.lastState?.q_commanded_deg?.[k] ?? Number(x.value)));
        app.motion.push({ type: 'joint_target', deg });
      });
      s.addEventListener('change', () => { app.motion.flush(); });
      const fault = document.createElement('span');
      fault.className = 'jfault';
      fault.dataset.testid = `joint-fault-${i}`;
      row.append(label, s, val, fault);
      row.onclick = () => { this.selected = i; };
      box.appendChild(row);
      this.sliders.push(s);
    });
    $('gripper-row').hidden = !w.model.gripper;
    // A URDF arm's jaw joint (welcome.model.gripper_joint): the slider drives it closed .. open.
    const gj = w.model.gripper_joint;
    $('gripper-name').textContent = gj ? `gripper (${gj.name})` : 'gripper';
    const unit = gj?.type === 'prismatic' ? 'mm' : '°';
    const closed = gj?.closed_deg ?? gj?.closed_mm, open = gj?.open_deg ?? gj?.open_mm;
    $('gripper-row').title = gj && closed !== undefined && open !== undefined
      ? `Gripper joint ${gj.name}: closed (0) = ${closed.toFixed(1)}${unit} to open (1) = ${open.toFixed(1)}${unit}`
      : 'Gripper: closed (0) to open (1)';
  }

  render(st: StateMsg): void {
    this.sliders.forEach((s, i) => {
      const qc = st.q_commanded_deg?.[i], qm = st.q_measured_deg?.[i];
      if (i !== this.sliderActive && qc !== undefined) s.value = String(qc);
      const row = s.parentElement!;
      row.classList.toggle('selected', i === this.selected && st.mode === 'direct');
      (row.children[2] as HTMLElement).textContent = `${fmt(qc)} / ${fmt(qm)}`;
      showFault(row.children[3] as HTMLElement, servoOn(st, this.channels[i]));
    });
    showFault($('gripper-fault'), servoOn(st, this.gripperChannel));
    if (st.gripper_open !== undefined) {
      const jaw = st.gripper_joint?.measured_deg ?? st.gripper_joint?.measured_mm;
      const unit = st.gripper_joint?.measured_deg !== undefined ? '°' : 'mm';
      $('gripper-val').textContent = st.gripper_open.toFixed(2) + (jaw !== undefined ? ` (${jaw.toFixed(1)}${unit})` : '');
    }
  }
}

/** The bus servo on a channel, when the backend reports servos (bus arms only). */
function servoOn(st: StateMsg, channel: number | undefined): ServoHealth | undefined {
  if (channel === undefined || channel < 0) return undefined;
  return st.device?.servos?.find((h) => h.channel === channel);
}

/** A joint row's fault badge: the servo's error bits by name, or "silent" while it does not answer. */
function showFault(el: HTMLElement, h: ServoHealth | undefined): void {
  const words = h ? [...(h.stale ? ['silent'] : []), ...h.faults] : [];
  const text = words.join(' ');
  if (el.textContent !== text) el.textContent = text;
  el.hidden = words.length === 0;
  el.title = h ? `servo id ${h.id} (channel ${h.channel}): ${text || 'ok'}; ${h.missed} missed replies, `
    + `${fmt(h.temperature_c, 0)} °C, ${fmt(h.voltage_v, 1)} V, load ${fmt(h.load_percent, 0)} %` : '';
}
