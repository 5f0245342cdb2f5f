// Chorus headset page: streams both controllers' state to the workstation over a websocket.
//
// Message: see teleop_service/webxr/protocol.py. Conventions applied here, once, in controllerMessage():
//   orientation is sent w, x, y, z (WebXR's DOMPointReadOnly is x, y, z, w);
//   joystick = [axes[2], -axes[3]] so that stick up is +y (forward); WebXR's axis 3 is +down;
//   xr-standard buttons: 0 trigger, 1 squeeze (grip), 3 thumbstick press, 4 A/X (primary), 5 B/Y (secondary).
// Button meaning (the server maps it): X = head tracks left hand, A = right hand, Y or B = head off,
// Y and B together = takeover.
//
// Test hook: window.chorusTest.sendControllers(snapshot) sends a synthetic snapshot through sendSnapshot(),
// the same function the XR frame callback uses (WebXR cannot run in a headless browser).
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
  ws = sock;
  sock.onopen = () => { attempt = 0; lastAckMs = null; showConnected(); };
  sock.onmessage = (event) => {
    const reply = JSON.parse(event.data);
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

// --- WebXR -------------------------------------------------------------------------------------------

let gl = null;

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
}

async function startSession(mode) {
  const session = await navigator.xr.requestSession(mode, {
    requiredFeatures: ["local-floor"],
    optionalFeatures: ["dom-overlay"],
    domOverlay: { root: statusEl },
  });
  gl = gl || document.getElementById("gl").getContext("webgl", { xrCompatible: true });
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
};

connect();
setupXR();
