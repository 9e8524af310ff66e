// What every panel gets: the connection, the 3D view, sending, notes and the mode switch that
// operator inputs need.
import type { Connection } from './conn';
import type { View3D } from './view3d';
import { Throttle } from './ui';
import type { Msg, Reply } from './types';

export class App {
  /** Joint and tool inputs at ~30 Hz (sliders, gizmo drags). */
  readonly motion: Throttle;
  private modeRequest: { mode: string; at: number } | null = null;

  constructor(readonly conn: Connection, readonly view: View3D, readonly note: (text: string, kind?: 'info' | 'error') => void) {
    this.motion = new Throttle(33, (m) => void this.send(m));
  }

  /** Sends; a refusal shows in the messages panel (Connection.onReply); resolves with the reply. */
  send(msg: Msg): Promise<Reply> { return this.conn.send(msg); }

  currentMode(): string { return this.conn.lastState?.mode ?? ''; }

  /** Mode switching for inputs: joint inputs need `direct`; tool inputs from `direct` go to `inverse`. */
  ensureMode(kind: 'joint' | 'tool'): void {
    const m = this.currentMode();
    const want = kind === 'joint' ? (m !== 'direct' ? 'direct' : null) : (m === 'direct' || m === '' ? 'inverse' : null);
    if (!want) return;
    if (this.modeRequest && this.modeRequest.mode === want && performance.now() - this.modeRequest.at < 500) return;
    this.modeRequest = { mode: want, at: performance.now() };
    this.note(`mode → ${want} (for ${kind} input)`);
    void this.send({ type: 'mode', mode: want });
  }
}
