// Browser tests of the telearm UI against the real `telearm run --robot avrsim` (ctest label e2e).
// Each case starts its own station on a free port and kills it afterwards. Needs web/dist (the
// telearm_web build target), web/node_modules (playwright-core) and /usr/bin/chromium.
// Env: TELEARM_EXE (the telearm binary), TELEARM_E2E_ARTIFACTS (screenshots and logs),
// TELEARM_E2E_ONLY (a substring: run only the cases whose name contains it).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { startStation, launchBrowser, openUi, lastPulses, sleep, repoRoot, webDir, installSyntheticGamepad, setGamepadAxes, setGamepadButtons, pageErrors } from './lib.mjs';
import { pointsToSurface } from './mesh_distance.mjs';

const artifacts = process.env.TELEARM_E2E_ARTIFACTS ?? path.join(repoRoot, 'build', 'e2e-artifacts');
fs.mkdirSync(artifacts, { recursive: true });
const only = process.env.TELEARM_E2E_ONLY ?? '';
const T0 = Date.now();
const step = (what) => { if (process.env.TELEARM_E2E_VERBOSE) console.log(`# ${((Date.now() - T0) / 1000).toFixed(1)} s: ${what}`); };
let browser;

before(async () => {
  assert.ok(fs.existsSync(path.join(webDir, 'index.html')), `${webDir}/index.html missing: build the UI first (cmake target telearm_web, or npm run build in web/)`);
  browser = await launchBrowser();
});
after(async () => { await browser?.close(); });

/**
 * A keep-out sphere placed with the scene panel as a user does it: "+ sphere", then its centre and
 * radius fields, all in one turn of the page (each edit builds on the station's last push, so a
 * push landing between two of them would undo the first); waits for the scene to hold it there
 * (to the 0.1 mm the fields show). Returns its id.
 */
async function placeSphereWithPanel(page, centre, radius, what) {
  await tid(page, 'add-sphere').click();
  await waitFor(page, () => window.telearm.scene.items.some((i) => i.kind === 'keep_out_sphere'), null, 5000, 'the sphere in a scene push');
  const id = await page.evaluate(() => window.telearm.scene.items.find((i) => i.kind === 'keep_out_sphere').id);
  await page.evaluate(([id, fields]) => {
    for (const [k, v] of fields) {
      const el = document.querySelector(`[data-testid="scene-${k}-${id}"]`);
      el.focus();
      el.value = v.toFixed(1);
      el.dispatchEvent(new Event('change', { bubbles: true }));
      el.blur();
    }
  }, [id, [['x', centre[0]], ['y', centre[1]], ['z', centre[2]], ['radius', radius]]]);
  await waitFor(page, ([id, c, r]) => {
    const s = window.telearm.scene.items.find((i) => i.id === id);
    return s && Math.hypot(...s.center_mm.map((v, i) => v - c[i])) < 0.2 && Math.abs(s.radius_mm - r) < 0.2;
  }, [id, centre.map((v) => Number(v.toFixed(1))), Number(radius.toFixed(1))], 5000, what);
  return id;
}

/**
 * A test case with its own station; screenshots and console errors go to the artifacts folder.
 * `stationArgs`: extra `telearm run` arguments (an array, or a function called when the case
 * runs, so that skipped cases prepare nothing); `robot`: the backend (default avrsim); `skip`: false
 * or the reason the case cannot run here.
 */
function e2e(name, fn, { timeout = 60000, stationArgs = [], robot = 'avrsim', skip = false } = {}) {
  const slug = name.replace(/[^a-z0-9]+/gi, '-').replace(/^-|-$/g, '').toLowerCase();
  test(name, { timeout, skip: only && !name.includes(only) ? `TELEARM_E2E_ONLY=${only}` : skip }, async () => {
    const extra = typeof stationArgs === 'function' ? stationArgs() : stationArgs;
    const station = await startStation({ name: slug, artifacts, extra, robot });
    const pages = [];
    const consoleLog = [];
    const open = async (url = station.url, opts = {}) => { const r = await openUi(browser, url, { consoleLog, ...opts }); pages.push(r.page); return r; };
    try {
      await fn({ station, open, consoleLog, shot: (page, tag) => page.screenshot({ path: path.join(artifacts, `${slug}${tag ? '-' + tag : ''}.png`) }) });
    } catch (e) {
      for (const [i, p] of pages.entries()) await p.screenshot({ path: path.join(artifacts, `${slug}-failure-${i}.png`) }).catch(() => {});
      if (consoleLog.length) fs.writeFileSync(path.join(artifacts, `${slug}.console.txt`), consoleLog.join('\n') + '\n');
      throw e;
    } finally {
      for (const p of pages) await p.context().close().catch(() => {});
      await station.stop();
    }
  });
}

// ------------------------------------------------------------------ page helpers
const tid = (page, id) => page.locator(`[data-testid="${id}"]`);
const state = (page) => page.evaluate(() => window.telearm.lastState);

async function waitFor(page, fn, arg, timeout = 10000, what = 'condition') {
  try {
    await page.waitForFunction(fn, arg, { timeout, polling: 10 });
  } catch (e) {
    const st = await state(page).catch(() => null);
    throw new Error(`timed out after ${timeout} ms waiting for ${what}; station state ${st?.state}, mode ${st?.mode}, step ${st?.step}, device ${st?.device?.status}, ` +
      `link ${JSON.stringify(st?.link)}\n${e.message}`);
  }
}
const waitStationState = (page, s, timeout = 10000) =>
  waitFor(page, (s) => window.telearm.lastState?.state === s, s, timeout, `station state ${s}`);
const waitLeaseYou = (page) => waitFor(page, () => window.telearm.lastState?.lease?.you === true, null, 5000, 'the lease (auto-take on load)');

async function arm(page) {
  step('arm');
  await waitLeaseYou(page);
  // The simulator boots and the station handshakes first (CONNECTING → IDLE).
  await waitFor(page, () => ['IDLE', 'ARMED', 'HOLD', 'MOVING'].includes(window.telearm.lastState?.state), null, 20000, 'the station ready (IDLE)');
  await tid(page, 'arm').click();
  await waitFor(page, () => ['ARMED', 'MOVING', 'HOLD'].includes(window.telearm.lastState?.state), null, 10000, 'ARMED after the Arm button');
}

async function setMode(page, mode) {
  await tid(page, `mode-${mode}`).click();
  await waitFor(page, (m) => window.telearm.lastState?.mode === m, mode, 5000, `mode ${mode}`);
}

/** Commanded and measured agree within 1° (and with `target`, if given) and hold still for 200 ms. */
async function waitSettled(page, target = null, timeout = 10000) {
  await page.evaluate(() => { window.__settle = { q: null, since: 0 }; });
  await page.waitForFunction((target) => {
    const st = window.telearm.lastState;
    if (!st) return false;
    const ok = st.q_commanded_deg.every((q, i) => Math.abs(q - st.q_measured_deg[i]) < 1 && (!target || Math.abs(q - target[i]) < 0.5));
    const w = window.__settle;
    const same = w.q && w.q.every((q, i) => Math.abs(q - st.q_commanded_deg[i]) < 0.05);
    if (!ok || !same) { w.q = st.q_commanded_deg.slice(); w.since = performance.now(); return false; }
    return performance.now() - w.since > 200;
  }, target, { timeout, polling: 20 }).catch(async (e) => {
    const st = await state(page).catch(() => null);
    throw new Error(`not settled${target ? ' at ' + target.map((v) => v.toFixed(1)) : ''} within ${timeout} ms: station ${st?.state}, mode ${st?.mode}, step ${st?.step}, ` +
      `q commanded ${st?.q_commanded_deg?.map((v) => v.toFixed(1))}, measured ${st?.q_measured_deg?.map((v) => v.toFixed(1))}\n${e.message}`);
  });
}

async function jointTarget(page, deg) {
  step(`joint_target ${deg.map((v) => v.toFixed(0))}`);
  const r = await page.evaluate((deg) => window.telearm.send({ type: 'joint_target', deg }), deg);
  assert.ok(r.ok, `joint_target ${JSON.stringify(deg)}: ${r.code} ${r.error}`);
  await waitSettled(page, deg);
}

/** Home plus small per-joint offsets (keeps every servo of the thesis calibration in 0..180). */
function nearHome(welcome, offsets) {
  return welcome.model.joints.map((j) => {
    const o = offsets[j.name] ?? 0;
    return Math.min(j.max_deg, Math.max(j.min_deg, j.home_deg + o));
  });
}
// A and B: the arm reaching forward and low, swung ±30° about the base axis (tool ~100 mm apart).
const OFFSETS_A = { base: 30, shoulder: -35, elbow: 30, wrist_pitch: -30, tool_roll: 0 };
const OFFSETS_B = { base: -30, shoulder: -35, elbow: 30, wrist_pitch: -30, tool_roll: 10 };
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
const toolPoint = (st) => { const f = st.frames_measured?.at(-1); return f ? [f[3], f[7], f[11]] : st.tool.position_mm; };

/** Types a pose into the six fields and presses "Go to pose" (one round trip to the page). */
async function enterPose(page, p, zyx) {
  await page.evaluate(([v]) => {
    ['pose-x', 'pose-y', 'pose-z', 'pose-yaw', 'pose-pitch', 'pose-roll'].forEach((id, i) => {
      const el = document.querySelector(`[data-testid="${id}"]`);
      el.value = v[i].toFixed(2);
      el.dispatchEvent(new Event('input', { bubbles: true }));
      el.dispatchEvent(new Event('change', { bubbles: true }));
    });
    document.querySelector('[data-testid="pose-apply"]').click();
  }, [[...p, ...zyx]]);
}

/** Angle interpolation along the short way round (degrees). */
const lerpDeg = (a, b, f) => { let d = ((b - a + 540) % 360) - 180; return a + d * f; };

// ------------------------------------------------------------------ cases

e2e('token: no token or a wrong token gets 401 and no UI', async ({ station, shot }) => {
  const context = await browser.newContext();
  try {
    const page = await context.newPage();
    for (const url of [`${station.base}/`, `${station.base}/?token=wrong${station.token}`, `${station.base}/index.html?token=x`]) {
      const resp = await page.goto(url);
      assert.equal(resp.status(), 401, `${url} → ${resp.status()}`);
      assert.equal(await page.locator('[data-testid="estop"]').count(), 0, `${url}: the UI must not load`);
      assert.equal(await page.evaluate(() => typeof window.telearm), 'undefined');
    }
    await shot(page, '401');
    const wsStatus = await new Promise((resolve) => {
      const req = http.get(`${station.base}/ws?token=wrong`, { headers: { Connection: 'Upgrade', Upgrade: 'websocket', 'Sec-WebSocket-Version': '13',
        'Sec-WebSocket-Key': 'dGhlIHNhbXBsZSBub25jZQ==', Origin: station.base } }, (res) => { res.resume(); resolve(res.statusCode); });
      req.on('upgrade', (res, sock) => { sock.destroy(); resolve(res.statusCode); });
      req.on('error', (e) => resolve(String(e)));
    });
    assert.equal(wsStatus, 401, `/ws with a wrong token → ${wsStatus}`);
    // and the right token loads it
    const ok = await page.goto(station.url);
    assert.equal(ok.status(), 200);
  } finally { await context.close(); }
});

e2e('canvas renders the arm (screenshot is not one colour)', async ({ open, shot }) => {
  const { page } = await open();
  await waitFor(page, () => window.telearm.fps > 0, null, 5000, 'a first fps figure');
  // Joint-angle sectors carry the model's joint names and measured angles, one per actuated
  // joint: thesis-5dof's locked q4 row and the flange-to-tool step have none.
  await tid(page, 'ov-sectors').check();
  const names = await page.evaluate(() => window.telearm.welcome.model.joints.map((j) => j.name));
  await waitFor(page, (n) => [...document.querySelectorAll('#labels .jlabel')].filter((d) => d.style.display !== 'none').length === n, names.length, 5000, 'one sector label per joint');
  const texts = await page.evaluate(() => [...document.querySelectorAll('#labels .jlabel')].filter((d) => d.style.display !== 'none').map((d) => d.textContent));
  const st = await state(page);
  names.forEach((n, i) => {
    const t = texts.find((x) => x.startsWith(n + ' '));
    assert.ok(t, `no sector label for ${n}: ${JSON.stringify(texts)}`);
    assert.ok(Math.abs(parseFloat(t.slice(n.length + 1)) - st.q_measured_deg[i]) < 2, `${t} vs measured ${st.q_measured_deg[i]}`);
  });
  await tid(page, 'ov-sectors').uncheck();
  await sleep(500);
  await shot(page, 'page');
  await tid(page, 'view3d').screenshot({ path: path.join(artifacts, 'canvas-renders-the-arm-canvas.png') });
  const stats = await page.evaluate(() => {
    const src = document.querySelector('[data-testid="view3d"]');
    const c = document.createElement('canvas');
    c.width = 200; c.height = 150;
    const g = c.getContext('2d');
    g.drawImage(src, 0, 0, c.width, c.height);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4) colours.add((d[i] >> 3) << 10 | (d[i + 1] >> 3) << 5 | (d[i + 2] >> 3));
    return { colours: colours.size, w: src.width, h: src.height };
  });
  assert.ok(stats.w > 100 && stats.h > 100, `canvas ${stats.w}×${stats.h}`);
  assert.ok(stats.colours > 20, `the canvas shows ${stats.colours} distinct colours (blank?)`);
});

e2e('joint slider i changes servo i\'s measured pulse within 1 s', async ({ station, open, shot }) => {
  const { page } = await open();
  const welcome = await page.evaluate(() => window.telearm.welcome);
  const cal = await page.evaluate(() => window.telearm.send({ type: 'calibration_get' }));
  assert.ok(cal.ok, `calibration_get: ${cal.error}`);
  await arm(page);
  await setMode(page, 'direct');
  await waitSettled(page);
  const results = [];
  for (let i = 0; i < welcome.model.joints.length; i++) {
    const cj = cal.calibration?.joints?.[i];
    const channel = cj ? cj.servo_channel : i;
    if (channel === null || channel === undefined || channel < 0) continue; // a virtual joint without a servo
    const st = await state(page);
    const before = lastPulses(station.logFile);
    assert.ok(before && Number.isFinite(before.us[channel]), `no pulses for channel ${channel} in ${station.logFile}`);
    const q = st.q_commanded_deg[i];
    const delta = q + 12 <= welcome.model.joints[i].max_deg ? 12 : -12;
    // Drag: a few input events like a hand on the slider, then the final value.
    const slider = tid(page, `joint-slider-${i}`);
    const t0 = Date.now();
    for (const f of [0.25, 0.5, 0.75, 1]) {
      await slider.evaluate((el, v) => { el.value = String(v); el.dispatchEvent(new Event('input', { bubbles: true })); }, q + delta * f);
      await sleep(15);
    }
    await slider.evaluate((el) => el.dispatchEvent(new Event('change', { bubbles: true })));
    let moved = null;
    while (Date.now() - t0 < 1000) {
      const now = lastPulses(station.logFile);
      if (now && Math.abs(now.us[channel] - before.us[channel]) > 5) { moved = { dt: Date.now() - t0, from: before.us[channel], to: now.us[channel] }; break; }
      await sleep(10);
    }
    if (!moved) {
      const why = await page.evaluate(() => ({ last: window.telearm.log.filter((e) => e.sent.type === 'joint_target').slice(-2).map((e) => [e.sent.deg, e.reply]),
        st: (({ state, mode, step, q_commanded_deg, q_measured_deg, device }) => ({ state, mode, step, q_commanded_deg, q_measured_deg, device }))(window.telearm.lastState) }));
      assert.fail(`joint ${i} (${welcome.model.joints[i].name}) slider ${q.toFixed(1)} → ${(q + delta).toFixed(1)}°: servo channel ${channel} pulse stayed at ${before.us[channel]} µs for 1 s; ${JSON.stringify(why)}`);
    }
    results.push(`joint ${i} → ch ${channel}: ${moved.from.toFixed(0)} → ${moved.to.toFixed(0)} µs after ${moved.dt} ms`);
    await waitSettled(page);
  }
  fs.writeFileSync(path.join(artifacts, 'joint-slider-pulses.txt'), results.join('\n') + '\n');
  assert.ok(results.length >= 4, `only ${results.length} joints have servos`);
  await shot(page, 'after');
});

e2e('numeric pose entry moves the tool there (within 2 mm)', async ({ open, shot }) => {
  const { page } = await open();
  const welcome = await page.evaluate(() => window.telearm.welcome);
  await arm(page);
  await setMode(page, 'direct');
  // A reachable target: the tool pose at configuration B; then start from A.
  await jointTarget(page, nearHome(welcome, OFFSETS_B));
  const target = (await state(page)).tool;
  await jointTarget(page, nearHome(welcome, OFFSETS_A));
  const start = toolPoint(await state(page));
  assert.ok(dist(start, target.position_mm) > 20, 'A and B should be apart');
  await setMode(page, 'inverse');
  await enterPose(page, target.position_mm, target.zyx_deg);
  await waitFor(page, (p) => {
    const f = window.telearm.lastState.frames_measured?.at(-1);
    const x = f ? [f[3], f[7], f[11]] : window.telearm.lastState.tool.position_mm;
    return Math.hypot(x[0] - p[0], x[1] - p[1], x[2] - p[2]) < 2 && Math.hypot(...window.telearm.lastState.tool.position_mm.map((v, i) => v - p[i])) < 2;
  }, target.position_mm, 10000, `tool within 2 mm of ${target.position_mm.map((v) => v.toFixed(1))}`);
  await shot(page, 'arrived');
});

e2e('a keep-out sphere across the path keeps the tool outside', async ({ open, shot }) => {
  const { page } = await open();
  const welcome = await page.evaluate(() => window.telearm.welcome);
  await arm(page);
  await setMode(page, 'direct');
  await jointTarget(page, nearHome(welcome, OFFSETS_B));
  const B = (await state(page)).tool;
  await jointTarget(page, nearHome(welcome, OFFSETS_A));
  const A = (await state(page)).tool;
  step('A and B recorded');
  const mid = A.position_mm.map((v, i) => (v + B.position_mm[i]) / 2);
  const radius = Math.max(10, Math.min(25, dist(A.position_mm, B.position_mm) / 5));
  // Place the sphere with the UI: "+ sphere", then its fields.
  const id = await placeSphereWithPanel(page, mid, radius, 'the sphere at the midpoint');
  step('sphere placed');
  await shot(page, 'sphere');
  // Sample the measured tool point during the whole crossing.
  await page.evaluate(() => {
    window.__samples = [];
    window.__steps = new Set();
    window.__sampler = setInterval(() => { const st = window.telearm.lastState; const f = st.frames_measured?.at(-1); window.__samples.push(f ? [f[3], f[7], f[11]] : st.tool.position_mm); window.__steps.add(st.step); }, 10);
  });
  await setMode(page, 'restricted');
  // 1. Drag the gizmo's centre handle from the tool towards B's place on screen (crosses the sphere).
  await tid(page, 'gizmo-tool').click();
  await tid(page, 'gizmo-translate').click();
  await sleep(200);
  const [s0, s1] = await page.evaluate(([a, b]) => [window.telearm.toScreen(a), window.telearm.toScreen(b)], [toolPoint(await state(page)), B.position_mm]);
  await page.mouse.move(s0[0], s0[1]);
  await sleep(100);
  await page.mouse.down();
  for (let k = 1; k <= 20; k++) { await page.mouse.move(s0[0] + ((s1[0] - s0[0]) * k) / 20, s0[1] + ((s1[1] - s0[1]) * k) / 20); await sleep(30); }
  await page.mouse.up();
  const dragged = await page.evaluate(() => window.telearm.log.filter((e) => e.sent.type === 'tool_pose').length);
  step(`gizmo drag sent ${dragged} tool_pose`);
  assert.ok(dragged >= 3, `the gizmo drag sent ${dragged} tool_pose messages`);
  await sleep(1500);
  // 2. Then a pose sequence typed into the fields, A → B through the sphere.
  const steps = 12;
  for (let k = 1; k <= steps; k++) {
    const p = A.position_mm.map((v, i) => v + ((B.position_mm[i] - v) * k) / steps);
    await enterPose(page, p, A.zyx_deg.map((v, i) => lerpDeg(v, B.zyx_deg[i], k / steps)));
    await sleep(120);
  }
  step('pose sequence sent');
  await sleep(2500);
  const { samples, steps: seen } = await page.evaluate(() => { clearInterval(window.__sampler); return { samples: window.__samples, steps: [...window.__steps] }; });
  await shot(page, 'after');
  const c = mid;
  const minD = Math.min(...samples.map((p) => dist(p, c)));
  const end = samples.at(-1);
  // Progress along A→B (mm): the tool really went towards the sphere, it did not just sit still.
  const ab = B.position_mm.map((v, i) => v - A.position_mm[i]);
  const abLen = Math.hypot(...ab);
  const progress = Math.max(...samples.map((p) => p.reduce((acc, v, i) => acc + (v - A.position_mm[i]) * ab[i], 0) / abLen));
  const report = { A: A.position_mm, B: B.position_mm, centre: c, radius, min_distance_to_centre_mm: minD, progress_mm: progress, path_mm: abLen, end, steps_seen: seen, samples: samples.length };
  fs.writeFileSync(path.join(artifacts, 'keep-out-sphere.json'), JSON.stringify(report, null, 1) + '\n');
  assert.ok(samples.length > 100, `only ${samples.length} samples`);
  assert.ok(minD >= radius - 0.5, `the tool came within ${minD.toFixed(2)} mm of the sphere's centre (radius ${radius.toFixed(1)} mm)`);
  // It went up to the sphere (stopped at it, or around it): at least a third of the way, i.e. next to the sphere.
  assert.ok(progress > abLen / 2 - radius - 40, `the tool hardly moved towards the sphere: ${progress.toFixed(1)} of ${abLen.toFixed(1)} mm; steps ${seen}`);
}, { timeout: 90000 });

// ------------------------------------------------------------------ planning views (issue 15)
// The Planning panel, the IK branch ghosts, the C-space slice and the clearance read-out against
// the real station's planner: a keep-out sphere where the joint-space straight line from A to B
// puts the tool (configuration M, half way), a plan around it, the branches of B's pose, a slice
// of the first two joints, Execute. What the page draws is checked against the station's own
// replies and state (the log and lastState), not against the page's read-outs.
const OFFSETS_M = { base: 0, shoulder: -35, elbow: 30, wrist_pitch: -30, tool_roll: 5 };

/** Fills an <input> the way typing does (value, input, change). */
async function fill(page, id, v) {
  await page.evaluate(([id, v]) => {
    const el = document.querySelector(`[data-testid="${id}"]`);
    el.value = String(v);
    el.dispatchEvent(new Event('input', { bubbles: true }));
    el.dispatchEvent(new Event('change', { bubbles: true }));
  }, [id, v]);
}

/** The latest reply the page's own connection got to a message of `type` (from window.telearm.log). */
const lastReply = (page, type) => page.evaluate((type) => window.telearm.log.filter((e) => e.sent.type === type && e.reply).at(-1)?.reply ?? null, type);

e2e('planning views: plan around a keep-out sphere, preview, IK branch ghosts, C-space slice, Execute, clearance', async ({ station, open, consoleLog, shot }) => {
  // 3D at half the pixel ratio (as the clean tour): the preview redraws the view 30 times a second,
  // and software WebGL at full size takes the CPU the simulator needs (its link watchdog fired once
  // in a full e2e run on a busy 2-core machine). The checks here read no 3D pixels.
  const { page } = await open(`${station.url}&pr=0.5`);
  const welcome = await page.evaluate(() => window.telearm.welcome);
  assert.ok(welcome.planning?.algorithms?.includes('rrt_connect'), `welcome.planning: ${JSON.stringify(welcome.planning)}`);
  assert.ok(welcome.modes?.includes('planned'), `welcome.modes: ${JSON.stringify(welcome.modes)}`);
  assert.equal(await tid(page, 'plan-execute').isDisabled(), true, 'Execute is disabled without a plan');
  await arm(page);
  await setMode(page, 'direct');
  const qA = nearHome(welcome, OFFSETS_A), qB = nearHome(welcome, OFFSETS_B), qM = nearHome(welcome, OFFSETS_M);
  await jointTarget(page, qB);
  const B = (await state(page)).tool;
  await jointTarget(page, qM);
  const M = (await state(page)).tool;
  const centre = M.position_mm;
  await jointTarget(page, qA);
  const radius = 25;
  assert.ok(dist(toolPoint(await state(page)), centre) > radius + 40, 'A is clear of the sphere to come');

  // The sphere, placed with the scene panel ("+ sphere", then its fields).
  step('sphere');
  const id = await placeSphereWithPanel(page, centre, radius, 'the sphere at M\'s tool point');

  // Clearance: the page's line and read-out are the state's pair and distance.
  await waitFor(page, () => {
    const c = window.telearm.lastState?.clearance;
    return c && document.querySelector('[data-testid="clearance"]').dataset.distanceMm === c.distance_mm.toFixed(1) && window.telearm.planView.clearance.shown;
  }, null, 5000, 'the clearance read-out showing the state\'s distance');
  {
    const [st, pv, text] = await page.evaluate(() => [window.telearm.lastState, window.telearm.planView, document.querySelector('[data-testid="clearance-mm"]').textContent]);
    assert.equal(text, `${st.clearance.distance_mm.toFixed(1)} mm`);
    assert.ok(maxAbsDiff(pv.clearance.a, st.clearance.point_a_mm) < 0.01 && maxAbsDiff(pv.clearance.b, st.clearance.point_b_mm) < 0.01,
      `drawn pair ${JSON.stringify(pv.clearance)} vs the state's ${JSON.stringify(st.clearance)}`);
    assert.ok(Math.abs(dist(st.clearance.point_a_mm, st.clearance.point_b_mm) - st.clearance.distance_mm) < 0.5, `the pair is ${st.clearance.distance_mm} mm apart: ${JSON.stringify(st.clearance)}`);
    const p = welcome.planning;
    const band = st.clearance.distance_mm <= p.stop_at_mm ? 'stop' : st.clearance.distance_mm < p.slow_within_mm ? 'slow' : 'clear';
    assert.equal(pv.clearance.band, band, `distance ${st.clearance.distance_mm} mm`);
  }

  // Branches of B's pose: one ghost per IK solution, each ghost's tool on B's point.
  step('branches');
  await enterPoseFields(page, B.position_mm, B.zyx_deg);
  await tid(page, 'plan-branches').click();
  await waitFor(page, () => Number(document.querySelector('[data-testid="branch-list"]').dataset.count) >= 2 && window.telearm.planView.ghosts >= 2, null, 10000, 'two or more branch ghosts');
  const branchesReply = await lastReply(page, 'ik_branches');
  assert.ok(branchesReply.ok, JSON.stringify(branchesReply));
  const pv1 = await page.evaluate(() => window.telearm.planView);
  assert.equal(pv1.ghosts, branchesReply.branches.length);
  assert.equal(pv1.ghostsFree, branchesReply.branches.filter((b) => b.free).length);
  pv1.ghostTools.forEach((t, k) => assert.ok(dist(t, B.position_mm) < 1, `branch ${k} ghost's tool at ${t.map((v) => v.toFixed(1))}, the pose at ${B.position_mm.map((v) => v.toFixed(1))}`));
  // Pick the free branch nearest to qB: it becomes the joint goal, and the arm does not move.
  const free = branchesReply.branches.map((b, k) => ({ k, b, d: maxAbsDiff(b.joints_deg, qB) })).filter((x) => x.b.free).sort((a, b) => a.d - b.d);
  assert.ok(free.length >= 1 && free[0].d < 1, `no free branch at qB: ${JSON.stringify(branchesReply.branches)}`);
  await tid(page, 'plan-goal-sliders').click();
  await tid(page, `branch-use-${free[0].k}`).click();
  const goal = await page.evaluate((n) => [...Array(n).keys()].map((i) => Number(document.querySelector(`[data-testid="plan-joint-${i}"]`).value)), qB.length);
  assert.ok(maxAbsDiff(goal, free[0].b.joints_deg) < 0.01, `goal ${goal} vs the branch ${free[0].b.joints_deg}`);
  assert.equal(await tid(page, 'plan-goal').inputValue(), 'joints');
  assert.ok(maxAbsDiff((await state(page)).q_commanded_deg, qA) < 0.05, 'picking a branch moved the arm');
  await shot(page, 'branches');

  // Plan: the tool path around the sphere, drawn, and the ghost on the station's samples.
  step('plan');
  await tid(page, 'plan-algorithm').selectOption('rrt_connect');
  await fill(page, 'plan-budget', 2);
  await fill(page, 'plan-seed', 7);
  await tid(page, 'plan-plan').click();
  await waitFor(page, () => document.querySelector('[data-testid="plan-status"]').dataset.planId, null, 15000, 'a plan in the panel');
  const planReply = await lastReply(page, 'plan');
  assert.ok(planReply.ok, JSON.stringify(planReply));
  const plan = planReply.plan;
  const sent = await page.evaluate(() => window.telearm.log.filter((e) => e.sent.type === 'plan').at(-1).sent);
  assert.deepEqual({ algorithm: sent.algorithm, time_budget_s: sent.time_budget_s, seed: sent.seed }, { algorithm: 'rrt_connect', time_budget_s: 2, seed: 7 });
  assert.ok(maxAbsDiff(sent.joints_deg, goal) < 1e-9);
  assert.ok(maxAbsDiff(plan.waypoints_deg.at(-1), goal) < 0.5, `the plan ends at ${plan.waypoints_deg.at(-1)}, the goal is ${goal}`);
  assert.ok(maxAbsDiff(plan.waypoints_deg[0], qA) < 0.5, `the plan starts at ${plan.waypoints_deg[0]}, the arm is at ${qA}`);
  const nearest = Math.min(...plan.tool_path_mm.map((p) => dist(p, centre)));
  assert.ok(nearest > radius, `the planned tool path comes within ${nearest.toFixed(1)} mm of the sphere's centre (radius ${radius})`);
  const planStatus = await tid(page, 'plan-status').evaluate((e) => ({ ...e.dataset, text: e.textContent }));
  assert.equal(Number(planStatus.planPoints), plan.tool_path_mm.length);
  assert.equal(Number(planStatus.waypoints), plan.waypoints_deg.length);
  assert.match(planStatus.text, new RegExp(`${plan.waypoints_deg.length} waypoints, ${plan.duration_s.toFixed(2)} s long`));
  assert.equal((await page.evaluate(() => window.telearm.planView)).toolPathPoints, plan.tool_path_mm.length);
  // The preview ghost steps through the samples: its tool on the station's tool path.
  await waitFor(page, () => window.telearm.planView.preview && window.telearm.planView.previewSample > 0, null, 5000, 'the preview ghost moving');
  for (let k = 0; k < 3; k++) {
    const pv = await page.evaluate(() => window.telearm.planView);
    const d = dist(pv.previewTool, plan.tool_path_mm[pv.previewSample]);
    assert.ok(d < 1, `preview at sample ${pv.previewSample}: ghost tool ${pv.previewTool.map((v) => v.toFixed(1))}, the plan's ${plan.tool_path_mm[pv.previewSample].map((v) => v.toFixed(1))}`);
    await sleep(150);
  }
  assert.ok(maxAbsDiff((await state(page)).q_commanded_deg, qA) < 0.05, 'Plan moved the arm');
  await shot(page, 'plan');

  // The C-space slice of the first two joints: the blocked count is the reply's, the canvas shades them.
  step('slice');
  await tid(page, 'cs-i').selectOption('0');
  await tid(page, 'cs-j').selectOption('1');
  await fill(page, 'cs-cells', 32);
  await tid(page, 'cs-slice').click();
  await waitFor(page, () => document.querySelector('[data-testid="cspace"]').dataset.cells === '32', null, 10000, 'the slice drawn');
  const slice = await lastReply(page, 'cspace_slice');
  assert.ok(slice.ok, JSON.stringify(slice));
  assert.deepEqual(slice.joints, [0, 1]);
  assert.deepEqual(slice.names, welcome.model.joints.slice(0, 2).map((j) => j.name));
  assert.equal(slice.blocked.length, 32 * 32);
  const blockedCount = [...slice.blocked].filter((c) => c === '1').length;
  const cs = await tid(page, 'cspace').evaluate((e) => ({ ...e.dataset }));
  assert.ok(blockedCount > 0 && blockedCount < 32 * 32, `${blockedCount} blocked cells`);
  assert.equal(slice.blocked_count, blockedCount);
  assert.equal(Number(cs.blocked), blockedCount);
  assert.equal(Number(cs.pathPoints), plan.samples_deg.length);
  // Pixels: a blocked and a free cell's centres (away from the path and the dot) have the two shades.
  const shades = await page.evaluate(([blocked, n, path]) => {
    const cv = document.querySelector('[data-testid="cspace"]');
    const d = cv.dataset, k = cv.width / cv.clientWidth;
    const g = cv.getContext('2d');
    const s = window.telearm.slice;
    const X = (q) => Number(d.plotX) + ((q - s.lo_deg[0]) / (s.hi_deg[0] - s.lo_deg[0])) * Number(d.plotW);
    const Y = (q) => Number(d.plotY) + Number(d.plotH) - ((q - s.lo_deg[1]) / (s.hi_deg[1] - s.lo_deg[1])) * Number(d.plotH);
    const cellPx = (r, c) => [Number(d.plotX) + ((c + 0.5) / n) * Number(d.plotW), Number(d.plotY) + Number(d.plotH) - ((r + 0.5) / n) * Number(d.plotH)];
    const marks = [...path.map((q) => [X(q[0]), Y(q[1])]), [Number(d.dotX), Number(d.dotY)]];
    const out = { '1': null, '0': null };
    for (let r = 0; r < n; r++) for (let c = 0; c < n; c++) {
      const [x, y] = cellPx(r, c);
      if (out[blocked[r * n + c]] || marks.some(([mx, my]) => Math.hypot(mx - x, my - y) < 12)) continue;
      const px = g.getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data;
      out[blocked[r * n + c]] = [px[0], px[1], px[2]];
    }
    return out;
  }, [slice.blocked, 32, plan.samples_deg]);
  assert.deepEqual(shades['1'], [0xb5, 0x34, 0x3a], `a blocked cell's colour ${shades['1']}`);
  assert.deepEqual(shades['0'], [0x1a, 0x2a, 0x22], `a free cell's colour ${shades['0']}`);
  await shot(page, 'slice');

  // The ellipsoid: the state's radii at the display scale, and the overlay toggle hides it.
  const el = await page.evaluate(() => [window.telearm.planView.ellipsoid, window.telearm.lastState.ellipsoid]);
  assert.ok(el[1] && el[0].shown, `ellipsoid ${JSON.stringify(el)}`);
  const sorted = (a) => a.slice().sort((x, y) => x - y);
  sorted(el[0].radii_mm).forEach((r, i) => assert.ok(Math.abs(r - Math.max(0.5, sorted(el[1].radii_mm_s)[i] * 0.25)) < 0.05 * r + 0.5, `drawn radii ${el[0].radii_mm} vs the state's ${el[1].radii_mm_s} × 0.25`));
  await tid(page, 'ov-ellipsoid').uncheck();
  assert.equal((await page.evaluate(() => window.telearm.planView.ellipsoid.shown)), false);
  await tid(page, 'ov-ellipsoid').check();
  assert.equal((await page.evaluate(() => window.telearm.planView.ellipsoid.shown)), true);

  // Execute: the arm runs the plan (the commanded tool stays out of the sphere) and ends at its last waypoint.
  step('execute');
  assert.equal(await tid(page, 'plan-execute').isDisabled(), false, 'Execute is enabled with a plan and the arm armed');
  await page.evaluate(() => {
    window.__exec = { tool: [], playing: false };
    window.__execTimer = setInterval(() => { const st = window.telearm.lastState; const f = st.frames_commanded.at(-1); window.__exec.tool.push([f[3], f[7], f[11]]); if (st.trajectory?.state === 'playing') window.__exec.playing = true; }, 10);
  });
  await tid(page, 'plan-execute').click();
  await waitFor(page, (q) => window.__exec.playing && window.telearm.lastState.trajectory.state === 'idle' &&
    window.telearm.lastState.q_commanded_deg.every((v, i) => Math.abs(v - q[i]) < 0.5), plan.waypoints_deg.at(-1), 15000 + plan.duration_s * 3000, 'playback done at the plan\'s last waypoint');
  const exec = await page.evaluate(() => { clearInterval(window.__execTimer); return window.__exec; });
  const closest = Math.min(...exec.tool.map((p) => dist(p, centre)));
  assert.ok(closest > radius, `while executing, the commanded tool came within ${closest.toFixed(1)} mm of the sphere's centre (radius ${radius})`);
  await waitSettled(page, plan.waypoints_deg.at(-1), 10000);
  assert.equal(await tid(page, 'plan-execute').isDisabled(), true, 'Execute is disabled once the plan ran');
  // The slice's dot followed the arm: it sits at the commanded base and shoulder angles now.
  await waitFor(page, () => {
    const d = document.querySelector('[data-testid="cspace"]').dataset, s = window.telearm.slice, q = window.telearm.lastState.q_commanded_deg;
    const x = Number(d.plotX) + ((q[0] - s.lo_deg[0]) / (s.hi_deg[0] - s.lo_deg[0])) * Number(d.plotW);
    const y = Number(d.plotY) + Number(d.plotH) - ((q[1] - s.lo_deg[1]) / (s.hi_deg[1] - s.lo_deg[1])) * Number(d.plotH);
    return Math.abs(Number(d.dotX) - x) < 0.6 && Math.abs(Number(d.dotY) - y) < 0.6;
  }, null, 3000, 'the C-space dot at the commanded joints');
  assert.equal((await page.evaluate(() => window.telearm.planView)).preview, false, 'the preview stops at Execute');
  await waitFor(page, () => {
    const c = window.telearm.lastState?.clearance;
    return c && document.querySelector('[data-testid="clearance-mm"]')?.textContent === `${c.distance_mm.toFixed(1)} mm` && window.telearm.planView.clearance.shown;
  }, null, 5000, 'the clearance read-out at B');
  await shot(page, 'executed');

  // Mode planned (its button comes from the welcome): a joint target back to A plans and runs at once.
  step('mode planned');
  await setMode(page, 'planned');
  const r = await page.evaluate((q) => window.telearm.send({ type: 'joint_target', deg: q }), qA);
  assert.ok(r.ok && r.plan, `joint_target in mode planned: ${JSON.stringify(r).slice(0, 300)}`);
  await waitFor(page, (id) => document.querySelector('[data-testid="plan-status"]').dataset.planId === String(id), r.plan.id, 5000, 'the planned move in the panel');
  await waitSettled(page, qA, 15000 + r.plan.duration_s * 3000);

  // A pose goal inside the sphere: no collision-free IK solution, so no_path, and the panel says why.
  step('no_path');
  await tid(page, 'plan-goal').selectOption('pose');
  await enterPoseFields(page, M.position_mm, M.zyx_deg);
  await tid(page, 'plan-plan').click();
  await waitFor(page, () => document.querySelector('[data-testid="plan-status"]').classList.contains('failed'), null, 15000, 'the failure in the panel');
  const failed = await lastReply(page, 'plan');
  assert.equal(failed.ok, false);
  assert.equal(failed.code, 'no_path', JSON.stringify(failed));
  assert.ok(maxAbsDiff((await page.evaluate(() => window.telearm.log.filter((e) => e.sent.type === 'plan').at(-1).sent)).position_mm, M.position_mm.map((v) => Number(v.toFixed(2)))) < 1e-9);
  assert.equal(await tid(page, 'plan-status').textContent(), `no plan — no_path: ${failed.error}`);
  assert.equal(await tid(page, 'plan-execute').isDisabled(), true, 'Execute is disabled after a failed plan');
  assert.equal((await page.evaluate(() => window.telearm.planView)).toolPathPoints, 0);

  // Clear: no path, no ghosts, no plan.
  await tid(page, 'plan-clear').click();
  const pv2 = await page.evaluate(() => window.telearm.planView);
  assert.deepEqual([pv2.toolPathPoints, pv2.ghosts, pv2.preview], [0, 0, false]);
  assert.equal(await tid(page, 'plan-status').textContent(), 'no plan');
  assert.equal(await tid(page, 'cspace').evaluate((e) => e.dataset.pathPoints), '0');
  // Nothing refused but the deliberate no_path.
  const errors = (await pageErrors(page, consoleLog)).filter((e) => !e.includes(failed.error));
  assert.deepEqual(errors, [], `the page showed errors:\n${errors.join('\n')}`);
}, { timeout: 150000 });

// The ghosts' kinematics (web/src/ghost_fk.ts) on a URDF arm: the SO-101's first joint turns
// about an axis off the base frame's z, which the page learns from two states; after one move the
// frames it predicts for another configuration are the ones the station then sends.
e2e('planning views: ghost frames of the SO-101 (URDF) are the station\'s frames', async ({ open }) => {
  const { page } = await open();
  const welcome = await page.evaluate(() => window.telearm.welcome);
  await waitLeaseYou(page);
  await waitFor(page, () => window.telearm.lastState?.state === 'IDLE', null, 20000, 'the station ready (IDLE)');
  await tid(page, 'arm').click();
  await waitFor(page, () => ['ARMED', 'HOLD'].includes(window.telearm.lastState?.state), null, 10000, 'ARMED');
  const clamp = (q) => q.map((v, i) => Math.min(welcome.model.joints[i].max_deg - 1, Math.max(welcome.model.joints[i].min_deg + 1, v)));
  const home = welcome.model.joints.map((j) => j.home_deg);
  const q0 = clamp(home.map((v) => v + 12)), q1 = clamp(home.map((v, i) => v + (i % 2 ? -20 : 25)));
  await jointTarget(page, q0);
  const predicted = await page.evaluate((q) => window.telearm.ghostFrames(q), q1);
  await jointTarget(page, q1);
  const actual = (await state(page)).frames_commanded;
  assert.equal(predicted.length, actual.length);
  actual.forEach((f, k) => {
    const dp = Math.max(...[3, 7, 11].map((i) => Math.abs(f[i] - predicted[k][i])));
    const dr = Math.max(...[0, 1, 2, 4, 5, 6, 8, 9, 10].map((i) => Math.abs(f[i] - predicted[k][i])));
    assert.ok(dp < 0.05 && dr < 1e-4, `frame ${k}: the ghost's is ${dp.toFixed(3)} mm and ${dr.toExponential(1)} (rotation) off the station's`);
  });
}, { robot: 'sim', stationArgs: ['--model', 'so101'], timeout: 60000 });

// Scene fields edited one after another, each in its own turn of the page (a push of the station
// lands between them): every edit stays. The panel used to rebuild each edit on the last push,
// which could predate the previous edit, and lost it (10 of 12 rounds here).
e2e('scene panel: fields edited in a row keep every edit', async ({ open }) => {
  const { page } = await open();
  await waitLeaseYou(page);
  await tid(page, 'add-sphere').click();
  await waitFor(page, () => window.telearm.scene.items.length === 1, null, 5000, 'the sphere in the scene');
  const id = await page.evaluate(() => window.telearm.scene.items[0].id);
  for (let round = 0; round < 8; round++) {
    const want = [100 + round, -50 - round, 200 + round, 20 + round];
    for (const [k, v] of [['x', want[0]], ['y', want[1]], ['z', want[2]], ['radius', want[3]]]) await fill(page, `scene-${k}-${id}`, v);
    await waitFor(page, (w) => { const it = window.telearm.scene.items[0]; return [...it.center_mm, it.radius_mm].every((g, i) => Math.abs(g - w[i]) < 0.01); },
      want, 3000, `round ${round}: the sphere at (${want.slice(0, 3)}) r ${want[3]}`);
  }
}, { robot: 'sim' });

// The planner's two other obstacle kinds (docs/api.md, scene): a keep-out cylinder and a
// triangle mesh, added over the page's connection, are listed and drawn where the items say.
e2e('scene: a keep-out cylinder and a keep-out mesh are listed and drawn where they are', async ({ open }) => {
  const { page } = await open();
  await waitLeaseYou(page);
  const cyl = { id: 'pole', kind: 'keep_out_cylinder', center_mm: [150, -100, 120], axis: [1, 0, 0], radius_mm: 20, length_mm: 200 };
  const verts = [[100, 100, 50], [180, 100, 50], [100, 160, 50], [100, 100, 130]];
  const mesh = { id: 'tet', kind: 'keep_out_mesh', vertices_mm: verts, triangles: [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]] };
  for (const item of [cyl, mesh]) {
    const r = await page.evaluate((item) => window.telearm.send({ type: 'scene_add', item }), item);
    assert.ok(r.ok, `scene_add ${item.kind}: ${r.code} ${r.error}`);
  }
  await waitFor(page, () => window.telearm.drawnItemBox('pole') && window.telearm.drawnItemBox('tet'), null, 5000, 'both items drawn');
  assert.match(await tid(page, 'scene-item-pole').textContent(), /keep-out cylinder r 20 × 200/);
  assert.match(await tid(page, 'scene-item-tet').textContent(), /keep-out mesh \(4 triangles\)/);
  // The cylinder along x: 200 long, 40 across (its 28 facets touch the circle, so within 0.7 mm).
  const cb = await page.evaluate(() => window.telearm.drawnItemBox('pole'));
  const near = (a, b, tol, what) => a.forEach((v, i) => assert.ok(Math.abs(v - b[i]) <= tol, `${what}: ${a.map((x) => x.toFixed(2))} vs ${b}`));
  near(cb.min, [50, -120, 100], 0.7, 'cylinder box min');
  near(cb.max, [250, -80, 140], 0.7, 'cylinder box max');
  // The mesh: exactly its vertices' box.
  const mb = await page.evaluate(() => window.telearm.drawnItemBox('tet'));
  near(mb.min, [100, 100, 50], 0.01, 'mesh box min');
  near(mb.max, [180, 160, 130], 0.01, 'mesh box max');
}, { robot: 'sim' });

/** Types a pose into the six Tool pose fields (without pressing Go). */
async function enterPoseFields(page, p, zyx) {
  for (const [k, v] of [['x', p[0]], ['y', p[1]], ['z', p[2]], ['yaw', zyx[0]], ['pitch', zyx[1]], ['roll', zyx[2]]]) await fill(page, `pose-${k}`, v.toFixed(2));
}

e2e('E-STOP reaches the firmware within 100 ms p99 over 20 clicks', async ({ open, shot }) => {
  const { page } = await open();
  await waitLeaseYou(page);
  const lat = [];
  for (let k = 0; k < 20; k++) {
    const st = await state(page);
    if (st.state === 'ESTOP' || st.state === 'LINK_LOST') {
      await tid(page, 'reset').click();
      await tid(page, 'reset-confirm').click();
      await waitStationState(page, 'IDLE');
    }
    await arm(page);
    const ms = await page.evaluate(() => new Promise((resolve, reject) => {
      const t0 = performance.now();
      const n0 = window.telearm.log.length;
      document.querySelector('[data-testid="estop"]').click();
      const check = () => {
        const e = window.telearm.log.slice(n0).find((x) => x.sent.type === 'estop');
        const replied = e && e.reply;
        if (replied && !e.reply.ok) return reject(new Error(`estop reply: ${JSON.stringify(e.reply)}`));
        // Reached the firmware = its ACK of ESTOP (it enters ESTOP before acknowledging); shown =
        // a pushed state with the device's own telemetry saying estop.
        if (replied && window.telearm.lastState?.device?.status === 'estop') return resolve({ ack: e.t_reply - t0, shown: performance.now() - t0 });
        if (performance.now() - t0 > 3000) return reject(new Error(`no estop within 3 s: reply ${JSON.stringify(e?.reply)}, device ${window.telearm.lastState?.device?.status}`));
        setTimeout(check, 1);
      };
      check();
    }));
    lat.push(ms);
    await waitStationState(page, 'ESTOP', 2000);
    if (k === 0) await shot(page, 'estopped');
  }
  const acks = lat.map((x) => x.ack).sort((a, b) => a - b);
  const shown = lat.map((x) => x.shown).sort((a, b) => a - b);
  const pct = (v, q) => v[Math.min(v.length - 1, Math.ceil(q * v.length) - 1)];
  const summary = { n: acks.length, p50_ms: pct(acks, 0.5), p99_ms: pct(acks, 0.99), max_ms: acks.at(-1), all_ms: acks.map((v) => Math.round(v * 10) / 10),
                    shown_p50_ms: pct(shown, 0.5), shown_p99_ms: pct(shown, 0.99) };
  fs.writeFileSync(path.join(artifacts, 'estop-latency.json'), JSON.stringify(summary, null, 1) + '\n');
  console.log(`# estop click -> firmware ACK: p50 ${summary.p50_ms.toFixed(1)} ms, p99 ${summary.p99_ms.toFixed(1)} ms; ` +
              `click -> ESTOP shown from device telemetry: p50 ${summary.shown_p50_ms.toFixed(1)} ms, p99 ${summary.shown_p99_ms.toFixed(1)} ms`);
  assert.ok(summary.p99_ms <= 100, `E-STOP p99 ${summary.p99_ms.toFixed(1)} ms > 100 ms: ${summary.all_ms.join(', ')}`);
  assert.ok(summary.shown_p99_ms <= 300, `E-STOP shown p99 ${summary.shown_p99_ms.toFixed(1)} ms > 300 ms`);
}, { timeout: 120000 });

e2e('a second browser context cannot take control while the lease is held', async ({ open, shot }) => {
  const a = await open();
  await waitLeaseYou(a.page);
  const b = await open();
  await waitFor(b.page, () => window.telearm.lastState?.lease?.holder !== null && window.telearm.lastState?.lease?.you === false, null, 5000, 'B sees another holder');
  await sleep(700); // B's auto-take must not have happened
  assert.match(await tid(b.page, 'lease-status').innerText(), /someone else/);
  await tid(b.page, 'lease-take').click();
  await sleep(300);
  const bTake = await b.page.evaluate(() => window.telearm.log.filter((e) => e.sent.type === 'lease').map((e) => e.reply));
  assert.ok(bTake.length >= 1 && bTake.every((r) => r && r.ok === false && r.code === 'no_lease'), `B's take: ${JSON.stringify(bTake)}`);
  const bArm = await b.page.evaluate(() => window.telearm.send({ type: 'arm' }));
  assert.equal(bArm.code, 'no_lease', `B's arm: ${JSON.stringify(bArm)}`);
  assert.match(await tid(b.page, 'lease-status').innerText(), /someone else/);
  assert.equal(await tid(a.page, 'lease-status').innerText(), 'you');
  assert.equal((await state(a.page)).lease.you, true);
  await shot(b.page, 'b');
  // ...but B's E-STOP is accepted (estop needs no lease).
  const bStop = await b.page.evaluate(() => window.telearm.send({ type: 'estop' }));
  assert.ok(bStop.ok, `B's estop: ${JSON.stringify(bStop)}`);
});

e2e('calibration panel: two references find a reversed base, Save writes the file; scenes save and load', async ({ station, open, consoleLog, shot }) => {
  const { page } = await open();
  await arm(page);
  await setMode(page, 'direct');
  const home = (await page.evaluate(() => window.telearm.welcome)).model.joints.map((j) => j.home_deg);
  await page.locator('summary', { hasText: 'Calibration' }).click();
  await tid(page, 'calib-joint').selectOption('0');
  // Base at +10° (servo 90): the operator calls it 0°. Then +40° (servo 120), which they see at -30°.
  const record = async (q, at, refs) => {
    await jointTarget(page, [q, ...home.slice(1)]);
    await waitFor(page, () => /°$/.test(document.querySelector('[data-testid="calib-servo-now"]').textContent), null, 5000, 'the live servo angle');
    await tid(page, 'calib-ref').fill(String(at));
    await tid(page, 'calib-record').click();
    await waitFor(page, (n) => document.querySelector('[data-testid="calib-fit-0"]')?.children[1]?.textContent === String(n), refs, 5000, `${refs} reference(s) on joint 0`);
  };
  await record(10, 0, 1);
  await record(40, -30, 2);
  const row = await tid(page, 'calib-fit-0').innerText();
  assert.match(row, /REVERSED/, row);
  assert.match(row, /−1/, row);
  // What the references were read from: the simulator measured the base servo at the 120° pulse.
  const p = lastPulses(station.logFile);
  assert.ok(Math.abs(p.us[0] - Math.round(544 + (120 * 1856) / 180)) <= 2, `base pulse ${p.us[0]} µs`);
  assert.ok(!(await tid(page, 'calib-save').isDisabled()), 'Save is enabled once something changed');
  await tid(page, 'calib-save').click();
  await waitFor(page, () => /^saved/.test(document.querySelector('[data-testid="calib-status"]').textContent), null, 5000, 'the panel saying saved');
  for (let t = 0; t < 50 && !fs.existsSync(station.calibrationFile); t++) await sleep(50);
  const saved = JSON.parse(fs.readFileSync(station.calibrationFile, 'utf8'));
  assert.equal(saved.joints[0].sign, -1);
  assert.ok(Math.abs(saved.joints[0].scale - 1) < 0.01 && Math.abs(saved.joints[0].offset_servo_deg - 90) < 0.15, JSON.stringify(saved.joints[0]));
  await shot(page, 'calibration');

  // Scene: add a sphere, download the scene, remove the sphere, load the file back.
  await tid(page, 'add-sphere').click();
  await waitFor(page, () => window.telearm.scene.items.length === 1, null, 5000, 'the sphere in the scene');
  const [download] = await Promise.all([page.waitForEvent('download'), tid(page, 'scene-save').click()]);
  const file = path.join(artifacts, 'scene-download.json');
  await download.saveAs(file);
  const doc = JSON.parse(fs.readFileSync(file, 'utf8'));
  assert.equal(doc.items.length, 1);
  assert.equal(doc.items[0].kind, 'keep_out_sphere');
  const id = doc.items[0].id;
  await tid(page, `scene-delete-${id}`).click();
  await waitFor(page, () => window.telearm.scene.items.length === 0, null, 5000, 'the sphere removed');
  await tid(page, 'scene-load').setInputFiles(file);
  await waitFor(page, (id) => window.telearm.scene.items.length === 1 && window.telearm.scene.items[0].id === id, id, 5000, 'the scene loaded back');
  // Up to here nothing was refused but the warning this case provokes (the reversed base); what
  // follows is the one deliberately bad action.
  const errors = (await pageErrors(page, consoleLog)).filter((e) => !/joint 0 turns the other way than the calibration said/.test(e));
  assert.deepEqual(errors, [], `calibration and scene files showed errors:\n${errors.join('\n')}`);
  // A bad file is refused with a message naming the field, and the scene is unchanged.
  const bad = path.join(artifacts, 'scene-bad.json');
  fs.writeFileSync(bad, JSON.stringify({ version: 1, items: [{ kind: 'keep_out_sphere', center_mm: [0, 0, 0], radius_mm: -5 }] }));
  await tid(page, 'scene-load').setInputFiles(bad);
  await waitFor(page, () => /radius_mm/.test(document.querySelector('[data-testid="messages"]').textContent), null, 5000, 'the refusal naming radius_mm');
  assert.equal((await page.evaluate(() => window.telearm.scene.items.length)), 1);
}, { timeout: 90000 });

// ------------------------------------------------------------------ the clean tour
// One station (with its own --db, so recordings work) and every panel pressed as a new user
// would: no note, reply or console line of the tour may be an error or a timeout. What each
// control did is checked on the station's state (window.telearm.lastState), not on the page's
// own read-outs.

/** Sets a range input the way dragging it does (value, then input and change events). */
async function setRange(page, id, v) {
  await page.evaluate(([id, v]) => {
    const el = document.querySelector(`[data-testid="${id}"]`);
    el.value = String(v);
    el.dispatchEvent(new Event('input', { bubbles: true }));
    el.dispatchEvent(new Event('change', { bubbles: true }));
  }, [id, v]);
}

/** Opens a collapsed <details> panel by its summary, as a user would. */
async function openPanel(page, title) {
  const d = page.locator('details', { has: page.locator('summary', { hasText: title }) });
  if (!(await d.evaluate((e) => e.open))) await d.locator('summary').click();
}

/**
 * Watches in the page, every 10 ms, for the joints (what: 'joints', tolerances in deg) or the
 * tool point (what: 'tool', in mm) to come within tolerance of each target in turn: the
 * commanded ones within `tolCommanded` (the player's output passes through every waypoint; the
 * page sees only the states it gets, at most 50 a second and fewer on a busy machine) and
 * the measured ones within `tolMeasured` (the arm follows it: the measured joints lag the
 * commanded by the servo's and the telemetry's delay, and the player does not dwell at a
 * waypoint between two segments).
 */
async function watchReach(page, targets, what, tolCommanded, tolMeasured) {
  await page.evaluate(([targets, what, tols]) => {
    clearInterval(window.__reach?.timer);
    const w = window.__reach = { targets, series: [0, 1].map(() => ({ reached: [], best: targets.map(() => Infinity) })), timer: 0 };
    w.timer = setInterval(() => {
      const st = window.telearm.lastState;
      if (!st) return;
      [[st.q_commanded_deg, st.frames_commanded], [st.q_measured_deg, st.frames_measured]].forEach(([q, frames], m) => {
        const s = w.series[m], k = s.reached.length;
        if (k >= targets.length) return;
        const f = frames.at(-1);
        const d = what === 'joints' ? Math.max(...targets[k].map((v, i) => Math.abs(v - q[i]))) : Math.hypot(...targets[k].map((v, i) => v - f[[3, 7, 11][i]]));
        s.best[k] = Math.min(s.best[k], d);
        if (d < tols[m]) s.reached.push(performance.now());
      });
    }, 10);
  }, [targets, what, [tolCommanded, tolMeasured]]);
}
const reachedCount = (page) => page.evaluate(() => Math.max(...window.__reach.series.map((s) => s.reached.length)));
async function waitReached(page, n, timeout, what) {
  try {
    await page.waitForFunction((n) => window.__reach.series.every((s) => s.reached.length >= n), n, { timeout, polling: 20 });
  } catch {
    const w = await page.evaluate(() => ({ series: window.__reach.series, st: window.telearm.lastState }));
    const [c, m] = w.series.map((s) => `reached ${s.reached.length} of ${n}, closest per target ${s.best.map((b) => b.toFixed(2))}`);
    assert.fail(`${what} in ${timeout} ms: commanded ${c}; measured ${m}; ` +
      `station ${w.st.state}, mode ${w.st.mode}, trajectory ${JSON.stringify(w.st.trajectory)}, q measured ${w.st.q_measured_deg.map((v) => v.toFixed(1))}`);
  }
}

/**
 * Clicks a button from inside the page as soon as the commanded joints are more than `deg` from
 * `from` (a click through the browser's input takes a round trip the player does not wait for).
 */
async function clickWhenMoved(page, testid, from, deg, what, timeout = 5000) {
  await page.evaluate(([testid, from, deg, timeout]) => new Promise((resolve, reject) => {
    const t0 = performance.now();
    const check = () => {
      const st = window.telearm.lastState;
      if (st.trajectory.state === 'playing' && Math.max(...st.q_commanded_deg.map((q, i) => Math.abs(q - from[i]))) > deg) {
        document.querySelector(`[data-testid="${testid}"]`).click();
        return resolve();
      }
      if (performance.now() - t0 > timeout) return reject(new Error(`no move of ${deg}° while playing within ${timeout} ms: ${JSON.stringify(st.trajectory)}`));
      setTimeout(check, 2);
    };
    check();
  }), [testid, from, deg, timeout]).catch((e) => assert.fail(`${what}: ${e.message}`));
}

const maxAbsDiff = (a, b) => Math.max(...a.map((v, i) => Math.abs(v - b[i])));
const commandedTool = (st) => { const f = st.frames_commanded.at(-1); return [f[3], f[7], f[11]]; };

/** Waits for until(lastState, start) in the page: passed as source text, so `until` may be built here. */
const waitUntilState = (page, until, start, timeout, what) =>
  waitFor(page, `(${until.toString()})(window.telearm.lastState, ${JSON.stringify(start)})`, null, timeout, what);

/**
 * Holds `keys` down until the state meets `until` (a page function of (st, start)), within
 * `timeout`, from the arm at rest; returns the state when pressed and when released.
 */
async function holdKeys(page, keys, until, what, timeout = 4000) {
  await waitSettled(page);  // the last jog's deceleration is not this one's motion
  const start = await state(page);
  for (const k of keys) await page.keyboard.down(k);
  try {
    await waitUntilState(page, until, start, timeout, what);
  } finally {
    for (const k of keys) await page.keyboard.up(k);
  }
  return { start, end: await state(page) };
}

/** Like holdKeys, with the synthetic gamepad's axes deflected and LB (the deadman) held instead; both return to rest after. */
async function holdPad(page, axes, until, what, timeout = 4000) {
  await waitSettled(page);
  const start = await state(page);
  await setGamepadButtons(page, { 4: 1 });
  await setGamepadAxes(page, axes);
  try {
    await waitUntilState(page, until, start, timeout, what);
  } finally {
    await setGamepadAxes(page, [0, 0, 0, 0]);
    await setGamepadButtons(page, { 4: 0 });
  }
  return { start, end: await state(page) };
}

const OFFSETS_C = { base: 10, shoulder: -25, elbow: 25, wrist_pitch: -25, tool_roll: -10 };

e2e('clean tour: every panel pressed, Play and Replay move the arm, no error anywhere', async ({ station, open, consoleLog, shot }) => {
  // 3D at half the pixel ratio (?pr=0.5): the tour checks no pixels, and software WebGL at full
  // size takes the CPU the simulator and the station need on a 2-core machine.
  const lowRes = `${station.url}&pr=0.5`;
  const { page } = await open(lowRes, { initScript: installSyntheticGamepad });
  try { await tour(page); } catch (e) {
    e.message += `\nstate changes: ${JSON.stringify(await page.evaluate(() => window.__hist).catch(() => null))}`;
    throw e;
  }
  async function tour(page) {
  // The station's state changes, for the failure message (a LINK_LOST says when and how).
  await page.evaluate(() => {
    window.__hist = [];
    let last = '';
    setInterval(() => {
      const st = window.telearm.lastState, k = `${st.state}|${st.device?.status}`;
      if (k !== last) { last = k; window.__hist.push({ t_s: st.t_s, state: st.state, device: st.device?.status, age_s: st.device?.telemetry_age_s, link: st.link }); }
    }, 20);
  });
  const welcome = await page.evaluate(() => window.telearm.welcome);
  const home = welcome.model.joints.map((j) => j.home_deg);
  const qA = nearHome(welcome, OFFSETS_A), qB = nearHome(welcome, OFFSETS_B), qC = nearHome(welcome, OFFSETS_C);
  await arm(page);
  await setMode(page, 'direct');
  assert.match(await tid(page, 'gamepad').innerText(), /telearm-e2e synthetic pad/, 'the page reads the synthetic gamepad');

  // ---- waypoints in joint space: A and B, then Play from home at speed 2 with pause and resume.
  step('waypoints (joint)');
  await openPanel(page, 'Waypoints');
  await tid(page, 'wp-space').selectOption('joint');
  await jointTarget(page, qA);
  await tid(page, 'wp-add').click();
  await jointTarget(page, qB);
  await tid(page, 'wp-add').click();
  await waitFor(page, () => document.querySelectorAll('[data-testid="wp-list"] li').length === 2, null, 5000, 'two waypoints listed');
  assert.match(await tid(page, 'wp-1').innerText(), /^q \(/);
  await jointTarget(page, home);
  await watchReach(page, [qA, qB], 'joints', 1.5, 3);
  await tid(page, 'wp-play').click();
  await clickWhenMoved(page, 'wp-pause', home, 3, 'pause while moving off home');
  assert.equal((await state(page)).mode, 'trajectory');
  assert.equal((await state(page)).trajectory.speed, 1);
  await waitFor(page, () => window.telearm.lastState.trajectory.state === 'paused', null, 3000, 'the player paused');
  await waitSettled(page);
  const paused = await state(page);
  assert.equal(paused.trajectory.state, 'paused');
  assert.ok(maxAbsDiff(paused.q_measured_deg, qA) > 2, `paused at A already: ${paused.q_measured_deg}`);
  assert.equal(await reachedCount(page), 0, `pause came after A: paused at ${paused.q_commanded_deg.map((v) => v.toFixed(1))}, A ${qA}, trajectory ${JSON.stringify(paused.trajectory)}`);
  await tid(page, 'wp-resume').click();
  await waitFor(page, () => window.telearm.lastState.trajectory.state === 'playing', null, 3000, 'the player resumed');
  await waitReached(page, 2, 15000, 'Play through joint waypoints A, B');
  await waitFor(page, () => window.telearm.lastState.trajectory.state !== 'playing', null, 5000, 'the player done');
  await waitSettled(page, qB);
  // Play again from B (to A first) at speed 2 and stop it on the way with ■.
  await setRange(page, 'wp-speed', 2);
  assert.equal(await tid(page, 'wp-speed-val').innerText(), '2.00');
  await watchReach(page, [qA], 'joints', 1.5, 3);
  await tid(page, 'wp-play').click();
  await clickWhenMoved(page, 'wp-stop', qB, 3, '■ while moving off B');
  assert.equal((await state(page)).trajectory.speed, 2, 'the speed slider sets the playback speed');
  await waitFor(page, () => window.telearm.lastState.trajectory.state === 'idle' && window.telearm.lastState.state === 'HOLD', null, 3000, 'stopped: player idle, station HOLD');
  await waitSettled(page);
  assert.equal(await reachedCount(page), 0, '■ stopped the arm before A');

  // ---- recording: record a move to C (from where ■ stopped the arm).
  step('recording');
  await setMode(page, 'direct');
  await tid(page, 'record-toggle').click();
  await waitFor(page, () => window.telearm.lastState.recording?.active === true, null, 3000, 'recording');
  const session = (await state(page)).recording.session;
  await waitFor(page, (n) => document.querySelector('[data-testid="record-toggle"]').textContent.includes(`Stop rec (${n})`), session, 3000, 'the button offering to stop');
  await jointTarget(page, qC);
  await tid(page, 'record-toggle').click();
  await waitFor(page, () => window.telearm.lastState.recording?.active === false, null, 3000, 'recording stopped');

  // ---- waypoints in task space: the tool poses at A and B, played from C.
  step('waypoints (task)');
  await tid(page, 'wp-clear').click();
  await waitFor(page, () => document.querySelectorAll('[data-testid="wp-list"] li').length === 0, null, 3000, 'the list cleared');
  await tid(page, 'wp-space').selectOption('task');
  const poses = [];
  for (const q of [qA, qB]) {
    await jointTarget(page, q);
    poses.push(commandedTool(await state(page)));
    await tid(page, 'wp-add').click();
  }
  await waitFor(page, () => document.querySelectorAll('[data-testid="wp-list"] li').length === 2, null, 5000, 'two task waypoints listed');
  assert.match(await tid(page, 'wp-0').innerText(), /^p \(/);
  await jointTarget(page, qC);
  await setRange(page, 'wp-speed', 1);
  await watchReach(page, poses, 'tool', 3, 5);
  await tid(page, 'wp-play').click();
  await waitReached(page, 2, 15000, 'Play through task waypoints A, B');
  await waitFor(page, () => window.telearm.lastState.trajectory.state !== 'playing', null, 5000, 'the task player done');

  // ---- replay the recording: the arm goes to where it started, then along it to C.
  step('replay');
  await openPanel(page, 'Recordings');
  await tid(page, 'sessions').click();
  await waitFor(page, (id) => !!document.querySelector(`[data-testid="session-replay-${id}"]`), session, 5000, `session ${session} listed`);
  assert.match(await tid(page, 'session-list').innerText(), new RegExp(`#${session} .* ui`));
  const listed = await page.evaluate((id) => window.telearm.log.filter((e) => e.sent.type === 'sessions').at(-1).reply.sessions.find((x) => x.id === id), session);
  assert.ok(listed.samples > 50, `session ${session}: ${JSON.stringify(listed)}`);
  // From B (where the task play ended) the replay ends where the recording did, at C. (The
  // station does not wait at the recording's first pose: it chases the samples from where the
  // arm is, so only the end is checked.)
  assert.ok(maxAbsDiff((await state(page)).q_measured_deg, qC) > 20, 'the replay starts away from C');
  await watchReach(page, [qC], 'joints', 1.5, 3);
  await tid(page, `session-replay-${session}`).click();
  await waitFor(page, (n) => window.telearm.lastState.trajectory.state === 'playing' && window.telearm.lastState.trajectory.count === n, listed.samples, 3000, 'the replay playing the listed samples');
  await waitReached(page, 1, 15000, `Replay of session ${session}`);
  await waitFor(page, () => window.telearm.lastState.trajectory.state !== 'playing', null, 5000, 'the replay done');

  // ---- keyboard and gamepad jog in every mode (from C).
  step('jog');
  await setMode(page, 'direct');
  await page.locator('#view').click({ position: { x: 5, y: 5 } });  // focus off the panels' inputs
  await page.keyboard.press('1');
  let j = await holdKeys(page, ['ArrowUp'], (st, s0) => st.q_commanded_deg[0] > s0.q_commanded_deg[0] + 4, 'direct: ↑ jogs joint 1 up');
  assert.ok(maxAbsDiff(j.end.q_commanded_deg.slice(1), j.start.q_commanded_deg.slice(1)) < 0.5, 'direct ↑ moved only joint 1');
  await page.keyboard.press('2');
  j = await holdKeys(page, ['ArrowDown'], (st, s0) => st.q_commanded_deg[1] < s0.q_commanded_deg[1] - 4, 'direct: 2 then ↓ jogs joint 2 down');
  assert.ok(Math.abs(j.end.q_commanded_deg[0] - j.start.q_commanded_deg[0]) < 0.5, 'direct ↓ moved only joint 2');
  j = await holdPad(page, [0, -0.8, 0, 0], (st, s0) => st.q_commanded_deg[1] > s0.q_commanded_deg[1] + 4, 'direct: the left stick jogs the selected joint');
  assert.ok(Math.abs(j.end.q_commanded_deg[0] - j.start.q_commanded_deg[0]) < 0.5, 'the stick moved only joint 2');
  await waitSettled(page);
  const toolAxis = (k, sign, mm) => new Function('st', 's0', `const f = st.frames_commanded.at(-1), g = s0.frames_commanded.at(-1); return ${sign} * (f[${[3, 7, 11][k]}] - g[${[3, 7, 11][k]}]) > ${mm};`);
  const moved = (r, k) => r.end.frames_commanded.at(-1)[[3, 7, 11][k]] - r.start.frames_commanded.at(-1)[[3, 7, 11][k]];
  await setMode(page, 'inverse');
  j = await holdKeys(page, ['w'], toolAxis(0, 1, 8), 'inverse: W jogs the tool +x');
  assert.ok(Math.abs(moved(j, 1)) < 4 && Math.abs(moved(j, 2)) < 4, `inverse W: y ${moved(j, 1).toFixed(1)}, z ${moved(j, 2).toFixed(1)} mm`);
  j = await holdPad(page, [0, 0, 0, 0.8], toolAxis(2, -1, 8), 'inverse: the right stick jogs the tool -z');
  await setMode(page, 'restricted');
  j = await holdKeys(page, ['a'], toolAxis(1, 1, 8), 'restricted: A jogs the tool +y');
  j = await holdPad(page, [0, 0.8, 0, 0], toolAxis(0, -1, 8), 'restricted: the left stick jogs the tool -x');
  // A plane fixture through the tool point (normal z): constrained jogs keep the tool on it.
  await tid(page, 'add-plane').click();
  await waitFor(page, () => window.telearm.scene.items.some((i) => i.kind === 'plane'), null, 3000, 'the plane in the scene');
  const plane = await page.evaluate(() => window.telearm.scene.items.find((i) => i.kind === 'plane'));
  assert.ok(dist(plane.point_mm, commandedTool(await state(page))) < 1, 'the plane goes through the tool point');
  await setMode(page, 'constrained');
  j = await holdKeys(page, ['w', 'r'], toolAxis(0, 1, 8), 'constrained: W+R move the tool along the plane');
  assert.ok(Math.abs(j.end.frames_commanded.at(-1)[11] - plane.point_mm[2]) < 1, `constrained: z left the plane: ${j.end.frames_commanded.at(-1)[11]} vs ${plane.point_mm[2]}`);
  j = await holdPad(page, [-0.8, 0, 0, -0.8], toolAxis(1, 1, 8), 'constrained: the sticks move the tool along the plane');
  assert.ok(Math.abs(j.end.frames_commanded.at(-1)[11] - plane.point_mm[2]) < 1, 'constrained: the stick took the tool off the plane');
  await tid(page, `scene-delete-${plane.id}`).click();
  await waitFor(page, () => window.telearm.scene.items.length === 0, null, 3000, 'the plane removed');
  // In trajectory mode the player drives: jog keys are held back with a note, nothing is refused.
  await setMode(page, 'trajectory');
  const t0 = await page.evaluate(() => performance.now());
  await page.keyboard.down('w');
  await waitFor(page, (t0) => window.telearm.notes.some((n) => n.t > t0 && n.kind === 'info' && /^jog: the trajectory mode drives/.test(n.text)), t0, 3000,
    'a note that jogging waits for another mode');
  await page.keyboard.up('w');
  const sent = await page.evaluate((t0) => window.telearm.log.filter((e) => e.t > t0 && e.sent.type === 'tool_twist').length, t0);
  assert.equal(sent, 0, 'trajectory mode: no tool_twist sent');
  assert.equal((await state(page)).mode, 'trajectory');

  // ---- a keep-out box beside the tool: "Go to pose" at its centre stops at it.
  step('keep-out box');
  await setMode(page, 'restricted');
  await waitSettled(page);
  await tid(page, 'add-box').click();
  await waitFor(page, () => window.telearm.scene.items.some((i) => i.kind === 'keep_out_box'), null, 3000, 'the box in the scene');
  const box = await page.evaluate(() => window.telearm.scene.items.find((i) => i.kind === 'keep_out_box'));
  await page.evaluate(() => {
    window.__samples = [];
    window.__sampler = setInterval(() => { const f = window.telearm.lastState.frames_measured.at(-1); window.__samples.push([f[3], f[7], f[11]]); }, 10);
  });
  const before = (await state(page)).tool;
  const y0 = before.position_mm[1];
  await enterPose(page, box.min_mm.map((v, i) => (v + box.max_mm[i]) / 2), before.zyx_deg);
  await waitFor(page, (y0) => window.telearm.lastState.tool.position_mm[1] < y0 - 5, y0, 3000, 'the tool on its way to the box');
  await waitSettled(page);
  const samples = await page.evaluate(() => { clearInterval(window.__sampler); return window.__samples; });
  const inside = samples.filter((p) => p.every((v, i) => v > box.min_mm[i] + 0.5 && v < box.max_mm[i] - 0.5));
  const yEnd = Math.min(...samples.map((p) => p[1]));
  assert.equal(inside.length, 0, `the tool entered the keep-out box: ${JSON.stringify(inside.slice(0, 3))} in ${JSON.stringify(box)}`);
  assert.ok(y0 - yEnd > 30, `the tool hardly went towards the box: y ${y0.toFixed(1)} → ${yEnd.toFixed(1)} (box from ${box.max_mm[1].toFixed(1)})`);
  // Stop ends the pose input the box is blocking: removing the box must not let it go on.
  await tid(page, 'stop').click();
  await waitStationState(page, 'HOLD', 3000);
  const held0 = (await state(page)).q_commanded_deg;
  await tid(page, `scene-delete-${box.id}`).click();
  await waitFor(page, () => window.telearm.scene.items.length === 0, null, 3000, 'the box removed');
  await waitSettled(page);
  assert.ok(maxAbsDiff((await state(page)).q_commanded_deg, held0) < 0.5, 'the arm moved on after Stop and the box removed');

  // ---- virtual objects: one of each shape at the tool, grasp one, carry it, release it.
  step('objects');
  await openPanel(page, 'Virtual objects');
  const at = commandedTool(await state(page));
  for (const s of ['box', 'sphere', 'cylinder']) await tid(page, `add-obj-${s}`).click();
  await waitFor(page, () => window.telearm.scene.items.filter((i) => i.kind === 'object').length === 3, null, 3000, 'three objects');
  const objs = await page.evaluate(() => window.telearm.scene.items);
  assert.deepEqual(objs.map((o) => o.shape).sort(), ['box', 'cylinder', 'sphere']);
  for (const o of objs) assert.ok(dist(o.position_mm, at) < 1, `${o.id} not at the tool`);
  await tid(page, 'grasp').click();
  // The panel and the station agree (a state built before the reply may arrive after it: the
  // panel does not let it flash the old value back).
  await waitFor(page, () => { const t = document.querySelector('[data-testid="grasped"]').textContent; return t !== 'none' && window.telearm.lastState.grasped === t; },
    null, 3000, 'an object grasped, the panel and the state agreeing');
  const held = await tid(page, 'grasped').innerText();
  assert.ok(objs.some((o) => o.id === held), `grasped ${held}`);
  await setMode(page, 'direct');
  await jointTarget(page, qA);
  const toolA = commandedTool(await state(page));
  assert.ok(dist(toolA, at) > 30, 'the carry moves the tool');
  await waitFor(page, ([id, p]) => { const d = window.telearm.drawnItemPosition(id); return d && Math.hypot(...d.map((v, i) => v - p[i])) < 2; },
    [held, toolA], 3000, 'the view drawing the carried object at the tool');
  await tid(page, 'release').click();
  await waitFor(page, ([id, p]) => { const o = window.telearm.scene.items.find((i) => i.id === id); return document.querySelector('[data-testid="grasped"]').textContent === 'none' &&
    o && Math.hypot(...o.position_mm.map((v, i) => v - p[i])) < 1; }, [held, toolA], 3000, 'the object released where the tool put it');
  for (const o of await page.evaluate(() => window.telearm.scene.items)) if (o.id !== held) assert.ok(dist(o.position_mm, at) < 1, `${o.id} moved without being grasped`);

  // ---- gripper, then the scene file: Save downloads what the station holds, Load puts it back.
  await setRange(page, 'gripper', 0.2);
  await waitFor(page, () => Math.abs(window.telearm.lastState.gripper_open - 0.2) < 0.02, null, 3000, 'the gripper at 0.2');
  const [download] = await Promise.all([page.waitForEvent('download'), tid(page, 'scene-save').click()]);
  const file = path.join(artifacts, 'tour-scene.json');
  await download.saveAs(file);
  const doc = JSON.parse(fs.readFileSync(file, 'utf8'));
  assert.deepEqual(doc.items.map((i) => i.id).sort(), objs.map((o) => o.id).sort());
  await tid(page, `scene-delete-${held}`).click();
  await waitFor(page, () => window.telearm.scene.items.length === 2, null, 3000, 'one object deleted');
  await tid(page, 'scene-load').setInputFiles(file);
  await waitFor(page, (n) => window.telearm.scene.items.length === n, doc.items.length, 3000, 'the scene file loaded');
  const back = (await page.evaluate(() => window.telearm.scene.items)).find((i) => i.id === held);
  assert.ok(back && dist(back.position_mm, toolA) < 1, `the loaded object: ${JSON.stringify(back)}`);
  await shot(page, 'tour');

  // ---- the lease between two pages, then E-STOP from the page without it.
  step('lease');
  const b = await open(lowRes);
  await waitFor(b.page, () => window.telearm.lastState?.lease?.you === false && window.telearm.lastState.lease.holder !== null, null, 5000, 'B sees A holding');
  assert.match(await tid(b.page, 'lease-status').innerText(), /someone else/);
  await tid(page, 'lease-release').click();
  await waitFor(b.page, () => window.telearm.lastState.lease.holder === null, null, 3000, 'B sees nobody holding');
  await waitFor(page, () => document.querySelector('[data-testid="lease-status"]').textContent === 'nobody', null, 3000, 'A showing nobody holding');
  await tid(b.page, 'lease-take').click();
  await waitFor(b.page, () => window.telearm.lastState.lease.you === true, null, 3000, 'B holding');
  await waitFor(page, () => /someone else/.test(document.querySelector('[data-testid="lease-status"]').textContent), null, 3000, 'A sees B holding');
  await tid(b.page, 'lease-release').click();
  await waitFor(page, () => window.telearm.lastState.lease.holder === null, null, 3000, 'B released');
  await tid(page, 'lease-take').click();
  await waitFor(page, () => window.telearm.lastState.lease.you === true, null, 3000, 'A holding again');
  await waitFor(page, () => ['ARMED', 'HOLD'].includes(window.telearm.lastState.state), null, 3000, 'still armed');
  await tid(b.page, 'estop').click();
  await waitFor(page, () => window.telearm.lastState.state === 'ESTOP' && window.telearm.lastState.device.status === 'estop', null, 3000, 'ESTOP from the page without the lease');
  assert.equal((await state(b.page)).lease.you, false);
  await tid(page, 'reset').click();
  await tid(page, 'reset-confirm').click();
  await waitStationState(page, 'IDLE');
  await tid(page, 'arm').click();
  await waitFor(page, () => ['ARMED', 'HOLD'].includes(window.telearm.lastState.state), null, 5000, 'armed after reset');
  await tid(page, 'disarm').click();
  await waitStationState(page, 'IDLE');

  const errors = [...await pageErrors(page, consoleLog), ...await pageErrors(b.page)];
  assert.deepEqual(errors, [], `the clean tour showed errors:\n${errors.join('\n')}`);
  }
}, { timeout: 150000 });

// ------------------------------------------------------------------ URDF visuals (meshes served by the station)
// Where a visual must be drawn is computed here from the files themselves (our own STL and
// Collada readers, the URDF conventions) and the state's frames, not with the UI's code.

const dataDir = path.join(repoRoot, 'tests', 'data');

/** An STL's vertices (file units): binary when the size matches the triangle count, else ASCII. */
function stlVertices(buf) {
  const out = [];
  if (buf.length >= 84 && 84 + 50 * buf.readUInt32LE(80) === buf.length) {
    const n = buf.readUInt32LE(80);
    for (let t = 0; t < n; t++) for (let k = 0; k < 3; k++) {
      const o = 84 + 50 * t + 12 + 12 * k;
      out.push([buf.readFloatLE(o), buf.readFloatLE(o + 4), buf.readFloatLE(o + 8)]);
    }
  } else {
    for (const m of buf.toString('utf8').matchAll(/vertex\s+(\S+)\s+(\S+)\s+(\S+)/g)) out.push([Number(m[1]), Number(m[2]), Number(m[3])]);
  }
  return out;
}

/**
 * A one-geometry Collada file's vertices in metres on the link's axes: the node's <translate>
 * times <unit meter>; <up_axis> turns nothing (URDF tools, RViz and MoveIt, ignore it).
 */
function daeVertices(text) {
  const meter = Number(/<unit[^>]*meter="([^"]+)"/.exec(text)?.[1] ?? 1);
  const tr = (/<translate>([^<]+)<\/translate>/.exec(text)?.[1] ?? '0 0 0').trim().split(/\s+/).map(Number);
  const f = /<float_array[^>]*>([^<]+)<\/float_array>/.exec(text)[1].trim().split(/\s+/).map(Number);
  const out = [];
  for (let i = 0; i < f.length; i += 3) {
    out.push([0, 1, 2].map((k) => (f[i + k] + tr[k]) * meter));
  }
  return out;
}

/** Vertices of a welcome visual in its shape frame (mm): box corners, or the mesh file's vertices × 1000 × scale. */
function shapeVertices(v, dir) {
  if (v.kind === 'box') {
    const h = v.size_mm.map((s) => s / 2), out = [];
    for (const sx of [-1, 1]) for (const sy of [-1, 1]) for (const sz of [-1, 1]) out.push([sx * h[0], sy * h[1], sz * h[2]]);
    return out;
  }
  const file = path.join(dir, decodeURIComponent(v.mesh_url.replace(/^\/meshes\//, '')));
  const raw = fs.readFileSync(file);
  const verts = file.endsWith('.dae') ? daeVertices(raw.toString('utf8')) : stlVertices(raw);
  return verts.map((p) => p.map((c, k) => c * 1000 * v.scale[k]));
}

/** 3×4 row-major a·b. */
const mul34 = (a, b) => {
  const r = [];
  for (let i = 0; i < 3; i++) for (let j = 0; j < 4; j++) r.push(a[4 * i] * b[j] + a[4 * i + 1] * b[4 + j] + a[4 * i + 2] * b[8 + j] + (j === 3 ? a[4 * i + 3] : 0));
  return r;
};
function expectedBox(frame, v, verts) {
  const T = mul34(frame, v.T_frame_shape);
  const min = [Infinity, Infinity, Infinity], max = [-Infinity, -Infinity, -Infinity];
  for (const p of verts) for (let i = 0; i < 3; i++) {
    const w = T[4 * i] * p[0] + T[4 * i + 1] * p[1] + T[4 * i + 2] * p[2] + T[4 * i + 3];
    min[i] = Math.min(min[i], w); max[i] = Math.max(max[i], w);
  }
  return { min, max };
}
const boxErr = (a, b) => Math.max(...[0, 1, 2].flatMap((i) => [Math.abs(a.min[i] - b.min[i]), Math.abs(a.max[i] - b.max[i])]));
const centre = (b) => b.min.map((m, i) => (m + b.max[i]) / 2);

/**
 * Waits until every box and mesh visual (indices `which`) is drawn within 0.5 mm of where the
 * state's frames put it, on the measured and the commanded arm; returns the measured boxes.
 * Polls because a render may lag the newest state by a frame.
 */
async function checkPlacement(page, dir, which, timeout = 10000) {
  const welcome = await page.evaluate(() => window.telearm.welcome);
  const vis = welcome.model.visuals;
  const verts = new Map(which.map((i) => [i, shapeVertices(vis[i], dir)]));
  const t0 = Date.now();
  let worst;
  for (;;) {
    const got = await page.evaluate((which) => ({ st: window.telearm.lastState,
      boxes: which.map((i) => [window.telearm.visualBox(i, 'measured'), window.telearm.visualBox(i, 'commanded')]) }), which);
    worst = { err: 0 };
    const measured = [];
    which.forEach((i, k) => {
      for (const [j, arm, frames] of [[0, 'measured', got.st.frames_measured], [1, 'commanded', got.st.frames_commanded]]) {
        const want = expectedBox(frames[vis[i].frame], vis[i], verts.get(i));
        const box = got.boxes[k][j];
        const err = box && box.visible ? boxErr(box, want) : Infinity;
        if (err > worst.err || !(err <= worst.err)) worst = { err, i, arm, link: vis[i].link, want, box };
        if (j === 0) measured.push(box);
      }
    });
    if (worst.err < 0.5) return measured;
    if (Date.now() - t0 > timeout) assert.fail(`visual ${worst.i} (${worst.link}, ${worst.arm}) drawn ${worst.err.toFixed(2)} mm from where the URDF puts it: ${JSON.stringify({ want: worst.want, drawn: worst.box })}`);
    await sleep(100);
  }
}

const waitMeshesSettled = (page, timeout = 20000) =>
  waitFor(page, () => window.telearm.visuals.meshes > 0 && window.telearm.visuals.pending === 0, null, timeout, 'every mesh loaded or failed');

e2e('URDF meshes: so101_class.urdf draws its gripper STL and boxes where the URDF says', async ({ open, shot }) => {
  const { page } = await open();
  await waitMeshesSettled(page);
  const vis = await page.evaluate(() => window.telearm.visuals);
  assert.deepEqual(vis.failed, [], `failed meshes: ${JSON.stringify(vis.failed)}`);
  assert.equal(vis.meshes, 1);
  assert.equal(vis.loaded, 1);
  const visuals = (await page.evaluate(() => window.telearm.welcome.model.visuals));
  const which = visuals.flatMap((v, i) => (v.kind === 'box' || v.kind === 'mesh' ? [i] : []));
  assert.ok(which.length >= 3, `boxes and meshes: ${which}`);
  await checkPlacement(page, dataDir, which);
  const { capsules, balls } = await page.evaluate(() => window.telearm.visuals);
  assert.deepEqual({ capsules, balls }, { capsules: 0, balls: 0 }, 'no capsule or ball when every shape is drawn');
  await shot(page, 'so101');
}, { stationArgs: ['--model', path.join(dataDir, 'so101_class.urdf')] });

e2e('URDF meshes: binary STL, Collada mm Z_UP and m Y_UP land where the URDF says and follow the joints', async ({ open, shot }) => {
  const { page } = await open();
  await waitMeshesSettled(page);
  const vis = await page.evaluate(() => window.telearm.visuals);
  assert.deepEqual(vis.failed, [], `failed meshes: ${JSON.stringify(vis.failed)}`);
  const welcome = await page.evaluate(() => window.telearm.welcome);
  const meshes = welcome.model.visuals.flatMap((v, i) => (v.kind === 'mesh' ? [i] : []));
  assert.deepEqual(meshes.map((i) => welcome.model.visuals[i].mesh_path.split('/').at(-1)),
    ['base.stl', 'upper_arm_mm_zup.dae', 'lower_arm_m_yup.dae', 'gripper.stl']);
  assert.equal(vis.loaded, 4);
  assert.equal(vis.fetches, new Set(meshes.map((i) => welcome.model.visuals[i].mesh_url)).size, 'one fetch per mesh URL');
  const before = await checkPlacement(page, dataDir, meshes);
  await shot(page, 'home');
  await arm(page);
  await setMode(page, 'direct');
  const offsets = { shoulder_pan: 25, shoulder_lift: 20, elbow_flex: -25, wrist_flex: 20, wrist_roll: 40 };
  await jointTarget(page, nearHome(welcome, offsets));
  const after = await checkPlacement(page, dataDir, meshes);
  const moved = (k) => dist(centre(before[k]), centre(after[k]));
  assert.ok(moved(0) < 0.5, `the base mesh moved ${moved(0).toFixed(1)} mm`);
  for (const k of [1, 2, 3]) assert.ok(moved(k) > 15, `mesh ${k} moved only ${moved(k).toFixed(1)} mm with the joints`);
  await shot(page, 'moved');
}, { stationArgs: ['--model', path.join(dataDir, 'so101_class_meshes.urdf')], timeout: 90000 });

e2e('URDF meshes: a missing, a broken, an unserved and an OBJ mesh fall back to capsules with a note', async ({ open, consoleLog, shot }) => {
  const { page } = await open();
  await waitMeshesSettled(page);
  const vis = await page.evaluate(() => window.telearm.visuals);
  const byFile = Object.fromEntries(vis.failed.map((f) => [f.path.split('/').at(-1), f]));
  assert.equal(vis.failed.length, 4, JSON.stringify(vis.failed));
  assert.match(byFile['missing.stl']?.reason ?? '', /HTTP 404/);
  assert.match(byFile['broken.dae']?.reason ?? '', /parse error|not a Collada/);
  assert.match(byFile['base.stl']?.reason ?? '', /not served/);
  assert.equal(byFile['base.stl'].url, null);
  assert.match(byFile['wrist.obj']?.reason ?? '', /unsupported mesh format "\.obj"/);
  assert.equal(vis.loaded, 1, 'the good Collada file still loads');
  // The failed links' capsules and joint balls stand in (frames 0 base, 2 upper arm, 4 wrist,
  // 5 gripper): the upper arm's capsule (frame 1 → 2), the wrist's (3 → 4) and the gripper's
  // (5 → tool; 4 → 5 is zero long); the base has a ball only. The rest are shapes.
  await waitFor(page, () => window.telearm.visuals.capsules === 3 && window.telearm.visuals.balls === 4, null, 5000,
    'three fallback capsules and four balls');
  const notes = await tid(page, 'messages').innerText();
  for (const f of ['missing.stl', 'broken.dae', '/opt/telearm-nowhere/base.stl', 'wrist.obj']) assert.ok(notes.includes(f), `no note names ${f}: ${notes}`);
  const good = (await page.evaluate(() => window.telearm.welcome.model.visuals)).flatMap((v, i) => (v.mesh_path?.endsWith('lower_arm_m_yup.dae') ? [i] : []));
  await checkPlacement(page, fallbackDir, good);
  // Still rendering, nothing thrown, and no reload loop: one fetch per URL.
  const n0 = await page.evaluate(() => window.telearm.stateCount);
  await waitFor(page, (n0) => window.telearm.stateCount > n0 + 10 && window.telearm.fps > 0, n0, 5000, 'states still rendered');
  assert.equal((await page.evaluate(() => window.telearm.visuals)).fetches, 4);
  assert.deepEqual(consoleLog.filter((l) => l.startsWith('pageerror')), []);
  await shot(page, 'fallback');
}, { stationArgs: () => ['--model', writeFallbackUrdf()] });

let fallbackDir = null;
/**
 * A copy of so101_class_meshes.urdf in a temp dir: gripper → a missing STL, upper arm → a broken
 * DAE, base → an absolute path (no URL), wrist → an OBJ file (served, but not a format the UI reads).
 */
function writeFallbackUrdf() {
  fallbackDir = fs.mkdtempSync(path.join(os.tmpdir(), 'telearm-e2e-meshes-'));
  fs.mkdirSync(path.join(fallbackDir, 'meshes'));
  fs.copyFileSync(path.join(dataDir, 'meshes', 'lower_arm_m_yup.dae'), path.join(fallbackDir, 'meshes', 'lower_arm_m_yup.dae'));
  // The base's <collision> mesh: the station builds the planner's collision model from it and
  // refuses a URDF whose collision mesh it cannot read (this case is about the visuals only).
  fs.copyFileSync(path.join(dataDir, 'meshes', 'base.stl'), path.join(fallbackDir, 'meshes', 'base.stl'));
  fs.writeFileSync(path.join(fallbackDir, 'meshes', 'wrist.obj'), 'v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nf 1 2 3\n');
  fs.writeFileSync(path.join(fallbackDir, 'meshes', 'broken.dae'), '<COLLADA version="1.4.1"><asset><unit meter="0.001"/></asset><library_geometries><geometry');
  let xml = fs.readFileSync(path.join(dataDir, 'so101_class_meshes.urdf'), 'utf8');
  const swap = (from, to) => { assert.ok(xml.includes(from), `so101_class_meshes.urdf changed: no ${from}`); xml = xml.replace(from, to); };
  swap('<mesh filename="meshes/gripper.stl"/>', '<mesh filename="meshes/missing.stl"/>');
  swap('<mesh filename="meshes/upper_arm_mm_zup.dae"/>', '<mesh filename="meshes/broken.dae"/>');
  swap('<sphere radius="0.02"/>', '<mesh filename="meshes/wrist.obj"/>');
  swap('<geometry><mesh filename="package://so101_class/meshes/base.stl" scale="0.001 0.001 0.001"/></geometry>\n      <material',
       '<geometry><mesh filename="/opt/telearm-nowhere/base.stl" scale="0.001 0.001 0.001"/></geometry>\n      <material');
  const file = path.join(fallbackDir, 'arm.urdf');
  fs.writeFileSync(file, xml);
  return file;
}
after(() => { if (fallbackDir) fs.rmSync(fallbackDir, { recursive: true, force: true }); });

// ------------------------------------------------------------------ the SO-101's heavy meshes, simplified
// The page simplifies every mesh once at load (web/src/robot_visuals.ts: meshoptimizer within a
// bounded error). Checked here against the STL files themselves, in node: fewer triangles than the
// file but some on every link, the renderer drawing fewer than the files hold, every vertex of the
// file within SO101_TOLERANCE_MM of the drawn surface, and every drawn vertex one of the file's.
const SO101_TOLERANCE_MM = 1.0; // the bound docs/web.md states (MESH_TOLERANCE_MM in robot_visuals.ts)
const so101Dir = path.join(repoRoot, 'models', 'so101');

/** A binary STL's triangles in mm (9 numbers each) and its distinct vertices in mm. */
function stlMm(file, scale) {
  const buf = fs.readFileSync(file);
  const n = buf.readUInt32LE(80);
  assert.equal(buf.length, 84 + 50 * n, `${file}: not a binary STL of ${n} triangles`);
  const tris = new Float64Array(n * 9);
  const seen = new Map();
  for (let t = 0; t < n; t++) for (let k = 0; k < 9; k++) tris[t * 9 + k] = buf.readFloatLE(84 + 50 * t + 12 + 4 * k) * 1000 * scale[k % 3];
  for (let i = 0; i < tris.length; i += 3) seen.set(`${tris[i]},${tris[i + 1]},${tris[i + 2]}`, i);
  const points = new Float64Array(seen.size * 3);
  let j = 0;
  for (const i of seen.values()) { points[j++] = tris[i]; points[j++] = tris[i + 1]; points[j++] = tris[i + 2]; }
  return { triangles: n, tris, points };
}

e2e('URDF meshes: the SO-101 draws its 13 STL meshes simplified, every link, within 1 mm of the files', async ({ open, shot }) => {
  const { page } = await open();
  await waitMeshesSettled(page, 90000);
  const vis = await page.evaluate(() => window.telearm.visuals);
  assert.deepEqual(vis.failed, [], `failed meshes: ${JSON.stringify(vis.failed)}`);
  const visuals = await page.evaluate(() => window.telearm.welcome.model.visuals);
  const meshIdx = visuals.flatMap((v, i) => (v.kind === 'mesh' ? [i] : []));
  assert.equal(meshIdx.length, 17, 'so101_new_calib.urdf has 17 mesh visuals');
  assert.equal(vis.loaded, 17);
  assert.equal(vis.fetches, 13, 'one fetch per STL file');
  // Every link with a mesh is drawn with triangles, fewer than its files'.
  const perLink = new Map();
  const byUrl = new Map();
  let fileSum = 0, drawnSum = 0;
  for (const i of meshIdx) {
    const g = await page.evaluate((i) => { const m = window.telearm.meshGeometry(i); return m && { ...m, positions: m.positions.length }; }, i);
    assert.ok(g, `visual ${i} (${visuals[i].link}): no geometry`);
    const file = path.join(so101Dir, decodeURIComponent(visuals[i].mesh_url.replace(/^\/meshes\//, '')));
    const fileTris = fs.readFileSync(file).readUInt32LE(80);
    assert.equal(g.triangles_file, fileTris, `${path.basename(file)}: the page read ${g.triangles_file} triangles, the file has ${fileTris}`);
    assert.ok(g.simplified, `${path.basename(file)} was not simplified: ${g.note}`);
    assert.ok(g.triangles > 0 && g.triangles < fileTris, `${path.basename(file)}: ${g.triangles} triangles drawn of the file's ${fileTris}`);
    assert.equal(g.positions, g.triangles * 9);
    const l = perLink.get(g.link) ?? { drawn: 0, file: 0 };
    l.drawn += g.triangles; l.file += fileTris;
    perLink.set(g.link, l);
    fileSum += fileTris; drawnSum += g.triangles;
    if (!byUrl.has(g.url)) byUrl.set(g.url, { i, file, scale: visuals[i].scale });
  }
  for (const [link, l] of perLink) assert.ok(l.drawn > 0 && l.drawn < l.file, `link ${link}: ${l.drawn} triangles drawn, ${l.file} in its files`);
  // The renderer's own count (renderer.info of the last frame): at least the solid arm's meshes
  // (the ghost lies on it and is not drawn; the gizmo and arrows add a few), far fewer than the files.
  await page.evaluate(() => window.telearm.send({ type: 'heartbeat' }).catch(() => null));
  const ri = await page.evaluate(() => window.telearm.renderInfo);
  assert.ok(ri.triangles >= drawnSum && ri.triangles < drawnSum + 5000,
    `renderer drew ${ri.triangles} triangles a frame; the meshes as simplified have ${drawnSum} (files: ${fileSum})`);
  assert.ok(ri.triangles < fileSum / 5, `renderer drew ${ri.triangles} triangles a frame, the files have ${fileSum}`);
  // Shape: every vertex of each file within the bound of the drawn surface, and every drawn vertex on the file.
  const report = [];
  for (const [url, { i, file, scale }] of byUrl) {
    const drawn = await page.evaluate((i) => window.telearm.meshGeometry(i).positions, i);
    const mm = Float64Array.from(drawn, (v, k) => v * 1000 * scale[k % 3]);
    const orig = stlMm(file, scale);
    const away = pointsToSurface(orig.points, mm, SO101_TOLERANCE_MM);
    assert.equal(away.over.length, 0, `${path.basename(file)}: ${away.over.length} of its ${away.checked} vertices are farther than ` +
      `${SO101_TOLERANCE_MM} mm from the drawn surface (up to ${away.max.toFixed(3)} mm)`);
    const onFile = pointsToSurface(mm, orig.tris, 0.001);
    assert.equal(onFile.over.length, 0, `${path.basename(file)}: ${onFile.over.length} drawn vertices are off the file's surface (up to ${onFile.max.toFixed(3)} mm)`);
    report.push({ file: path.basename(file), url, triangles_file: orig.triangles, triangles: drawn.length / 9, max_error_mm: Number(away.max.toFixed(3)) });
  }
  fs.writeFileSync(path.join(artifacts, 'so101-meshes.json'), JSON.stringify({ tolerance_mm: SO101_TOLERANCE_MM, triangles_file: fileSum,
    triangles_drawn: drawnSum, renderer_triangles: ri.triangles, meshes: report }, null, 1) + '\n');
  await shot(page, 'so101');
}, { stationArgs: ['--model', 'so101'], robot: 'sim', timeout: 240000 });

// ------------------------------------------------------------------ bus servos
// The SO-101 on six emulated STS3215 (telearm-bussim, the Feetech protocol over a pty): the page
// arms it, a joint and the jaw move and are measured back from the servos' Present_Position, and
// the overload bit that servo id 3 reports (injected by the emulator) is named on its joint's row
// (elbow_flex, channel 2) and in the counters, and on no other row.
e2e('bus arm: the SO-101 on emulated STS3215 servos arms, moves in direct, inverse and trajectory, and shows a servo\'s overload on its joint', async ({ open, shot }) => {
  const { page } = await open();
  await waitFor(page, () => window.telearm.welcome?.robot?.startsWith('bussim'), null, 20000, 'welcome from the bussim backend');
  const welcome = await page.evaluate(() => window.telearm.welcome);
  assert.deepEqual(welcome.model.joints.map((j) => j.servo_channel), [0, 1, 2, 3, 4]);
  assert.equal(welcome.model.gripper_channel, 5);
  await arm(page);
  // The fault is in every status packet of id 3, so it shows as soon as the servos are read.
  await waitFor(page, () => document.querySelector('[data-testid="joint-fault-2"]')?.textContent === 'overload', null, 10000,
    'overload on the elbow_flex row');
  assert.equal(await tid(page, 'joint-fault-2').isVisible(), true);
  for (const i of [0, 1, 3, 4]) assert.equal(await tid(page, `joint-fault-${i}`).isVisible(), false, `joint ${i} shows no fault`);
  assert.equal(await tid(page, 'gripper-fault').isVisible(), false);
  assert.match(await tid(page, 'counters').innerText(), /servo faults\s+id 3: overload/);
  const target = welcome.model.joints.map((j) => j.home_deg);
  target[0] += 20; target[3] -= 15;
  await jointTarget(page, target);
  const st = await state(page);
  assert.ok(Math.abs(st.q_measured_deg[0] - target[0]) < 1, `shoulder_pan measured ${st.q_measured_deg[0]}, commanded ${target[0]}`);
  assert.ok(st.device.servos.every((h) => h.replies > 0 && !h.stale), JSON.stringify(st.device.servos));
  // Inverse: the tool 25 mm lower, typed into the pose fields; the measured tool (from the servos'
  // positions through FK) gets there.
  step('inverse: tool 25 mm lower');
  await setMode(page, 'inverse');
  const goal = [st.tool.position_mm[0], st.tool.position_mm[1], st.tool.position_mm[2] - 25];
  await enterPose(page, goal, st.tool.zyx_deg);
  await waitFor(page, (g) => { const m = window.telearm.lastState?.tool_measured?.position_mm;
    return m && Math.hypot(m[0] - g[0], m[1] - g[1], m[2] - g[2]) < 3; }, goal, 15000, 'the measured tool at the typed pose');
  await waitSettled(page);
  // Trajectory: two joint waypoints played; the arm ends at the last, measured.
  step('trajectory: two waypoints');
  const w1 = welcome.model.joints.map((j) => j.home_deg), w2 = w1.slice();
  w1[0] -= 15; w2[0] += 10; w2[2] += 20;
  for (const m of [{ type: 'waypoints_set', waypoints: [{ deg: w1 }, { deg: w2 }] }, { type: 'play', space: 'joint' }]) {
    const r = await page.evaluate((m) => window.telearm.send(m), m);
    assert.ok(r.ok, `${m.type}: ${r.code} ${r.error}`);
  }
  await waitSettled(page, w2, 20000);
  assert.equal((await state(page)).mode, 'trajectory');
  // The jaw: the gripper slider drives servo 6, and its measured angle follows.
  const jaw0 = st.gripper_joint.measured_deg;
  await setRange(page, 'gripper', 1);
  await waitFor(page, (j0) => Math.abs(window.telearm.lastState.gripper_joint.measured_deg - j0) > 20, jaw0, 10000, 'the jaw measured opening');
  await shot(page, 'bus-overload');
}, { robot: 'bussim', stationArgs: ['--model', 'so101', '--bussim-args', '--error-bits 3:0x20'], timeout: 90000 });

// ------------------------------------------------------------------ remote operation (issue 16)
// The link badge and alarm (web/src/link_panel.ts), the input timing envelope on every message
// (conn.ts), the commanded ghost's default on a slow link (overlays_panel.ts), the camera view.
e2e('remote: every message carries seq and t_client_ms, the link badge shows RTT and state age, no alarm; the station killed raises the alarm within 2 s', async ({ station, open, consoleLog, shot }) => {
  const { page } = await open();
  // The station pings every 500 ms and reports after each answer: a finite RTT within a few s.
  await waitFor(page, () => Number.isFinite(window.telearm.link?.rtt_ms) && Number.isFinite(window.telearm.link?.rtt_min_ms), null, 8000, 'a link report with a measured RTT');
  await waitFor(page, () => !window.telearm.linkView.alarm && document.querySelector('[data-testid="link-alarm"]').hidden, null, 5000, 'no link alarm while states flow');
  const got = await page.evaluate(() => {
    const age = window.telearm.stateAgeMs; // refreshes the badge from the latest report first
    const l = window.telearm.link;
    return { l, age, text: Object.fromEntries(['rtt', 'age', 'jitter', 'scale', 'dropped'].map((k) =>
      [k, document.querySelector(`[data-testid="link-${k}"]`).textContent])), sent: window.telearm.log.map((e) => e.sent), now: performance.timeOrigin + performance.now() };
  });
  // The age: since the last state (the station sends tens a second) + rtt_min/2; under the alarm's 500 ms.
  assert.ok(got.age >= got.l.rtt_min_ms / 2 && got.age < 500, `state age ${got.age} ms (rtt_min ${got.l.rtt_min_ms} ms)`);
  assert.equal(got.text.rtt, `${got.l.rtt_ms.toFixed(1)} (min ${got.l.rtt_min_ms.toFixed(1)})`);
  assert.match(got.text.age, /^\d+$/);
  assert.equal(got.text.jitter, got.l.jitter_ms.toFixed(1));
  assert.equal(got.text.scale, got.l.speed_scale.toFixed(2));
  assert.equal(got.text.dropped, String(got.l.dropped_old + got.l.dropped_out_of_order));
  assert.ok(got.l.speed_scale > 0.25 - 1e-9 && got.l.speed_scale <= 1, `speed scale ${got.l.speed_scale}`);  // a busy machine's loopback can exceed 100 ms
  // The envelope on every logged message (hello, lease ...): seq strictly rising, t_client_ms this page's clock.
  assert.ok(got.sent.length >= 1, 'some messages logged');
  for (const [i, m] of got.sent.entries()) {
    assert.ok(Number.isInteger(m.seq) && m.seq >= 0, `message ${i} ${JSON.stringify(m)}: no seq`);
    if (i) assert.ok(m.seq > got.sent[i - 1].seq, `seq not rising: ${got.sent[i - 1].seq} then ${m.seq}`);
    assert.ok(Math.abs(m.t_client_ms - got.now) < 60000 && m.t_client_ms <= got.now, `t_client_ms ${m.t_client_ms} vs now ${got.now}`);
  }
  // A jog stream is stamped too, and the station judges it timed: its timed-input count rises (link report's
  // dropped counters stay 0, and no stale_input came back).
  await arm(page);
  await setMode(page, 'direct');
  await page.keyboard.down('ArrowUp');
  await waitFor(page, () => window.telearm.lastState?.state === 'MOVING', null, 5000, 'MOVING while the jog key is held');
  await page.keyboard.up('ArrowUp');
  const jogs = await page.evaluate(() => window.telearm.log.map((e) => e.sent).filter((m) => m.type === 'joint_jog'));
  assert.ok(jogs.length >= 1 && jogs.every((m) => Number.isInteger(m.seq) && Number.isFinite(m.t_client_ms)), JSON.stringify(jogs.slice(0, 3)));
  assert.equal(await page.evaluate(() => window.telearm.staleInputs), 0);
  assert.deepEqual(await pageErrors(page, consoleLog), []);
  // A page whose stamps are 2 s behind (its inputs as if held up 2 s on the way): the station drops
  // each jog as stale_input, the arm does not move, the page counts them with no note per jog.
  await waitSettled(page);
  const q0 = (await state(page)).q_commanded_deg;
  await page.evaluate(() => { window.__origin = performance.timeOrigin; Object.defineProperty(performance, 'timeOrigin', { value: window.__origin - 2000, configurable: true }); });
  await page.keyboard.down('ArrowUp');
  try {
    await waitFor(page, () => window.telearm.staleInputs >= 5, null, 5000, 'five stale_input replies to the held-up jogs');
  } finally { await page.keyboard.up('ArrowUp'); }
  await waitFor(page, () => Number(document.querySelector('[data-testid="link-dropped"]').textContent) >= 5, null, 3000, 'the dropped count in the badge');
  assert.ok(maxAbsDiff((await state(page)).q_commanded_deg, q0) < 0.01, 'stale jogs moved nothing');
  const notes = await page.evaluate(() => window.telearm.notes.filter((n) => /stale/.test(n.text)).length);
  assert.equal(notes, 0, 'no note per stale jog');
  assert.match(await tid(page, 'link-dropped').getAttribute('title'), /too old.*stale_input replies to this page: \d+ \(last: joint_jog: \d+ ms old/);
  await page.evaluate(() => Object.defineProperty(performance, 'timeOrigin', { value: window.__origin, configurable: true }));
  // The predictive display: a report over 50 ms switches the ghost on (once per rise: the operator may turn it off again).
  await tid(page, 'ov-ghost').click();
  assert.equal(await page.evaluate(() => window.telearm.ghostOn), false);
  // One turn of the page: the station's own reports (loopback, under 40 ms) cannot come between.
  const g = await page.evaluate((l) => {
    const box = document.querySelector('[data-testid="ov-ghost"]');
    window.telearm.onLinkReport(l);
    const on = [window.telearm.ghostOn, box.checked];
    box.click();  // the operator turns it off on the slow link ...
    window.telearm.onLinkReport(l);
    const off = [window.telearm.ghostOn, box.checked];  // ... and it stays off
    box.click();
    return { on, off, back: window.telearm.ghostOn };
  }, { ...got.l, rtt_ms: 80, rtt_min_ms: 75 });
  assert.deepEqual(g, { on: [true, true], off: [false, false], back: true }, 'ghost: on over 50 ms, then the operator\'s choice');
  assert.ok((await page.evaluate(() => window.telearm.notes.map((n) => n.text))).some((t) => /round trip 80 ms: the commanded ghost is on/.test(t)));
  await shot(page, 'link');
  // The station gone: no states, the socket closes; the alarm within 2 s of the kill.
  const t0 = Date.now();
  const stopped = station.stop();
  await waitFor(page, () => !document.querySelector('[data-testid="link-alarm"]').hidden, null, 2000, 'the link alarm after the station was killed');
  const ms = Date.now() - t0;
  assert.ok(ms <= 2000, `alarm after ${ms} ms`);
  assert.match(await tid(page, 'link-alarm').innerText(), /LINK ALARM/);
  await stopped;
  await shot(page, 'link-alarm');
}, { timeout: 60000 });

// The camera relay (telearm run --camera): lavfi's test pattern through the station to the page.
e2e('remote: the camera view shows decoded 640x480 frames with a finite age and a rising count; PiP moves it over the 3D view', async ({ open, consoleLog, shot }) => {
  const { page } = await open();
  const cam = await page.evaluate(() => window.telearm.welcome.camera);
  assert.ok(cam && typeof cam.url === 'string', `welcome.camera: ${JSON.stringify(cam)}`);
  await waitFor(page, () => window.telearm.camera?.frames >= 2 && window.telearm.camera.state === 'streaming', null, 15000, 'camera frames drawn');
  // The size the page decoded (recorded at each frame's load: the element's own naturalWidth is 0
  // while the next frame's URL is loading).
  const a = await page.evaluate(() => ({ ...window.telearm.camera }));
  assert.equal(a.naturalWidth, 640, `naturalWidth ${a.naturalWidth}`);
  assert.equal(a.naturalHeight, 480, `naturalHeight ${a.naturalHeight}`);
  assert.equal(a.last.width, 640);
  assert.ok(Number.isFinite(a.ageMs) && a.ageMs >= 0 && a.ageMs < 2000, `frame age ${a.ageMs} ms`);
  assert.match(await tid(page, 'camera-age').innerText(), /^\d+$/);
  assert.match(await tid(page, 'camera-state').innerText(), /^streaming$/);
  await waitFor(page, (n) => window.telearm.camera.frames >= n + 5, a.frames, 10000, 'five more camera frames');
  await waitFor(page, () => Number(document.querySelector('[data-testid="camera-fps"]').textContent) > 0, null, 3000, 'a frame rate');
  // Beside the 3D view, then picture-in-picture over it, and back.
  const inView = () => page.evaluate(() => document.getElementById('view').contains(document.querySelector('[data-testid="camera-view"]')));
  assert.equal(await inView(), false);
  await tid(page, 'camera-pip').click();
  assert.equal(await inView(), true);
  await shot(page, 'camera-pip');
  await tid(page, 'camera-pip').click();
  assert.equal(await inView(), false);
  await shot(page, 'camera');
  const b = await page.evaluate(() => window.telearm.camera);
  assert.ok(b.last.seq > a.last.seq, `seq ${a.last.seq} then ${b.last.seq}`);
  assert.equal(b.badFrames, 0);
  assert.deepEqual(await pageErrors(page, consoleLog), []);
}, { stationArgs: ['--camera', 'lavfi:testsrc2=size=640x480:rate=15'], timeout: 60000 });
