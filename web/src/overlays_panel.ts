// "Overlays": what the 3D view draws besides the arm (DH frames, tool vectors, joint-angle
// sectors with their labels, the commanded ghost, the pose read-out, the manipulability ellipsoid).
import type { PlanView } from './plan_view';
import type { View3D } from './view3d';
import { $ } from './ui';

export class OverlaysPanel {
  private readonly labelPool: HTMLDivElement[] = [];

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
