#!/usr/bin/env node
// UI frame-rate benchmark (not a timed test): headless chromium opens the telearm UI against
// `telearm run --robot avrsim` (50 Hz telemetry) and reports the page's frame rate over 5 s.
// Target: >= 55 fps. With --model so101 (the SO-101's 13 STL meshes, ~400k triangles in their
// files, `--robot sim` by default) it waits until every mesh is loaded and simplified, then
// measures; target >= 30 fps. Exits 1 when the target is not met. Usage:
//   node bench/ui_fps.mjs [--url URL (a running station; default: start TELEARM_EXE run)]
//                         [--model so101] [--robot avrsim|sim] [--query 'simplify=0&pr=1' (page options)]
//                         [--seconds 5] [--width 1280] [--height 800] [--json FILE]
// Besides fps it reports the triangles and draw calls of a frame (three's renderer.info), the
// canvas's pixel ratio and chromium's CPU time per frame (all its processes, from /proc): on a
// shared machine fps moves with the load, CPU per frame much less.
import fs from 'node:fs';
import path from 'node:path';
import { startStation, launchBrowser, openUi, sleep, repoRoot } from '../tests/e2e/lib.mjs';

const argv = process.argv.slice(2);
const opt = (name, dflt) => { const i = argv.indexOf(`--${name}`); return i >= 0 ? argv[i + 1] : dflt; };
const seconds = Number(opt('seconds', 5));
const viewport = { width: Number(opt('width', 1280)), height: Number(opt('height', 800)) };
const model = opt('model', null);
const robot = opt('robot', model ? 'sim' : 'avrsim');
const query = opt('query', '');
const targetFps = model ? 30 : 55;
const artifacts = path.join(repoRoot, 'build', 'bench-ui');
const tag = `ui-fps${model ? '-' + path.basename(model).replace(/\.urdf$/, '') : ''}`;

/** CPU time (ms) of every process below this one (chromium's browser, GPU and renderer processes). */
function childrenCpuMs() {
  const hz = 100; // USER_HZ: the kernel reports /proc/PID/stat times in 1/100 s on Linux
  const procs = [];
  for (const d of fs.readdirSync('/proc')) {
    if (!/^\d+$/.test(d)) continue;
    try {
      const s = fs.readFileSync(`/proc/${d}/stat`, 'utf8');
      const f = s.slice(s.lastIndexOf(')') + 2).split(' ');
      procs.push({ pid: Number(d), ppid: Number(f[1]), ms: ((Number(f[11]) + Number(f[12])) * 1000) / hz });
    } catch { /* the process ended */ }
  }
  const mine = new Set([process.pid]);
  for (let grew = true; grew;) {
    grew = false;
    for (const p of procs) if (!mine.has(p.pid) && mine.has(p.ppid)) { mine.add(p.pid); grew = true; }
  }
  return procs.filter((p) => p.pid !== process.pid && mine.has(p.pid)).reduce((t, p) => t + p.ms, 0);
}

let station = null;
let url = opt('url', null);
if (!url) {
  station = await startStation({ name: tag, artifacts, robot, extra: model ? ['--model', model] : [] });
  url = station.url;
}
if (query) url += (url.includes('?') ? '&' : '?') + query;
const browser = await launchBrowser();
let out;
try {
  const { page } = await openUi(browser, url, { viewport });
  const t0 = Date.now();
  await page.waitForFunction(() => window.telearm.visuals.pending === 0, null, { timeout: 120000 });
  const loadS = (Date.now() - t0) / 1000;
  await sleep(3000); // warm-up: shaders compiled, plots filled, the pixel ratio adapted
  const cpu0 = childrenCpuMs();
  const r = await page.evaluate((ms) => new Promise((resolve) => {
    const t = window.telearm;
    let frames = 0, worst = 0, last = performance.now();
    const s0 = t.stateCount;
    const t0 = last;
    const tick = (now) => {
      frames++;
      worst = Math.max(worst, now - last);
      last = now;
      if (now - t0 < ms) requestAnimationFrame(tick);
      else resolve({ frames, seconds: (now - t0) / 1000, worst_frame_ms: worst, states: t.stateCount - s0,
        draws_per_s: t.drawsPerS, js_ms_per_frame: t.frameMs });
    };
    requestAnimationFrame(tick);
  }), seconds * 1000);
  const cpuMs = childrenCpuMs() - cpu0;
  const info = await page.evaluate(() => ({ render: window.telearm.renderInfo, visuals: window.telearm.visuals }));
  out = {
    model: model ?? 'default', robot, query, fps: r.frames / r.seconds, worst_frame_ms: r.worst_frame_ms, telemetry_hz: r.states / r.seconds,
    draws_per_s: r.draws_per_s, js_ms_per_frame: r.js_ms_per_frame, chromium_cpu_ms_per_frame: cpuMs / r.frames,
    triangles_per_frame: info.render.triangles, draw_calls: info.render.calls, pixel_ratio: info.render.pixelRatio,
    mesh_triangles_file: info.visuals.triangles_file, mesh_triangles_drawn: info.visuals.triangles, mesh_load_s: loadS,
    viewport, seconds: r.seconds, target_fps: targetFps,
  };
  await page.screenshot({ path: path.join(fs.mkdirSync(artifacts, { recursive: true }) ?? artifacts, `${tag}.png`) });
  console.log(`ui_fps${model ? ' ' + model : ''}${query ? ' ?' + query : ''}: ${out.fps.toFixed(1)} fps over ${out.seconds.toFixed(1)} s ` +
    `(worst frame ${out.worst_frame_ms.toFixed(0)} ms), telemetry ${out.telemetry_hz.toFixed(1)} Hz, ${out.draws_per_s} draws/s, ` +
    `${out.js_ms_per_frame.toFixed(2)} ms JS/frame, chromium ${out.chromium_cpu_ms_per_frame.toFixed(1)} ms CPU/frame, ` +
    `${out.triangles_per_frame} triangles in ${out.draw_calls} draw calls at pixel ratio ${out.pixel_ratio.toFixed(2)}` +
    (info.visuals.meshes ? `, meshes ${out.mesh_triangles_file} → ${out.mesh_triangles_drawn} triangles (loaded in ${loadS.toFixed(1)} s)` : '') +
    `, ${viewport.width}x${viewport.height} — target >= ${targetFps} fps: ${out.fps >= targetFps ? 'met' : 'NOT met'}`);
  const jf = opt('json', null);
  if (jf) fs.writeFileSync(jf, JSON.stringify(out, null, 1) + '\n');
} finally {
  await browser.close();
  await station?.stop();
}
if (out.fps < targetFps) process.exitCode = 1;
