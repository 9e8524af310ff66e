// The messages panel: the station's refusals and the page's own notes, newest first. The panel
// shows the latest 8; `notes` keeps the last 500 (window.telearm.notes, for tests).
import { $ } from './ui';

export interface Note { t: number; kind: 'info' | 'error'; text: string }

export class MessagesPanel {
  readonly notes: Note[] = [];

  note(text: string, kind: 'info' | 'error' = 'info'): void {
    this.notes.push({ t: performance.now(), kind, text });
    if (this.notes.length > 500) this.notes.splice(0, this.notes.length - 500);
    const box = $('messages');
    const el = document.createElement('div');
    el.className = `msg ${kind}`;
    el.textContent = `${new Date().toLocaleTimeString()} ${text}`;
    box.prepend(el);
    while (box.childElementCount > 8) box.lastElementChild!.remove();
  }
}
