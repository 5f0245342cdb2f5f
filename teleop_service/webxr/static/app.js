// Chorus headset page: streams both controllers' state to the workstation over a websocket.
//
// Message: see teleop_service/webxr/protocol.py. Conventions applied here, once, in controllerMessage():
//   orientation is sent w, x, y, z (WebXR's DOMPointReadOnly is x, y, z, w);
//   joystick = [axes[2], -axes[3]] so that stick up is +y (forward); WebXR's axis 3 is +down;
//   xr-standard buttons: 0 trigger, 1 squeeze (grip), 3 thumbstick press, 4 A/X (primary), 5 B/Y (secondary).
// Button meaning (the server maps it): X = head tracks left hand, A = right hand, Y or B = head off,
// Y and B together = takeover.
//
// The other way, the server sends the robot's head camera (binary: length-prefixed JSON header, then a JPEG;
// see teleop_service/webxr/camera.py) and the operator's status (JSON "status": each arm's clutch, the head
// mode, walking). Both are drawn on one canvas, the panel: shown on the page, and in VR as a textured quad
// in front of the operator. Latency shown = the frame's age when the server sent it + half the ack round
// trip + this page's decode and draw, so no clock needs to agree with the robot's.
//
// Test hook: window.chorusTest.sendControllers(snapshot) sends a synthetic snapshot through sendSnapshot(),
// the same function the XR frame callback uses (WebXR cannot run in a headless browser);
// chorusTest.camera() and chorusTest.panelPixel(x, y) read back what the panel shows, and
// chorusTest.renderPanelInGL(size, heights) draws it as VR does, through WebGL, and reads that back.
"use strict";

const BTN = { TRIGGER: 0, SQUEEZE: 1, STICK_PRESS: 3, PRIMARY: 4, SECONDARY: 5 };
const AXIS = { STICK_X: 2, STICK_Y: 3 };
const BACKOFF_MS = { first: 250, max: 5000 };
// Newest state wins: if the socket is backed up, skip frames instead of queueing stale ones.
const MAX_BUFFERED_BYTES = 16 * 1024;

const statusEl = document.getElementById("status");
let ws = null;
let attempt = 0;          // failed connection attempts since the last success
let seq = 0;
let lastAckMs = null;     // round trip of the newest ack
let lastError = null;
let overlayShownAt = 0;

// --- the websocket, reconnecting by itself ---------------------------------------------------------

function setStatus(kind, text) {
  statusEl.className = kind;
  statusEl.textContent = text;
}

function showConnected() {
  const ack = lastAckMs === null ? "no ack yet" : `ack ${lastAckMs.toFixed(0)} ms`;
  setStatus("connected", `connected · ${ack}` + (lastError ? ` · rejected: ${lastError}` : ""));
}

// The pairing code the terminal printed, in the page's address (?pair=...): the server refuses a
// websocket without it.
const PAIRING_CODE = new URLSearchParams(location.search).get("pair") || "";

function connect() {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const sock = new WebSocket(`${scheme}//${location.host}/ws?pair=${encodeURIComponent(PAIRING_CODE)}`);
  sock.binaryType = "arraybuffer";
  ws = sock;
  sock.onopen = () => { attempt = 0; lastAckMs = null; showConnected(); };
  sock.onmessage = (event) => {
    if (event.data instanceof ArrayBuffer) { onCameraPacket(event.data, performance.now()); return; }
    const reply = JSON.parse(event.data);
    if (reply.type === "status") { operator = reply; drawPanel(); return; }
    if (reply.type === "ack") { lastAckMs = performance.now() - reply.t; lastError = null; }
    else if (reply.type === "error") { lastError = reply.reason; }
    // Repaint at most 5 times a second: the page sends at the XR frame rate.
    const now = performance.now();
    if (now - overlayShownAt > 200 || reply.type === "error") { overlayShownAt = now; showConnected(); }
  };
  sock.onclose = () => {
    if (ws !== sock) return;
    ws = null;
    const delay = Math.min(BACKOFF_MS.first * 2 ** attempt, BACKOFF_MS.max);
    attempt += 1;
    setStatus("reconnecting", `reconnecting in ${(delay / 1000).toFixed(2)} s (attempt ${attempt})`);
    setTimeout(connect, delay);
  };
  // onerror is always followed by onclose, which schedules the retry.
}

// --- one frame's controllers -> message -> socket ----------------------------------------------------

// A snapshot is {left, right}, each null (absent / untracked) or
//   {position: {x,y,z}, orientation: {x,y,z,w}, buttons: [{value, pressed}], axes: [numbers]}
// i.e. the shapes of XRRigidTransform and Gamepad, so the XR callback passes them straight through.
function controllerMessage(c) {
  if (!c) {
    return { connected: false, position: [0, 0, 0], orientation: [1, 0, 0, 0], trigger: 0, grip: 0,
             joystick: [0, 0], joystick_pressed: false, primary: false, secondary: false };
  }
  const button = (i) => c.buttons[i] || { value: 0, pressed: false };
  const axis = (i) => c.axes[i] ?? 0;
  const p = c.position, q = c.orientation;
  return {
    connected: true,
    position: [p.x, p.y, p.z],
    orientation: [q.w, q.x, q.y, q.z],
    trigger: button(BTN.TRIGGER).value,
    grip: button(BTN.SQUEEZE).value,
    joystick: [axis(AXIS.STICK_X), -axis(AXIS.STICK_Y)],
    joystick_pressed: button(BTN.STICK_PRESS).pressed,
    primary: button(BTN.PRIMARY).pressed,
    secondary: button(BTN.SECONDARY).pressed,
  };
}

function buildMessage(snapshot) {
  return { type: "state", seq: seq++, t: performance.now(),
           left: controllerMessage(snapshot.left), right: controllerMessage(snapshot.right) };
}

// Returns whether the message went out (false while disconnected or backed up).
function sendSnapshot(snapshot) {
  const msg = buildMessage(snapshot);
  if (!ws || ws.readyState !== WebSocket.OPEN || ws.bufferedAmount > MAX_BUFFERED_BYTES) return false;
  ws.send(JSON.stringify(msg));
  return true;
}

// --- the camera panel: the robot's head camera and the operator's status ------------------------------

const panel = document.getElementById("panel");
const panelCtx = panel.getContext("2d");
const STATUS_BAR_PX = 44;
// The robot's camera may be small (128 px for the policies): drawn scaled up to at least this width, so
// that the status text fits and stays legible in VR.
const PANEL_MIN_WIDTH_PX = 640;
const FPS_WINDOW_MS = 1000;
let operator = null;       // the newest "status" message
let picture = null;        // the newest decoded frame (ImageBitmap)
let decoding = false;      // one JPEG decodes at a time; packets arriving meanwhile replace each other
let pendingPacket = null;
const camera = { frames: 0, seq: null, name: null, width: 0, height: 0, latencyMs: null, fps: 0, drawnAt: [] };
let panelVersion = 0;      // bumped on each draw, so VR uploads the texture only when it changed

function onCameraPacket(buffer, receivedAt) {
  if (decoding) { pendingPacket = { buffer, receivedAt }; return; }
  decoding = true;
  const length = new DataView(buffer).getUint32(0);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, length)));
  const jpeg = new Blob([new Uint8Array(buffer, 4 + length)], { type: "image/jpeg" });
  createImageBitmap(jpeg).then((bitmap) => {
    if (picture) picture.close();
    picture = bitmap;
    const drawnAt = performance.now();
    camera.frames += 1;
    Object.assign(camera, { seq: header.seq, name: header.camera, width: header.width, height: header.height });
    camera.latencyMs = header.age_ms + (lastAckMs === null ? 0 : lastAckMs / 2) + (drawnAt - receivedAt);
    camera.drawnAt.push(drawnAt);
    while (camera.drawnAt[0] < drawnAt - FPS_WINDOW_MS) camera.drawnAt.shift();
    const span = drawnAt - camera.drawnAt[0];
    camera.fps = span > 0 ? (camera.drawnAt.length - 1) * 1000 / span : 0;
    drawPanel();
  }).catch((err) => { lastError = `camera frame: ${err}`; }).finally(() => {
    decoding = false;
    if (pendingPacket) { const next = pendingPacket; pendingPacket = null; onCameraPacket(next.buffer, next.receivedAt); }
  });
}

function clutchText(side, label) {
  const engaged = operator && operator[side].clutch;
  return { text: `${label} arm ${engaged ? "engaged" : "free"}`, color: engaged ? "#4ade80" : "#9ca3af" };
}

function drawPanel() {
  const scale = picture ? Math.max(1, PANEL_MIN_WIDTH_PX / picture.width) : 1;
  const width = picture ? Math.round(picture.width * scale) : panel.width;
  const imageHeight = picture ? Math.round(picture.height * scale) : panel.height - STATUS_BAR_PX;
  const height = imageHeight + STATUS_BAR_PX;
  if (panel.width !== width || panel.height !== height) { panel.width = width; panel.height = height; }
  const ctx = panelCtx;
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, width, height);
  if (picture) ctx.drawImage(picture, 0, 0, width, imageHeight);
  else { ctx.fillStyle = "#888"; ctx.font = "20px system-ui, sans-serif"; ctx.fillText("waiting for the robot's camera", 16, 32); }
  const barTop = height - STATUS_BAR_PX;
  ctx.fillStyle = "#1f2937";
  ctx.fillRect(0, barTop, width, STATUS_BAR_PX);
  ctx.font = "bold 17px system-ui, sans-serif";
  ctx.textBaseline = "middle";
  let x = 10;
  const head = operator ? { off: "head fixed", left: "head tracks left hand", right: "head tracks right hand" }[operator.head] : "head ?";
  const parts = [clutchText("left", "L"), clutchText("right", "R"), { text: head, color: "#93c5fd" }];
  if (operator && !operator.connected) parts.unshift({ text: "controllers idle", color: "#f87171" });
  if (operator && operator.walking) parts.push({ text: "walking", color: "#fbbf24" });
  for (const part of parts) {
    ctx.fillStyle = part.color;
    ctx.fillText(part.text, x, barTop + STATUS_BAR_PX / 2);
    x += ctx.measureText(part.text).width + 18;
  }
  if (picture) {
    const info = `${camera.name} · ${camera.fps.toFixed(0)} fps · ${camera.latencyMs.toFixed(0)} ms`;
    ctx.font = "16px monospace";
    ctx.textBaseline = "top";
    const w = ctx.measureText(info).width;
    ctx.fillStyle = "rgba(0, 0, 0, 0.6)";
    ctx.fillRect(width - w - 16, 4, w + 12, 22);
    ctx.fillStyle = "#fff";
    ctx.fillText(info, width - w - 10, 7);
  }
  panelVersion += 1;
}

// --- WebXR -------------------------------------------------------------------------------------------

let gl = null;
// The panel in VR: a quad PANEL_WIDTH_M wide, its centre PANEL_AT in the reference space (local-floor:
// metres, y up, -z ahead of where the session started).
const PANEL_WIDTH_M = 1.0;
const PANEL_AT = [0, 1.4, -1.3];
let quad = null;           // {program, buffer, texture, uploaded, locations}

function makeQuad() {
  const vs = `attribute vec2 corner; uniform mat4 projection, view; uniform vec3 centre; uniform vec2 size;
    varying vec2 uv;
    void main() { uv = vec2(corner.x + 0.5, 0.5 - corner.y);
      gl_Position = projection * view * vec4(centre + vec3(corner * size, 0.0), 1.0); }`;
  const fs = `precision mediump float; uniform sampler2D image; varying vec2 uv;
    void main() { gl_FragColor = texture2D(image, uv); }`;
  const program = gl.createProgram();
  for (const [type, source] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
    const shader = gl.createShader(type);
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(`panel shader: ${gl.getShaderInfoLog(shader)}`);
    gl.attachShader(program, shader);
  }
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(`panel program: ${gl.getProgramInfoLog(program)}`);
  const buffer = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-0.5, -0.5, 0.5, -0.5, -0.5, 0.5, 0.5, 0.5]), gl.STATIC_DRAW);
  const texture = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, texture);
  for (const [name, value] of [[gl.TEXTURE_MIN_FILTER, gl.LINEAR], [gl.TEXTURE_MAG_FILTER, gl.LINEAR],
                               [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]]) {
    gl.texParameteri(gl.TEXTURE_2D, name, value);
  }
  const at = (name) => gl.getUniformLocation(program, name);
  return { program, buffer, texture, uploaded: -1, corner: gl.getAttribLocation(program, "corner"),
           projection: at("projection"), view: at("view"), centre: at("centre"), size: at("size") };
}

function glContext() {
  gl = gl || document.getElementById("gl").getContext("webgl", { xrCompatible: true });
  return gl;
}

// The panel quad seen through one eye (or the test hook's camera): column-major 4x4 matrices.
function drawPanelQuad(projection, view) {
  quad = quad || makeQuad();
  gl.useProgram(quad.program);
  gl.bindTexture(gl.TEXTURE_2D, quad.texture);
  if (quad.uploaded !== panelVersion) {
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, panel);
    quad.uploaded = panelVersion;
  }
  gl.bindBuffer(gl.ARRAY_BUFFER, quad.buffer);
  gl.enableVertexAttribArray(quad.corner);
  gl.vertexAttribPointer(quad.corner, 2, gl.FLOAT, false, 0, 0);
  gl.uniform3fv(quad.centre, PANEL_AT);
  gl.uniform2f(quad.size, PANEL_WIDTH_M, PANEL_WIDTH_M * panel.height / panel.width);
  gl.uniformMatrix4fv(quad.projection, false, projection);
  gl.uniformMatrix4fv(quad.view, false, view);
  gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
}

function drawPanelInXR(frame, layer) {
  const pose = frame.getViewerPose(frame.session.chorusRefSpace);
  if (!pose) return;
  for (const view of pose.views) {
    const viewport = layer.getViewport(view);
    gl.viewport(viewport.x, viewport.y, viewport.width, viewport.height);
    drawPanelQuad(view.projectionMatrix, view.transform.inverse.matrix);
  }
}

// What an eye at the panel's height, 1.3 m in front of it, sees through a 60° lens: the VR drawing path
// without WebXR (which a headless browser lacks). Returns the pixels at the given heights (fractions of
// the picture from its bottom) down its middle column, [r, g, b] each.
function renderPanelInGL(size, heights) {
  const g = glContext();
  const canvas = g.canvas;
  canvas.width = canvas.height = size;
  g.bindFramebuffer(g.FRAMEBUFFER, null);
  g.viewport(0, 0, size, size);
  g.clearColor(0.07, 0.07, 0.1, 1);
  g.clear(g.COLOR_BUFFER_BIT);
  const f = 1 / Math.tan(Math.PI / 6), near = 0.1, far = 10;
  const projection = new Float32Array([f, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1,
                                       0, 0, 2 * far * near / (near - far), 0]);
  const view = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, -PANEL_AT[0], -PANEL_AT[1], 0, 1]);
  drawPanelQuad(projection, view);
  return heights.map((h) => {
    const pixel = new Uint8Array(4);
    g.readPixels(Math.floor(size / 2), Math.floor(h * (size - 1)), 1, 1, g.RGBA, g.UNSIGNED_BYTE, pixel);
    return Array.from(pixel.slice(0, 3));
  });
}

function onXRFrame(time, frame) {
  const session = frame.session;
  session.requestAnimationFrame(onXRFrame);
  const refSpace = session.chorusRefSpace;
  const snapshot = { left: null, right: null };
  for (const source of session.inputSources) {
    if (!(source.handedness in snapshot) || !source.gripSpace || !source.gamepad) continue;
    const pose = frame.getPose(source.gripSpace, refSpace);
    if (!pose) continue;  // tracking lost: sent as disconnected, so that arm holds
    snapshot[source.handedness] = {
      position: pose.transform.position, orientation: pose.transform.orientation,
      buttons: source.gamepad.buttons, axes: source.gamepad.axes,
    };
  }
  sendSnapshot(snapshot);
  // A session only runs frames with a base layer; clear it so the headset shows something.
  const layer = session.renderState.baseLayer;
  gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
  gl.clearColor(0.07, 0.07, 0.1, session.chorusMode === "immersive-ar" ? 0 : 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
  drawPanelInXR(frame, layer);
}

async function startSession(mode) {
  const session = await navigator.xr.requestSession(mode, {
    requiredFeatures: ["local-floor"],
    optionalFeatures: ["dom-overlay"],
    domOverlay: { root: statusEl },
  });
  glContext();
  await gl.makeXRCompatible();
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) });
  session.chorusRefSpace = await session.requestReferenceSpace("local-floor");
  session.chorusMode = mode;
  session.requestAnimationFrame(onXRFrame);
}

async function setupXR() {
  const support = document.getElementById("xr-support");
  if (!navigator.xr) { support.textContent = "WebXR is not available (needs HTTPS and a WebXR browser)."; return; }
  for (const [id, mode] of [["enter-vr", "immersive-vr"], ["enter-ar", "immersive-ar"]]) {
    const button = document.getElementById(id);
    button.disabled = !(await navigator.xr.isSessionSupported(mode).catch(() => false));
    button.onclick = () => startSession(mode).catch((err) => { support.textContent = `XR failed: ${err}`; });
  }
  support.textContent = "Put on the headset and press Enter VR.";
}

window.chorusTest = {
  sendControllers: (snapshot) => sendSnapshot(snapshot),
  buildMessage: (snapshot) => buildMessage(snapshot),
  status: () => statusEl.textContent,
  // What the panel shows: frames drawn, the newest one's sequence number, size and latency, the rate,
  // and the operator's status as received.
  camera: () => ({ frames: camera.frames, seq: camera.seq, name: camera.name, width: camera.width,
                   height: camera.height, latencyMs: camera.latencyMs, fps: camera.fps, operator }),
  // One pixel of the panel, at (x, y) as fractions of its width and height: [r, g, b].
  panelPixel: (x, y) => Array.from(panelCtx.getImageData(Math.floor(x * (panel.width - 1)),
                                                         Math.floor(y * (panel.height - 1)), 1, 1).data.slice(0, 3)),
  renderPanelInGL: (size, heights) => renderPanelInGL(size, heights),
};

drawPanel();
connect();
setupXR();
