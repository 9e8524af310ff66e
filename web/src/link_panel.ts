// The link badge over the 3D view and the link alarm (docs/web.md "Remote operation"): how old
// what the operator sees is, what the station does about the delay (speed scale, dropped inputs),
// and a red banner when the states stop coming. Built here (not in index.html), like the
// camera view.
import type { Connection } from './conn';
import { fmt } from './ui';

/** No state for longer than this (the station's default input TTL, docs/api.md) raises the alarm. */
export const ALARM_AFTER_MS = 500;

export interface LinkView {
  /** The state's age (ms): time since the last state arrived here + rtt_min/2 (the station → page half of the round trip). */
  stateAgeMs: number | null;
  /** Time since the last state arrived (ms), what the alarm looks at; null before the first. */
  sinceStateMs: number | null;
  alarm: boolean;
  alarmReason: string;
}

/** The state age rule: ms since the state arrived + rtt_min/2 (0 until the station has measured a round trip). */
export function stateAgeMs(sinceStateMs: number | null, rttMinMs: number | null | undefined): number | null {
  if (sinceStateMs === null) return null;
  return sinceStateMs + (typeof rttMinMs === 'number' && Number.isFinite(rttMinMs) ? rttMinMs / 2 : 0);
}

/** Sets text and class only when they changed (the badge refreshes at 10 Hz). */
function put(e: HTMLElement, text: string, cls = ''): void {
  if (e.textContent !== text) e.textContent = text;
  if (e.className !== cls) e.className = cls;
}

function el<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Record<string, string>, text = ''): HTMLElementTagNameMap[K] {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

export class LinkPanel {
  readonly view: LinkView = { stateAgeMs: null, sinceStateMs: null, alarm: false, alarmReason: '' };
  private readonly rtt: HTMLElement;
  private readonly age: HTMLElement;
  private readonly jitter: HTMLElement;
  private readonly scale: HTMLElement;
  private readonly dropped: HTMLElement;
  private readonly alarmEl: HTMLElement;

  constructor(private readonly conn: Connection) {
    const badge = el('span', { class: 'link-badge', 'data-testid': 'link-badge',
      title: 'The network to the station: round trip (its minimum), jitter, how old the shown state is (since it arrived + half the minimum round trip), the speed scale the station applies to jogs for this delay, and your motion inputs it dropped (too old / out of order; refused here)' });
    this.rtt = el('b', { 'data-testid': 'link-rtt' }, '–');
    this.jitter = el('b', { 'data-testid': 'link-jitter' }, '–');
    this.age = el('b', { 'data-testid': 'link-age' }, '–');
    this.scale = el('b', { 'data-testid': 'link-scale' }, '–');
    this.dropped = el('b', { 'data-testid': 'link-dropped' }, '–');
    badge.append('rtt ', this.rtt, ' ms · jitter ', this.jitter, ' ms', document.createElement('br'), 'state age ', this.age, ' ms · speed ×', this.scale, ' · dropped ', this.dropped);
    // Over the 3D view's top right corner, under the alarm's place: the status bar is full at
    // common widths, and anything added there pushes the E-STOP out of sight.
    document.getElementById('view')!.appendChild(badge);
    this.alarmEl = el('div', { id: 'link-alarm', 'data-testid': 'link-alarm', role: 'alert' });
    this.alarmEl.hidden = true;
    document.body.appendChild(this.alarmEl);
    // A timer, not the render loop: the alarm must rise while the page draws nothing new.
    window.setInterval(() => this.tick(), 100);
    this.tick();
  }

  /** Recomputes the age and the alarm, and refreshes the badge (10 Hz). */
  tick(now = performance.now()): void {
    const { conn, view } = this;
    const l = conn.link;
    view.sinceStateMs = conn.lastStateAt > 0 ? now - conn.lastStateAt : null;
    view.stateAgeMs = stateAgeMs(view.sinceStateMs, l?.rtt_min_ms);
    const closed = !conn.connected;
    const silent = view.sinceStateMs === null || view.sinceStateMs > ALARM_AFTER_MS;
    view.alarm = closed || silent;
    view.alarmReason = closed ? (conn.status === 'no-token' ? 'no token: not connected to the station' : 'the link to the station is closed — reconnecting; the arm is not under your control')
      : view.sinceStateMs === null ? 'connected, but no state from the station yet'
      : `no state from the station for ${fmt(view.sinceStateMs / 1000, 1)} s (over ${ALARM_AFTER_MS} ms): what you see is old`;
    put(this.rtt, l ? `${fmt(l.rtt_ms, 1)} (min ${fmt(l.rtt_min_ms, 1)})` : '–');
    put(this.jitter, l ? fmt(l.jitter_ms, 1) : '–');
    put(this.age, fmt(view.stateAgeMs, 0), view.stateAgeMs !== null && view.stateAgeMs > ALARM_AFTER_MS ? 'link-bad' : '');
    put(this.scale, l ? fmt(l.speed_scale, 2) : '–', l && l.speed_scale < 1 ? 'link-warn' : '');
    const old = l?.dropped_old ?? 0, order = l?.dropped_out_of_order ?? 0;
    put(this.dropped, `${old + order}`, old + order > 0 ? 'link-warn' : '');
    this.dropped.title = `station: ${old} too old, ${order} out of order; stale_input replies to this page: ${conn.staleInputs}` +
      (conn.lastStale ? ` (last: ${conn.lastStale})` : '');
    if (this.alarmEl.hidden === view.alarm) this.alarmEl.hidden = !view.alarm;
    const text = `LINK ALARM — ${view.alarmReason}`;
    if (view.alarm && this.alarmEl.textContent !== text) this.alarmEl.textContent = text;
  }
}
