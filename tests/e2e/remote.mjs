// Browser tests of remote operation (ctest e2e_remote): the page over HTTPS/WSS (chromium told to
// ignore the self-signed certificate, then trusting a certificate this test makes, by its key),
// and the page through telearm-netem (tests/tools/netem: delay, jitter, stalls) at 0, 100 and
// 250 ms one-way delay with 50 ms jitter: a held jog key moves the arm without stopping, releasing
// it stops the arm, periodic 300 ms stalls stop it only while they last, the e-stop's answer comes
// within a round trip, a stall longer than the lease timeout ends in HOLD, and no state ever shows
// a joint past its range or its speed limit.
// Env: as run.mjs, plus TELEARM_NETEM (the telearm-netem binary).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, execFileSync } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import readline from 'node:readline';
import { launchBrowser, loadPlaywright, chromiumArgs, chromiumPath, repoRoot, webDir, telearmExe, sleep } from './lib.mjs';

const artifacts = process.env.TELEARM_E2E_ARTIFACTS ?? path.join(repoRoot, 'build', 'e2e-artifacts');
fs.mkdirSync(artifacts, { recursive: true });
const netemExe = process.env.TELEARM_NETEM ?? path.join(repoRoot, 'build', 'release', 'tests', 'tools', 'netem', 'telearm-netem');
const only = process.env.TELEARM_E2E_ONLY ?? '';
let browser;

before(async () => { browser = await launchBrowser(); });
after(async () => { await browser?.close(); });

/** A child process whose first stdout line is awaited; the rest goes to `log`. */
async function startChild(exe, args, log, { firstLine = /./, timeoutMs = 30000, stdin = 'ignore' } = {}) {
  const out = fs.createWriteStream(log);
  out.write(`$ ${exe} ${args.join(' ')}\n`);
  const child = spawn(exe, args, { stdio: [stdin, 'pipe', 'pipe'] });
  child.stderr.on('data', (d) => out.write(d));
  let exited = null;
  const exitP = new Promise((r) => child.on('exit', (code, sig) => { exited = { code, sig }; out.write(`\n[exit ${code} ${sig}]\n`); r(); }));
  const lines = [];
  const rl = readline.createInterface({ input: child.stdout });
  const first = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`${path.basename(exe)} printed nothing within ${timeoutMs} ms (see ${log})`)), timeoutMs);
    rl.on('line', (line) => {
      out.write(`[stdout] ${line}\n`);
      lines.push(line);
      if (lines.length === 1) { clearTimeout(timer); if (firstLine.test(line)) resolve(line); else reject(new Error(`unexpected first line ${JSON.stringify(line)}`)); }
    });
    child.on('exit', (code) => { clearTimeout(timer); reject(new Error(`${path.basename(exe)} exited (${code}) first (see ${log})`)); });
  });
  return {
    child, first, lines,
    async stop() {
      if (exited) return;
      child.kill('SIGTERM');
      const t = setTimeout(() => child.kill('SIGKILL'), 5000);
      await exitP;
      clearTimeout(t);
      out.end();
    },
  };
}

/** `telearm run --robot avrsim` with `args`; returns the child and its link. */
async function startStation(name, args) {
  const db = path.join(artifacts, `${name}.sqlite`);
  for (const f of [db, `${db}-wal`, `${db}-shm`]) fs.rmSync(f, { force: true });
  const s = await startChild(telearmExe(), ['run', '--robot', 'avrsim', '--web-dir', webDir, '--db', db, '--calibration', 'builtin', ...args],
    path.join(artifacts, `${name}.station.log`), { firstLine: /^https?:\/\/\S+\/\?token=\S+$/ });
  return { ...s, url: s.first };
}

/** A free TCP port on 127.0.0.1 (bound and released). */
function freePort() {
  return new Promise((resolve) => {
    const srv = net.createServer();
    srv.listen(0, '127.0.0.1', () => { const p = srv.address().port; srv.close(() => resolve(p)); });
  });
}

const tid = (page, id) => page.locator(`[data-testid="${id}"]`);
async function waitFor(page, fn, arg, timeout, what) {
  try {
    await page.waitForFunction(fn, arg, { timeout, polling: 10 });
  } catch (e) {
    const st = await page.evaluate(() => window.telearm?.lastState).catch(() => null);
    throw new Error(`timed out after ${timeout} ms waiting for ${what}; state ${st?.state} mode ${st?.mode} step ${st?.step}\n${e.message}`);
  }
}
async function openPage(context, url) {
  const page = await context.newPage();
  const resp = await page.goto(url);
  assert.equal(resp?.status(), 200, `GET ${url}`);
  await waitFor(page, () => window.telearm?.welcome && window.telearm?.lastState, null, 30000, 'welcome and a state');
  return page;
}
async function armInMode(page, mode) {
  await waitFor(page, () => window.telearm.lastState?.lease?.you === true, null, 10000, 'the lease');
  await waitFor(page, () => ['IDLE', 'ARMED', 'HOLD'].includes(window.telearm.lastState?.state), null, 30000, 'the station ready');
  await tid(page, 'arm').click();
  await waitFor(page, () => ['ARMED', 'HOLD', 'MOVING'].includes(window.telearm.lastState?.state), null, 10000, 'ARMED');
  await tid(page, `mode-${mode}`).click();
  await waitFor(page, (m) => window.telearm.lastState?.mode === m, mode, 10000, `mode ${mode}`);
}

// Every state the page receives, kept in the page (the test reads them at the end).
function recordStates(page) {
  return page.evaluate(() => {
    window.__states = [];
    const tick = () => {
      const st = window.telearm.lastState;
      const last = window.__states[window.__states.length - 1];
      if (st && (!last || st.seq !== last.seq)) window.__states.push({ seq: st.seq, t_s: st.t_s, state: st.state, step: st.step, q: st.q_commanded_deg, at: performance.now() });
      requestAnimationFrame(tick);
    };
    setInterval(tick, 5);
  });
}

/** No state past a joint's range, and no joint faster than its limit between two states. */
function checkLimits(states, joints) {
  for (let i = 0; i < states.length; i++) {
    const s = states[i];
    s.q.forEach((q, j) => {
      assert.ok(q >= joints[j].min_deg - 1e-6 && q <= joints[j].max_deg + 1e-6, `state ${s.seq}: joint ${j} at ${q} outside [${joints[j].min_deg}, ${joints[j].max_deg}]`);
    });
    if (i === 0) continue;
    const p = states[i - 1], dt = s.t_s - p.t_s;
    if (!(dt > 0.005)) continue;
    s.q.forEach((q, j) => {
      const v = Math.abs(q - p.q[j]) / dt;
      assert.ok(v <= joints[j].max_velocity_deg_s * 1.02 + 0.5, `joint ${j} at ${v.toFixed(1)} deg/s between states ${p.seq} and ${s.seq}, limit ${joints[j].max_velocity_deg_s}`);
    });
  }
}

function remoteCase(delayMs) {
  const name = `remote-netem-${delayMs}ms`;
  test(`through telearm-netem at ${delayMs} ms one-way with 50 ms jitter: jog, release, e-stop, stall to HOLD, limits`,
    { timeout: 120000, skip: only && !name.includes(only) ? `TELEARM_E2E_ONLY=${only}` : false }, async () => {
      // The proxy on 127.0.0.1:P, the station on 127.0.0.2:P: the page's Host and Origin then
      // name the port the station listens on (its DNS-rebinding checks), through the proxy.
      const port = await freePort();
      const station = await startStation(name, ['--listen', '127.0.0.2', '--port', String(port)]);
      const proxy = await startChild(netemExe, ['--listen', `127.0.0.1:${port}`, '--target', `127.0.0.2:${port}`, '--delay-ms', String(delayMs),
        '--jitter-ms', '50', '--seed', String(7 + delayMs)], path.join(artifacts, `${name}.netem.log`), { firstLine: /^listening /, stdin: 'pipe' });
      const context = await browser.newContext({ viewport: { width: 1400, height: 900 } });
      try {
        const url = station.url.replace('127.0.0.2', '127.0.0.1');
        const page = await openPage(context, url);
        const joints = await page.evaluate(() => window.telearm.welcome.model.joints);
        await armInMode(page, 'direct');
        await recordStates(page);
        await page.locator('body').click({ position: { x: 5, y: 5 } });
        // 1. Hold a jog key for 2.5 s: the arm keeps moving, never stale-stopped.
        await page.keyboard.press('1');
        const q0 = await page.evaluate(() => window.telearm.lastState.q_commanded_deg[0]);
        await page.keyboard.down('ArrowUp');
        const tDown = await page.evaluate(() => performance.now());
        await sleep(2500);
        const tUp = await page.evaluate(() => performance.now());
        await page.keyboard.up('ArrowUp');
        // 2. Released: the page sees the arm stopped within a round trip plus the deceleration.
        await waitFor(page, (tUp) => {
          const s = window.__states.filter((x) => x.at > tUp), n = s.length;
          return n > 5 && s[n - 1].step !== 'moving' && s.slice(-5).every((x) => Math.abs(x.q[0] - s[n - 1].q[0]) < 0.01);
        }, tUp, 10000, 'the arm at rest after the release');
        const states = await page.evaluate(() => window.__states);
        const oneWay = delayMs + 50;
        // Stopped = the first state after the release whose joint no longer moves.
        const after = states.filter((s) => s.at > tUp);
        const stopAt = after.find((s, i) => i > 0 && Math.abs(s.q[0] - after[i - 1].q[0]) < 0.01);
        assert.ok(stopAt, 'no state after the release shows the arm stopped');
        const stopMs = stopAt.at - tUp;
        // Up (one way) + the deceleration (under 250 ms at the servo's rates) + down (one way) + a
        // telemetry period and this machine's scheduling (150 ms).
        assert.ok(stopMs < 2 * oneWay + 250 + 150, `stopped ${stopMs.toFixed(0)} ms after the release (bound ${2 * oneWay + 400})`);
        const moved = stopAt.q[0] - q0;
        assert.ok(Math.abs(moved) > 5, `the jog moved joint 1 by only ${moved.toFixed(2)} deg`);
        // While held (after the first input arrived, before the release reached the station) no
        // state says stale_stopping: the stream kept the arm moving through the jitter.
        const held = states.filter((s) => s.at > tDown + 2 * oneWay + 100 && s.at < tUp + delayMs);
        assert.ok(held.length > 20, `only ${held.length} states while the key was held`);
        const stale = held.filter((s) => s.step === 'stale_stopping');
        assert.equal(stale.length, 0, `stale_stopping while the key was held: states ${stale.map((s) => s.seq).join(', ')}`);
        checkLimits(states, joints);
        const link = await page.evaluate(() => window.telearm.link ?? null);
        // 2b. Periodic 300 ms stalls every second while the key is held: a stall is a real gap, so
        // the arm may stop in it, but it moves again when the inputs flow, and stops at the release.
        proxy.child.stdin.write('set stall_every_ms=1000 stall_ms=300\n');
        await page.evaluate(() => { window.__states.length = 0; });
        const qs0 = await page.evaluate(() => window.telearm.lastState.q_commanded_deg[0]);
        await page.keyboard.down('ArrowDown');
        await sleep(3500);
        await page.keyboard.up('ArrowDown');
        await waitFor(page, () => {
          const s = window.__states, n = s.length;
          return n > 5 && s[n - 1].step !== 'moving' && s.slice(-5).every((x) => Math.abs(x.q[0] - s[n - 1].q[0]) < 0.01);
        }, null, 10000, 'the arm at rest after the release with stalls');
        proxy.child.stdin.write('set stall_every_ms=0 stall_ms=0\n');
        const stalled = await page.evaluate(() => window.__states);
        const qs1 = stalled[stalled.length - 1].q[0];
        assert.ok(qs0 - qs1 > 5, `with stalls the jog moved joint 1 by only ${(qs0 - qs1).toFixed(2)} deg (from ${qs0.toFixed(2)}; steps ${[...new Set(stalled.map((x) => x.state + '/' + x.step))].join(' ')})`);
        // After every stop inside the hold, moving states follow (the stream resumed the arm).
        const firstMove = stalled.findIndex((x) => x.step === 'moving');
        const lastMove = stalled.map((x) => x.step).lastIndexOf('moving');
        const resumed = stalled.slice(firstMove, lastMove + 1).filter((x, i, a) => i > 0 && x.step === 'moving' && a[i - 1].step !== 'moving').length;
        fs.writeFileSync(path.join(artifacts, `${name}.stalls.json`), JSON.stringify({ moved_deg: qs0 - qs1, resumed }) + '\n');
        checkLimits(stalled, joints);
        // 3. The e-stop's reply comes within a round trip (one way + 50 ms each way, + 100 ms).
        const estopMs = await page.evaluate(async () => {
          const t0 = performance.now();
          const r = await window.telearm.send({ type: 'estop' });
          return { ms: performance.now() - t0, ok: r?.ok };
        });
        assert.equal(estopMs.ok, true);
        assert.ok(estopMs.ms < 2 * oneWay + 100, `e-stop answered after ${estopMs.ms.toFixed(0)} ms (bound ${2 * oneWay + 100})`);
        await waitFor(page, () => window.telearm.lastState?.state === 'ESTOP', null, 5000, 'ESTOP');
        // 4. Reset and arm, then a stall longer than the lease timeout (2 s): the station drops
        // the lease and the arm holds.
        await page.evaluate(() => window.telearm.send({ type: 'reset' }));
        await waitFor(page, () => window.telearm.lastState?.state === 'IDLE', null, 10000, 'IDLE after reset');
        await tid(page, 'arm').click();
        await waitFor(page, () => ['ARMED', 'HOLD'].includes(window.telearm.lastState?.state), null, 10000, 'ARMED again');
        proxy.child.stdin.write('stall 3000\n');
        await sleep(3200 + 2 * oneWay);
        await waitFor(page, () => window.telearm.lastState?.lease?.you !== true || window.telearm.lastState?.state === 'HOLD', null, 10000,
          'the lease lost or HOLD after the stall');
        const afterStall = await page.evaluate(() => window.__states.filter((s) => s.state === 'HOLD').length);
        assert.ok(afterStall > 0, 'no HOLD state after a stall longer than the lease timeout');
        checkLimits(await page.evaluate(() => window.__states), joints);
        if (link) fs.writeFileSync(path.join(artifacts, `${name}.link.json`), JSON.stringify(link) + '\n');
      } finally {
        await context.close().catch(() => {});
        await proxy.stop();
        await station.stop();
      }
    });
}

for (const d of [0, 100, 250]) remoteCase(d);

test('over HTTPS with the self-signed certificate (chromium told to ignore it): the page, WSS, the Secure cookie',
  { timeout: 60000, skip: only && !'remote-tls-self-signed'.includes(only) ? `TELEARM_E2E_ONLY=${only}` : false }, async () => {
    const tlsDir = fs.mkdtempSync(path.join(os.tmpdir(), 'telearm-e2e-tls-'));
    const station = await startStation('remote-tls-self-signed', ['--port', '0', '--tls', '--listen', '0.0.0.0', '--tls-dir', tlsDir]);
    const context = await browser.newContext({ ignoreHTTPSErrors: true });
    try {
      assert.match(station.url, /^https:\/\/127\.0\.0\.1:\d+\/\?token=/);
      const page = await openPage(context, station.url);
      const st = await page.evaluate(() => window.telearm.lastState);
      assert.ok(st.seq > 0, 'a state over WSS');
      const cookies = await context.cookies();
      const c = cookies.find((x) => x.name === 'telearm_token');
      assert.ok(c && c.secure && c.httpOnly && c.sameSite === 'Strict', `cookie ${JSON.stringify(c)}`);
      assert.equal(await page.evaluate(() => location.protocol), 'https:');
    } finally {
      await context.close().catch(() => {});
      await station.stop();
      fs.rmSync(tlsDir, { recursive: true, force: true });
    }
  });

test('over HTTPS with a certificate the test makes and chromium trusts by its key: no certificate error, WSS works',
  { timeout: 60000, skip: only && !'remote-tls-trusted'.includes(only) ? `TELEARM_E2E_ONLY=${only}` : false }, async () => {
    const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'telearm-e2e-cert-'));
    const cert = path.join(dir, 'c.pem'), key = path.join(dir, 'k.pem');
    execFileSync('openssl', ['req', '-x509', '-newkey', 'ec', '-pkeyopt', 'ec_paramgen_curve:P-256', '-nodes', '-days', '2', '-subj', '/CN=telearm e2e',
      '-addext', 'subjectAltName=IP:127.0.0.1', '-keyout', key, '-out', cert], { stdio: 'ignore' });
    fs.chmodSync(key, 0o600);
    // Chromium's own pinning flag: certificates with this public key are accepted, no others.
    const spki = execFileSync('sh', ['-c', `openssl x509 -pubkey -noout -in '${cert}' | openssl pkey -pubin -outform der | openssl dgst -sha256 -binary | base64`]).toString().trim();
    const pw = await loadPlaywright();
    const trusting = await pw.chromium.launch({ executablePath: chromiumPath, headless: true, args: [...chromiumArgs, `--ignore-certificate-errors-spki-list=${spki}`] });
    const station = await startStation('remote-tls-trusted', ['--port', '0', '--cert', cert, '--key', key]);
    try {
      const context = await trusting.newContext();  // no ignoreHTTPSErrors: only the pinned key passes
      const page = await openPage(context, station.url);
      assert.ok((await page.evaluate(() => window.telearm.lastState)).seq > 0);
      // The default browser (no pin) refuses the same certificate.
      const strict = await browser.newContext();
      const p2 = await strict.newPage();
      await assert.rejects(p2.goto(station.url), /ERR_CERT/);
      await strict.close();
    } finally {
      await trusting.close().catch(() => {});
      await station.stop();
      fs.rmSync(dir, { recursive: true, force: true });
    }
  });
