// Browser tests of the operator inputs on the page (ctest e2e_input, label e2e), against the real
// `telearm run --robot avrsim`: the touch layout on an emulated phone (390×844, touch, pixel ratio
// 3) with its hold-to-move deadman, joystick, z slider, twist pad and big E-STOP; the phone's
// orientation (synthetic deviceorientation events) through the station's "phone" source; the
// gamepad (a synthetic pad in the standard mapping) with its dead zones and LB deadman; the Input
// panel's controls. Touches are real touch events (CDP Input.dispatchTouchEvent), several fingers
// at once. Env: as run.mjs (TELEARM_EXE, TELEARM_E2E_ARTIFACTS, TELEARM_E2E_ONLY).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import readline from 'node:readline';
import { startStation, launchBrowser, repoRoot, webDir, installSyntheticGamepad, setGamepadAxes, setGamepadButtons, pageErrors } from './lib.mjs';

const artifacts = process.env.TELEARM_E2E_ARTIFACTS ?? path.join(repoRoot, 'build', 'e2e-artifacts');
fs.mkdirSync(artifacts, { recursive: true });
const only = process.env.TELEARM_E2E_ONLY ?? '';
let browser;

before(async () => {
  assert.ok(fs.existsSync(path.join(webDir, 'index.html')), `${webDir}/index.html missing: build the UI first (cmake target telearm_web, or npm run build in web/)`);
  browser = await launchBrowser();
});
after(async () => { await browser?.close(); });

const PHONE = { viewport: { width: 390, height: 844 }, isMobile: true, hasTouch: true, deviceScaleFactor: 3 };
const DESKTOP = { viewport: { width: 1400, height: 900 } };

/**
 * The simulated serial IMU (tests/tools/imu_sim, docs/input-imu.md) on a pty, turning slowly about
 * z: resolves with the pty's path (its only stdout line) and stop().
 */
/** The bad line the simulated IMU sends twice a second: markup, which the page must show as text. */
const IMU_MARKUP_LINE = 'Q <img src=x onerror="window.__xss=1"> 0 0 0';

async function startImuSim(log) {
  const child = spawn(imuSimExe, ['--format', 'quat', '--rate-hz', '50', '--yaw-deg-s', '5', '--garbage-every', '25', '--garbage-line', IMU_MARKUP_LINE],
    { stdio: ['ignore', 'pipe', 'pipe'] });
  const out = fs.createWriteStream(log);
  child.stderr.on('data', (d) => out.write(d));
  const exited = new Promise((r) => child.on('exit', r));
  const pty = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`telearm-imu-sim printed no pty path within 10 s (see ${log})`)), 10000);
    readline.createInterface({ input: child.stdout }).once('line', (l) => { clearTimeout(timer); resolve(l.trim()); });
    child.on('exit', (code) => { clearTimeout(timer); reject(new Error(`telearm-imu-sim exited (code ${code}) before printing its pty (see ${log})`)); });
  });
  return { pty, async stop() { child.kill('SIGTERM'); await exited; out.end(); } };
}
const imuSimExe = process.env.TELEARM_IMU_SIM ?? path.join(repoRoot, 'build', 'release', 'tests', 'tools', 'imu_sim', 'telearm-imu-sim');

/** A case with its own station and one page (contextOptions: the emulated device; imu: a simulated IMU given to the station); artifacts on failure. */
function e2e(name, fn, { timeout = 90000, contextOptions = DESKTOP, initScript = null, imu = false } = {}) {
  const slug = `input-${name.replace(/[^a-z0-9]+/gi, '-').replace(/^-|-$/g, '').toLowerCase()}`;
  const skip = only && !name.includes(only) ? `TELEARM_E2E_ONLY=${only}` : imu && !fs.existsSync(imuSimExe) ? `no telearm-imu-sim at ${imuSimExe} (set TELEARM_IMU_SIM)` : false;
  test(name, { timeout, skip }, async () => {
    const sim = imu ? await startImuSim(path.join(artifacts, `${slug}.imu-sim.log`)) : null;
    const station = await startStation({ name: slug, artifacts, extra: sim ? ['--imu', `serial:${sim.pty}`] : [] }).catch(async (e) => { await sim?.stop(); throw e; });
    const consoleLog = [];
    const context = await browser.newContext(contextOptions);
    if (initScript) await context.addInitScript(initScript);
    const page = await context.newPage();
    page.on('console', (m) => { if (m.type() === 'error') consoleLog.push(`console.error: ${m.text()}`); });
    page.on('pageerror', (e) => consoleLog.push(`pageerror: ${e.message}`));
    try {
      // 3D at half the pixel ratio: no pixels are checked, and software WebGL at 3× takes the CPU the simulator needs.
      const resp = await page.goto(`${station.url}&pr=0.5`);
      assert.equal(resp?.status(), 200, `GET ${station.url} → ${resp?.status()}`);
      await waitFor(page, () => window.telearm && window.telearm.welcome && window.telearm.lastState, null, 15000, 'welcome and a first state');
      await fn({ page, context, station, consoleLog, shot: (tag) => page.screenshot({ path: path.join(artifacts, `${slug}-${tag}.png`) }) });
    } catch (e) {
      await page.screenshot({ path: path.join(artifacts, `${slug}-failure.png`) }).catch(() => {});
      if (consoleLog.length) fs.writeFileSync(path.join(artifacts, `${slug}.console.txt`), consoleLog.join('\n') + '\n');
      throw e;
    } finally {
      await context.close().catch(() => {});
      await station.stop();
      await sim?.stop();
    }
  });
}

// ------------------------------------------------------------------ helpers
const tid = (page, id) => page.locator(`[data-testid="${id}"]`);
const state = (page) => page.evaluate(() => window.telearm.lastState);

async function waitFor(page, fn, arg, timeout = 10000, what = 'condition') {
  try {
    await page.waitForFunction(fn, arg, { timeout, polling: 10 });
  } catch (e) {
    const st = await state(page).catch(() => null);
    throw new Error(`timed out after ${timeout} ms waiting for ${what}; station ${st?.state}, mode ${st?.mode}, input ${JSON.stringify(st?.input)}\n${e.message}`);
  }
}
const waitStationState = (page, s, timeout = 10000) => waitFor(page, (s) => window.telearm.lastState?.state === s, s, timeout, `station state ${s}`);

async function arm(page) {
  await waitFor(page, () => window.telearm.lastState?.lease?.you === true, null, 5000, 'the lease (auto-take on load)');
  await waitFor(page, () => ['IDLE', 'ARMED', 'HOLD', 'MOVING'].includes(window.telearm.lastState?.state), null, 20000, 'the station ready (IDLE)');
  await tid(page, 'arm').click();
  await waitFor(page, () => ['ARMED', 'MOVING', 'HOLD'].includes(window.telearm.lastState?.state), null, 10000, 'ARMED after the Arm button');
}

async function setMode(page, mode) {
  await tid(page, `mode-${mode}`).click();
  await waitFor(page, (m) => window.telearm.lastState?.mode === m, mode, 5000, `mode ${mode}`);
}

/** Commanded and measured agree within 1° and hold still for 200 ms. */
async function waitSettled(page, timeout = 10000) {
  await page.evaluate(() => { window.__settle = { q: null, since: 0 }; });
  await waitFor(page, () => {
    const st = window.telearm.lastState, w = window.__settle;
    const ok = st.q_commanded_deg.every((q, i) => Math.abs(q - st.q_measured_deg[i]) < 1);
    const same = w.q && w.q.every((q, i) => Math.abs(q - st.q_commanded_deg[i]) < 0.05);
    if (!ok || !same) { w.q = st.q_commanded_deg.slice(); w.since = performance.now(); return false; }
    return performance.now() - w.since > 200;
  }, null, timeout, 'the arm settled');
}

const toolOf = (st) => { const f = st.frames_commanded.at(-1); return [f[3], f[7], f[11]]; };
/** The commanded tool frame's rotation (row-major 3×3). */
const rotOf = (st) => { const f = st.frames_commanded.at(-1); return [[f[0], f[1], f[2]], [f[4], f[5], f[6]], [f[8], f[9], f[10]]]; };

/**
 * A "nothing moves" check with a deadline, not a sleep: waits until the page has run `ticks` more
 * jog ticks and received `states` more states since `since`, then returns what was sent meanwhile.
 */
async function afterTicks(page, since, ticks = 12, states = 12) {
  await waitFor(page, ([t0, s0, n, m]) => window.telearm.input.jogTicks >= t0 + n && window.telearm.stateCount >= s0 + m,
    [since.ticks, since.states, ticks, states], 5000, `${ticks} jog ticks and ${states} states`);
  return page.evaluate((t0) => window.telearm.log.filter((e) => e.t > t0).map((e) => e.sent), since.t);
}
const mark = (page) => page.evaluate(() => ({ t: performance.now(), ticks: window.telearm.input.jogTicks, states: window.telearm.stateCount }));
const isMotion = (m) => ['tool_twist', 'joint_jog', 'joint_target', 'tool_pose', 'gripper'].includes(m.type);
const nonZeroTwist = (m) => m.type === 'tool_twist' && [...m.linear_mm_s, ...m.angular_deg_s].some((v) => v !== 0);

/** Real touch events through CDP: several fingers at once, each by its id. touchEnd names the fingers lifted. */
class Fingers {
  constructor(cdp) { this.cdp = cdp; this.pts = new Map(); }
  list() { return [...this.pts].map(([id, p]) => ({ id, x: p.x, y: p.y, radiusX: 4, radiusY: 4, force: 1 })); }
  async down(id, x, y) { this.pts.set(id, { x, y }); await this.cdp.send('Input.dispatchTouchEvent', { type: 'touchStart', touchPoints: this.list() }); }
  async move(id, x, y) { this.pts.set(id, { x, y }); await this.cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: this.list() }); }
  async up(id) {
    const p = this.pts.get(id);
    this.pts.delete(id);
    await this.cdp.send('Input.dispatchTouchEvent', { type: 'touchEnd', touchPoints: [{ id, x: p.x, y: p.y }] });
  }
  async upAll() { for (const id of [...this.pts.keys()]) await this.up(id); }
}

/** An element's centre and half size on the page (CSS px), scrolled into view first. */
async function centreOf(page, id) {
  await tid(page, id).scrollIntoViewIfNeeded();
  const b = await tid(page, id).boundingBox();
  assert.ok(b, `${id} has no box (hidden?)`);
  return { x: b.x + b.width / 2, y: b.y + b.height / 2, rx: b.width / 2, ry: b.height / 2 };
}

/** Waits until until(lastState, start) holds (a page function given as source), from `start`. */
const waitUntilState = (page, until, start, timeout, what) =>
  waitFor(page, `(${until.toString()})(window.telearm.lastState, ${JSON.stringify(start)})`, null, timeout, what);

// ------------------------------------------------------------------ (a) the phone layout and touch jog

e2e('phone: touch layout, the joystick jogs only with the deadman held, z slider, twist, big E-STOP', async ({ page, context, consoleLog, shot }) => {
  // The touch layout is used: the controls shown, the plots hidden, the 3D view on top.
  await waitFor(page, () => document.body.classList.contains('touch'), null, 3000, 'body.touch on a 390 px wide touch screen');
  for (const id of ['deadman', 'joystick', 'zslider', 'twist', 'phone-tilt', 'estop-big']) assert.ok(await tid(page, id).isVisible(), `${id} visible in the touch layout`);
  assert.equal(await tid(page, 'plots').isVisible(), false, 'the plots are hidden on a phone');
  const view = await page.locator('#view').boundingBox(), pad = await tid(page, 'joystick').boundingBox();
  assert.ok(view.y < pad.y && view.width >= 380, `the 3D view on top, full width: view ${JSON.stringify(view)}, joystick ${JSON.stringify(pad)}`);
  const big = await tid(page, 'estop-big').boundingBox();
  assert.ok(big.y + big.height <= 844 && big.y > 700 && big.width > 300 && big.height >= 56, `the big E-STOP at the bottom edge, large: ${JSON.stringify(big)}`);
  await shot('layout');

  const cdp = await context.newCDPSession(page);
  const f = new Fingers(cdp);
  await arm(page);
  await setMode(page, 'inverse');
  await waitSettled(page);

  // The joystick pushed without the deadman: nothing sent, nothing moves, one note says why.
  const js = await centreOf(page, 'joystick');
  let m0 = await mark(page);
  const st0 = await state(page);
  await f.down(2, js.x, js.y);
  await f.move(2, js.x, js.y - js.rx * 0.9);
  await waitFor(page, () => window.telearm.input.touch.stick[1] > 0.8, null, 3000, 'the page reads the joystick up');
  let sent = await afterTicks(page, m0);
  await f.up(2);
  assert.deepEqual(sent.filter(isMotion), [], 'joystick without the deadman: no motion message');
  assert.ok(Math.hypot(...toolOf(await state(page)).map((v, i) => v - toolOf(st0)[i])) < 0.5, 'joystick without the deadman: the tool did not move');
  assert.ok(await page.evaluate((t) => window.telearm.notes.some((n) => n.t > t && /touch: hold the HOLD TO MOVE button/.test(n.text)), m0.t), 'a note says to hold the deadman');

  /** Holds the deadman (finger 1), then deflects `control` (finger 2) by (dx, dy) of its half size until `until`; lifts both. */
  async function jog(control, dx, dy, until, what) {
    await waitSettled(page);
    const start = await state(page);
    const c = await centreOf(page, control);
    const dm = await centreOf(page, 'deadman');
    await f.down(1, dm.x, dm.y);
    await waitFor(page, () => window.telearm.input.touch.deadman, null, 2000, 'the deadman held');
    await f.down(2, c.x, c.y);
    await f.move(2, c.x + dx * c.rx, c.y + dy * c.ry);
    try {
      await waitUntilState(page, until, start, 6000, what);
    } finally {
      await f.up(2);
      await f.up(1);
    }
    // Released: a zero twist goes out and the arm comes to HOLD.
    await waitFor(page, () => { const l = window.telearm.log.filter((e) => e.sent.type === 'tool_twist').at(-1); return l && l.sent.linear_mm_s.every((v) => v === 0) && l.sent.angular_deg_s.every((v) => v === 0); },
      null, 2000, 'a zero tool_twist after the release');
    await waitStationState(page, 'HOLD', 5000);
    await waitSettled(page);
    return { start, end: await state(page) };
  }
  const moved = (r, k) => toolOf(r.end)[k] - toolOf(r.start)[k];
  // Joystick up = tool +x (base frame), left = +y; the z slider up = +z.
  let r = await jog('joystick', 0, -0.8, (st, s0) => st.frames_commanded.at(-1)[3] - s0.frames_commanded.at(-1)[3] > 8, 'deadman + joystick up: the tool +x');
  assert.ok(Math.abs(moved(r, 1)) < 4 && Math.abs(moved(r, 2)) < 4, `joystick up: y ${moved(r, 1).toFixed(1)}, z ${moved(r, 2).toFixed(1)} mm (only x expected)`);
  r = await jog('joystick', -0.8, 0, (st, s0) => st.frames_commanded.at(-1)[7] - s0.frames_commanded.at(-1)[7] > 8, 'deadman + joystick left: the tool +y');
  assert.ok(Math.abs(moved(r, 0)) < 4 && Math.abs(moved(r, 2)) < 4, `joystick left: x ${moved(r, 0).toFixed(1)}, z ${moved(r, 2).toFixed(1)} mm (only y expected)`);
  r = await jog('zslider', 0, -0.8, (st, s0) => st.frames_commanded.at(-1)[11] - s0.frames_commanded.at(-1)[11] > 8, 'deadman + z slider up: the tool +z');
  assert.ok(Math.abs(moved(r, 0)) < 4 && Math.abs(moved(r, 1)) < 4, `z slider up: x ${moved(r, 0).toFixed(1)}, y ${moved(r, 1).toFixed(1)} mm (only z expected)`);
  const released = await mark(page);
  sent = await afterTicks(page, released);
  assert.deepEqual(sent.filter(nonZeroTwist), [], 'after the release nothing more is sent');

  // Twist: the deadman held, two fingers on the pad turned 40° counter-clockwise (as seen) → the tool yaws +.
  await waitSettled(page);
  const yaw0 = rotOf(await state(page));
  const dm = await centreOf(page, 'deadman'), tw = await centreOf(page, 'twist');
  const rr = Math.min(tw.rx, tw.ry) * 0.8;
  await f.down(1, dm.x, dm.y);
  await f.down(3, tw.x - rr, tw.y);
  await f.down(4, tw.x + rr, tw.y);
  const turn = 40 * Math.PI / 180;
  for (let k = 1; k <= 4; k++) {  // counter-clockwise on screen: the right finger goes up (y down on screen)
    const a = (turn * k) / 4;
    await f.move(3, tw.x - rr * Math.cos(a), tw.y + rr * Math.sin(a));
    await f.move(4, tw.x + rr * Math.cos(a), tw.y - rr * Math.sin(a));
  }
  await waitFor(page, () => window.telearm.input.touch.twist > 0.5, null, 3000, 'the page reads a + twist');
  // The rotation about base z since the start: atan2 of the change in the tool's x axis direction.
  const yawFrom = (R0) => `((st) => { const f = st.frames_commanded.at(-1); const a0 = Math.atan2(${R0[1][0]}, ${R0[0][0]}); const a = Math.atan2(f[4], f[0]); return ((a - a0) * 180 / Math.PI + 540) % 360 - 180; })(window.telearm.lastState)`;
  try {
    await waitFor(page, `${yawFrom(yaw0)} > 5`, null, 6000, 'deadman + twist: the tool yaws + about z by 5°');
    const twists = await page.evaluate((t) => window.telearm.log.filter((e) => e.t > t && e.sent.type === 'tool_twist').map((e) => e.sent), released.t);
    assert.ok(twists.some((m) => m.angular_deg_s[2] > 0 && m.linear_mm_s.every((v) => v === 0)), `a twist with a + yaw rate only: ${JSON.stringify(twists.slice(-3))}`);
  } finally { await f.upAll(); }
  await waitStationState(page, 'HOLD', 5000);
  await shot('jogged');

  // The big E-STOP: a tap → ESTOP.
  const b = await centreOf(page, 'estop-big');
  await f.down(5, b.x, b.y);
  await f.up(5);
  await waitStationState(page, 'ESTOP', 3000);
  assert.deepEqual(await pageErrors(page, consoleLog), [], 'no errors on the page');
}, { contextOptions: PHONE });

// ------------------------------------------------------------------ (c) the gamepad

/** The reference dead zone, computed here: radial, rescaled from its edge; [up, left] of a stick as tool [x, y]. */
function expectedStick(x, y, dz = 0.15) {
  const m = Math.hypot(x, y);
  if (m <= dz) return [0, 0];
  const s = Math.min(1, (m - dz) / (1 - dz));
  return [-(y / m) * s, -(x / m) * s];
}

e2e('gamepad: the dead zone and the missing deadman move nothing; LB held jogs x/z, the triggers the gripper', async ({ page, consoleLog }) => {
  await waitFor(page, () => /connected · hold LB to jog/.test(document.querySelector('[data-testid="gamepad-status"]').textContent), null, 3000, 'the gamepad status: connected, deadman not held');
  await arm(page);
  await setMode(page, 'inverse');
  await waitSettled(page);
  const st0 = await state(page);

  // The dead zone's shape and rescaling, as the page reads the pad (no deadman: nothing is sent either way).
  for (const [x, y] of [[0.1, -0.1], [0, -0.575], [0.3, 0.4], [-0.9, -0.9]]) {
    await setGamepadAxes(page, [x, y, 0, 0]);
    const m0 = await mark(page);
    await waitFor(page, (t) => window.telearm.input.jogTicks > t + 1, m0.ticks, 2000, 'two jog ticks');
    const got = await page.evaluate(() => window.telearm.input.pad.axes.slice(0, 2));
    const want = expectedStick(x, y);
    assert.ok(Math.abs(got[0] - want[0]) < 1e-9 && Math.abs(got[1] - want[1]) < 1e-9, `stick (${x}, ${y}): page read ${got}, expected ${want}`);
  }

  // In the dead zone with LB held: nothing sent, nothing moves.
  await setGamepadAxes(page, [0.1, -0.1, 0.05, 0.12]);  // first: LB with the last, large deflection would jog for a tick
  await setGamepadButtons(page, { 4: 1 });
  await waitFor(page, () => /deadman held/.test(document.querySelector('[data-testid="gamepad-status"]').textContent), null, 2000, 'the status: deadman held');
  let m0 = await mark(page);
  let sent = await afterTicks(page, m0);
  assert.deepEqual(sent.filter(isMotion), [], 'sticks inside the dead zone (LB held): no motion message');
  // Outside the dead zone without LB: nothing sent, one note.
  await setGamepadButtons(page, { 4: 0 });
  await setGamepadAxes(page, [0, -0.8, 0, 0]);
  m0 = await mark(page);
  sent = await afterTicks(page, m0);
  assert.deepEqual(sent.filter(isMotion), [], 'stick deflected without LB: no motion message');
  assert.ok(await page.evaluate((t) => window.telearm.notes.some((n) => n.t > t && /gamepad: hold LB \(button 4, the deadman\) to jog/.test(n.text)), m0.t - 1000), 'a note says to hold LB');
  const stN = await state(page);
  assert.ok(Math.hypot(...toolOf(stN).map((v, i) => v - toolOf(st0)[i])) < 0.5, `nothing moved without the deadman: tool ${toolOf(st0).map((v) => v.toFixed(1))} → ${toolOf(stN).map((v) => v.toFixed(1))} mm, ` +
    `sent ${JSON.stringify(await page.evaluate(() => window.telearm.log.slice(-30).map((e) => e.sent.type)))}`);

  /** Holds LB and deflects the pad (axes, buttons) until `until`; then lets go of everything. */
  async function hold(axes, buttons, until, what) {
    await setGamepadAxes(page, [0, 0, 0, 0]);
    await waitSettled(page);
    const start = await state(page);
    await setGamepadButtons(page, { 4: 1, ...buttons });
    await setGamepadAxes(page, axes);
    try { await waitUntilState(page, until, start, 6000, what); } finally {
      await setGamepadAxes(page, [0, 0, 0, 0]);
      await setGamepadButtons(page, { 4: 0, 6: 0, 7: 0 });
    }
    return { start, end: await state(page) };
  }
  const moved = (r, k) => toolOf(r.end)[k] - toolOf(r.start)[k];
  let r = await hold([0, -0.8, 0, 0], {}, (st, s0) => st.frames_commanded.at(-1)[3] - s0.frames_commanded.at(-1)[3] > 8, 'LB + left stick up: the tool +x');
  assert.ok(Math.abs(moved(r, 1)) < 4 && Math.abs(moved(r, 2)) < 4, `left stick up: y ${moved(r, 1).toFixed(1)}, z ${moved(r, 2).toFixed(1)} mm (only x expected)`);
  await waitStationState(page, 'HOLD', 5000);
  r = await hold([0, 0, 0, -0.8], {}, (st, s0) => st.frames_commanded.at(-1)[11] - s0.frames_commanded.at(-1)[11] > 8, 'LB + right stick up: the tool +z');
  assert.ok(Math.abs(moved(r, 0)) < 4 && Math.abs(moved(r, 1)) < 4, `right stick up: x ${moved(r, 0).toFixed(1)}, y ${moved(r, 1).toFixed(1)} mm (only z expected)`);
  await waitStationState(page, 'HOLD', 5000);
  // Releasing LB with the stick still deflected stops at once.
  await waitSettled(page);
  const s1 = await state(page);
  await setGamepadButtons(page, { 4: 1 });
  await setGamepadAxes(page, [0, -0.8, 0, 0]);
  await waitUntilState(page, (st, s0) => st.frames_commanded.at(-1)[3] - s0.frames_commanded.at(-1)[3] > 4, s1, 6000, 'LB + stick: moving');
  await setGamepadButtons(page, { 4: 0 });
  await waitStationState(page, 'HOLD', 5000);
  await setGamepadAxes(page, [0, 0, 0, 0]);

  // The triggers: RT opens, LT closes (the gripper command, and the state's gripper_open).
  const w = await page.evaluate(() => window.telearm.welcome);
  assert.ok(w.model.gripper, 'the thesis arm has a gripper');
  await page.evaluate(() => window.telearm.send({ type: 'gripper', open: 0.5 }));
  await waitFor(page, () => Math.abs(window.telearm.lastState.gripper_open - 0.5) < 0.02, null, 5000, 'the gripper at 0.5');
  let g0 = await state(page);
  await hold([0, 0, 0, 0], { 7: 1 }, (st, s0) => st.gripper_open > s0.gripper_open + 0.2, 'LB + RT: the gripper opens');
  g0 = await state(page);
  await hold([0, 0, 0, 0], { 6: 1 }, (st, s0) => st.gripper_open < s0.gripper_open - 0.2, 'LB + LT: the gripper closes');
  m0 = await mark(page);
  await setGamepadButtons(page, { 7: 1 });  // RT without LB: nothing
  sent = await afterTicks(page, m0);
  await setGamepadButtons(page, { 7: 0 });
  assert.deepEqual(sent.filter(isMotion), [], 'RT without LB: no gripper command');
  assert.ok(g0.gripper_open > 0.6, `the gripper opened first: ${g0.gripper_open}`);
  assert.deepEqual(await pageErrors(page, consoleLog), [], 'no errors on the page');
}, { initScript: installSyntheticGamepad });

// ------------------------------------------------------------------ (b) the phone's orientation

/** The reference quaternion, computed here another way: the matrix Rz(alpha)·Rx(beta)·Ry(gamma)
 *  (W3C DeviceOrientation, intrinsic Z-X'-Y'), then its quaternion by Shepperd's method. */
function referenceQuaternion(alpha, beta, gamma) {
  const r = Math.PI / 180, [a, b, g] = [alpha * r, beta * r, gamma * r];
  const Rz = [[Math.cos(a), -Math.sin(a), 0], [Math.sin(a), Math.cos(a), 0], [0, 0, 1]];
  const Rx = [[1, 0, 0], [0, Math.cos(b), -Math.sin(b)], [0, Math.sin(b), Math.cos(b)]];
  const Ry = [[Math.cos(g), 0, Math.sin(g)], [0, 1, 0], [-Math.sin(g), 0, Math.cos(g)]];
  const mul = (A, B) => A.map((row) => B[0].map((_, j) => row.reduce((s, v, k) => s + v * B[k][j], 0)));
  const R = mul(mul(Rz, Rx), Ry);
  const t = R[0][0] + R[1][1] + R[2][2];
  let q;
  if (t > 0) { const s = 2 * Math.sqrt(1 + t); q = [s / 4, (R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s]; }
  else if (R[0][0] > R[1][1] && R[0][0] > R[2][2]) { const s = 2 * Math.sqrt(1 + R[0][0] - R[1][1] - R[2][2]); q = [(R[2][1] - R[1][2]) / s, s / 4, (R[0][1] + R[1][0]) / s, (R[0][2] + R[2][0]) / s]; }
  else if (R[1][1] > R[2][2]) { const s = 2 * Math.sqrt(1 + R[1][1] - R[0][0] - R[2][2]); q = [(R[0][2] - R[2][0]) / s, (R[0][1] + R[1][0]) / s, s / 4, (R[1][2] + R[2][1]) / s]; }
  else { const s = 2 * Math.sqrt(1 + R[2][2] - R[0][0] - R[1][1]); q = [(R[1][0] - R[0][1]) / s, (R[0][2] + R[2][0]) / s, (R[1][2] + R[2][1]) / s, s / 4]; }
  return q;
}
/** Same rotation: |q1·q2| = 1 (q and -q are one rotation). */
const sameRotation = (q1, q2) => Math.abs(q1.reduce((s, v, i) => s + v * q2[i], 0)) > 1 - 1e-9;
/** The angle (deg) between two rotation matrices. */
const rotAngleDeg = (A, B) => {
  let tr = 0;
  for (let i = 0; i < 3; i++) for (let k = 0; k < 3; k++) tr += A[k][i] * B[k][i];
  return Math.acos(Math.max(-1, Math.min(1, (tr - 1) / 2))) * 180 / Math.PI;
};

e2e('phone tilt: deviceorientation events stream input_sample with the W3C quaternion, the deadman engages the phone source and the tool turns', async ({ page, context, consoleLog, shot }) => {
  const w = await page.evaluate(() => window.telearm.welcome);
  assert.ok(w.input?.sources?.includes('phone'), `the welcome lists the phone input source: welcome.input ${JSON.stringify(w.input)}`);
  await arm(page);
  await setMode(page, 'inverse');
  await waitSettled(page);
  const f = new Fingers(await context.newCDPSession(page));
  const tap = async (id) => { const c = await centreOf(page, id); await f.down(9, c.x, c.y); await f.up(9); };
  // The sensor: a deviceorientation event every 16 ms with the angles in window.__ori.
  await page.evaluate(() => {
    window.__ori = { alpha: 30, beta: 20, gamma: -10 };
    window.__oriTimer = setInterval(() => window.dispatchEvent(new DeviceOrientationEvent('deviceorientation', { ...window.__ori, absolute: false })), 16);
  });
  await tap('phone-tilt');
  await waitFor(page, () => window.telearm.lastState.input?.source === 'phone', null, 3000, 'the phone source selected by the tilt toggle');
  assert.match(await tid(page, 'phone-tilt').innerText(), /on/);
  await waitFor(page, () => window.telearm.log.filter((e) => e.sent.type === 'input_sample').length >= 10, null, 3000, 'input_sample messages streaming');
  const samples = (n) => page.evaluate((n) => window.telearm.log.filter((e) => e.sent.type === 'input_sample').slice(-n).map((e) => e.sent), n);
  for (const s of await samples(5)) {
    assert.equal(s.source, 'phone');
    assert.equal(s.deadman, false, 'deadman not held yet');
    assert.ok(sameRotation(s.orientation_wxyz, referenceQuaternion(30, 20, -10)), `sample ${s.orientation_wxyz} vs reference ${referenceQuaternion(30, 20, -10)} for (30, 20, -10)`);
  }
  let st = await state(page);
  assert.equal(st.input.engaged, false, 'not engaged without the deadman');
  const R0 = rotOf(st);

  // The deadman held: engaged (following); turn the phone 25° about its z: the tool turns.
  const dm = await centreOf(page, 'deadman');
  await f.down(1, dm.x, dm.y);
  await waitFor(page, () => window.telearm.lastState.input?.engaged === true && ['following', 'ramping'].includes(window.telearm.lastState.input.status), null, 3000, 'engaged by the deadman');
  assert.equal((await samples(1))[0].deadman, true, 'the samples carry deadman true');
  for (let k = 1; k <= 5; k++) {  // turned over ~0.25 s, not in one step
    await page.evaluate((a) => { window.__ori.alpha = a; }, 30 + 5 * k);
    // The page's next samples carry the new angle's quaternion (the reference computed here).
    await waitFor(page, (q) => {
      const s = window.telearm.log.filter((e) => e.sent.type === 'input_sample').at(-1).sent;
      return s.deadman && Math.abs(s.orientation_wxyz.reduce((d, v, i) => d + v * q[i], 0)) > 1 - 1e-9;
    }, referenceQuaternion(30 + 5 * k, 20, -10), 1000, `a sample at alpha ${30 + 5 * k}° matching the reference quaternion`);
  }
  await waitFor(page, `(${rotAngleDeg.toString()})(${JSON.stringify(R0)}, (${rotOf.toString()})(window.telearm.lastState)) > 5`, null, 6000, 'the tool turned by more than 5° with the phone');
  await waitFor(page, () => window.telearm.lastState.input.status === 'following', null, 3000, 'status following');
  const last = (await samples(1))[0];
  assert.ok(sameRotation(last.orientation_wxyz, referenceQuaternion(55, 20, -10)), `sample ${last.orientation_wxyz} vs reference for (55, 20, -10)`);
  await shot('following');

  // Released: disengaged, and the samples say so.
  await f.up(1);
  await waitFor(page, () => window.telearm.lastState.input?.engaged === false && window.telearm.lastState.input.status === 'disengaged', null, 3000, 'disengaged on release');
  assert.equal((await samples(1))[0].deadman, false);
  // The sensor goes quiet with the deadman held: stale after 300 ms, not following.
  await f.down(1, dm.x, dm.y);
  await waitFor(page, () => window.telearm.lastState.input?.engaged === true, null, 3000, 'engaged again');
  await page.evaluate(() => clearInterval(window.__oriTimer));
  await waitFor(page, () => window.telearm.lastState.input.engaged === false && ['stale', 'disengaged'].includes(window.telearm.lastState.input.status), null, 3000, 'stale without samples');
  await f.up(1);
  // The toggle off gives the arm back to the page.
  await tap('phone-tilt');
  await waitFor(page, () => window.telearm.lastState.input?.source === 'browser', null, 3000, 'the browser source again');
  assert.deepEqual(await pageErrors(page, consoleLog), [], 'no errors on the page');
}, { contextOptions: PHONE });

// ------------------------------------------------------------------ (d) the Input panel

e2e('Input panel: every source selected, the scale set, the IMU engaged and disengaged, jogs held back for another source, no error', async ({ page, consoleLog }) => {
  const w = await page.evaluate(() => window.telearm.welcome);
  assert.deepEqual(w.input?.sources, ['browser', 'imu', 'phone'], `the welcome lists the browser, the simulated IMU and the phone: welcome.input ${JSON.stringify(w.input)}`);
  assert.ok(await tid(page, 'input-panel').isVisible());
  for (const s of w.input.sources) assert.equal(await tid(page, `input-source-${s}`).count(), 1, `a button for source ${s}`);
  await arm(page);
  await setMode(page, 'inverse');  // the IMU turns the tool: a tool mode
  await waitFor(page, () => window.telearm.lastState.input?.source === 'browser', null, 3000, 'the browser source by default');
  await waitFor(page, () => /browser/.test(document.querySelector('[data-testid="input-status"]').textContent), null, 2000, 'the status line names the source');
  assert.ok(await tid(page, 'input-engage').isDisabled(), 'no clutch for the page itself');
  const listed = await tid(page, 'input-source-list').innerText();
  for (const s of w.input.sources) assert.match(listed, new RegExp(s), `the source list names ${s}: ${listed}`);

  // The scale: the slider's value goes to the station and comes back in the state.
  const setScale = (v) => page.evaluate((v) => {
    const el = document.querySelector('[data-testid="input-scale"]');
    el.value = String(v);
    el.dispatchEvent(new Event('input', { bubbles: true }));
    el.dispatchEvent(new Event('change', { bubbles: true }));
  }, v);
  assert.equal(await tid(page, 'input-scale').getAttribute('min'), String(w.input.scale_min));
  assert.equal(await tid(page, 'input-scale').getAttribute('max'), String(w.input.scale_max));
  await setScale(0.5);
  await waitFor(page, () => Math.abs(window.telearm.lastState.input.scale - 0.5) < 1e-6, null, 3000, 'browser scale 0.5 in the state');
  await waitFor(page, () => document.querySelector('[data-testid="input-scale-val"]').textContent === '0.50', null, 2000, 'the scale read-out 0.50');

  // Every source the station has: selected by its button, shown active; a source with a clutch gets Engage/Disengage pressed.
  for (const s of w.input.sources) {
    await tid(page, `input-source-${s}`).click();
    await waitFor(page, (s) => window.telearm.lastState.input.source === s, s, 3000, `source ${s} selected`);
    await waitFor(page, (s) => document.querySelector(`[data-testid="input-source-${s}"]`).classList.contains('active'), s, 2000, `the ${s} button active`);
    const available = await page.evaluate((s) => window.telearm.lastState.input.sources.find((x) => x.name === s)?.available, s);
    if (s === 'imu') assert.ok(available, 'the simulated IMU is available (fresh samples)');
    if ((s === 'leader' || s === 'imu') && available) {
      assert.equal(await tid(page, 'input-engage').isDisabled(), false, `${s}: Engage enabled`);
      await tid(page, 'input-engage').click();
      const R0 = rotOf(await state(page));
      await waitFor(page, () => window.telearm.lastState.input.engaged === true, null, 3000, `${s} engaged`);
      // The simulated IMU turns at 5°/s about z: the engaged tool turns with it.
      await waitFor(page, `(${rotAngleDeg.toString()})(${JSON.stringify(R0)}, (${rotOf.toString()})(window.telearm.lastState)) > 1`, null, 5000, `the tool turning with the ${s}`);
      await waitFor(page, () => document.querySelector('[data-testid="input-engage"]').textContent === 'Disengage', null, 2000, 'the button offers Disengage');
      await tid(page, 'input-engage').click();
      await waitFor(page, () => window.telearm.lastState.input.engaged === false, null, 3000, `${s} disengaged`);
    }
    // The mapping choice: none for the page itself; a device source's own mappings, each one
    // chosen goes to the station and comes back in the state.
    if (s === 'browser') assert.equal(await page.locator('#input-mapping-row').isVisible(), false, 'no mapping for the page itself');
    else {
      await waitFor(page, () => !document.getElementById('input-mapping-row').hidden, null, 2000, `the mapping choice for the ${s}`);
      const values = await page.evaluate(() => [...document.querySelectorAll('[data-testid="input-mapping"] option')].map((o) => o.value));
      const want = s === 'leader' ? ['absolute', 'relative'] : ['orientation', 'tilt'];
      assert.deepEqual(values, want, `the ${s}'s mappings`);
      for (const m of [...want.slice(1), want[0]]) {
        await tid(page, 'input-mapping').selectOption(m);
        await waitFor(page, ([s, m]) => window.telearm.lastState.input.source === s && window.telearm.lastState.input.mapping === m, [s, m], 3000, `${s} mapping ${m} in the state`);
      }
    }
    if (s !== 'browser') {
      // The page's own jog is held back while another source drives: a note, nothing sent.
      const t0 = await page.evaluate(() => performance.now());
      await page.locator('#view').click({ position: { x: 5, y: 5 } });
      await page.keyboard.down('w');
      await waitFor(page, ([t0, s]) => window.telearm.notes.some((n) => n.t > t0 && n.text.startsWith(`jog: the ${s} source drives the arm`)), [t0, s], 3000, `a note that the ${s} source drives`);
      await page.keyboard.up('w');
      const sent = await page.evaluate((t0) => window.telearm.log.filter((e) => e.t > t0 && e.sent.type === 'tool_twist').length, t0);
      assert.equal(sent, 0, `${s} selected: no tool_twist sent`);
    }
  }
  await tid(page, 'input-source-browser').click();
  await waitFor(page, () => window.telearm.lastState.input.source === 'browser', null, 3000, 'back to the browser source');

  // The IMU's bad lines (markup, quoted in the device error the state carries) are counted and
  // shown as text: no element made from them, nothing run.
  await waitFor(page, () => /<img/.test(window.telearm.lastState.input.sources.find((x) => x.name === 'imu')?.last_error ?? ''), null, 5000,
    'the state carries the IMU\'s last device error, quoting its line');
  const imuErr = await page.evaluate(() => window.telearm.lastState.input.sources.find((x) => x.name === 'imu'));
  assert.ok(imuErr.errors >= 1, `errors counted: ${JSON.stringify(imuErr)}`);
  await waitFor(page, () => /errors/.test(document.querySelector('[data-testid="input-src-imu"]').textContent), null, 3000, 'the source list counts the IMU\'s errors');
  assert.match(await tid(page, 'input-src-imu').getAttribute('title'), /Q <img src=x onerror="window.__xss=1">/, 'the error, as text, in the title');
  assert.equal(await page.locator('[data-testid="input-panel"] img').count(), 0, 'no element made from the device\'s text');
  assert.equal(await page.evaluate(() => window.__xss), undefined, 'nothing of it ran');
  assert.deepEqual(await pageErrors(page, consoleLog), [], 'no errors on the page');
}, { imu: true });
