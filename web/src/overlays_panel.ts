// "Overlays": what the 3D view draws besides the arm (DH frames, tool vectors, joint-angle
// sectors with their labels, the commanded ghost, the pose read-out, the manipulability ellipsoid).
import type { PlanView } from './plan_view';
import type { View3D } from './view3d';
import { $ } from './ui';

/** Over this round trip the commanded ghost goes on by itself; under GHOST_FAST_RTT_MS the link counts as fast again. */
export const GHOST_ON_RTT_MS = 50;
export const GHOST_FAST_RTT_MS = 40;

export class OverlaysPanel {
  private readonly labelPool: HTMLDivElement[] = [];
  /** The round trip is over GHOST_ON_RTT_MS (until it falls under GHOST_FAST_RTT_MS again). */
  private slowLink = false;

  constructor(private readonly view: View3D, planView: PlanView) {
    const ov = (id: string, f: (on: boolean) => void) => {
      const el = $<HTMLInputElement>(id);
      el.addEventListener('change', () => { f(el.checked); view.dirty = true; });
      f(el.checked);
    };
    ov('ov-frames', (on) => { view.overlays.frames = on; });
    ov('ov-vectors', (on) => { view.overlays.toolVectors = on; });
    ov('ov-sectors', (on) => { view.overlays.sectors = on; if (!on) $('labels').innerHTML = ''; });
    ov('ov-ghost', (on) => { view.overlays.ghost = on; });
    ov('ov-readout', (on) => { $('readout').hidden = !on; });
    ov('ov-ellipsoid', (on) => { planView.ellipsoidOn = on; const st = planView.lastState; if (st) planView.update(st); });
  }

  /**
   * The predictive display's default: when the round trip rises over 50 ms the commanded ghost
   * is switched on (the operator then sees where the arm is going, not only where it was). Only
   * on that rise, so an operator who turns it off on a slow link keeps it off; 40 ms to fall back
   * (a link near 50 ms does not flip it on again every report). Returns true if it switched it on.
   */
  onRtt(rttMs: number | null): boolean {
    if (rttMs === null || !Number.isFinite(rttMs)) return false;
    const wasSlow = this.slowLink;
    this.slowLink = wasSlow ? rttMs >= GHOST_FAST_RTT_MS : rttMs > GHOST_ON_RTT_MS;
    if (!this.slowLink || wasSlow) return false;
    const el = $<HTMLInputElement>('ov-ghost');
    if (el.checked) return false;
    el.checked = true;
    this.view.overlays.ghost = true;
    this.view.dirty = true;
    return true;
  }

  /** Each frame: the joint-angle labels over the view (when the sectors are on). */
  placeLabels(): void {
    const { view, labelPool } = this;
    if (!view.overlays.sectors) return;
    const box = $('labels');
    const labels = view.jointLabels;
    while (labelPool.length < labels.length) { const d = document.createElement('div'); d.className = 'jlabel'; box.appendChild(d); labelPool.push(d); }
    const w = view.renderer.domElement.clientWidth, h = view.renderer.domElement.clientHeight;
    const placed: [number, number][] = [];
    labelPool.forEach((d, i) => {
      const l = labels[i];
      if (!l) { d.style.display = 'none'; return; }
      const p = view.root.localToWorld(l.pos.clone()).project(view.camera);
      d.style.display = p.z < 1 ? '' : 'none';
      const x = ((p.x + 1) / 2) * w + 8;
      let y = ((1 - p.y) / 2) * h - 8;
      // Frames that share an origin (the spherical wrist) get their labels stacked, not overlaid.
      while (placed.some(([px, py]) => Math.abs(px - x) < 90 && Math.abs(py - y) < 15)) y += 15;
      placed.push([x, y]);
      d.style.transform = `translate(${x}px, ${y}px)`;
      if (d.textContent !== l.text) d.textContent = l.text;
    });
  }
}
