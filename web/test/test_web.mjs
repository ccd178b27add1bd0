// Drives web/index.html in headless Chromium (WebGPU on SwiftShader) and compares the page's
// four planes with the native CLI's npy files for the same image, passes and seed. Then the
// page's other controls: anytime predictions (a budget, a convergence tolerance) give the bits
// of that many passes; the shipped ensemble streamed through one weight slot gives the bits of
// the resident ensemble; f32 weights give the bits of the weights as stored; Winograd convs
// (both tiles) match the native CLI's planes as the direct ones do.
//
//   node web/test/test_web.mjs --native DIR --image NAME --passes M --seed S [--screenshot PNG]
//
// Serves web/ itself on a free port of 127.0.0.1. Exits non-zero on any failure: no WebGPU
// adapter, an error on the page, a plane of the wrong size, a difference over 1e-4 of the
// native plane's range.
import { readFileSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { createServer } from "node:http";
import { extname, join, normalize, resolve, dirname } from "node:path";
import { fileURLToPath } from "node:url";
import puppeteer from "puppeteer-core";

const TOLERANCE = 1e-4;
const PLANES = ["depth", "epistemic", "aleatoric", "total"];
const webRoot = resolve(dirname(fileURLToPath(import.meta.url)), "..");

function args() {
  const a = process.argv.slice(2);
  const get = (name) => {
    const i = a.indexOf(name);
    return i >= 0 ? a[i + 1] : undefined;
  };
  const out = {
    native: get("--native"),
    image: get("--image"),
    passes: Number(get("--passes")),
    seed: Number(get("--seed")),
    screenshot: get("--screenshot"),
  };
  if (!out.native || !out.image || !Number.isInteger(out.passes) || !Number.isInteger(out.seed)) {
    throw new Error("usage: test_web.mjs --native DIR --image NAME --passes M --seed S [--screenshot PNG]");
  }
  return out;
}

// A little-endian float32 npy file: {shape, data}.
function readNpy(path) {
  const buf = readFileSync(path);
  if (buf.toString("latin1", 1, 6) !== "NUMPY") throw new Error(`${path}: not an npy file`);
  const major = buf[6];
  const headerLen = major === 1 ? buf.readUInt16LE(8) : buf.readUInt32LE(8);
  const start = (major === 1 ? 10 : 12) + headerLen;
  const header = buf.toString("latin1", major === 1 ? 10 : 12, start);
  if (!header.includes("'<f4'")) throw new Error(`${path}: expected <f4, header ${header}`);
  const shape = header.match(/'shape': \(([^)]*)\)/)[1].split(",").filter((s) => s.trim()).map(Number);
  const bytes = buf.subarray(start);
  const data = new Float32Array(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.length));
  return { shape, data };
}

const TYPES = {
  ".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".json": "application/json",
  ".wasm": "application/wasm", ".png": "image/png", ".jpg": "image/jpeg",
};

function serve() {
  const server = createServer((req, res) => {
    const path = normalize(decodeURIComponent(new URL(req.url, "http://x").pathname));
    const file = join(webRoot, path.endsWith("/") ? join(path, "index.html") : path);
    if (!file.startsWith(webRoot)) {
      res.writeHead(403).end();
      return;
    }
    try {
      const body = readFileSync(file);
      res.writeHead(200, { "content-type": TYPES[extname(file)] ?? "application/octet-stream" });
      res.end(body);
    } catch {
      res.writeHead(404).end();
    }
  });
  return new Promise((ok) => server.listen(0, "127.0.0.1", () => ok(server)));
}

// Runs the form as it stands and waits for the outcome: the page's state and message.
async function submit(page, button) {
  await page.click(button);
  await page.waitForFunction(
    () => ["done", "ready", "error"].includes(document.body.dataset.state) && !document.querySelector("#load").disabled,
    { timeout: 300_000 },
  );
  const state = await page.$eval("body", (b) => b.dataset.state);
  const error = await page.$eval("#error", (e) => (e.hidden ? "" : e.textContent));
  return { state, error };
}

async function expectOk(page, button, what) {
  const r = await submit(page, button);
  if (r.state === "error") throw new Error(`${what}: ${r.error}`);
}

// The samples and a digest of the planes' bits (every float's bits, in order) of the page's
// prediction `key` ("last": the latest the page made), and the predictor's info.
function digest(page, key) {
  return page.evaluate((key, planes) => {
    const r = window.bayesdepthPage[key];
    let h = 0x811c9dc5 >>> 0;
    for (const p of planes) {
      const bits = new Uint32Array(new Float32Array(r[p]).buffer);
      for (const b of bits) h = Math.imul(h ^ b, 0x01000193) >>> 0;
    }
    return { samples: r.samples, bits: h, info: window.bayesdepthPage.info };
  }, key, PLANES);
}

function latest(page) {
  return digest(page, "last");
}

// The same image and seed through the page's API with `passes` and no stopping: the
// reference for an anytime prediction that ran that many.
async function reference(page, image, passes, seed) {
  await page.evaluate(async (image, passes, seed) => {
    const bytes = new Uint8Array(await (await fetch(`pkg/examples/${image}`)).arrayBuffer());
    window.bayesdepthPage.reference = await window.bayesdepthPage.predictor.predict(bytes, image, passes, seed);
  }, image, passes, seed);
  return digest(page, "reference");
}

async function setField(page, id, value) {
  await page.$eval(id, (e, v) => { e.value = v; }, value);
}

// Anytime predictions, the streamed ensemble and the weights' precision through the page's
// controls; returns what was shown, in words.
async function checkControls(page, opt) {
  await page.$eval("#file", (e) => { e.value = ""; });
  await page.select("#example", opt.image);
  await setField(page, "#seed", String(opt.seed));
  const batch = (await latest(page)).info.batch;
  await page.select("#passes", "32");
  // A zero budget runs one batch; a huge tolerance stops at the first comparison (2 batches).
  const stops = [];
  for (const [field, value, want] of [["#budget", "0", batch], ["#tolerance", "1e9", 2 * batch]]) {
    await setField(page, "#budget", "");
    await setField(page, "#tolerance", "");
    await setField(page, field, value);
    await expectOk(page, "#run", `anytime ${field} ${value}`);
    const got = await latest(page);
    if (got.samples !== want) throw new Error(`${field} ${value}: ${got.samples} samples, expected ${want} (batch ${batch})`);
    const ref = await reference(page, opt.image, got.samples, opt.seed);
    if (ref.bits !== got.bits) throw new Error(`${field} ${value}: the planes differ from ${got.samples} passes'`);
    stops.push(`${field.slice(1)} ${value}: ${got.samples} of 32 samples, the bits of ${got.samples} passes`);
  }
  await setField(page, "#budget", "");
  await setField(page, "#tolerance", "");
  // The ensemble: all members resident, then one resident (streamed), then f32 weights.
  await page.select("#passes", "1");
  const runs = {};
  for (const [key, resident, weights] of [["resident", "", "as-stored"], ["streamed", "1", "as-stored"], ["f32", "1", "f32"]]) {
    await page.select("#model", "ensemble.safetensors");
    await setField(page, "#resident", resident);
    await page.select("#weights", weights);
    await expectOk(page, "#load", `loading the ensemble (${key})`);
    await expectOk(page, "#run", `the ensemble (${key})`);
    runs[key] = await latest(page);
  }
  const { resident, streamed, f32 } = runs;
  if (resident.info.members !== 3 || resident.info.resident_members !== 3 || streamed.info.resident_members !== 1) {
    throw new Error(`members ${resident.info.members}, resident ${resident.info.resident_members} and ${streamed.info.resident_members}`);
  }
  if (streamed.samples !== 3 || streamed.bits !== resident.bits) throw new Error("the streamed ensemble's planes differ from the resident one's");
  if (!(streamed.info.memory.weights < resident.info.memory.weights)) {
    throw new Error(`streamed weights ${streamed.info.memory.weights} B, not under the resident ${resident.info.memory.weights} B`);
  }
  if (f32.bits !== streamed.bits) throw new Error("f32 weights give other planes than the weights as stored");
  // The shipped models store F16: as stored they stay f16 on the device (textures or f16
  // pairs, whichever the path reads), so f32 takes more.
  if (!(f32.info.memory.weights > streamed.info.memory.weights)) {
    throw new Error(`f32 weights ${f32.info.memory.weights} B, not over the f16 ones' ${streamed.info.memory.weights} B`);
  }
  // An ensemble's samples are its members: a budget is refused in words, the page stays usable.
  await setField(page, "#budget", "100");
  const refused = await submit(page, "#run");
  if (refused.state !== "error" || !refused.error.includes("ensemble")) {
    throw new Error(`a budget on an ensemble was not refused by name (state ${refused.state}, "${refused.error}")`);
  }
  await setField(page, "#budget", "");
  const mib = (b) => `${(b / 2 ** 20).toFixed(2)} MiB`;
  return `${stops.join("; ")}; the 3-member ensemble streamed through 1 slot gives the resident ` +
    `one's bits with weights ${mib(streamed.info.memory.weights)} against ${mib(resident.info.memory.weights)}; ` +
    `f32 weights give the same bits (${mib(f32.info.memory.weights)} against ${mib(streamed.info.memory.weights)} as stored); ` +
    `a budget on the ensemble was refused: "${refused.error}"`;
}

// The page's latest prediction against the native CLI's npy files of `opt`: per plane the
// largest difference, absolute and relative to the native plane's range (`worst`), and the
// prediction's size and samples.
async function againstNative(page, opt) {
  const got = await page.evaluate((planes) => {
    const r = window.bayesdepthPage.last;
    const b64 = (a) => {
      const b = new Uint8Array(a.buffer, a.byteOffset, a.byteLength);
      let s = "";
      for (let i = 0; i < b.length; i += 0x8000) s += String.fromCharCode(...b.subarray(i, i + 0x8000));
      return btoa(s);
    };
    const out = { width: r.width, height: r.height, samples: r.samples, planes: {} };
    for (const p of planes) out.planes[p] = b64(r[p]);
    return out;
  }, PLANES);
  const stem = opt.image.replace(/\.[^.]+$/, "");
  const worst = {};
  for (const p of PLANES) {
    const ref = readNpy(join(opt.native, `${stem}_${p}.npy`));
    const bytes = Buffer.from(got.planes[p], "base64");
    const mine = new Float32Array(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.length));
    if (ref.shape[0] !== got.height || ref.shape[1] !== got.width || mine.length !== ref.data.length) {
      throw new Error(`${p}: the page gave ${got.height}x${got.width} (${mine.length}), the CLI ${ref.shape.join("x")}`);
    }
    let lo = Infinity, hi = -Infinity, diff = 0;
    for (let i = 0; i < mine.length; i++) {
      lo = Math.min(lo, ref.data[i]);
      hi = Math.max(hi, ref.data[i]);
      const d = Math.abs(mine[i] - ref.data[i]);
      if (!(d <= diff)) diff = Number.isNaN(d) ? Infinity : Math.max(diff, d);
    }
    worst[p] = { abs: diff, rel: diff / (hi - lo || 1) };
  }
  return { worst, width: got.width, height: got.height, samples: got.samples };
}

// The demo model with its 3x3 stride-1 convs as Winograd convs of each tile (the Convs
// control): the predictor says so, and the planes match the native CLI's (direct convs) as
// the default path's do. Returns what was shown, in words.
async function checkWinograd(page, opt) {
  const shown = [];
  for (const [tile, name] of [["f2", "F2"], ["f4", "F4"]]) {
    await page.select("#model", "");
    await setField(page, "#resident", "");
    await page.select("#weights", "as-stored");
    await page.select("#winograd", tile);
    await expectOk(page, "#load", `loading the demo model with Winograd ${name}`);
    const info = await page.evaluate(() => window.bayesdepthPage.info);
    if (info.conv.winograd !== name) throw new Error(`Winograd ${name} asked, the predictor runs ${info.conv.winograd}`);
    await page.$eval("#file", (e) => { e.value = ""; });
    await page.select("#example", opt.image);
    await page.select("#passes", String(opt.passes));
    await setField(page, "#seed", String(opt.seed));
    await setField(page, "#budget", "");
    await setField(page, "#tolerance", "");
    await expectOk(page, "#run", `the demo model with Winograd ${name}`);
    const { worst } = await againstNative(page, opt);
    const bad = PLANES.filter((p) => !(worst[p].rel <= TOLERANCE));
    const largest = Math.max(...PLANES.map((p) => worst[p].rel));
    if (bad.length) {
      throw new Error(`Winograd ${name}: planes off the native CLI's by more than ${TOLERANCE} of their range: ` +
        PLANES.map((p) => `${p} ${worst[p].rel.toExponential(1)}`).join(", "));
    }
    shown.push(`Winograd ${name} ${largest.toExponential(2)}`);
  }
  await page.select("#winograd", "");
  return `with Winograd convs the planes match the native CLI's too (largest difference of a plane's range: ${shown.join(", ")})`;
}

async function main() {
  const opt = args();
  const server = await serve();
  const url = `http://127.0.0.1:${server.address().port}/`;
  const browser = await puppeteer.launch({
    executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
    headless: true,
    args: [
      "--no-sandbox",
      "--enable-unsafe-webgpu",
      "--enable-unsafe-swiftshader",
      "--use-webgpu-adapter=swiftshader",
    ],
  });
  const logs = [];
  try {
    const page = await browser.newPage();
    await page.setViewport({ width: 1360, height: 560 });
    page.on("console", (m) => logs.push(`console.${m.type()}: ${m.text()}`));
    page.on("pageerror", (e) => logs.push(`page error: ${e.message}`));
    await page.goto(url);
    const state = () => page.$eval("body", (b) => b.dataset.state);
    const errorText = () => page.$eval("#error", (e) => e.textContent);
    await page.waitForFunction(() => ["ready", "error"].includes(document.body.dataset.state), { timeout: 180_000 });
    if ((await state()) === "error") throw new Error(`the page did not start: ${await errorText()}`);
    const info = await page.evaluate(() => window.bayesdepthPage.info);
    await page.select("#example", opt.image);
    await page.select("#passes", String(opt.passes));
    await page.$eval("#seed", (e, s) => { e.value = s; }, String(opt.seed));
    await page.click("#run");
    await page.waitForFunction(() => ["done", "error"].includes(document.body.dataset.state), { timeout: 300_000 });
    if ((await state()) === "error") throw new Error(`the prediction failed: ${await errorText()}`);
    const got = await againstNative(page, opt);
    const worst = got.worst;
    if (opt.screenshot) {
      await page.screenshot({ path: opt.screenshot, fullPage: true });
    }
    // An unreadable file is refused on the page, in words, and the page stays usable.
    const junk = join(tmpdir(), "bayesdepth-not-an-image.png");
    writeFileSync(junk, "these bytes are no PNG");
    const input = await page.$("#file");
    await input.uploadFile(junk);
    await page.click("#run");
    await page.waitForFunction(() => ["done", "error"].includes(document.body.dataset.state) && !document.querySelector("#run").disabled, { timeout: 60_000 });
    const refusal = await errorText();
    if ((await state()) !== "error" || !refusal.includes("bayesdepth-not-an-image.png")) {
      throw new Error(`a file that is no image was not refused by name on the page (state ${await state()}, message "${refusal}")`);
    }
    const controls = await checkControls(page, opt);
    const winograd = await checkWinograd(page, opt);
    const bad = PLANES.filter((p) => !(worst[p].rel <= TOLERANCE));
    const detail = PLANES.map((p) => `${p} ${worst[p].rel.toExponential(1)}`).join(", ");
    const largest = Math.max(...PLANES.map((p) => worst[p].rel));
    const adapter = `${info.adapter || "unnamed adapter"} (${info.device_type}, conv ${info.conv.path}/${info.conv.lanes})`;
    if (bad.length) {
      throw new Error(`planes off the native CLI's by more than ${TOLERANCE} of their range: ${detail}`);
    }
    console.log(
      `web: ${opt.image}, M = ${opt.passes}, seed ${opt.seed} in headless Chromium on ${adapter}: ` +
      `the 4 planes (${got.width}x${got.height}, ${got.samples} samples) match the native CLI's npy files, ` +
      `largest difference ${largest.toExponential(2)} of a plane's range (${detail}; tolerance ${TOLERANCE})` +
      `; a file that is no image was refused on the page: "${refusal}"; ${controls}; ${winograd}` +
      (opt.screenshot ? `; screenshot ${opt.screenshot}` : ""),
    );
  } catch (e) {
    for (const l of logs.slice(-40)) console.error(l);
    throw e;
  } finally {
    await browser.close();
    server.close();
  }
}

main().catch((e) => {
  console.error(`test_web: FAILED: ${e.message}`);
  process.exit(1);
});
