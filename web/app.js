// The demo page: picks an image, runs bayesdepth's WebGPU predictor on it and draws the
// input, depth and the standard deviations (total, epistemic, aleatoric) with their ranges.
// The model (the built-in demo or the shipped ensemble), the weights' precision and the
// ensemble's resident members are chosen in the second form (Load rebuilds the predictor);
// a budget or a convergence tolerance makes the prediction anytime.
// window.bayesdepthPage.last is the latest prediction and .info the predictor's (adapter,
// model, memory): scripts/test_web.sh reads them.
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

function mib(bytes) {
  return `${(bytes / 2 ** 20).toFixed(2)} MiB`;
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
  const ran = r.samples === passes ? `M = ${passes} passes` : `${r.samples} samples (M = ${passes} at most)`;
  $("stats").textContent =
    `${ran} in ${r.seconds.toFixed(2)} s: ${perPass.toFixed(0)} ms per sample. ` +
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

// An optional number field: undefined where empty, else a finite number of at least 0.
function optional(id, what) {
  const text = $(id).value.trim();
  if (text === "") return undefined;
  const v = Number(text);
  if (!Number.isFinite(v) || v < 0) throw new Error(`${what} must be a number of at least 0, not ${text}`);
  return v;
}

function busy(yes) {
  $("run").disabled = yes;
  $("load").disabled = yes;
}

async function run(event) {
  event.preventDefault();
  $("error").hidden = true;
  busy(true);
  const passes = Number($("passes").value);
  const seed = Number($("seed").value);
  let name = "the image";
  try {
    if (!Number.isInteger(seed) || seed < 0 || seed > 4294967295) {
      throw new Error(`the seed must be a whole number from 0 to 4294967295, not ${$("seed").value}`);
    }
    const budget = optional("budget", "the budget (ms)");
    const tolerance = optional("tolerance", "the convergence tolerance");
    const image = await imageBytes();
    name = image.name;
    setState("running", `Predicting ${name} with M = ${passes}…`);
    const r = await page.predictor.predict(image.bytes, name, passes, seed, budget, tolerance);
    page.last = r;
    show(r, passes);
    setState("done", `Done: ${name}, ${r.samples} samples, seed ${seed}.`);
  } catch (e) {
    fail(`Could not predict ${name}: ${message(e)}`);
  } finally {
    busy(false);
  }
}

// The model the second form names, as bytes (undefined: the built-in demo).
async function modelBytes() {
  const name = $("model").value;
  if (!name) return { name: "the demo model", bytes: undefined };
  const response = await fetch(`pkg/models/${name}`);
  if (!response.ok) throw new Error(`the model ${name} could not be fetched (HTTP ${response.status})`);
  return { name, bytes: new Uint8Array(await response.arrayBuffer()) };
}

function describe() {
  const i = page.info;
  $("adapter").textContent =
    `Adapter: ${i.adapter || "(the browser gives no name)"} (${i.backend}, ${i.device_type}); ` +
    `conv kernels: ${i.conv.path} on workgroups of ${i.conv.lanes}; ${i.batch} samples per ` +
    `dispatch; model: ${i.model}, ${i.members} member${i.members > 1 ? "s" : ""}, ` +
    `${i.dropout.variant} p = ${Number(i.dropout.p.toPrecision(6))}.`;
  const streamed = i.resident_members < i.members
    ? `, ${i.resident_members} of ${i.members} members resident (the others streamed in per image)`
    : "";
  $("memory").textContent =
    `GPU memory: weights ${mib(i.memory.weights)} (${i.weights}${streamed}), ${mib(i.memory.total)} in all.`;
}

// Builds the predictor the second form describes (the first time: the defaults).
async function load(event) {
  if (event) event.preventDefault();
  $("error").hidden = true;
  busy(true);
  let name = "the model";
  try {
    const resident = optional("resident", "the resident members");
    if (resident !== undefined && (!Number.isInteger(resident) || resident < 1)) {
      throw new Error(`the resident members must be a whole number of at least 1, not ${resident}`);
    }
    const model = await modelBytes();
    name = model.name;
    setState("loading", `Loading ${name}…`);
    const predictor = await WebPredictor.create(model.bytes, $("weights").value, resident, $("winograd").value || undefined);
    if (page.predictor) page.predictor.free();
    page.predictor = predictor;
    page.info = JSON.parse(predictor.info());
  } catch (e) {
    fail(`The model did not load on this device: ${name}: ${message(e)}`);
    // The predictor before it, if any, still runs.
    $("load").disabled = false;
    $("run").disabled = !page.predictor;
    return false;
  }
  if (!page.info.adapter) {
    // wgpu names the adapter by its description, which browsers may leave empty; the
    // vendor and architecture say what it is.
    const a = await navigator.gpu.requestAdapter().catch(() => null);
    const ai = a && a.info;
    page.info.adapter = ai ? [ai.vendor, ai.architecture, ai.device].filter(Boolean).join(" ") : "";
  }
  describe();
  busy(false);
  setState("ready", "Ready: choose an image and M, then Run.");
  return true;
}

async function main() {
  $("controls").addEventListener("submit", run);
  $("model-controls").addEventListener("submit", load);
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
  await load();
}

main();
