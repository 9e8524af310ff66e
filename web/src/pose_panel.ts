// "Tool pose": six fields (position mm, Z-Y'-X'' deg) with "From current" and "Go to pose", and
// the gizmo on the tool in the 3D view (dragging it streams tool_pose).
import type { App } from './app';
import { $ } from './ui';
import type { StateMsg } from './types';

const poseIds = ['pose-x', 'pose-y', 'pose-z', 'pose-yaw', 'pose-pitch', 'pose-roll'];

export class PosePanel {
  private filled = false;

  /** `deselectItem`: the gizmo leaves a scene item (the scene panel's selection). */
  constructor(private readonly app: App, deselectItem: () => void) {
    const { view } = app;
    $('pose-fill').onclick = () => this.fill();
    $('pose-apply').onclick = () => {
      const v = poseIds.map((id) => Number($<HTMLInputElement>(id).value));
      if (v.some((x) => !Number.isFinite(x)) || poseIds.some((id) => $<HTMLInputElement>(id).value.trim() === '')) {
        app.note('pose: fill all six fields (or press "From current")', 'error');
        return;
      }
      app.ensureMode('tool');
      void app.send({ type: 'tool_pose', position_mm: v.slice(0, 3), zyx_deg: v.slice(3) });
    };
    for (const id of poseIds) $(id).addEventListener('keydown', (e) => { if ((e as KeyboardEvent).key === 'Enter') $('pose-apply').click(); });

    // In mode planned every tool_pose plans a path and runs it: the drag sends only where it ends.
    let plannedGoal: { position_mm: number[]; zyx_deg: number[] } | null = null;
    view.onToolDrag = (p, zyx) => {
      app.ensureMode('tool');
      const goal = { position_mm: p.map((x) => Math.round(x * 10) / 10), zyx_deg: zyx.map((x) => Math.round(x * 100) / 100) };
      if (app.currentMode() === 'planned') { plannedGoal = goal; return; }
      app.motion.push({ type: 'tool_pose', ...goal });
    };
    view.onToolDragEnd = () => {
      if (plannedGoal) { const g = plannedGoal; plannedGoal = null; void app.send({ type: 'tool_pose', ...g }); }
      app.motion.flush();
    };
    $('gizmo-tool').onclick = () => { deselectItem(); view.attachTool(app.conn.lastState); };
    $('gizmo-translate').onclick = () => view.setGizmoMode('translate');
    $('gizmo-rotate').onclick = () => { if (view.attachedTo !== 'tool') view.attachTool(app.conn.lastState); view.setGizmoMode('rotate'); };
    $('gizmo-off').onclick = () => { deselectItem(); view.detach(); };
  }

  /** The current tool pose into the fields. */
  fill(): void {
    const t = this.app.conn.lastState?.tool;
    if (!t) return;
    const v = [...t.position_mm, ...t.zyx_deg];
    poseIds.forEach((id, i) => { $<HTMLInputElement>(id).value = v[i].toFixed(1); });
  }

  /** The first tool pose fills the empty fields once. */
  onState(st: StateMsg): void {
    if (!this.filled && st.tool && poseIds.every((id) => $<HTMLInputElement>(id).value === '')) { this.filled = true; this.fill(); }
  }
}
