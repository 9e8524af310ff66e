#!/usr/bin/env node
// UI frame-rate benchmark (not a timed test): headless chromium opens the telearm UI against
// `telearm run --robot avrsim` (50 Hz telemetry) and reports the page's frame rate over 5 s.
// Target: >= 55 fps.  Usage:
//   node bench/ui_fps.mjs [--url URL (a running station; default: start TELEARM_EXE run)]
//                         [--seconds 5] [--width 1280] [--height 800] [--json FILE]
import fs from 'node:fs';
import path from 'node:path';
import { startStation, launchBrowser, openUi, sleep, repoRoot } from '../tests/e2e/lib.mjs';

const argv = process.argv.slice(2);
const opt = (name, dflt) => { const i = argv.indexOf(`--${name}`); return i >= 0 ? argv[i + 1] : dflt; };
const seconds = Number(opt('seconds', 5));
const viewport = { width: Number(opt('width', 1280)), height: Number(opt('height', 800)) };
const artifacts = path.join(repoRoot, 'build', 'bench-ui');

let station = null;
let url = opt('url', null);
if (!url) { station = await startStation({ name: 'ui-fps', artifacts }); url = station.url; }
const browser = await launchBrowser();
try {
  const { page } = await openUi(browser, url, { viewport });
  await sleep(2000); // warm-up: shaders compiled, plots filled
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
  const out = {
    fps: r.frames / r.seconds, worst_frame_ms: r.worst_frame_ms, telemetry_hz: r.states / r.seconds,
    draws_per_s: r.draws_per_s, js_ms_per_frame: r.js_ms_per_frame, viewport, seconds: r.seconds, target_fps: 55,
  };
  await page.screenshot({ path: path.join(fs.mkdirSync(artifacts, { recursive: true }) ?? artifacts, 'ui-fps.png') });
  console.log(`ui_fps: ${out.fps.toFixed(1)} fps over ${out.seconds.toFixed(1)} s (worst frame ${out.worst_frame_ms.toFixed(0)} ms), ` +
    `telemetry ${out.telemetry_hz.toFixed(1)} Hz, ${out.draws_per_s} draws/s, ${out.js_ms_per_frame.toFixed(2)} ms JS/frame, ` +
    `${viewport.width}x${viewport.height} — target >= 55 fps: ${out.fps >= 55 ? 'met' : 'NOT met'}`);
  const jf = opt('json', null);
  if (jf) fs.writeFileSync(jf, JSON.stringify(out, null, 1) + '\n');
} finally {
  await browser.close();
  await station?.stop();
}
