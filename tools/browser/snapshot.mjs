// Screenshots of a recording in rerun's web viewer, in headless Chromium, at given sim times.
//
// Usage: node snapshot.mjs JOB.json, where the job names the viewer page (served by
// `rerun --serve-web` on loopback), the browser binary and flags, the window size, the
// timeline and the shots: [{"t_s": 5.1, "out": "shot.png"}]. Prints one JSON line: how long the
// recording took to load, what the viewer holds, and where its time cursor was at each shot.
//
// The viewer is driven through the wasm viewer's own control API (`WebHandle.viewer_control`,
// protobuf messages of `rerun.viewer_control.v1alpha1`, encoded here by hand: only three
// requests are needed). Field numbers are those of rerun 0.41, the version the project pins.
import { chromium } from "playwright-core";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";

// -- protobuf, the little that is needed ----------------------------------------------------

function varint(n) {
  const out = [];
  let v = BigInt(n);
  if (v < 0n) v += 1n << 64n;
  do {
    let byte = Number(v & 0x7fn);
    v >>= 7n;
    if (v > 0n) byte |= 0x80;
    out.push(byte);
  } while (v > 0n);
  return out;
}

function field(num, bytes) {
  return [...varint((num << 3) | 2), ...varint(bytes.length), ...bytes];
}

function fieldVarint(num, n) {
  return [...varint(num << 3), ...varint(n)];
}

const utf8 = (s) => [...new TextEncoder().encode(s)];

function decode(bytes) {
  // A message as {field number: [values]}: varints as BigInt, length-delimited as bytes.
  const out = {};
  let i = 0;
  const readVarint = () => {
    let v = 0n;
    let shift = 0n;
    for (;;) {
      const b = bytes[i++];
      v |= BigInt(b & 0x7f) << shift;
      shift += 7n;
      if (b < 0x80) return v;
    }
  };
  while (i < bytes.length) {
    const key = Number(readVarint());
    const num = key >> 3;
    const wire = key & 7;
    let value;
    if (wire === 0) value = readVarint();
    else if (wire === 2) {
      const n = Number(readVarint());
      value = bytes.slice(i, i + n);
      i += n;
    } else if (wire === 1) {
      value = bytes.slice(i, i + 8);
      i += 8;
    } else if (wire === 5) {
      value = bytes.slice(i, i + 4);
      i += 4;
    } else throw new Error(`unexpected wire type ${wire}`);
    (out[num] ??= []).push(value);
  }
  return out;
}

const text = (b) => (b === undefined ? undefined : new TextDecoder().decode(b));
const signed = (v) => (v >= 1n << 63n ? v - (1n << 64n) : v);

// ViewerControlRequest.set_time_cursor (6): SetTimeCursorRequest {timeline (2): {name (1)},
// time (3): {time (1)}, play_state (5): PAUSED = 1}.
function setTimeRequest(timeline, nanos) {
  const request = [
    ...field(2, field(1, utf8(timeline))),
    ...field(3, fieldVarint(1, nanos)),
    ...fieldVarint(5, 1),
  ];
  return new Uint8Array(field(6, request));
}

// GetStateResponse: recordings (3): ViewerRecording {store_id (1), timelines (2):
// ViewerTimeline {timeline (1): {name (1)}, time_range (3): {start (1), end (2)}},
// current_time (3): TimeCursor {timeline (1), time (3): {time (1)}}}; loading (7).
function viewerState(bytes) {
  const msg = decode(bytes);
  const recordings = (msg[3] ?? []).map((raw) => {
    const rec = decode(raw);
    const timelines = (rec[2] ?? []).map((t) => {
      const tl = decode(t);
      const range = tl[3] ? decode(tl[3][0]) : {};
      return {
        name: text(decode(tl[1][0])[1]?.[0]),
        start: tl[3] ? Number(signed(range[1]?.[0] ?? 0n)) : null,
        end: tl[3] ? Number(signed(range[2]?.[0] ?? 0n)) : null,
      };
    });
    let cursor = null;
    if (rec[3]) {
      const tc = decode(rec[3][0]);
      const time = tc[3] ? decode(tc[3][0])[1] : undefined;
      cursor = {
        timeline: tc[1] ? text(decode(tc[1][0])[1]?.[0]) : null,
        time: tc[3] ? Number(signed(time?.[0] ?? 0n)) : null,
      };
    }
    return { store_id: text(rec[1]?.[0]), timelines, cursor };
  });
  return { recordings, loading: (msg[7] ?? []).length };
}

// -- the browser ----------------------------------------------------------------------------

async function state(page) {
  const bytes = await page.evaluate(() => Array.from(window._handle.viewer_state()));
  return viewerState(Uint8Array.from(bytes));
}

async function waitLoaded(page, timeline, deadline) {
  // Loaded: a recording has the timeline, nothing is loading, and its end stopped growing.
  let last = null;
  for (;;) {
    const s = await state(page);
    const rec = s.recordings.find((r) => r.timelines.some((t) => t.name === timeline));
    const end = rec?.timelines.find((t) => t.name === timeline).end ?? null;
    if (rec && s.loading === 0 && end !== null && end === last) return { recording: rec };
    last = end;
    if (Date.now() > deadline) throw new Error(`the recording did not load (state ${JSON.stringify(s)})`);
    await page.waitForTimeout(250);
  }
}

async function shoot(page, timeline, shot) {
  const nanos = Math.round(shot.t_s * 1e9);
  const request = Array.from(setTimeRequest(timeline, nanos));
  await page.evaluate((req) => window._handle.viewer_control(Uint8Array.from(req)), request);
  // Two frames after the cursor moved, so that every view has drawn at the new time.
  await page.evaluate(
    () => new Promise((done) => requestAnimationFrame(() => requestAnimationFrame(done))),
  );
  const s = await state(page);
  await page.screenshot({ path: shot.out });
  const cursor = s.recordings.map((r) => r.cursor).find((c) => c?.timeline === timeline);
  return { t_s: shot.t_s, out: shot.out, cursor_s: cursor?.time == null ? null : cursor.time / 1e9 };
}

async function main() {
  const job = JSON.parse(fs.readFileSync(process.argv[2], "utf8"));
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "rolecast-chromium-"));
  let browser = null;
  const close = async () => {
    if (browser) await browser.close().catch(() => {});
    fs.rmSync(profile, { recursive: true, force: true });
  };
  for (const sig of ["SIGINT", "SIGTERM"]) process.on(sig, () => close().then(() => process.exit(130)));
  try {
    const started = Date.now();
    browser = await chromium.launchPersistentContext(profile, {
      executablePath: job.chromium,
      headless: true,
      args: job.flags,
      viewport: { width: job.width, height: job.height },
    });
    const page = browser.pages()[0] ?? (await browser.newPage());
    const deadline = started + job.timeout_s * 1000;
    await page.goto(job.page, { timeout: job.timeout_s * 1000 });
    await page.waitForFunction(() => window._handle !== undefined, null, {
      timeout: Math.max(1, deadline - Date.now()),
    });
    const started_s = (Date.now() - started) / 1000;
    const { recording } = await waitLoaded(page, job.timeline, deadline);
    const load_s = (Date.now() - started) / 1000;
    const shots = [];
    for (const shot of job.shots) shots.push(await shoot(page, job.timeline, shot));
    process.stdout.write(JSON.stringify({ ok: true, started_s, load_s, recording, shots }) + "\n");
  } catch (err) {
    process.stdout.write(JSON.stringify({ ok: false, error: String(err?.message ?? err) }) + "\n");
    process.exitCode = 1;
  } finally {
    await close();
  }
}

await main();
