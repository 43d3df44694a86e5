// platoon-slam map viewer: WebGL2, no libraries, no network. The page embeds its data as
// base64 (see viewer/__init__.py) in <script type="application/json" id="map-data">.
"use strict";

(function () {
  const data = JSON.parse(document.getElementById("map-data").textContent);
  const canvas = document.getElementById("view");
  const gl = canvas.getContext("webgl2", { antialias: true, preserveDrawingBuffer: true });
  const status = document.getElementById("status");
  if (!gl) {
    status.textContent = "This browser has no WebGL2: the map cannot be shown.";
    return;
  }

  function decode(b64, Type) {
    const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    return new Type(bytes.buffer);
  }

  // ---------------------------------------------------------------- data
  const points = decode(data.points, Float32Array); // x y z, relative to data.origin
  const scanOf = decode(data.scan, Uint16Array); // the scan each point came from
  const above = decode(data.above, Float32Array); // height above the robots' path (the roof cut)
  const nPoints = points.length / 3;
  const lines = data.lines.map((l) => ({ ...l, xyz: decode(l.xyz, Float32Array) }));
  const markers = data.markers.map((m) => ({ ...m, xyz: decode(m.xyz, Float32Array) }));
  const mesh = data.mesh ? { xyz: decode(data.mesh.xyz, Float32Array), normals: decode(data.mesh.normals, Float32Array),
                             index: decode(data.mesh.index, Uint32Array), above: decode(data.mesh.above, Float32Array) } : null;
  let zMin = Infinity, zMax = -Infinity;
  for (let i = 2; i < points.length; i += 3) { zMin = Math.min(zMin, points[i]); zMax = Math.max(zMax, points[i]); }
  if (!isFinite(zMin)) { zMin = 0; zMax = 1; }

  // ---------------------------------------------------------------- GL programs
  function program(vs, fs) {
    const p = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(p, s);
    }
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }
  // A perceptual rainbow (turbo, polynomial fit) over 0..1.
  const TURBO_COEFFS = {  // the same polynomial in JavaScript, for the colour legend
    r: [0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943],
    g: [0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604],
    b: [0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973],
  };
  function turbo(t) {
    t = Math.min(1, Math.max(0, t));
    const c = (k) => Math.round(255 * Math.min(1, Math.max(0, k.reduce((s, a, i) => s + a * t ** i, 0))));
    return `rgb(${c(TURBO_COEFFS.r)}, ${c(TURBO_COEFFS.g)}, ${c(TURBO_COEFFS.b)})`;
  }
  const TURBO = `vec3 turbo(float t) {
    t = clamp(t, 0.0, 1.0);
    const vec4 kr = vec4(0.13572138, 4.61539260, -42.66032258, 132.13108234);
    const vec4 kg = vec4(0.09140261, 2.19418839, 4.84296658, -14.18503333);
    const vec4 kb = vec4(0.10667330, 12.64194608, -60.58204836, 110.36276771);
    const vec2 kr2 = vec2(-152.94239396, 59.28637943);
    const vec2 kg2 = vec2(4.27729857, 2.82956604);
    const vec2 kb2 = vec2(-89.90310912, 27.34824973);
    vec4 v4 = vec4(1.0, t, t * t, t * t * t);
    vec2 v2 = v4.zw * v4.z;
    return vec3(dot(v4, kr) + dot(v2, kr2), dot(v4, kg) + dot(v2, kg2), dot(v4, kb) + dot(v2, kb2));
  }`;
  const pointProg = program(`#version 300 es
    in vec3 position; in float value; in float above;
    uniform mat4 mvp; uniform float size;
    out float v; out float a;
    void main() { gl_Position = mvp * vec4(position, 1.0); gl_PointSize = size; v = value; a = above; }`,
  `#version 300 es
    precision highp float;
    in float v; in float a; uniform float cut; out vec4 colour;
    ${TURBO}
    void main() { if (a > cut) discard; colour = vec4(turbo(v), 1.0); }`);
  const flatProg = program(`#version 300 es
    in vec3 position; uniform mat4 mvp; uniform float size;
    void main() { gl_Position = mvp * vec4(position, 1.0); gl_PointSize = size; }`,
  `#version 300 es
    precision highp float; uniform vec4 rgba; out vec4 colour;
    void main() { colour = rgba; }`);
  const meshProg = program(`#version 300 es
    in vec3 position; in vec3 normal; in float above; uniform mat4 mvp; out vec3 n; out float h; out float a;
    uniform vec2 zRange;
    void main() { gl_Position = mvp * vec4(position, 1.0); n = normal; a = above;
                  h = (position.z - zRange.x) / (zRange.y - zRange.x); }`,
  `#version 300 es
    precision highp float; in vec3 n; in float h; in float a; uniform float cut; out vec4 colour;
    ${TURBO}
    void main() { if (a > cut) discard;
                  float l = 0.35 + 0.65 * abs(dot(normalize(n), normalize(vec3(0.3, 0.5, 0.8))));
                  colour = vec4(mix(vec3(0.8), turbo(h), 0.35) * l, 1.0); }`);

  function buffer(array, target = gl.ARRAY_BUFFER) {
    const b = gl.createBuffer();
    gl.bindBuffer(target, b);
    gl.bufferData(target, array, gl.STATIC_DRAW);
    return b;
  }
  const pointBuf = buffer(points);
  const heightValue = new Float32Array(nPoints), scanValue = new Float32Array(nPoints);
  const nScans = Math.max(1, data.scans - 1);
  for (let i = 0; i < nPoints; i++) {
    heightValue[i] = (points[3 * i + 2] - zMin) / Math.max(zMax - zMin, 1e-6);
    scanValue[i] = scanOf[i] / nScans;
  }
  const heightBuf = buffer(heightValue), scanBuf = buffer(scanValue), aboveBuf = buffer(above);
  for (const l of lines) l.buf = buffer(l.xyz);
  for (const m of markers) m.buf = buffer(m.xyz);
  if (mesh) {
    mesh.buf = buffer(mesh.xyz); mesh.nbuf = buffer(mesh.normals); mesh.abuf = buffer(mesh.above);
    mesh.ibuf = buffer(mesh.index, gl.ELEMENT_ARRAY_BUFFER);
  }
  const pickBuf = gl.createBuffer();

  function attribute(prog, name, buf, size) {
    const loc = gl.getAttribLocation(prog, name);
    if (loc < 0) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
  }

  // ---------------------------------------------------------------- camera
  const extent = data.extent; // [xmin, ymin, zmin, xmax, ymax, zmax] relative to origin
  const cam = { target: [0, 0, 0], distance: 10, yaw: -Math.PI / 2, pitch: 1.2, fov: Math.PI / 4 };
  // The whole map in view: the sphere round its extent fits the narrower of the two fields of
  // view, from the default direction (from the south, 69 degrees up).
  function fit() {
    cam.target = [(extent[0] + extent[3]) / 2, (extent[1] + extent[4]) / 2, (extent[2] + extent[5]) / 2];
    cam.yaw = -Math.PI / 2; cam.pitch = 1.2;
    const r = canvas.getBoundingClientRect(), aspect = r.width / Math.max(r.height, 1);
    const radius = 0.5 * Math.max(Math.hypot(extent[3] - extent[0], extent[4] - extent[1], extent[5] - extent[2]), 1.0);
    const half = Math.min(cam.fov / 2, Math.atan(aspect * Math.tan(cam.fov / 2)));
    cam.distance = 1.02 * radius / Math.sin(half);
  }
  // cut: points more than this above the robots' path are hidden (and cannot be picked), to
  // look into a tube from above; where the map has a roof it starts hiding it.
  const roofCut = data.roof_cut.default === null ? Infinity : data.roof_cut.default;
  const state = { colour: data.flat ? "scan" : "height", size: 2.0, showPoints: true, showMesh: !!mesh, measuring: false,
                  picked: [], cut: roofCut, moving: false };
  // While the view moves, only the first LOD_POINTS are drawn (the page's points are in random
  // order, so they are a uniform sample); all of them once it rests.
  const LOD_POINTS = 250000;
  let restTimer = null;
  function moved() {
    state.moving = true;
    clearTimeout(restTimer);
    restTimer = setTimeout(() => { state.moving = false; redraw(); }, 250);
    redraw();
  }

  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function eye() {
    const c = Math.cos(cam.pitch), s = Math.sin(cam.pitch);
    return [cam.target[0] + cam.distance * c * Math.cos(cam.yaw), cam.target[1] + cam.distance * c * Math.sin(cam.yaw),
            cam.target[2] + cam.distance * s];
  }
  // Column-major 4x4 matrices, as WebGL expects.
  function multiply(a, b) {
    const r = new Float32Array(16);
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) {
      let v = 0;
      for (let k = 0; k < 4; k++) v += a[k * 4 + j] * b[i * 4 + k];
      r[i * 4 + j] = v;
    }
    return r;
  }
  function viewMatrix() {
    const e = eye(), f = norm(sub(cam.target, e)), s = norm(cross(f, [0, 0, 1])), u = cross(s, f);
    return new Float32Array([s[0], u[0], -f[0], 0, s[1], u[1], -f[1], 0, s[2], u[2], -f[2], 0,
                             -dot(s, e), -dot(u, e), dot(f, e), 1]);
  }
  function projection() {
    const aspect = canvas.width / canvas.height, near = Math.max(cam.distance / 1000, 0.01), far = cam.distance * 20 + 100;
    const t = 1 / Math.tan(cam.fov / 2);
    return new Float32Array([t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, (far + near) / (near - far), -1,
                             0, 0, (2 * far * near) / (near - far), 0]);
  }
  function mvp() { return multiply(projection(), viewMatrix()); }

  // Screen position (CSS pixels) and depth of a point in map coordinates (relative to origin);
  // `r`: the canvas's bounding rectangle (asked once per search, not per point: it is slow).
  function project(m, x, y, z, r = canvas.getBoundingClientRect()) {
    const cx = m[0] * x + m[4] * y + m[8] * z + m[12], cy = m[1] * x + m[5] * y + m[9] * z + m[13];
    const cw = m[3] * x + m[7] * y + m[11] * z + m[15];
    if (cw <= 0) return null;
    return [(cx / cw + 1) / 2 * r.width, (1 - cy / cw) / 2 * r.height, cw];
  }

  // ---------------------------------------------------------------- drawing
  function resize() {
    const dpr = window.devicePixelRatio || 1, r = canvas.getBoundingClientRect();
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  }
  let pending = false;
  function redraw() { if (!pending) { pending = true; requestAnimationFrame(draw); } }
  function draw() {
    pending = false;
    resize();
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.08, 0.09, 0.11, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    const m = mvp(), dpr = window.devicePixelRatio || 1;
    if (mesh && state.showMesh) {
      gl.useProgram(meshProg);
      attribute(meshProg, "position", mesh.buf, 3);
      attribute(meshProg, "normal", mesh.nbuf, 3);
      attribute(meshProg, "above", mesh.abuf, 1);
      gl.uniformMatrix4fv(gl.getUniformLocation(meshProg, "mvp"), false, m);
      gl.uniform2f(gl.getUniformLocation(meshProg, "zRange"), zMin, zMax);
      gl.uniform1f(gl.getUniformLocation(meshProg, "cut"), Math.min(state.cut, 3.0e38));
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, mesh.ibuf);
      gl.drawElements(gl.TRIANGLES, mesh.index.length, gl.UNSIGNED_INT, 0);
    }
    if (state.showPoints && nPoints) {
      gl.useProgram(pointProg);
      attribute(pointProg, "position", pointBuf, 3);
      attribute(pointProg, "value", state.colour === "height" ? heightBuf : scanBuf, 1);
      attribute(pointProg, "above", aboveBuf, 1);
      gl.uniformMatrix4fv(gl.getUniformLocation(pointProg, "mvp"), false, m);
      gl.uniform1f(gl.getUniformLocation(pointProg, "size"), state.size * dpr);
      gl.uniform1f(gl.getUniformLocation(pointProg, "cut"), Math.min(state.cut, 3.0e38));
      gl.drawArrays(gl.POINTS, 0, state.moving ? Math.min(nPoints, LOD_POINTS) : nPoints);
    }
    gl.useProgram(flatProg);
    gl.uniformMatrix4fv(gl.getUniformLocation(flatProg, "mvp"), false, m);
    gl.disable(gl.DEPTH_TEST); // trajectories and markers stay visible through the walls
    for (const l of lines) {
      if (!document.getElementById("show-" + l.group).checked) continue;
      attribute(flatProg, "position", l.buf, 3);
      gl.uniform4fv(gl.getUniformLocation(flatProg, "rgba"), l.rgba);
      gl.drawArrays(l.pairs ? gl.LINES : gl.LINE_STRIP, 0, l.xyz.length / 3);
    }
    for (const mk of markers) {
      if (!document.getElementById("show-" + mk.group).checked) continue;
      attribute(flatProg, "position", mk.buf, 3);
      gl.uniform4fv(gl.getUniformLocation(flatProg, "rgba"), mk.rgba);
      gl.uniform1f(gl.getUniformLocation(flatProg, "size"), mk.size * dpr);
      gl.drawArrays(gl.POINTS, 0, mk.xyz.length / 3);
    }
    if (state.picked.length) {
      const xyz = new Float32Array(state.picked.flat());
      gl.bindBuffer(gl.ARRAY_BUFFER, pickBuf);
      gl.bufferData(gl.ARRAY_BUFFER, xyz, gl.DYNAMIC_DRAW);
      attribute(flatProg, "position", pickBuf, 3);
      gl.uniform4fv(gl.getUniformLocation(flatProg, "rgba"), [1, 1, 1, 1]);
      gl.uniform1f(gl.getUniformLocation(flatProg, "size"), 9 * dpr);
      gl.drawArrays(gl.POINTS, 0, state.picked.length);
      if (state.picked.length === 2) gl.drawArrays(gl.LINES, 0, 2);
    }
    showScale(m);
  }

  // ---------------------------------------------------------------- scale bar and colour legend
  // A bar of a round length (1, 2 or 5 times a power of ten) about 120 px long at the depth of
  // the camera's target, where the view is focused.
  const scale = { metres: 0, pixels: 0 };
  function showScale(m) {
    const r = canvas.getBoundingClientRect(), [tx, ty, tz] = cam.target;
    const e = eye(), f = norm(sub(cam.target, e)), s = norm(cross(f, [0, 0, 1]));
    const a = project(m, tx, ty, tz, r), b = project(m, tx + s[0], ty + s[1], tz + s[2], r);
    if (!a || !b) return;
    const perMetre = Math.hypot(b[0] - a[0], b[1] - a[1]);
    const target = 120 / perMetre, power = 10 ** Math.floor(Math.log10(target));
    const metres = [5, 2, 1].map((k) => k * power).find((v) => v <= target) || power;
    scale.metres = metres; scale.pixels = metres * perMetre;
    document.getElementById("scale-bar").style.width = scale.pixels.toFixed(1) + "px";
    document.getElementById("scale-label").textContent = metres >= 1 ? `${metres} m` : `${Math.round(metres * 100)} cm`;
  }
  function showLegend() {
    const stops = Array.from({ length: 11 }, (_, k) => `${turbo(k / 10)} ${k * 10}%`).join(", ");
    document.getElementById("legend-ramp").style.background = `linear-gradient(to right, ${stops})`;
    const [lo, hi, what] = state.colour === "height"
      ? [(zMin + data.origin[2]).toFixed(2) + " m", (zMax + data.origin[2]).toFixed(2) + " m", "height"]
      : ["0", String(Math.max(0, data.scans - 1)), "scan"];
    document.getElementById("legend-low").textContent = lo;
    document.getElementById("legend-high").textContent = hi;
    document.getElementById("legend-what").textContent = what;
  }
  function showCut() {
    const label = document.getElementById("cut-value");
    label.textContent = isFinite(state.cut) ? `above ${state.cut.toFixed(2)} m hidden` : "nothing hidden";
  }

  // ---------------------------------------------------------------- picking and measuring
  // The map point under the cursor: of the points drawn within `radius` CSS pixels of it, those
  // within 1.5 px of the nearest, and of these the one nearest the eye (the one in front).
  function pick(px, py, radius = 8) {
    const m = mvp(), near = [], r = canvas.getBoundingClientRect();
    const hw = r.width / 2, hh = r.height / 2, r2 = radius * radius;
    let dMin = Infinity;
    for (let i = 0; i < nPoints; i++) {  // inlined projection: this loop runs over every point
      const x = points[3 * i], y = points[3 * i + 1], z = points[3 * i + 2];
      if (above[i] > state.cut) continue;
      const cw = m[3] * x + m[7] * y + m[11] * z + m[15];
      if (cw <= 0) continue;
      const dx = ((m[0] * x + m[4] * y + m[8] * z + m[12]) / cw + 1) * hw - px;
      const dy = (1 - (m[1] * x + m[5] * y + m[9] * z + m[13]) / cw) * hh - py;
      const d2 = dx * dx + dy * dy;
      if (d2 > r2) continue;
      const d = Math.sqrt(d2);
      near.push([i, d, cw]);
      dMin = Math.min(dMin, d);
    }
    let best = null;
    for (const [i, d, depth] of near) if (d <= dMin + 1.5 && (best === null || depth < best[1])) best = [i, depth];
    return best === null ? null : [points[3 * best[0]], points[3 * best[0] + 1], points[3 * best[0] + 2]];
  }
  function world(p) { return [p[0] + data.origin[0], p[1] + data.origin[1], p[2] + data.origin[2]]; }
  function fmt(p) { return "(" + world(p).map((v) => v.toFixed(2)).join(", ") + ")"; }
  function showMeasurement() {
    const out = document.getElementById("measurement");
    const [a, b] = state.picked;
    if (!a) { out.textContent = state.measuring ? "click a first point" : ""; return; }
    if (!b) { out.textContent = "from " + fmt(a) + ": click a second point"; return; }
    const d = Math.hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    out.dataset.distance = d.toFixed(4);
    out.textContent = `distance ${d.toFixed(3)} m (horizontal ${Math.hypot(b[0] - a[0], b[1] - a[1]).toFixed(3)} m, ` +
      `vertical ${(b[2] - a[2]).toFixed(3)} m) between ${fmt(a)} and ${fmt(b)}`;
  }

  // ---------------------------------------------------------------- input
  let drag = null;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, button: e.button, shift: e.shiftKey, moved: false };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.button === 2 || drag.shift) { // pan in the view plane
      const e3 = eye(), f = norm(sub(cam.target, e3)), s = norm(cross(f, [0, 0, 1])), u = cross(s, f);
      const k = (2 * cam.distance * Math.tan(cam.fov / 2)) / canvas.getBoundingClientRect().height;
      for (let i = 0; i < 3; i++) cam.target[i] += k * (-dx * s[i] + dy * u[i]);
    } else { // orbit
      cam.yaw -= dx * 0.005;
      cam.pitch = Math.min(1.55, Math.max(-1.55, cam.pitch + dy * 0.005));
    }
    moved();
  });
  canvas.addEventListener("pointerup", (e) => {
    const click = drag && !drag.moved;
    drag = null;
    if (!click || !state.measuring) return;
    const r = canvas.getBoundingClientRect();
    const p = pick(e.clientX - r.left, e.clientY - r.top);
    if (!p) return;
    state.picked = state.picked.length >= 2 ? [p] : [...state.picked, p];
    showMeasurement();
    redraw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    cam.distance = Math.min(1e5, Math.max(0.2, cam.distance * Math.exp(e.deltaY * 0.001)));
    moved();
  }, { passive: false });
  window.addEventListener("resize", redraw);

  function control(id, event, fn) { document.getElementById(id).addEventListener(event, (e) => { fn(e.target); redraw(); }); }
  control("colour", "change", (t) => { state.colour = t.value; showLegend(); });
  control("size", "input", (t) => { state.size = Number(t.value); });
  control("show-points", "change", (t) => { state.showPoints = t.checked; });
  const cutTop = Math.max(data.roof_cut.max, 0.01);
  control("cut", "input", (t) => {  // 100: nothing hidden
    state.cut = Number(t.value) >= 100 ? Infinity : cutTop * Number(t.value) / 100;
    showCut();
  });
  control("fit", "click", () => fit());
  document.getElementById("cut").value = isFinite(state.cut) ? String(Math.round(100 * state.cut / cutTop)) : "100";
  document.getElementById("colour").value = state.colour;
  control("show-mesh", "change", (t) => { state.showMesh = t.checked; });
  for (const g of ["trajectories", "scans", "closures"]) control("show-" + g, "change", () => {});
  control("measure", "click", (t) => {
    state.measuring = !state.measuring;
    state.picked = [];
    t.classList.toggle("on", state.measuring);
    canvas.style.cursor = state.measuring ? "crosshair" : "grab";
    showMeasurement();
  });
  const keys = document.getElementById("trajectory-keys");
  for (const l of lines.filter((l) => l.group === "trajectories")) {
    const key = document.createElement("span");
    key.className = "key";
    key.style.background = `rgb(${l.rgba.slice(0, 3).map((c) => Math.round(255 * c)).join(", ")})`;
    keys.append(key, `${l.name} `);
  }
  document.getElementById("show-mesh").disabled = !mesh;
  document.getElementById("show-mesh").checked = !!mesh;

  status.textContent = `${nPoints.toLocaleString()} points` + (data.decimated ? ` (of ${data.total_points.toLocaleString()})` : "") +
    `, ${data.scans} scans; drag to orbit, right-drag or shift-drag to pan, wheel to zoom`;
  // For scripted checks (the project's browser test) and for users' own scripting.
  window.platoonViewer = {
    ready: true, nPoints, camera: cam, state, scale, fit,
    project: (xyz) => { const p = project(mvp(), xyz[0] - data.origin[0], xyz[1] - data.origin[1], xyz[2] - data.origin[2]);
                        return p && [p[0], p[1]]; },
    // Draw now; with `sync`, wait until the GPU has finished (for timing it).
    redraw: (sync = false) => { draw(); if (sync) gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4)); },
  };
  fit();
  showLegend();
  showCut();
  draw();
})();
