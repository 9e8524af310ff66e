// Small DOM helpers and the input throttle shared by the panels.
import type { Msg } from './types';

export const $ = <T extends HTMLElement = HTMLElement>(id: string) => document.getElementById(id) as T;
export const fmt = (v: number | undefined | null, d = 1) => (v === undefined || v === null || !Number.isFinite(v) ? '–' : v.toFixed(d));
export const vec = (a: number[] | undefined, d = 1) => (a ? a.map((x) => fmt(x, d)).join(', ') : '–');

const htmlCache = new Map<string, string>();
/** Text for innerHTML: what a station relays from outside (a URDF's joint names, a device's
 *  error quoting what it sent) is shown, never parsed as markup. */
export function esc(text: string): string {
  return text.replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' })[c] as string);
}

/** Sets innerHTML only when it changed (no layout work for identical read-outs). */
export function setHtml(id: string, html: string): void {
  if (htmlCache.get(id) === html) return;
  htmlCache.set(id, html);
  $(id).innerHTML = html;
}

/** At most one message per `ms`; the latest one pending goes out when the interval ends (or on flush). */
export class Throttle {
  private last = 0;
  private pending: Msg | null = null;
  private timer = 0;
  constructor(private readonly ms: number, private readonly out: (m: Msg) => void) {}
  push(m: Msg): void {
    const now = performance.now();
    if (now - this.last >= this.ms) { this.last = now; this.pending = null; this.out(m); return; }
    this.pending = m;
    if (!this.timer) this.timer = window.setTimeout(() => this.flush(), this.ms - (now - this.last));
  }
  flush(): void {
    window.clearTimeout(this.timer); this.timer = 0;
    if (this.pending) { const m = this.pending; this.pending = null; this.last = performance.now(); this.out(m); }
  }
}
