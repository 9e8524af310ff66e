// The header's controls: the link pill and banner, the control lease (Take / Release, and the
// automatic take on load when nobody holds it), E-STOP and the deliberate two-step reset.
import type { App } from './app';
import type { ConnStatus } from './conn';
import { $ } from './ui';
import type { StateMsg } from './types';

export class ControlBar {
  private autoTakeDone = false;
  private userReleased = false;

  constructor(private readonly app: App) {
    const { conn } = app;
    conn.onStatus = (s) => this.setConnStatus(s);
    this.setConnStatus(conn.status);
    conn.onLease = () => this.updateLease();
    $('lease-take').onclick = async () => {
      this.userReleased = false;
      const r = await app.send({ type: 'lease', action: 'take' });
      if (!r.ok) app.note('someone else holds the control lease', 'error');
    };
    $('lease-release').onclick = () => { this.userReleased = true; void app.send({ type: 'lease', action: 'release' }); };
    $('estop').onclick = () => this.estop();
    $('reset').onclick = () => { $('reset-confirm').hidden = false; $('reset-cancel').hidden = false; $('reset').hidden = true; };
    $('reset-cancel').onclick = () => { $('reset-confirm').hidden = true; $('reset-cancel').hidden = true; };
    $('reset-confirm').onclick = async () => {
      $('reset-confirm').hidden = true; $('reset-cancel').hidden = true;
      const r = await app.send({ type: 'reset' });
      if (r.ok) app.note('reset: station is IDLE (arm again to move)');
    };
  }

  /** E-STOP: the button, Space and Esc (the jog input's keys) all come here. */
  estop(): void { void this.app.send({ type: 'estop' }); }

  private setConnStatus(s: ConnStatus): void {
    const el = $('conn');
    const text = { connecting: 'connecting…', open: 'connected', disconnected: 'DISCONNECTED', 'no-token': 'no token' }[s];
    el.textContent = text;
    el.className = `pill conn-${s}`;
    const banner = $('banner');
    if (s === 'open') { banner.hidden = true; this.autoTakeDone = false; }
    else {
      banner.hidden = false;
      banner.textContent = s === 'no-token'
        ? 'No token in this address: open the exact URL that `telearm run` printed (…/?token=…).'
        : s === 'disconnected' ? 'Disconnected from the station — reconnecting…' : 'Connecting to the station…';
      banner.className = `banner-${s}`;
    }
  }

  private leaseText(): string {
    const { conn } = this.app;
    const h = conn.lastState?.lease?.holder ?? conn.leaseHolder;
    const you = conn.welcome && h === conn.welcome.client;
    return h === null || h === undefined ? 'nobody' : you ? 'you' : `someone else (client ${h})`;
  }

  updateLease(): void {
    const el = $('lease-status');
    const t = this.leaseText();
    el.textContent = t;
    el.className = t === 'you' ? 'lease-you' : t === 'nobody' ? 'lease-nobody' : 'lease-other';
    document.body.classList.toggle('viewonly', t !== 'you');
    $('lease-status').title = t === 'you' ? 'You have control' : t === 'nobody' ? 'Nobody has control: press Take' : 'Another client has control: you can watch and press E-STOP';
    $('lease-take').toggleAttribute('disabled', t === 'you');
    $('lease-release').toggleAttribute('disabled', t !== 'you');
  }

  /** On every rendered state: the first one after connecting takes the lease if nobody holds it. */
  onState(st: StateMsg): void {
    const { conn } = this.app;
    if (!this.autoTakeDone && conn.connected) {
      this.autoTakeDone = true;
      if ((st.lease?.holder ?? null) === null && !this.userReleased) {
        void this.app.send({ type: 'lease', action: 'take' }).then((r) => { if (r.ok) this.app.note('took the control lease (nobody held it)'); });
      }
    }
  }

  /** The read-outs (10 Hz, and at once on a change of station state). */
  render(st: StateMsg): void {
    const inEstop = st.state === 'ESTOP' || st.state === 'LINK_LOST';
    const confirming = !$('reset-confirm').hidden;
    $('reset').hidden = !inEstop || confirming;
    if (!inEstop) { $('reset-confirm').hidden = true; $('reset-cancel').hidden = true; }
    document.body.classList.toggle('estopped', st.state === 'ESTOP');
    this.updateLease();
  }
}
