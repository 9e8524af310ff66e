// Recordings: the header's Record toggle (commanded and measured q into the station's database)
// and the "Recordings" panel: list the sessions, replay one.
import type { App } from './app';
import { $, esc, fmt } from './ui';
import type { StateMsg } from './types';

interface SessionInfo { id: number | string; started_utc?: string; samples?: number; duration_s?: number; note?: string }

export class RecordingPanel {
  constructor(app: App) {
    $('record-toggle').onclick = () => {
      const active = !!app.conn.lastState?.recording?.active;
      void app.send({ type: 'record', action: active ? 'stop' : 'start', note: 'ui' });
    };
    $('sessions').onclick = async () => {
      const r = await app.send({ type: 'sessions' });
      const ul = $('session-list');
      ul.innerHTML = '';
      const list = (r.sessions as SessionInfo[] | undefined) ?? [];
      for (const s of list) {
        const li = document.createElement('li');
        li.textContent = `#${s.id} ${s.started_utc ?? ''} ${fmt(s.duration_s, 1)} s ${s.samples ?? ''} samples ${s.note ?? ''} `;
        const b = document.createElement('button');
        b.textContent = 'replay';
        b.dataset.testid = `session-replay-${s.id}`;
        b.onclick = () => void app.send({ type: 'replay', session: Number(s.id), speed: 1 });
        li.appendChild(b);
        ul.appendChild(li);
      }
      if (!list.length) ul.innerHTML = `<li class="small">${r.ok ? 'no sessions yet' : 'error: ' + esc(String(r.error ?? r.code))}</li>`;
    };
  }

  render(st: StateMsg): void {
    const rec = !!st.recording?.active;
    $('record-toggle').textContent = rec ? `■ Stop rec (${st.recording?.session ?? ''})` : '● Record';
    $('record-toggle').classList.toggle('recording', rec);
  }
}
