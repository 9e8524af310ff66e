// "Input": which source drives the arm (the page itself, a leader arm, an IMU, the phone), the
// clutch (Engage / Disengage), the selected source's motion scale and the station's read-out of
// it: status, why it last let go, the leader's disagreement, each source's sample age.
import type { App } from './app';
import type { InputWelcome } from './input_types';
import { $, Throttle, esc, fmt, setHtml } from './ui';
import type { StateMsg, Welcome } from './types';

const SOURCE_TITLES: Record<string, string> = {
  browser: 'This page: keys, gamepad, touch jog, sliders and the gizmo',
  leader: 'A leader arm: the follower copies its joints while engaged',
  imu: 'An IMU: the tool turns with it while engaged',
  phone: 'This phone\'s orientation sensor (Phone tilt): the deadman is the clutch',
};

/** Each device source's mappings (input_select's `mapping`), the default first. */
const MAPPINGS: Record<string, [string, string][]> = {
  leader: [['absolute', 'absolute: the follower mirrors the leader (engages within the threshold)'], ['relative', 'relative: the follower moves by the leader\'s motion since engaging, scaled']],
  imu: [['orientation', 'orientation: the tool turns with the device'], ['tilt', 'tilt: tilting the device moves the tool, orientation held']],
  phone: [['orientation', 'orientation: the tool turns with the phone'], ['tilt', 'tilt: tilting the phone moves the tool, orientation held']],
};

export class InputPanel {
  private info: InputWelcome | null = null;
  private scaleDragging = false;
  private readonly scaleOut: Throttle;
  onSource: (source: string) => void = () => {};
  private lastSource = '';

  constructor(private readonly app: App) {
    // The scale at most 10 times a second while dragged, the last value on release.
    this.scaleOut = new Throttle(100, (m) => void app.send(m));
    const scale = $<HTMLInputElement>('input-scale');
    scale.addEventListener('input', () => {
      this.scaleDragging = true;
      $('input-scale-val').textContent = Number(scale.value).toFixed(2);
      const source = app.conn.lastState?.input?.source ?? 'browser';
      this.scaleOut.push({ type: 'input_scale', source, scale: Number(scale.value) });
    });
    scale.addEventListener('change', () => { this.scaleOut.flush(); this.scaleDragging = false; });
    const mapping = $<HTMLSelectElement>('input-mapping');
    mapping.onchange = () => {
      const source = app.conn.lastState?.input?.source;
      if (source && MAPPINGS[source]) void app.send({ type: 'input_select', source, mapping: mapping.value as 'absolute' | 'relative' | 'orientation' | 'tilt' });
    };
    $('input-engage').onclick = () => {
      const engaged = app.conn.lastState?.input?.engaged ?? false;
      void app.send({ type: 'clutch', engaged: !engaged });
    };
  }

  onWelcome(w: Welcome): void {
    this.info = w.input ?? null;
    const box = $('input-sources');
    box.innerHTML = '';
    const has = !!this.info?.sources?.length;
    $('input-none').hidden = has;
    $('input-controls').hidden = !has;
    if (!this.info || !has) return;
    const scale = $<HTMLInputElement>('input-scale');
    scale.min = String(this.info.scale_min);
    scale.max = String(this.info.scale_max);
    for (const name of this.info.sources) {
      const b = document.createElement('button');
      b.dataset.source = name;
      b.dataset.testid = `input-source-${name}`;
      b.textContent = name;
      b.title = `${SOURCE_TITLES[name] ?? name}${this.info.devices?.[name] ? ` (${this.info.devices[name]})` : ''}`;
      b.onclick = () => void this.app.send({ type: 'input_select', source: name });
      box.appendChild(b);
    }
  }

  render(st: StateMsg): void {
    const inp = st.input;
    if (!inp) { setHtml('input-status', this.info ? 'input: waiting for the station\'s input state' : ''); return; }
    if (inp.source !== this.lastSource) { this.lastSource = inp.source; this.onSource(inp.source); }
    document.querySelectorAll<HTMLButtonElement>('#input-sources button').forEach((b) => b.classList.toggle('active', b.dataset.source === inp.source));
    const engage = $<HTMLButtonElement>('input-engage');
    engage.textContent = inp.engaged ? 'Disengage' : 'Engage';
    engage.classList.toggle('warn', inp.engaged);
    // The page's own input has no clutch; the phone's clutch is its deadman (hold to move).
    engage.disabled = inp.source === 'browser' || inp.source === 'phone';
    engage.title = inp.source === 'browser' ? 'The page\'s own input needs no clutch'
      : inp.source === 'phone' ? 'The phone\'s clutch is the HOLD TO MOVE button' : 'Engage: take the device\'s pose now as the reference (the arm does not jump)';
    // The mapping choice of the selected device source (none for the page itself).
    const choices = MAPPINGS[inp.source];
    const mapping = $<HTMLSelectElement>('input-mapping');
    $('input-mapping-row').hidden = !choices;
    if (choices && mapping.dataset.source !== inp.source) {
      mapping.dataset.source = inp.source;
      mapping.replaceChildren(...choices.map(([value, title]) => {
        const o = document.createElement('option');
        o.value = value;
        o.textContent = value;
        o.title = title;
        return o;
      }));
    }
    if (choices && inp.mapping && document.activeElement !== mapping && mapping.value !== inp.mapping) mapping.value = inp.mapping;
    if (!this.scaleDragging) {
      $<HTMLInputElement>('input-scale').value = String(inp.scale);
      $('input-scale-val').textContent = fmt(inp.scale, 2);
    }
    const parts = [`<b>${inp.source}</b>`, inp.engaged ? 'engaged' : 'not engaged', inp.status];
    if (inp.reason) parts.push(`last let go: ${esc(inp.reason)}`);
    if (inp.source === 'leader' && inp.error_deg !== undefined) parts.push(`${inp.mapping ?? ''} leader−follower ${fmt(inp.error_deg, 1)}°${inp.error_joint !== undefined && inp.error_joint >= 0 ? ` (joint ${inp.error_joint + 1})` : ''}`);
    if ((inp.source === 'imu' || inp.source === 'phone') && inp.mapping) parts.push(inp.mapping === 'tilt' ? 'tilt moves the tool' : 'turns the tool');
    setHtml('input-status', parts.join(' · '));
    setHtml('input-source-list', (inp.sources ?? []).map((s) =>
      `<span class="${s.available ? 'src-ok' : 'src-off'}" data-testid="input-src-${s.name}"${s.last_error ? ` title="${esc(s.last_error)}"` : ''}>${s.name} ${s.available ? '✓' : '✗'}${s.age_ms !== undefined ? ` ${fmt(s.age_ms, 0)} ms` : ''}${s.errors ? ` · ${s.errors} errors` : ''}</span>`).join(' · '));
  }
}
