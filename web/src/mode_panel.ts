import type { ModeMsg } from './api_types';
// "Mode & arming": the five modes (docs/api.md: Modes), Arm, Disarm, Stop, and the mode/step read-out.
import type { App } from './app';
import { $ } from './ui';
import type { StateMsg } from './types';

export class ModePanel {
  constructor(app: App) {
    document.querySelectorAll<HTMLButtonElement>('#mode-buttons button').forEach((b) => {
      b.onclick = () => void app.send({ type: 'mode', mode: b.dataset.mode as ModeMsg['mode'] });
    });
    $('arm').onclick = () => void app.send({ type: 'arm' });
    $('disarm').onclick = () => void app.send({ type: 'disarm' });
    $('stop').onclick = () => void app.send({ type: 'stop' });
  }

  render(st: StateMsg): void {
    $('mode').textContent = st.mode;
    $('step').textContent = st.step ?? '–';
    document.querySelectorAll<HTMLButtonElement>('#mode-buttons button').forEach((b) => b.classList.toggle('active', b.dataset.mode === st.mode));
  }
}
