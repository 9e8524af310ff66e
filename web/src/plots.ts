// uPlot charts: commanded vs measured q(t) per joint over a scrolling 10 s window, and the link's
// round-trip time. Samples are appended per state; charts redraw at a few Hz (cheap at 50 Hz).
import uPlot from 'uplot';
import 'uplot/dist/uPlot.min.css';
import type { StateMsg } from './types';
import { LINK_COLORS } from './view3d';

const WINDOW_S = 10;

function hex(c: number): string { return '#' + c.toString(16).padStart(6, '0'); }

class Series {
  readonly cols: number[][];
  constructor(n: number) { this.cols = Array.from({ length: n + 1 }, () => []); }
  push(t: number, vals: (number | null | undefined)[]): void {
    this.cols[0].push(t);
    for (let i = 0; i < vals.length && i + 1 < this.cols.length; i++) this.cols[i + 1].push(vals[i] ?? NaN);
    const cut = t - WINDOW_S;
    let k = 0;
    while (k < this.cols[0].length && this.cols[0][k] < cut) k++;
    if (k > 0) for (const c of this.cols) c.splice(0, k);
  }
  clear(): void { for (const c of this.cols) c.length = 0; }
}

export class Plots {
  private joints: { plot: uPlot; data: Series }[] = [];
  private rtt: { plot: uPlot; data: Series } | null = null;
  private lastT = -Infinity;
  private lastDraw = 0;

  constructor(private readonly host: HTMLElement) {}

  setJoints(names: string[]): void {
    for (const j of this.joints) j.plot.destroy();
    this.rtt?.plot.destroy();
    this.host.innerHTML = '';
    this.joints = [];
    const width = Math.max(200, this.host.clientWidth - 8);
    names.forEach((name, i) => {
      const el = document.createElement('div');
      el.className = 'plot';
      el.dataset.testid = `plot-joint-${i}`;
      this.host.appendChild(el);
      const c = hex(LINK_COLORS[(i + 1) % LINK_COLORS.length]);
      const data = new Series(2);
      const plot = new uPlot({
        title: `${name} (°): commanded vs measured`, width, height: 110,
        legend: { show: false }, cursor: { show: false },
        scales: { x: { time: false } },
        axes: [{ stroke: '#99a', grid: { stroke: '#2a2f3a' }, size: 26, font: '10px sans-serif' }, { stroke: '#99a', grid: { stroke: '#2a2f3a' }, size: 40, font: '10px sans-serif' }],
        series: [{}, { label: 'commanded', stroke: c, dash: [6, 4], width: 1.5 }, { label: 'measured', stroke: c, width: 2 }],
      }, data.cols as uPlot.AlignedData, el);
      this.joints.push({ plot, data });
    });
    const el = document.createElement('div');
    el.className = 'plot';
    el.dataset.testid = 'plot-rtt';
    this.host.appendChild(el);
    const data = new Series(2);
    this.rtt = {
      data, plot: new uPlot({
        title: 'link RTT (ms): p50, p99', width, height: 110,
        legend: { show: false }, cursor: { show: false }, scales: { x: { time: false } },
        axes: [{ stroke: '#99a', grid: { stroke: '#2a2f3a' }, size: 26, font: '10px sans-serif' }, { stroke: '#99a', grid: { stroke: '#2a2f3a' }, size: 40, font: '10px sans-serif' }],
        series: [{}, { label: 'p50', stroke: '#06d6a0', width: 1.5 }, { label: 'p99', stroke: '#ef476f', width: 1.5 }],
      }, data.cols as uPlot.AlignedData, el),
    };
  }

  add(st: StateMsg): void {
    if (!(st.t_s > this.lastT)) { if (st.t_s < this.lastT - 1) this.reset(); else return; }
    this.lastT = st.t_s;
    this.joints.forEach((j, i) => j.data.push(st.t_s, [st.q_commanded_deg?.[i], st.q_measured_deg?.[i]]));
    this.rtt?.data.push(st.t_s, [st.link?.rtt_p50_ms, st.link?.rtt_p99_ms]);
  }

  private reset(): void { for (const j of this.joints) j.data.clear(); this.rtt?.data.clear(); this.lastT = -Infinity; }

  /** Redraws at most every `minMs`; call from the render loop when the plots are visible. */
  draw(now: number, minMs = 100): void {
    if (now - this.lastDraw < minMs) return;
    this.lastDraw = now;
    for (const j of [...this.joints, ...(this.rtt ? [this.rtt] : [])]) {
      const t = j.data.cols[0];
      if (!t.length) continue;
      const hi = t[t.length - 1];
      j.plot.batch(() => {
        j.plot.setData(j.data.cols as uPlot.AlignedData);
        j.plot.setScale('x', { min: hi - WINDOW_S, max: hi });
      });
    }
  }

  resize(): void {
    const width = Math.max(200, this.host.clientWidth - 8);
    for (const j of [...this.joints, ...(this.rtt ? [this.rtt] : [])]) j.plot.setSize({ width, height: 110 });
  }
}
