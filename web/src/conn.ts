// The WebSocket link to the station: connect with the page's token, reconnect with backoff,
// heartbeat every 500 ms, request/reply matching by id. Only the latest state is kept. Every
// message carries the input timing envelope (docs/api.md "Inputs over a real network"): a
// strictly increasing seq and the send time on this page's clock, so the station can drop a
// motion input that arrives out of order or too old.
import type { LinkReport, Msg, Reply, SceneDoc, StateMsg, Welcome } from './types';

interface Pending { msg: Msg; entry: LogEntry; resolve: (r: Reply) => void; timer: number }

export type ConnStatus = 'connecting' | 'open' | 'disconnected' | 'no-token';

export interface LogEntry { t: number; sent: Msg; reply?: Reply; t_reply?: number }

/** The send time the envelope carries: ms on this page's clock (wall-clock based, monotonic). */
export const clientNowMs = (): number => performance.timeOrigin + performance.now();

export class Connection {
  status: ConnStatus = 'connecting';
  welcome: Welcome | null = null;
  lastState: StateMsg | null = null;
  stateCount = 0;
  lastStateAt = 0;
  leaseHolder: number | null = null;
  /** The station's latest link report for this connection (pushed after each answered ping), and when it came. */
  link: LinkReport | null = null;
  linkAt = 0;
  /** Motion inputs of this page the station dropped as stale (stale_input replies; only motion inputs get
   *  them): counted and shown in the link badge, not one note each. */
  staleInputs = 0;
  lastStale: string | null = null;
  readonly log: LogEntry[] = [];
  onWelcome: (w: Welcome) => void = () => {};
  onScene: (s: SceneDoc) => void = () => {};
  onStatus: (s: ConnStatus) => void = () => {};
  onLease: (holder: number | null) => void = () => {};
  onReply: (msg: Msg, r: Reply) => void = () => {};
  onState: (s: StateMsg) => void = () => {};
  onLink: (l: LinkReport) => void = () => {};

  private ws: WebSocket | null = null;
  private nextId = 1;
  /** The envelope's seq: one counter for the page's life, so it rises across reconnects too. */
  private nextSeq = 0;
  // Replies echo the message's "id" (docs/api.md: it is only the request's correlation id; items
  // and sessions are named by item_id / session). A caller's own id is kept, so several may be
  // in flight under one key: a FIFO per key.
  private pending = new Map<number | string, Pending[]>();
  private backoffMs = 250;
  private heartbeatTimer = 0;
  private reconnectTimer = 0;

  constructor(private readonly url: string | null) {}

  start(): void {
    if (!this.url) { this.setStatus('no-token'); return; }
    this.open();
  }

  private setStatus(s: ConnStatus): void {
    if (this.status === s) return;
    this.status = s;
    this.onStatus(s);
  }

  private open(): void {
    this.setStatus('connecting');
    let ws: WebSocket;
    try { ws = new WebSocket(this.url!); } catch { this.scheduleReconnect(); return; }
    this.ws = ws;
    ws.onopen = () => {
      this.backoffMs = 250;
      this.setStatus('open');
      this.send({ type: 'hello', api: 1 }, false);
      window.clearInterval(this.heartbeatTimer);
      this.heartbeatTimer = window.setInterval(() => this.send({ type: 'heartbeat' }, false), 500);
    };
    ws.onmessage = (ev) => this.receive(ev.data);
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.ws = null;
      window.clearInterval(this.heartbeatTimer);
      this.failPending('disconnected');
      this.setStatus('disconnected');
      this.scheduleReconnect();
    };
    ws.onerror = () => { /* onclose follows */ };
  }

  private scheduleReconnect(): void {
    window.clearTimeout(this.reconnectTimer);
    const delay = this.backoffMs * (0.8 + 0.4 * Math.random());
    this.backoffMs = Math.min(this.backoffMs * 2, 5000);
    this.reconnectTimer = window.setTimeout(() => this.open(), delay);
  }

  private failPending(why: string): void {
    for (const [id, list] of this.pending) {
      for (const p of list) {
        window.clearTimeout(p.timer);
        const r: Reply = { type: 'reply', id, ok: false, code: 'disconnected', error: why };
        p.entry.reply = r; p.entry.t_reply = performance.now();
        p.resolve(r);
      }
    }
    this.pending.clear();
  }

  private takePending(id: number | string, p?: Pending): Pending | undefined {
    const list = this.pending.get(id);
    if (!list) return undefined;
    const k = p ? list.indexOf(p) : 0;
    if (k < 0) return undefined;
    const [got] = list.splice(k, 1);
    if (!list.length) this.pending.delete(id);
    return got;
  }

  private receive(data: unknown): void {
    if (typeof data !== 'string') return;
    let m: any;
    try { m = JSON.parse(data); } catch { return; }
    switch (m.type) {
      case 'state':
        this.lastState = m as StateMsg;
        this.stateCount++;
        this.lastStateAt = performance.now();
        this.onState(this.lastState);
        if (m.lease && m.lease.holder !== this.leaseHolder) { this.leaseHolder = m.lease.holder ?? null; this.onLease(this.leaseHolder); }
        break;
      case 'welcome': {
        this.welcome = m as Welcome;
        this.onWelcome(this.welcome);
        if (m.scene) this.onScene(m.scene);
        // The answer to our `hello` (docs/api.md): it carries the hello's id.
        const p = typeof m.id === 'number' || typeof m.id === 'string' ? this.takePending(m.id) : undefined;
        if (p) {
          window.clearTimeout(p.timer);
          const r: Reply = { type: 'reply', id: m.id, ok: true };
          p.entry.reply = r; p.entry.t_reply = performance.now();
          this.onReply(p.msg, r);
          p.resolve(r);
        }
        break;
      }
      case 'estop_confirmed':
        // The e-stop's reply came when it latched; this is the device's answer. Only a failure
        // is news (the page then shows why the device did not confirm).
        if (m.ok === false) this.onReply({ type: 'estop' }, { type: 'reply', ok: false, code: 'device', error: String(m.error ?? 'the device did not confirm the e-stop') });
        break;
      case 'scene':
        if (m.scene) this.onScene(m.scene);
        break;
      case 'link':
        this.link = m as LinkReport;
        this.linkAt = performance.now();
        this.onLink(this.link);
        break;
      case 'lease':
        this.leaseHolder = m.holder ?? null;
        this.onLease(this.leaseHolder);
        break;
      case 'reply': {
        const p = typeof m.id === 'number' || typeof m.id === 'string' ? this.takePending(m.id) : undefined;
        if (m.code === 'stale_input') { this.staleInputs++; this.lastStale = String(m.error ?? ''); }
        if (p) {
          window.clearTimeout(p.timer);
          p.entry.reply = m; p.entry.t_reply = performance.now();
          this.onReply(p.msg, m);
          p.resolve(m);
        }
        break;
      }
    }
  }

  get connected(): boolean { return this.ws !== null && this.ws.readyState === WebSocket.OPEN; }

  /** Sends a message; resolves with its reply (or a synthetic failed reply on timeout/disconnect). */
  send(msg: Msg, logIt = true): Promise<Reply> {
    const own = typeof msg.id === 'string' || typeof msg.id === 'number';
    const id: number | string = own ? (msg.id as number | string) : this.nextId++;
    const full = { ...msg, id };
    return new Promise((resolve) => {
      const entry: LogEntry = { t: performance.now(), sent: full };
      if (!this.connected) {
        const r: Reply = { type: 'reply', id, ok: false, code: 'disconnected', error: 'not connected to the station' };
        entry.reply = r; entry.t_reply = entry.t;
        if (logIt) this.pushLog(entry);
        this.onReply(full, r);
        resolve(r);
        return;
      }
      if (logIt) this.pushLog(entry);
      const p: Pending = { msg: full, entry, resolve, timer: 0 };
      p.timer = window.setTimeout(() => {
        this.takePending(id, p);
        const r: Reply = { type: 'reply', id, ok: false, code: 'timeout', error: 'no reply within 5 s' };
        entry.reply = r; entry.t_reply = performance.now();
        this.onReply(full, r);
        resolve(r);
      }, 5000);
      const list = this.pending.get(id);
      if (list) list.push(p); else this.pending.set(id, [p]);
      // Stamped at the send itself: the seq in send order, the time as late as possible.
      const stamped = { ...full, seq: this.nextSeq++, t_client_ms: clientNowMs() };
      entry.sent = stamped;
      this.ws!.send(JSON.stringify(stamped));
    });
  }

  private pushLog(e: LogEntry): void {
    this.log.push(e);
    if (this.log.length > 200) this.log.splice(0, this.log.length - 200);
  }
}

/** ws(s)://HOST/ws?token=TOKEN from the page's own address, or null without a token. */
export function stationUrl(loc: Location = window.location): string | null {
  const token = new URLSearchParams(loc.search).get('token');
  if (!token) return null;
  const scheme = loc.protocol === 'https:' ? 'wss' : 'ws';
  return `${scheme}://${loc.host}/ws?token=${encodeURIComponent(token)}`;
}
