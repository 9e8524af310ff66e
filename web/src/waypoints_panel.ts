// "Waypoints": append the commanded pose (joint or task space), clear, and the player: Play at a
// speed, pause, resume, stop. The list is the station's (its reply to waypoint_add has every
// waypoint); the player's state comes with each state.
import type { App } from './app';
import { $, fmt, vec } from './ui';
import type { StateMsg } from './types';

type WaypointJson = { deg?: number[]; position_mm?: number[]; zyx_deg?: number[] };

export class WaypointsPanel {
  constructor(app: App) {
    const space = () => $<HTMLSelectElement>('wp-space').value as 'joint' | 'task';
    $('wp-add').onclick = async () => {
      const r = await app.send({ type: 'waypoint_add', space: space() });
      if (r.ok) this.renderList((r.waypoints as WaypointJson[] | undefined) ?? []);
    };
    $('wp-clear').onclick = async () => { const r = await app.send({ type: 'waypoints_clear' }); if (r.ok) this.renderList([]); };
    $('wp-play').onclick = () => void app.send({ type: 'play', speed: Number($<HTMLInputElement>('wp-speed').value), space: space() });
    $('wp-pause').onclick = () => void app.send({ type: 'pause' });
    $('wp-resume').onclick = () => void app.send({ type: 'resume' });
    $('wp-stop').onclick = () => void app.send({ type: 'stop' });
    $('wp-speed').addEventListener('input', () => { $('wp-speed-val').textContent = Number($<HTMLInputElement>('wp-speed').value).toFixed(2); });
  }

  private renderList(list: WaypointJson[]): void {
    const ol = $('wp-list');
    ol.innerHTML = '';
    list.forEach((w, i) => {
      const li = document.createElement('li');
      li.textContent = w.deg ? `q (${vec(w.deg, 0)})°` : `p (${vec(w.position_mm, 0)}) mm, zyx (${vec(w.zyx_deg, 0)})°`;
      li.dataset.testid = `wp-${i}`;
      ol.appendChild(li);
    });
  }

  render(st: StateMsg): void {
    const tr = st.trajectory;
    $('wp-state').textContent = tr ? `player ${tr.state} · ${tr.index}/${tr.count} · ×${fmt(tr.speed, 2)}` : '–';
  }
}
