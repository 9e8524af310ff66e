// The camera view (docs/web.md "Remote operation"): the station's camera relay over a second
// WebSocket (welcome.camera.url). Each binary message is one frame: a 4-byte big-endian header
// length N, N bytes of JSON {seq, width, height, capture_unix_ms, age_at_send_ms}, the JPEG.
// Each frame is acknowledged ({"ack":seq}) once it is decoded, or at once when a newer one
// replaces it undrawn: the station keeps at most 2 frames unacknowledged and skips to the
// newest, so a slow page gets fewer, newer frames instead of a growing queue.
import type { CameraInfo } from './types';
import { fmt } from './ui';

/** The relay's own socket state here, or the station's capture state (camera_status; src/telearm/camera: stopped too). */
export type CameraState = 'connecting' | 'streaming' | 'reconnecting' | 'failed' | 'stopped';

export interface FrameHeader { seq: number; width: number; height: number; capture_unix_ms?: number; age_at_send_ms?: number }

/** What the panel shows (window.telearm.camera, for tests). */
export interface CameraInfoView {
  state: CameraState; error: string | null; frames: number; fps: number; ageMs: number | null;
  last: FrameHeader | null; naturalWidth: number; naturalHeight: number; pip: boolean; reconnects: number; badFrames: number;
}

/** Splits one relay message into its header and JPEG bytes; throws with what was wrong. */
export function parseFrame(buf: ArrayBuffer): { header: FrameHeader; jpeg: Uint8Array } {
  if (buf.byteLength < 4) throw new Error(`camera frame: expected a 4-byte header length, got ${buf.byteLength} bytes`);
  const n = new DataView(buf).getUint32(0, false);
  if (4 + n > buf.byteLength) throw new Error(`camera frame: header length ${n} but only ${buf.byteLength - 4} bytes follow`);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n))) as FrameHeader;
  if (typeof header.seq !== 'number') throw new Error(`camera frame: header without a numeric "seq": ${JSON.stringify(header)}`);
  return { header, jpeg: new Uint8Array(buf, 4 + n) };
}

/** ws(s)://HOST{path}?token=TOKEN, like the /ws link (conn.ts stationUrl). */
export function cameraUrl(path: string, loc: Location = window.location): string | null {
  const token = new URLSearchParams(loc.search).get('token');
  if (!token) return null;
  const u = new URL(path, loc.href);
  u.protocol = loc.protocol === 'https:' ? 'wss:' : 'ws:';
  u.searchParams.set('token', token);
  return u.toString();
}

/** A frame to draw, with the socket it came on (its ack goes back on that one only). */
interface Frame { header: FrameHeader; jpeg: Uint8Array; ageMs: number | null; ws: WebSocket }

export class CameraPanel {
  readonly info: CameraInfoView = { state: 'connecting', error: null, frames: 0, fps: 0, ageMs: null, last: null,
    naturalWidth: 0, naturalHeight: 0, pip: false, reconnects: 0, badFrames: 0 };
  private readonly root: HTMLElement;
  private readonly img: HTMLImageElement;
  private readonly stateEl: HTMLElement;
  private readonly ageEl: HTMLElement;
  private readonly fpsEl: HTMLElement;
  private readonly pipBtn: HTMLButtonElement;
  private ws: WebSocket | null = null;
  private closed = false;
  private backoffMs = 250;
  private reconnectTimer = 0;
  private statsTimer = 0;
  private decoding = false;
  private next: Frame | null = null;
  private url: string | null = null;
  private readonly shownAt: number[] = [];
  private lastShownAt = 0;

  /** rttMinMs: the link report's minimum round trip (the frame's age adds half of it). */
  constructor(readonly camera: CameraInfo, private readonly rttMinMs: () => number | null) {
    this.root = document.createElement('div');
    this.root.id = 'camera-view';
    this.root.dataset.testid = 'camera-view';
    this.root.innerHTML = `<div class="camera-bar"><b>camera</b> <span data-testid="camera-state" class="camera-state">connecting</span>
      · age <b data-testid="camera-age">–</b> ms · <b data-testid="camera-fps">–</b> fps
      <span class="spacer"></span><button data-testid="camera-pip" title="Show the camera over the 3D view (picture in picture), or back beside it">PiP</button></div>
      <img data-testid="camera-img" alt="camera" width="${camera.width}" height="${camera.height}">`;
    this.img = this.root.querySelector('img')!;
    this.stateEl = this.root.querySelector('[data-testid="camera-state"]')!;
    this.ageEl = this.root.querySelector('[data-testid="camera-age"]')!;
    this.fpsEl = this.root.querySelector('[data-testid="camera-fps"]')!;
    this.pipBtn = this.root.querySelector('[data-testid="camera-pip"]')!;
    this.root.title = `camera ${camera.source ?? ''} (${camera.width}x${camera.height}, at most ${camera.max_fps} fps): age = the station's age at send + half the minimum round trip`;
    this.pipBtn.onclick = () => this.setPip(!this.info.pip);
    this.place();
    this.url = cameraUrl(camera.url);
    this.statsTimer = window.setInterval(() => this.updateStats(), 250);
    if (!this.url) this.setState('failed', 'no token in the page address');
    else this.open();
  }

  /** Beside the 3D view (top of the right column), or picture-in-picture over it. */
  setPip(on: boolean): void {
    this.info.pip = on;
    this.pipBtn.classList.toggle('active', on);
    this.place();
  }

  private place(): void {
    this.root.classList.toggle('pip', this.info.pip);
    const host = this.info.pip ? document.getElementById('view')! : document.getElementById('plots-col')!;
    if (this.root.parentElement !== host) host.prepend(this.root);
  }

  /** Closes the relay and removes the panel (a welcome without a camera). */
  destroy(): void {
    this.closed = true;
    window.clearTimeout(this.reconnectTimer);
    window.clearInterval(this.statsTimer);
    this.ws?.close();
    this.ws = null;
    if (this.img.src.startsWith('blob:')) URL.revokeObjectURL(this.img.src);
    this.root.remove();
  }

  private setState(s: CameraState, error: string | null = null): void {
    this.info.state = s;
    this.info.error = error;
    const text = error ? `${s}: ${error}` : s;
    if (this.stateEl.textContent !== text) this.stateEl.textContent = text;
    this.stateEl.className = `camera-state cam-${s}`;
  }

  private open(): void {
    this.setState(this.info.reconnects ? 'reconnecting' : 'connecting', this.info.error);
    let ws: WebSocket;
    try { ws = new WebSocket(this.url!); } catch (e) { this.setState('reconnecting', String(e)); this.scheduleReconnect(); return; }
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    ws.onopen = () => { this.backoffMs = 250; };
    ws.onmessage = (ev) => this.receive(ws, ev.data);
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      this.next = null;
      if (this.closed) return;
      this.setState('reconnecting', ev.reason || `the camera link closed (code ${ev.code})`);
      this.scheduleReconnect();
    };
    ws.onerror = () => { /* onclose follows */ };
  }

  private scheduleReconnect(): void {
    window.clearTimeout(this.reconnectTimer);
    const delay = this.backoffMs * (0.8 + 0.4 * Math.random());
    this.backoffMs = Math.min(this.backoffMs * 2, 5000);
    this.info.reconnects++;
    this.reconnectTimer = window.setTimeout(() => this.open(), delay);
  }

  private ack(f: Frame): void {
    if (f.ws === this.ws && f.ws.readyState === WebSocket.OPEN) f.ws.send(JSON.stringify({ ack: f.header.seq }));
  }

  private receive(ws: WebSocket, data: unknown): void {
    if (typeof data === 'string') {
      let m: { type?: string; state?: string; error?: string | null };
      try { m = JSON.parse(data); } catch { return; }
      if (m.type === 'camera_status' && typeof m.state === 'string') {
        const known = ['streaming', 'connecting', 'reconnecting', 'failed', 'stopped'].includes(m.state);
        this.setState((known ? m.state : 'failed') as CameraState, known ? m.error ?? null : `unknown camera state "${m.state}"${m.error ? ': ' + m.error : ''}`);
      }
      return;
    }
    if (!(data instanceof ArrayBuffer)) return;
    let f: { header: FrameHeader; jpeg: Uint8Array };
    try { f = parseFrame(data); } catch (e) {
      this.info.badFrames++;
      this.setState(this.info.state, (e as Error).message);
      return;
    }
    // The age when it arrived: the station's age at send + the station → page half of the round trip.
    const rttMin = this.rttMinMs();
    const ageMs = typeof f.header.age_at_send_ms === 'number' ? f.header.age_at_send_ms + (rttMin !== null ? rttMin / 2 : 0) : null;
    const frame: Frame = { header: f.header, jpeg: f.jpeg, ageMs, ws };
    if (this.decoding) {
      // Still drawing the previous one: keep only the newest, and let the station send on.
      if (this.next) this.ack(this.next);
      this.next = frame;
      return;
    }
    this.show(frame);
  }

  private show(f: Frame): void {
    this.decoding = true;
    const url = URL.createObjectURL(new Blob([f.jpeg as BlobPart], { type: 'image/jpeg' }));
    const prev = this.img.src;
    const done = (ok: boolean) => {
      this.decoding = false;
      this.ack(f);
      if (ok) {
        if (prev.startsWith('blob:')) URL.revokeObjectURL(prev);
        this.info.frames++;
        this.info.last = f.header;
        this.info.ageMs = f.ageMs;
        this.info.naturalWidth = this.img.naturalWidth;
        this.info.naturalHeight = this.img.naturalHeight;
        this.shownAt.push(performance.now());
        if (this.info.state !== 'streaming' || this.info.error) this.setState('streaming');
        this.ageEl.textContent = fmt(f.ageMs, 0);
      } else {
        URL.revokeObjectURL(url);
        this.info.badFrames++;
        this.setState(this.info.state, `frame ${f.header.seq} is not a decodable JPEG`);
      }
      const n = this.next;
      this.next = null;
      if (n) this.show(n);
    };
    this.img.onload = () => done(true);
    this.img.onerror = () => done(false);
    this.img.src = url;
  }

  /** Frames drawn over the last second; a picture that stopped changing is marked (its age shown is that frame's). */
  private updateStats(): void {
    const now = performance.now();
    const last = this.shownAt.length ? this.shownAt[this.shownAt.length - 1] : this.lastShownAt;
    while (this.shownAt.length && now - this.shownAt[0] > 1000) this.lastShownAt = this.shownAt.shift()!;
    this.info.fps = this.shownAt.length;
    const t = String(this.info.fps);
    if (this.fpsEl.textContent !== t) this.fpsEl.textContent = t;
    const stalled = this.info.frames > 0 && now - last > 1000;
    this.ageEl.classList.toggle('cam-stalled', stalled);
    this.ageEl.title = stalled ? `no new frame for ${fmt((now - last) / 1000, 1)} s: the picture is older than this` : '';
  }
}
