// The demo page: picks an image, runs bayesdepth's WebGPU predictor on it and draws the
// input, depth and the standard deviations (total, epistemic, aleatoric) with their ranges.
// window.bayesdepthPage.last is the latest prediction (scripts/test_web.sh reads its planes).
import init, { WebPredictor, colorbar } from "./pkg/bayesdepth_web.js";

const $ = (id) => document.getElementById(id);
const page = { predictor: null, last: null, info: null };
window.bayesdepthPage = page;

function setState(state, text) {
  document.body.dataset.state = state;
  $("status").textContent = text;
}

function fail(message) {
  $("error").textContent = message;
  $("error").hidden = false;
  setState("error", "Stopped: see the message below.");
}

function message(e) {
  return e && e.message ? e.message : String(e);
}

function draw(canvas, width, height, rgba) {
  canvas.width = width;
  canvas.height = height;
  canvas.getContext("2d").putImageData(new ImageData(new Uint8ClampedArray(rgba), width, height), 0, 0);
}

function range(id, min, max, unit) {
  const box = $(id);
  box.replaceChildren();
  const lo = document.createElement("span");
  lo.textContent = `${min.toFixed(3)}`;
  const bar = document.createElement("canvas");
  draw(bar, 140, 1, colorbar(140));
  const hi = document.createElement("span");
  hi.textContent = `${max.toFixed(3)} ${unit}`;
  box.append(lo, bar, hi);
}

function show(r, passes) {
  draw($("input"), r.width, r.height, r.input_rgba);
  $("input-range").textContent = `${r.width} x ${r.height} pixels`;
  for (const plane of ["depth", "total", "epistemic", "aleatoric"]) {
    const c = r.colored(plane);
    draw($(plane), r.width, r.height, c.rgba);
    range(`${plane}-range`, c.min, c.max, "m");
  }
  $("results").hidden = false;
  const perPass = (1000 * r.seconds) / r.samples;
  const share = 100 * r.epistemic_share;
  $("stats").textContent =
    `M = ${passes} passes in ${r.seconds.toFixed(2)} s: ${perPass.toFixed(0)} ms per pass. ` +
    `Of the total variance, ${share.toFixed(1)}% is epistemic (the model's doubt, the spread of ` +
    `the passes) and ${(100 - share).toFixed(1)}% aleatoric (the noise the network predicts).`;
}

async function imageBytes() {
  const file = $("file").files[0];
  if (file) {
    return { name: file.name, bytes: new Uint8Array(await file.arrayBuffer()) };
  }
  const name = $("example").value;
  const response = await fetch(`pkg/examples/${name}`);
  if (!response.ok) {
    throw new Error(`the example ${name} could not be fetched (HTTP ${response.status})`);
  }
  return { name, bytes: new Uint8Array(await response.arrayBuffer()) };
}

async function run(event) {
  event.preventDefault();
  $("error").hidden = true;
  $("run").disabled = true;
  const passes = Number($("passes").value);
  const seed = Number($("seed").value);
  let name = "the image";
  try {
    if (!Number.isInteger(seed) || seed < 0 || seed > 4294967295) {
      throw new Error(`the seed must be a whole number from 0 to 4294967295, not ${$("seed").value}`);
    }
    const image = await imageBytes();
    name = image.name;
    setState("running", `Predicting ${name} with M = ${passes}…`);
    const r = await page.predictor.predict(image.bytes, name, passes, seed);
    page.last = r;
    show(r, passes);
    setState("done", `Done: ${name}, M = ${passes}, seed ${seed}.`);
  } catch (e) {
    fail(`Could not predict ${name}: ${message(e)}`);
  } finally {
    $("run").disabled = false;
  }
}

async function main() {
  $("controls").addEventListener("submit", run);
  try {
    const examples = await (await fetch("pkg/examples.json")).json();
    for (const name of examples) {
      const option = document.createElement("option");
      option.textContent = name;
      $("example").append(option);
    }
  } catch (e) {
    fail(`The example list did not load: ${message(e)}`);
  }
  if (!navigator.gpu) {
    fail("This browser has no WebGPU (navigator.gpu is missing). Use a browser with WebGPU " +
      "switched on, e.g. a recent Chrome or Edge, or Firefox 141 and later.");
    return;
  }
  try {
    await init();
  } catch (e) {
    fail(`The WebAssembly module did not load: ${message(e)}`);
    return;
  }
  try {
    page.predictor = await WebPredictor.create();
  } catch (e) {
    fail(`The model did not load on this device: ${message(e)}`);
    return;
  }
  page.info = JSON.parse(page.predictor.info());
  const i = page.info;
  if (!i.adapter) {
    // wgpu names the adapter by its description, which browsers may leave empty; the
    // vendor and architecture say what it is.
    const a = await navigator.gpu.requestAdapter().catch(() => null);
    const ai = a && a.info;
    i.adapter = ai ? [ai.vendor, ai.architecture, ai.device].filter(Boolean).join(" ") : "";
  }
  $("adapter").textContent =
    `Adapter: ${i.adapter || "(the browser gives no name)"} (${i.backend}, ${i.device_type}); ` +
    `conv kernels: ${i.conv.path} on workgroups of ${i.conv.lanes}; ${i.batch} samples per ` +
    `dispatch; model: ${i.model}, ${i.dropout.variant} p = ${Number(i.dropout.p.toPrecision(6))}.`;
  $("run").disabled = false;
  setState("ready", "Ready: choose an image and M, then Run.");
}

main();
