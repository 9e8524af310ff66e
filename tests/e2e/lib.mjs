// Helpers for the browser tests and the UI benchmark: start `telearm run`, launch Debian's
// chromium through playwright-core (from web/node_modules), open the UI and wait for it.
import { spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import readline from 'node:readline';
import { fileURLToPath, pathToFileURL } from 'node:url';

export const repoRoot = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
export const webDir = process.env.TELEARM_WEB_DIR ?? path.join(repoRoot, 'web', 'dist');
export const chromiumPath = process.env.TELEARM_CHROMIUM ?? '/usr/bin/chromium';
export const chromiumArgs = ['--no-sandbox', '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--no-first-run', '--disable-default-apps'];

export async function loadPlaywright() {
  const req = createRequire(path.join(repoRoot, 'web', 'package.json'));
  const mod = await import(pathToFileURL(req.resolve('playwright-core')).href);
  return mod.default ?? mod;
}

export function telearmExe() {
  const exe = process.env.TELEARM_EXE ?? path.join(repoRoot, 'build', 'release', 'apps', 'telearm', 'telearm');
  if (!fs.existsSync(exe)) throw new Error(`telearm executable not found at ${exe} (set TELEARM_EXE)`);
  return exe;
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/**
 * Starts `telearm run --robot avrsim --port 0` (plus `extra` arguments) and resolves once it has
 * printed its URL. Returns { url, base, token, logFile, calibrationFile, stop() }. Its stdout/stderr go to
 * `${artifacts}/${name}.station.log`; the simulator's JSON lines to `${artifacts}/${name}.avrsim.jsonl`.
 * `robot`: another backend (e.g. 'sim', the firmware core in-process: no simulator, no log).
 */
export async function startStation({ name, artifacts, extra = [], timeoutMs = 30000, robot = 'avrsim' }) {
  fs.mkdirSync(artifacts, { recursive: true });
  const logFile = path.join(artifacts, `${name}.avrsim.jsonl`);
  const db = path.join(artifacts, `${name}.sqlite`);
  const calibrationFile = path.join(artifacts, `${name}.calibration.json`);
  for (const f of [logFile, db, `${db}-wal`, `${db}-shm`, calibrationFile, `${calibrationFile}.bak`]) fs.rmSync(f, { force: true });
  // The built-in calibration (never one the developer saved) and saves into the artifacts.
  const avrsim = robot === 'avrsim' ? ['--avrsim-log', logFile, '--avrsim-report-hz', '50'] : [];
  const args = ['run', '--robot', robot, '--port', '0', '--web-dir', webDir, ...avrsim,
    '--db', db, '--calibration', 'builtin', '--calibration-out', calibrationFile, ...extra];
  const out = fs.createWriteStream(path.join(artifacts, `${name}.station.log`));
  out.write(`$ ${telearmExe()} ${args.join(' ')}\n`);
  const child = spawn(telearmExe(), args, { stdio: ['pipe', 'pipe', 'pipe'] });
  child.stderr.on('data', (d) => out.write(d));
  let exited = null;
  const exitP = new Promise((r) => child.on('exit', (code, sig) => { exited = { code, sig }; out.write(`\n[exit code=${code} signal=${sig}]\n`); r(); }));
  const rl = readline.createInterface({ input: child.stdout });
  const url = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`telearm run printed no URL within ${timeoutMs} ms (see ${name}.station.log)`)), timeoutMs);
    let first = true;
    rl.on('line', (line) => {
      out.write(`[stdout] ${line}\n`);
      if (first) { first = false; clearTimeout(timer); resolve(line.trim()); }
    });
    child.on('exit', (code) => { clearTimeout(timer); reject(new Error(`telearm run exited (code ${code}) before printing its URL (see ${name}.station.log)`)); });
    child.on('error', (e) => { clearTimeout(timer); reject(e); });
  });
  const m = /^http:\/\/127\.0\.0\.1:(\d+)\/\?token=(\S+)$/.exec(url);
  if (!m) { child.kill('SIGKILL'); throw new Error(`first stdout line is not http://127.0.0.1:PORT/?token=TOKEN: ${JSON.stringify(url)}`); }
  const base = `http://127.0.0.1:${m[1]}`;
  return {
    url, base, token: m[2], logFile, calibrationFile,
    get exited() { return exited; },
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

/** The simulator's latest `pulses` line (pulse_us per channel), or null. Reads only the file's tail. */
export function lastPulses(logFile) {
  let text;
  try {
    const fd = fs.openSync(logFile, 'r');
    try {
      const size = fs.fstatSync(fd).size;
      const n = Math.min(size, 8192);
      const buf = Buffer.alloc(n);
      fs.readSync(fd, buf, 0, n, size - n);
      text = buf.toString('utf8');
    } finally { fs.closeSync(fd); }
  } catch { return null; }
  const lines = text.trimEnd().split('\n');
  for (let i = lines.length - 1; i >= 0; i--) {
    try {
      const j = JSON.parse(lines[i]);
      if (j.event === 'pulses') return { t_s: j.t_s, us: j.pulse_us ?? j.us };
    } catch { /* a partial line */ }
  }
  return null;
}

/**
 * Run as root, chromium raises its own main, IO, GPU and compositor threads to nice -8: its
 * software WebGL then outruns the station and the simulator on a busy 2-core machine, the
 * firmware's 250 ms link watchdog fires and the station goes LINK_LOST mid-test. So, as root,
 * chromium starts through setpriv without CAP_SYS_NICE and stays at the priority it was given,
 * like the station's. (Not root: it cannot raise its priority anyway.)
 */
function chromiumLauncher() {
  if (process.getuid?.() !== 0 || !fs.existsSync('/usr/bin/setpriv')) return chromiumPath;
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'telearm-chromium-'));
  const wrapper = path.join(dir, 'chromium');
  fs.writeFileSync(wrapper, `#!/bin/sh\nexec /usr/bin/setpriv --bounding-set -sys_nice --inh-caps -sys_nice -- ${JSON.stringify(chromiumPath)} "$@"\n`, { mode: 0o755 });
  process.on('exit', () => fs.rmSync(dir, { recursive: true, force: true }));
  return wrapper;
}

export async function launchBrowser() {
  const pw = await loadPlaywright();
  if (!fs.existsSync(chromiumPath)) throw new Error(`no chromium at ${chromiumPath}`);
  return pw.chromium.launch({ executablePath: chromiumLauncher(), headless: true, args: chromiumArgs });
}

/**
 * Opens the UI in a fresh context and waits for welcome + state. `initScript`: a function run in
 * the page before its own scripts (e.g. installSyntheticGamepad).
 */
export async function openUi(browser, url, { viewport = { width: 1400, height: 900 }, consoleLog = null, initScript = null } = {}) {
  const context = await browser.newContext({ viewport });
  if (initScript) await context.addInitScript(initScript);
  const page = await context.newPage();
  if (consoleLog) {
    page.on('console', (m) => { if (m.type() === 'error') consoleLog.push(`console.${m.type()}: ${m.text()}`); });
    page.on('pageerror', (e) => consoleLog.push(`pageerror: ${e.message}`));
  }
  const resp = await page.goto(url);
  if (!resp || resp.status() !== 200) throw new Error(`GET ${url} → ${resp && resp.status()}`);
  await page.waitForFunction(() => window.telearm && window.telearm.welcome && window.telearm.lastState, null, { timeout: 15000 });
  return { context, page };
}

/**
 * An init script (openUi's initScript): navigator.getGamepads returns one connected pad,
 * window.__pad, whose axes and buttons the test sets with setGamepadAxes and setGamepadButtons. Chromium headless has no gamepad.
 */
export function installSyntheticGamepad() {
  const pad = { id: 'telearm-e2e synthetic pad', index: 0, connected: true, mapping: 'standard', timestamp: 0,
    axes: [0, 0, 0, 0], buttons: Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 })), vibrationActuator: null };
  window.__pad = pad;
  Object.defineProperty(navigator, 'getGamepads', { configurable: true, value: () => [pad, null, null, null] });
}

export const setGamepadAxes = (page, axes) =>
  page.evaluate((axes) => { window.__pad.axes = axes; window.__pad.timestamp = performance.now(); }, axes);

/** Sets the synthetic pad's buttons (standard mapping index → value 0..1; pressed above 0.5), e.g. { 4: 1 } holds LB, the deadman. */
export const setGamepadButtons = (page, values) =>
  page.evaluate((values) => {
    for (const [i, v] of Object.entries(values)) window.__pad.buttons[Number(i)] = { pressed: v > 0.5, touched: v > 0, value: v };
    window.__pad.timestamp = performance.now();
  }, values);

/**
 * Every error the page showed or got: error notes of the messages panel (window.telearm.notes,
 * which keeps what the 8-line panel dropped), failed replies in the Connection's log, and the
 * console's errors and page errors (consoleLog, as openUi collects them).
 */
export async function pageErrors(page, consoleLog = []) {
  const got = await page.evaluate(() => ({
    notes: window.telearm.notes.filter((n) => n.kind === 'error').map((n) => `note: ${n.text}`),
    panel: [...document.querySelectorAll('#messages .msg.error')].map((e) => `panel: ${e.textContent}`),
    replies: window.telearm.log.filter((e) => e.reply && !e.reply.ok).map((e) => `reply to ${JSON.stringify(e.sent)}: ${e.reply.code} ${e.reply.error ?? ''}`),
  }));
  return [...got.notes, ...got.panel, ...got.replies, ...consoleLog];
}
