// "Virtual objects": a box, sphere or cylinder at the tool (scene items of kind object), grasp
// the nearest within reach, carry it (the 3D view draws it with the tool), release it there.
import type { App } from './app';
import type { ScenePanel } from './scene_panel';
import { $ } from './ui';
import type { StateMsg, Welcome } from './types';

export class ObjectsPanel {
  private grasped: string | null = null;

  constructor(private readonly app: App, scene: ScenePanel) {
    const addObj = (shape: 'box' | 'sphere' | 'cylinder') => () => {
      const p = scene.toolPos();
      const base = { kind: 'object' as const, shape, position_mm: p, zyx_deg: [0, 0, 0] };
      void scene.addItem(shape === 'box' ? { ...base, size_mm: [40, 40, 40] } : shape === 'sphere' ? { ...base, radius_mm: 20 } : { ...base, radius_mm: 15, height_mm: 60 });
    };
    $('add-obj-box').onclick = addObj('box');
    $('add-obj-sphere').onclick = addObj('sphere');
    $('add-obj-cylinder').onclick = addObj('cylinder');
    $('grasp').onclick = async () => { const r = await app.send({ type: 'grasp' }); if (r.ok) this.fromReply(typeof r.grasped === 'string' ? r.grasped : null); };
    $('release').onclick = async () => { const r = await app.send({ type: 'release' }); if (r.ok) this.fromReply(null); };
  }

  /** A state built before the reply can arrive after it: for a moment after a grasp or release
   *  reply, a state that disagrees with it is taken as older (it would flash the old value). */
  private replyUntil = 0;
  private fromReply(id: string | null): void {
    this.replyUntil = performance.now() + 500;
    this.setGrasped(id);
  }

  private setGrasped(id: string | null): void { this.grasped = id; $('grasped').textContent = id ?? 'none'; this.app.view.setGrasped(id); }

  /** The welcome says what is grasped already (another page may have grasped it). */
  onWelcome(w: Welcome): void {
    const g = (w as unknown as { grasped?: unknown }).grasped;
    this.setGrasped(typeof g === 'string' ? g : null);
  }

  render(st: StateMsg): void {
    if (st.grasped === undefined || st.grasped === this.grasped) { this.replyUntil = 0; return; }
    if (performance.now() < this.replyUntil) return;
    this.setGrasped(st.grasped);
  }
}
