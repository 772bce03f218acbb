// The page of `anaglyph-caustics serve`. Talks to the server of app/server.py; every
// message it shows comes from the server as text and is inserted as text, never as HTML.

const $ = (id) => document.getElementById(id);
const state = {
  session: null, ws: null, params: [], inputs: null, preview: null,
  inFlight: false, pending: false, designed: false, lens: null,
  traceFrames: [],
};
// read by the tests and the benchmark
window.__app = { previews: 0, traceUpdates: 0, traceCancelled: 0, ready: false,
                 lastPreviewMs: null, inputsLoaded: 0, lensShown: 0, errors: 0 };

function showError(msg) {
  const box = $("error");
  box.textContent = msg;
  box.hidden = false;
  window.__app.errors += 1;
}
function clearError() { $("error").hidden = true; $("error").textContent = ""; }
function setStatus(text) { $("status").textContent = text; }

async function api(path, { method = "GET", body = null, headers = {}, raw = false } = {}) {
  const h = { ...headers, "X-Session": state.session || "" };
  let payload = body;
  if (body !== null && !(body instanceof Blob) && !(body instanceof ArrayBuffer)) {
    h["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  let resp;
  try {
    resp = await fetch(path, { method, headers: h, body: payload });
  } catch (e) {
    throw new Error("the app's server does not answer; start `anaglyph-caustics serve` again and reload");
  }
  if (!resp.ok) {
    let msg = `the server answered ${resp.status}`;
    try { msg = (await resp.json()).error || msg; } catch (e) { /* not JSON */ }
    throw new Error(msg);
  }
  return raw ? resp : resp.json();
}

// ------------------------------------------------------------------ connection
function connect() {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(`ws://${location.host}/ws`);
    state.ws = ws;
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "hello") { state.session = m.session; resolve(m); }
      else if (m.type === "error") { showError(m.error); }
      else onTraceMessage(m);
    };
    ws.onerror = () => reject(new Error("cannot open the connection to the app's server; reload the page"));
    ws.onclose = () => { if (state.session) setStatus("disconnected — reload the page"); };
  });
}

async function waitReady() {
  for (;;) {
    const h = await api("/api/health");
    if (h.ready) { window.__app.ready = true; setStatus("ready"); return; }
    setStatus("compiling the engine (once per start)…");
    await new Promise((r) => setTimeout(r, 500));
  }
}

// ------------------------------------------------------------------ parameters
function fmt(v, unit) {
  if (typeof v !== "number") return String(v);
  const s = Math.abs(v) >= 100 ? v.toFixed(0) : Math.abs(v) >= 1 ? v.toFixed(2) : v.toPrecision(3);
  return unit ? `${s} ${unit}` : s;
}

function buildForm(spec) {
  const form = $("params");
  form.textContent = "";
  for (const p of spec) {
    const row = document.createElement("div");
    row.className = "param";
    row.title = p.help;
    const label = document.createElement("label");
    label.htmlFor = `p-${p.name}`;
    label.textContent = p.label + (p.unit ? ` (${p.unit})` : "");
    const info = document.createElement("span");
    info.className = "info";
    info.textContent = "ⓘ";
    info.title = p.help;
    label.append(" ", info);
    row.append(label);
    let input;
    if (p.kind === "select") {
      input = document.createElement("select");
      for (const c of p.choices) {
        const o = document.createElement("option");
        o.value = c; o.textContent = c; input.append(o);
      }
      input.value = p.default;
    } else {
      input = document.createElement("input");
      input.type = p.kind === "range" ? "range" : "number";
      input.min = p.min; input.max = p.max; input.step = p.step;
      input.value = p.default;
    }
    input.id = `p-${p.name}`;
    input.name = p.name;
    input.dataset.default = p.default;
    row.append(input);
    const out = document.createElement("output");
    out.id = `p-${p.name}-value`;
    out.textContent = p.kind === "range" ? fmt(+p.default) : `default ${p.default}`;
    row.append(out);
    // sliders follow the hand; typed numbers and choices count once complete
    input.addEventListener(p.kind === "range" ? "input" : "change", () => {
      if (p.kind === "range") out.textContent = fmt(+input.value);
      schedulePreview();
    });
    form.append(row);
  }
}

function formValues() {
  const v = {};
  for (const p of state.params) {
    const el = $(`p-${p.name}`);
    v[p.name] = p.kind === "select" ? el.value : Number(el.value);
  }
  return v;
}

// ------------------------------------------------------------------ inputs
function showInputs(inp) {
  state.inputs = inp;
  $("in-intensity").src = inp.intensity_png;
  $("in-cue").src = inp.cue_png;
  const r = inp.intensity_range, c = inp.cue_range;
  $("in-intensity-range").textContent =
    `intensity ${inp.width}×${inp.height} px, ${fmt(r[0])} … ${fmt(r[1])}`;
  $("in-cue-range").textContent =
    `${inp.cue_kind} ${fmt(c[0])} … ${fmt(c[1])} ${inp.cue_unit || ""}`;
  window.__app.inputsLoaded += 1;
  schedulePreview();
}

async function loadExample() {
  clearError();
  try {
    const inp = await api("/api/example", { method: "POST",
      body: { name: $("example").value, width: Number($("example-width").value) } });
    showInputs(inp);
  } catch (e) { showError(e.message); }
}

async function useUploads() {
  clearError();
  const files = { intensity: $("upload-intensity").files[0], cue: $("upload-cue").files[0] };
  try {
    for (const role of ["intensity", "cue"]) {
      const f = files[role];
      if (!f) throw new Error(`choose the ${role === "cue" ? "disparity or depth" : "intensity"} image first`);
      await api(`/api/upload/${role}`, { method: "POST", body: f,
        headers: { "X-Filename": f.name, "Content-Type": "application/octet-stream" } });
    }
    showInputs(await api("/api/inputs", { method: "POST", body: { cue_kind: $("cue-kind").value } }));
  } catch (e) { showError(e.message); }
}

async function useStereo() {
  clearError();
  const files = { left: $("upload-left").files[0], right: $("upload-right").files[0] };
  try {
    for (const role of ["left", "right"]) {
      const f = files[role];
      if (!f) throw new Error(`choose the ${role} view of the stereo pair first`);
      await api(`/api/upload/${role}`, { method: "POST", body: f,
        headers: { "X-Filename": f.name, "Content-Type": "application/octet-stream" } });
    }
    showInputs(await api("/api/stereo", { method: "POST",
      body: { width: Number($("example-width").value) } }));
  } catch (e) { showError(e.message); }
}

// ------------------------------------------------------------------ live preview
let autoTraceTimer = null;
function schedulePreview() {
  if (!state.inputs) return;
  clearTimeout(autoTraceTimer);
  if (state.inFlight) { state.pending = true; return; }
  runPreview();
}

async function runPreview() {
  state.inFlight = true;
  state.pending = false;
  const t0 = performance.now();
  try {
    const pv = await api("/api/design", { method: "POST", body: formValues() });
    clearError();
    showPreview(pv);
    window.__app.lastPreviewMs = performance.now() - t0;
    window.__app.previews += 1;
    markLensStale();
    resetTrace();
    // automatic trace: once the parameters have rested for 0.6 s
    if ($("auto-trace").checked && !state.pending) {
      autoTraceTimer = setTimeout(startTrace, 600);
    }
  } catch (e) { showError(e.message); }
  state.inFlight = false;
  if (state.pending) runPreview();
}

const FIGURES = [
  ["size_px", "image", (v) => `${v[0]} × ${v[1]} px`],
  ["caustic_size_mm", "caustic on the wall", (v) => `${fmt(v[0])} × ${fmt(v[1])} mm`],
  ["pixel_size_mm", "pixel size p_s", (v) => fmt(v, "mm")],
  ["overlaps_initial", "overlaps before relaxation", (v) => String(v)],
  ["overlaps_final", "overlaps left", (v) => String(v)],
  ["mean_abs_intensity_error", "mean |e_i| (95 %)", (v, f) => `${fmt(v)} (${fmt(f.p95_abs_intensity_error)})`],
  ["mean_abs_disparity_error", "mean |e_d| (95 %)", (v, f) => `${fmt(v)} (${fmt(f.p95_abs_disparity_error)})`],
  ["max_abs_target_disparity_mm", "largest |target disparity|", (v) => fmt(v, "mm")],
];

function fillTable(table, rows) {
  table.textContent = "";
  for (const [k, v] of rows) {
    const tr = document.createElement("tr");
    const th = document.createElement("th"); th.textContent = k;
    const td = document.createElement("td"); td.textContent = v;
    tr.append(th, td); table.append(tr);
  }
}

function showPreview(pv) {
  state.preview = pv;
  const im = pv.images;
  $("pv-anaglyph").src = im.anaglyph;
  $("pv-red").src = im.red;
  $("pv-cyan").src = im.cyan;
  $("pv-target").src = im.target;
  $("pv-ierr").src = im.intensity_error;
  $("pv-derr").src = im.disparity_error;
  const f = pv.figures;
  $("pv-ierr-cap").textContent = `intensity error e_i (Eq. 10), ±${fmt(f.intensity_error_scale)}`;
  $("pv-derr-cap").textContent = `disparity error e_d (Eq. 11), ±${fmt(f.disparity_error_scale)}`;
  fillTable($("figures"), FIGURES.map(([k, label, show]) => [label, show(f[k], f)])
    .concat([["design time", `${fmt(pv.seconds.total * 1000, "ms")} (CPU ${fmt(pv.seconds.cpu * 1000, "ms")})`]]));
  state.designed = true;
  updateParallax();
}

let parallaxBusy = false, parallaxPending = false;
async function updateParallax() {
  if (!state.preview) return;
  const d = state.preview.figures.screen_distance_mm * Number($("parallax").value);
  $("parallax-mm").textContent = fmt(d, "mm");
  if (parallaxBusy) { parallaxPending = true; return; }
  parallaxBusy = true;
  parallaxPending = false;
  try {
    const r = await api(`/api/parallax?d=${encodeURIComponent(d)}`);
    $("pv-parallax").src = r.anaglyph;
    $("pv-parallax").dataset.distanceMm = r.distance_mm;
  } catch (e) { showError(e.message); }
  parallaxBusy = false;
  if (parallaxPending) updateParallax();
}

// ------------------------------------------------------------------ traced preview
function resetTrace() {
  $("trace-progress").value = 0;
  $("trace-status").textContent = state.designed ? "press Trace for the photon-traced image" : "";
}

function startTrace() {
  if (!state.designed) { showError("design a lens first: choose an example or upload images"); return; }
  state.ws.send(JSON.stringify({ type: "trace", photons: Number($("photons").value) }));
  $("trace-status").textContent = "tracing…";
}

const TRACE_FIGURES = [
  ["light_throughput", "light reaching the screen", (v) => fmt(100 * v, "%")],
  ["stray_light_fraction", "stray light", (v) => fmt(100 * v, "%")],
  ["intensity_correlation", "intensity correlation with the design", (v) => fmt(v)],
  ["intensity_error_design", "mean |intensity error| against the design", (v) => fmt(v)],
  ["disparity_error_mean_percent_of_range", "mean disparity error", (v) => fmt(v, "% of range")],
  ["disparity_measured_vs_designed_slope", "measured / designed disparity", (v) => fmt(v)],
  ["parallax_measured_vs_designed_slope", "measured / designed parallax", (v) => fmt(v)],
  ["photons_per_second", "tracer speed", (v) => fmt(v / 1e6, "M photons/s")],
];

function onTraceMessage(m) {
  if (m.type === "trace") {
    $("tr-anaglyph").src = m.images.anaglyph;
    $("tr-caustic").src = m.images.caustic;
    $("trace-progress").value = m.photons / m.of;
    $("trace-status").textContent =
      `${fmt(m.photons / 1e6)} M of ${fmt(m.of / 1e6)} M photons, ${fmt(m.elapsed_s, "s")}` +
      (m.done ? " — done" : "");
    fillTable($("trace-figures"), TRACE_FIGURES.filter(([k]) => m.metrics[k] !== null && m.metrics[k] !== undefined)
      .map(([k, label, show]) => [label, show(m.metrics[k])]));
    if (m.parallax && m.parallax.length) {
      state.traceFrames = m.parallax;
      const s = $("tr-parallax");
      s.max = m.parallax.length - 1;
      s.value = Math.floor(m.parallax.length / 2);
      $("tr-parallax-row").hidden = false;
      showTraceFrame();
    }
    window.__app.traceUpdates += 1;
  } else if (m.type === "trace-start") {
    $("tr-parallax-row").hidden = true;
  } else if (m.type === "trace-cancelled") {
    $("trace-status").textContent = "trace stopped by a change";
    window.__app.traceCancelled += 1;
  } else if (m.type === "trace-error") {
    showError(m.error);
  }
}

function showTraceFrame() {
  const f = state.traceFrames[Number($("tr-parallax").value)];
  if (!f) return;
  $("tr-parallax-mm").textContent = `${fmt(f.distance_mm, "mm")} from the lens`;
  $("tr-caustic").src = f.png;
}

// ------------------------------------------------------------------ 3-D
function markLensStale() {
  if (state.lens) $("lens-stale").textContent = "the design changed: press the button to update";
}

async function show3d() {
  clearError();
  try {
    const resp = await api("/api/lens3d", { raw: true });
    const buf = await resp.arrayBuffer();
    const n = new DataView(buf).getUint32(0, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const xz = new Float32Array(buf, 4 + n);
    state.lens = { header, xz };
    $("lens-stale").textContent = "";
    const h = header;
    fillTable($("lens-figures"), [
      ["size (x × y × thickness)", `${fmt(h.size_mm[0])} × ${fmt(h.size_mm[1])} × ${fmt(h.size_mm[2])} mm`],
      ["rows (sheets of " + fmt(h.sheet_thickness_mm, "mm") + ")", String(h.row_count)],
      ["laser-cutter sheets", String(h.sheets)],
      ["volume", fmt(h.volume_cm3, "cm³")],
      ["mass", `${fmt(h.mass_g, "g")} (${fmt(h.density_kg_m3)} kg/m³)`],
      ["profile, alignment", `${h.profile}, ${h.alignment}`],
      ["lowest point above the wall", fmt(h.screen_distance_mm, "mm")],
    ]);
    const rp = $("row-pick");
    rp.max = h.rows.length - 1;
    rp.value = Math.floor(h.rows.length / 2);
    drawProfile();
    await render3d(header, xz);
    window.__app.lensShown += 1;
  } catch (e) { showError(e.message); }
}

function drawProfile() {
  if (!state.lens) return;
  const { header, xz } = state.lens;
  const r = header.rows[Number($("row-pick").value)];
  $("row-pick-n").textContent = `row ${r.row + 1} of ${header.rows.length}`;
  let xmin = Infinity, xmax = -Infinity, zmin = Infinity, zmax = -Infinity;
  for (let i = r.start; i < r.start + r.count; i++) {
    xmin = Math.min(xmin, xz[2 * i]); xmax = Math.max(xmax, xz[2 * i]);
    zmin = Math.min(zmin, xz[2 * i + 1]); zmax = Math.max(zmax, xz[2 * i + 1]);
  }
  const full = xmax - xmin;
  const w = Math.max(2, full * Number($("row-zoom").value));
  const x0 = xmin + (full - w) * Number($("row-pan").value);
  const pad = 0.05 * (zmax - zmin);
  let d = "";
  for (let i = 0; i < r.count; i++) {
    const k = r.start + i;
    d += (i ? "L" : "M") + xz[2 * k].toFixed(4) + " " + (-xz[2 * k + 1]).toFixed(4);
  }
  $("profile-path").setAttribute("d", d + "Z");
  $("profile").setAttribute("viewBox", `${x0} ${-zmax - pad} ${w} ${zmax - zmin + 2 * pad}`);
  $("profile-note").textContent =
    `row ${r.row + 1}: x ${fmt(x0)} … ${fmt(x0 + w)} mm of ${fmt(full)} mm, ` +
    `thickness ${fmt(zmin)} … ${fmt(zmax)} mm (true proportions)`;
}

let three = null;
async function render3d(header, xz) {
  const canvas = $("three");
  const probe = document.createElement("canvas");
  if (!(probe.getContext("webgl2") || probe.getContext("webgl"))) {
    $("lens-stale").textContent = "this browser has no WebGL: the 3-D view is off (the close-up below works)";
    return;
  }
  const THREE = await import("three");
  const { OrbitControls } = await import("three/addons/controls/OrbitControls.js");
  if (!three) {
    // no multisampling: a software WebGL (no GPU) takes seconds per frame with it
    const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0xf4f4f0);
    const camera = new THREE.PerspectiveCamera(35, canvas.width / canvas.height, 0.1, 10000);
    const controls = new OrbitControls(camera, canvas);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(0.3, 0.5, 1.0);
    scene.add(sun);
    three = { THREE, renderer, scene, camera, controls, mesh: null };
    controls.addEventListener("change", () => renderer.render(scene, camera));
  }
  const T = three;
  if (T.mesh) { T.scene.remove(T.mesh); T.mesh.geometry.dispose(); }
  // each row: its (x, z) outline extruded from y0 to y1; shown with x right, y up and
  // the lens's thickness towards the viewer (z), the side the light comes from
  const pos = [];
  for (const r of header.rows) {
    const pts = [];
    for (let i = 0; i < r.count; i++) pts.push(new THREE.Vector2(xz[2 * (r.start + i)], xz[2 * (r.start + i) + 1]));
    for (let i = 0; i < r.count; i++) {
      const a = pts[i], b = pts[(i + 1) % r.count];
      pos.push(a.x, r.y0, a.y, b.x, r.y0, b.y, b.x, r.y1, b.y,
               a.x, r.y0, a.y, b.x, r.y1, b.y, a.x, r.y1, a.y);
    }
    const tris = THREE.ShapeUtils.triangulateShape(pts, []);
    for (const [i, j, k] of tris) {
      for (const [y, order] of [[r.y0, [i, k, j]], [r.y1, [i, j, k]]]) {
        for (const q of order) pos.push(pts[q].x, y, pts[q].y);
      }
    }
  }
  const geom = new THREE.BufferGeometry();
  geom.setAttribute("position", new THREE.Float32BufferAttribute(pos, 3));
  geom.computeVertexNormals();
  const mat = new THREE.MeshStandardMaterial({ color: 0x9fc7e6, metalness: 0.0, roughness: 0.35,
                                               side: THREE.DoubleSide, flatShading: true });
  T.mesh = new THREE.Mesh(geom, mat);
  T.mesh.scale.z = Number($("thickness-scale").value);
  T.scene.add(T.mesh);
  const [sx, sy] = header.size_mm;
  // from below and aside: the prisms face the wall (z = 0 is the lens's lowest point)
  T.camera.position.set(0.45 * sx, -0.8 * sy, -0.9 * Math.max(sx, sy));
  T.controls.target.set(0, 0.5 * (header.rows[0].y0 + header.rows[header.rows.length - 1].y1), 0);
  T.controls.update();
  T.renderer.render(T.scene, T.camera);
}

// ------------------------------------------------------------------ download
async function downloadZip() {
  clearError();
  const btn = $("download-zip");
  btn.disabled = true;
  $("zip-status").textContent = "writing the fabrication files…";
  try {
    const resp = await api("/api/lens.zip", { raw: true });
    const blob = await resp.blob();
    const m = /filename="?([^";]+)"?/.exec(resp.headers.get("Content-Disposition") || "");
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = m ? m[1] : "lens.zip";
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 60000);
    $("zip-status").textContent = `${fmt(blob.size / 1e6, "MB")} ready`;
  } catch (e) { showError(e.message); $("zip-status").textContent = ""; }
  btn.disabled = false;
}

// ------------------------------------------------------------------ start
async function main() {
  try {
    await connect();
    const spec = await api("/api/parameters");
    state.params = spec.parameters;
    buildForm(spec.parameters);
    for (const ex of spec.examples) {
      const o = document.createElement("option");
      o.value = ex.name; o.textContent = ex.name; o.title = ex.description;
      $("example").append(o);
    }
    $("example-width").max = spec.limits.example_width;
    $("limits").textContent = `at most ${spec.limits.pixels.toLocaleString("en")} pixels and ` +
      `${spec.limits.upload_bytes >> 20} MiB per image; both images of the same size`;
    $("load-example").addEventListener("click", loadExample);
    $("use-uploads").addEventListener("click", useUploads);
    $("use-stereo").addEventListener("click", useStereo);
    $("reset").addEventListener("click", () => {
      for (const p of state.params) {
        const el = $(`p-${p.name}`);
        el.value = el.dataset.default;
        el.dispatchEvent(new Event(p.kind === "range" ? "input" : "change"));
      }
    });
    $("parallax").addEventListener("input", updateParallax);
    $("trace").addEventListener("click", startTrace);
    $("tr-parallax").addEventListener("input", showTraceFrame);
    $("show-3d").addEventListener("click", show3d);
    $("thickness-scale").addEventListener("change", () => {
      if (!three || !three.mesh) return;
      three.mesh.scale.z = Number($("thickness-scale").value);
      three.renderer.render(three.scene, three.camera);
    });
    for (const id of ["row-pick", "row-zoom", "row-pan"]) $(id).addEventListener("input", drawProfile);
    $("download-zip").addEventListener("click", downloadZip);
    await waitReady();
  } catch (e) { showError(e.message); }
}

main();
