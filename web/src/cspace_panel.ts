// "C-space slice": two joints, a cell count, Slice (cspace_slice: which pairs of the two joints'
// angles collide with the scene or the arm itself, the other joints held at the commanded angles
// of that moment). The canvas shades the blocked cells, labels the axes with the joint names and
// their degree ranges, follows the commanded configuration with a dot, and draws the plan (its
// samples as a line, its waypoints as dots) projected on the two joints.
import type { App } from './app';
import { $, vec } from './ui';
import type { CspaceSlice, Plan, StateMsg, Welcome } from './types';

const MARGIN = { left: 38, right: 8, top: 8, bottom: 30 };
const BLOCKED = '#b5343a', FREE = '#1a2a22', GRID = '#2c3140', PATH = '#4cc9f0', DOT = '#ffffff';

export class CspacePanel {
  slice: CspaceSlice | null = null;
  private names: string[] = [];
  private plan: Plan | null = null;
  private map: HTMLCanvasElement | null = null;  // the cells, drawn once per slice
  private lastDot = '';

  constructor(private readonly app: App) {
    $('cs-slice').onclick = () => void this.doSlice();
    this.draw(null);
  }

  onWelcome(w: Welcome): void {
    this.names = w.model.joints.map((j) => j.name);
    for (const [id, def] of [['cs-i', 0], ['cs-j', 1]] as const) {
      const sel = $<HTMLSelectElement>(id);
      const was = sel.value;
      sel.innerHTML = '';
      this.names.forEach((n, i) => { const o = document.createElement('option'); o.value = String(i); o.textContent = `${i + 1} ${n}`; sel.appendChild(o); });
      sel.value = was !== '' && Number(was) < this.names.length ? was : String(Math.min(def, this.names.length - 1));
    }
  }

  private async doSlice(): Promise<void> {
    const i = Number($<HTMLSelectElement>('cs-i').value), j = Number($<HTMLSelectElement>('cs-j').value);
    const cellsText = $<HTMLInputElement>('cs-cells').value;
    const cells = Number(cellsText);
    if (i === j) { $('cs-status').textContent = `pick two different joints (both are ${this.names[i]})`; return; }
    if (!Number.isInteger(cells) || cells < 8 || cells > 128) { $('cs-status').textContent = `cells: expected an integer 8..128, got "${cellsText}"`; return; }
    $('cs-status').textContent = 'slicing…';
    const r = await this.app.send({ type: 'cspace_slice', joints: [i, j], cells });
    if (!r.ok) { $('cs-status').textContent = `no slice — ${r.code ?? 'error'}: ${r.error ?? ''}`; return; }
    const s = r as unknown as CspaceSlice;
    const n = s.cells;
    if (typeof s.blocked !== 'string' || s.blocked.length !== n * n) {
      $('cs-status').textContent = `the slice has ${typeof s.blocked === 'string' ? s.blocked.length : 'no'} cells, expected ${n}×${n}`;
      return;
    }
    this.slice = { joints: s.joints, names: s.names, cells: n, lo_deg: s.lo_deg, hi_deg: s.hi_deg, fixed_deg: s.fixed_deg, blocked: s.blocked, blocked_count: s.blocked_count };
    const blocked = [...s.blocked].filter((c) => c === '1').length;
    if (s.blocked_count !== undefined && s.blocked_count !== blocked) this.app.note(`cspace_slice: blocked_count ${s.blocked_count} but ${blocked} cells are '1'`, 'error');
    const cv = $<HTMLCanvasElement>('cspace');
    cv.dataset.blocked = String(blocked);
    cv.dataset.cells = String(n);
    cv.dataset.joints = s.joints.join(',');
    $('cs-status').textContent = `${blocked} of ${n * n} cells blocked; the other joints at (${vec(s.fixed_deg, 0)})°`;
    this.map = null;
    this.draw(this.app.conn.lastState);
  }

  setPlan(plan: Plan | null): void { this.plan = plan; this.draw(this.app.conn.lastState); }

  /** 10 Hz: the dot follows the commanded joints (redrawn only when it moved). */
  render(st: StateMsg): void {
    if (!this.slice) return;
    const [i, j] = this.slice.joints;
    const key = `${st.q_commanded_deg?.[i]?.toFixed(1)},${st.q_commanded_deg?.[j]?.toFixed(1)}`;
    if (key === this.lastDot) return;
    this.draw(st);
  }

  /** The plot area in the canvas's CSS pixels, and cell k's centre on each axis. */
  private geometry(cv: HTMLCanvasElement) {
    const w = cv.clientWidth || 300, h = cv.clientHeight || 300;
    return { w, h, x0: MARGIN.left, y0: MARGIN.top, pw: w - MARGIN.left - MARGIN.right, ph: h - MARGIN.top - MARGIN.bottom };
  }

  private draw(st: StateMsg | null): void {
    const cv = $<HTMLCanvasElement>('cspace');
    const g0 = this.geometry(cv);
    const dpr = window.devicePixelRatio || 1;
    if (cv.width !== Math.round(g0.w * dpr)) { cv.width = Math.round(g0.w * dpr); cv.height = Math.round(g0.h * dpr); this.map = null; }
    const g = cv.getContext('2d');
    if (!g) return;
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, g0.w, g0.h);
    const { x0, y0, pw, ph } = g0;
    Object.assign(cv.dataset, { plotX: String(x0), plotY: String(y0), plotW: String(pw), plotH: String(ph) });
    const s = this.slice;
    if (!s) {
      g.fillStyle = '#8a91a3'; g.font = '12px system-ui, sans-serif';
      g.fillText('Slice: the two joints\u2019 blocked angles', x0 + 8, y0 + ph / 2);
      return;
    }
    const n = s.cells;
    // Cells: row r is joint j's cell r from lo_j up, so row 0 is drawn at the bottom.
    if (!this.map) {
      const m = document.createElement('canvas');
      m.width = n; m.height = n;
      const mg = m.getContext('2d')!;
      const img = mg.createImageData(n, n);
      const rgb = (hex: string) => [1, 3, 5].map((k) => parseInt(hex.slice(k, k + 2), 16));
      const [b, f] = [rgb(BLOCKED), rgb(FREE)];
      for (let r = 0; r < n; r++) {
        for (let c = 0; c < n; c++) {
          const px = ((n - 1 - r) * n + c) * 4, on = s.blocked[r * n + c] === '1' ? b : f;
          img.data[px] = on[0]; img.data[px + 1] = on[1]; img.data[px + 2] = on[2]; img.data[px + 3] = 255;
        }
      }
      mg.putImageData(img, 0, 0);
      this.map = m;
    }
    g.imageSmoothingEnabled = false;
    g.drawImage(this.map, x0, y0, pw, ph);
    g.strokeStyle = GRID; g.lineWidth = 1; g.strokeRect(x0 + 0.5, y0 + 0.5, pw - 1, ph - 1);
    const [i, j] = s.joints;
    const name = (k: 0 | 1) => s.names?.[k] ?? this.names[s.joints[k]] ?? `q${s.joints[k] + 1}`;
    const X = (q: number) => x0 + ((q - s.lo_deg[0]) / (s.hi_deg[0] - s.lo_deg[0])) * pw;
    const Y = (q: number) => y0 + ph - ((q - s.lo_deg[1]) / (s.hi_deg[1] - s.lo_deg[1])) * ph;
    // Axes: names and degree ranges.
    g.fillStyle = '#c8cedc'; g.font = '11px system-ui, sans-serif';
    g.textAlign = 'left'; g.fillText(`${s.lo_deg[0].toFixed(0)}°`, x0, y0 + ph + 12);
    g.textAlign = 'right'; g.fillText(`${s.hi_deg[0].toFixed(0)}°`, x0 + pw, y0 + ph + 12);
    g.textAlign = 'center'; g.fillText(`${name(0)} (x)`, x0 + pw / 2, y0 + ph + 25);
    g.textAlign = 'right'; g.fillText(`${s.hi_deg[1].toFixed(0)}°`, x0 - 3, y0 + 10); g.fillText(`${s.lo_deg[1].toFixed(0)}°`, x0 - 3, y0 + ph);
    g.save(); g.translate(12, y0 + ph / 2); g.rotate(-Math.PI / 2); g.textAlign = 'center';
    g.fillText(`${name(1)} (y)`, 0, 0); g.restore();
    // The plan, projected on the two joints.
    let pathPoints = 0;
    const p = this.plan;
    if (p && p.samples_deg.length) {
      g.strokeStyle = PATH; g.lineWidth = 2; g.beginPath();
      p.samples_deg.forEach((q, k) => { if (k === 0) g.moveTo(X(q[i]), Y(q[j])); else g.lineTo(X(q[i]), Y(q[j])); });
      g.stroke();
      pathPoints = p.samples_deg.length;
      g.fillStyle = PATH;
      for (const q of p.waypoints_deg) { g.beginPath(); g.arc(X(q[i]), Y(q[j]), 3.5, 0, 2 * Math.PI); g.fill(); }
    }
    cv.dataset.pathPoints = String(pathPoints);
    cv.dataset.waypoints = String(p ? p.waypoints_deg.length : 0);
    // The commanded configuration, live.
    const qc = st?.q_commanded_deg;
    if (qc && Number.isFinite(qc[i]) && Number.isFinite(qc[j])) {
      const x = X(qc[i]), y = Y(qc[j]);
      g.fillStyle = DOT; g.strokeStyle = '#000'; g.lineWidth = 1.5;
      g.beginPath(); g.arc(x, y, 4.5, 0, 2 * Math.PI); g.fill(); g.stroke();
      cv.dataset.dotX = x.toFixed(1); cv.dataset.dotY = y.toFixed(1);
      this.lastDot = `${qc[i].toFixed(1)},${qc[j].toFixed(1)}`;
    }
  }
}
