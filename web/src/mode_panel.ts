import type { ModeMsg } from './api_types';
// "Mode & arming": the station's modes (the welcome lists them; docs/api.md: Modes), Arm, Disarm,
// Stop, and the mode/step read-out.
import type { App } from './app';
import { $ } from './ui';
import type { StateMsg, Welcome } from './types';

/** Hints for the modes the page knows; a mode the welcome adds later gets a button all the same. */
const MODE_TITLES: Record<string, string> = {
  direct: 'Joints: sliders, keys 1–6 and arrows',
  inverse: 'Tool pose; an unreachable pose is refused',
  restricted: 'Tool pose; out of reach goes to the nearest reachable pose',
  constrained: 'Restricted plus the scene\'s plane/line fixtures',
  trajectory: 'The waypoint player drives',
  planned: 'Tool pose and joint targets plan a path around the scene and run it at once (Play plans between waypoints)',
};

export class ModePanel {
  constructor(private readonly app: App) {
    this.wire();
    $('arm').onclick = () => void app.send({ type: 'arm' });
    $('disarm').onclick = () => void app.send({ type: 'disarm' });
    $('stop').onclick = () => void app.send({ type: 'stop' });
  }

  private wire(): void {
    document.querySelectorAll<HTMLButtonElement>('#mode-buttons button').forEach((b) => {
      // The mode names are the welcome's: the registry checks them (bad_message otherwise).
      b.onclick = () => void this.app.send({ type: 'mode', mode: b.dataset.mode as ModeMsg['mode'] });
    });
  }

  /** One button per mode of the welcome (the page's own five when a station lists none). */
  onWelcome(w: Welcome): void {
    if (!w.modes?.length) return;
    const box = $('mode-buttons');
    box.innerHTML = '';
    for (const m of w.modes) {
      const b = document.createElement('button');
      b.dataset.mode = m;
      b.dataset.testid = `mode-${m}`;
      b.textContent = m;
      b.title = MODE_TITLES[m] ?? m;
      box.appendChild(b);
    }
    this.wire();
  }

  render(st: StateMsg): void {
    $('mode').textContent = st.mode;
    $('step').textContent = st.step ?? '–';
    document.querySelectorAll<HTMLButtonElement>('#mode-buttons button').forEach((b) => b.classList.toggle('active', b.dataset.mode === st.mode));
  }
}
