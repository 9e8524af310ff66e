// The read-outs: station state and device status in the header, firmware, the frame rate, the
// pose read-out over the 3D view and the link / control counters under the plots.
import { $, fmt, setHtml, vec } from './ui';
import type { StateMsg, Welcome } from './types';

/** Bus arms: one line for the servos' faults (what each one reports by id), empty when none. */
function servoRows(st: StateMsg): [string, string][] {
  const servos = st.device?.servos ?? [];
  if (servos.length === 0) return [];
  const bad = servos.filter((h) => h.stale || h.faults.length > 0)
    .map((h) => `id ${h.id}: ${[...(h.stale ? ['silent'] : []), ...h.faults].join(' ')}`);
  const missed = servos.reduce((n, h) => n + h.missed, 0);
  return [['servo faults', bad.length ? bad.join(' · ') : 'none'], ['servo replies missed', String(missed)]];
}

function stateClass(s: string): string { return `pill st-${s.replace(/[^A-Z_]/gi, '')}`; }

export class StatusPanel {
  onWelcome(w: Welcome): void {
    $('firmware').textContent = w.firmware ?? '–';
    $('firmware').title = w.robot ?? '';
    document.title = `telearm — ${w.model?.name ?? ''}`;
  }

  /** Once a second: frames drawn and states received. */
  showRates(fps: number, statesPerS: number, title: string): void {
    $('fps').textContent = `${fps} fps · ${statesPerS} st/s`;
    $('fps').title = title;
  }

  render(st: StateMsg, statesPerS: number): void {
    const ss = $('station-state');
    if (ss.textContent !== st.state) { ss.textContent = st.state; ss.className = stateClass(st.state); }
    $('device-status').textContent = st.device?.status ?? '–';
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
    const l = st.link ?? {}, c = st.control ?? {};
    const rows: [string, string][] = [
      ['link RTT p50 / p99', `${fmt(l.rtt_p50_ms, 1)} / ${fmt(l.rtt_p99_ms, 1)} ms`],
      ['frames sent / received', `${l.frames_sent ?? '–'} / ${l.frames_received ?? '–'}`],
      ['retransmits · timeouts', `${l.retransmits ?? '–'} · ${l.timeouts ?? '–'}`],
      ['CRC errors host / device', `${l.crc_errors ?? '–'} / ${l.device_crc_errors ?? '–'}`],
      ['telemetry age', `${fmt((st.device?.telemetry_age_s ?? NaN) * 1000, 0)} ms`],
      ['control', `${c.rate_hz ?? '–'} Hz · overruns ${c.overruns ?? '–'} · p99 ${c.cycle_p99_us ?? '–'} µs`],
      ['pulses µs', vec(st.device?.pulses_us, 0)],
      ...servoRows(st),
      ['states/s · seq', `${statesPerS} · ${st.seq}`],
    ];
    setHtml('counters', rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join(''));
  }
}
