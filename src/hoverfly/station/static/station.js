// hoverfly ground station page: plain JavaScript, no build step, no library.
// Speaks the protocol of hoverfly/station/protocol.py over one WebSocket.
"use strict";

const PROTOCOL = 1;
const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token") || "";

// Everything the page knows, exposed as window.station for tests and the curious.
const S = {
  connected: false,
  canControl: false,
  worlds: [],
  info: null,          // mission_info
  tiles: new Map(),    // "row,col" -> {row, col, canvas, seq}
  extent: null,        // [x0, y0, x1, y1]
  trail: [],           // [[x, y], ...]
  pose: null,          // vehicle_state
  scan: null,
  plan: null,
  status: null,
  refused: [],         // [{x, y, until}]
  nextId: 1,
  pending: new Map(),  // command id -> description
  results: [],         // command_result messages
  stats: {messages: {}, bytes: {}, scanLatencyMs: [], frames: 0, since: performance.now(), mapSeq: -1, tilesDecoded: 0},
};
window.station = S;

// ---------------------------------------------------------------- view (world <-> screen)
const canvas = $("map");
const ctx = canvas.getContext("2d");
const view = {cx: 0, cy: 0, scale: 40, user: false};  // scale: pixels per metre

function resize() {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.max(1, Math.round(r.width * dpr));
  canvas.height = Math.max(1, Math.round(r.height * dpr));
  dirty();
}
function w2s(x, y) {
  const dpr = window.devicePixelRatio || 1;
  return [canvas.width / 2 + (x - view.cx) * view.scale * dpr, canvas.height / 2 - (y - view.cy) * view.scale * dpr];
}
// Client (CSS pixel) coordinates of a world point, and back.
S.worldToClient = (x, y) => {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const [sx, sy] = w2s(x, y);
  return [r.left + sx / dpr, r.top + sy / dpr];
};
function clientToWorld(cx, cy) {
  const r = canvas.getBoundingClientRect();
  const px = cx - r.left, py = cy - r.top;
  return [view.cx + (px - r.width / 2) / view.scale, view.cy - (py - r.height / 2) / view.scale];
}
function fit() {
  let box = S.extent;
  if (!box && S.pose) box = [S.pose.position_m[0] - 4, S.pose.position_m[1] - 4, S.pose.position_m[0] + 4, S.pose.position_m[1] + 4];
  if (!box) return;
  const r = canvas.getBoundingClientRect();
  const w = Math.max(box[2] - box[0], 2), h = Math.max(box[3] - box[1], 2);
  view.cx = (box[0] + box[2]) / 2;
  view.cy = (box[1] + box[3]) / 2;
  view.scale = 0.92 * Math.min(r.width / w, r.height / h);
}

// ---------------------------------------------------------------- drawing
let frameWanted = false;
let scanToStamp = null;  // the scan drawn in the frame being prepared
function dirty() {
  if (frameWanted) return;
  frameWanted = true;
  requestAnimationFrame(draw);
}

function draw() {
  frameWanted = false;
  if (!view.user) fit();
  const dpr = window.devicePixelRatio || 1;
  const s = view.scale * dpr;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#555a60";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const info = S.info;
  if (info) {
    ctx.imageSmoothingEnabled = false;
    const n = info.tile_cells, res = info.resolution_m, side = n * res;
    for (const t of S.tiles.values()) {
      if (!t.canvas) continue;
      const [x, y] = w2s(info.anchor_xy_m[0] + t.col * side, info.anchor_xy_m[1] + (t.row + 1) * side);
      ctx.drawImage(t.canvas, x, y, side * s + 0.5, side * s + 0.5);
    }
  }
  const line = (pts, color, width) => {
    if (!pts || pts.length < 2) return;
    ctx.beginPath();
    pts.forEach((p, i) => { const [x, y] = w2s(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.strokeStyle = color; ctx.lineWidth = width * dpr; ctx.stroke();
  };
  const dot = (x, y, r, color) => { const [a, b] = w2s(x, y); ctx.beginPath(); ctx.arc(a, b, r * dpr, 0, 2 * Math.PI); ctx.fillStyle = color; ctx.fill(); };
  // Frontiers: the regions the explorer scored (size by cells) and their candidate goals.
  if (S.plan) {
    for (const f of S.plan.frontiers) {
      dot(f.centroid_xy_m[0], f.centroid_xy_m[1], 3 + Math.min(8, Math.sqrt(f.size_cells) / 2), "rgba(255,152,0,0.55)");
      dot(f.goal_xyt[0], f.goal_xyt[1], 2.5, "#ff9800");
    }
  }
  line(S.trail, "#e53935", 2);
  if (S.plan) line(S.plan.path_xy_m, "#1e88e5", 2);
  if (S.scan) {
    ctx.fillStyle = S.scan.ok ? "#00e5ff" : "#ff4081";
    const r = 1.6 * dpr;
    for (const p of S.scan.points_m) { const [x, y] = w2s(p[0], p[1]); ctx.fillRect(x - r / 2, y - r / 2, r, r); }
    scanToStamp = S.scan;
  }
  if (S.plan) {
    ctx.font = `${11 * dpr}px system-ui, sans-serif`;
    S.plan.queued_goals_xy_m.forEach((g, i) => {
      dot(g[0], g[1], 7, "#43a047");
      const [x, y] = w2s(g[0], g[1]);
      ctx.fillStyle = "#fff"; ctx.textAlign = "center"; ctx.textBaseline = "middle"; ctx.fillText(String(i + 1), x, y);
    });
    if (S.plan.goal_xy_m) {
      const [x, y] = w2s(S.plan.goal_xy_m[0], S.plan.goal_xy_m[1]);
      ctx.beginPath(); ctx.arc(x, y, 10 * dpr, 0, 2 * Math.PI); ctx.strokeStyle = "#76ff03"; ctx.lineWidth = 2.5 * dpr; ctx.stroke();
    }
  }
  const now = performance.now();
  S.refused = S.refused.filter((r) => r.until > now);
  for (const r of S.refused) {
    const [x, y] = w2s(r.x, r.y), d = 7 * dpr;
    ctx.beginPath(); ctx.moveTo(x - d, y - d); ctx.lineTo(x + d, y + d); ctx.moveTo(x + d, y - d); ctx.lineTo(x - d, y + d);
    ctx.strokeStyle = "#ff1744"; ctx.lineWidth = 3 * dpr; ctx.stroke();
  }
  if (S.refused.length) setTimeout(dirty, 250);
  if (S.pose) {
    const p = S.pose, [x, y] = w2s(p.position_m[0], p.position_m[1]);
    // 3-sigma ellipse of the (x, y) covariance.
    const [a, b, c] = p.cov_xy_m2, tr = a + c, det = a * c - b * b;
    const l1 = tr / 2 + Math.sqrt(Math.max(tr * tr / 4 - det, 0)), l2 = Math.max(tr - l1, 0);
    const ang = Math.atan2(l1 - a, b || 1e-12);
    ctx.beginPath();
    ctx.ellipse(x, y, Math.max(3 * Math.sqrt(l1) * s, 1), Math.max(3 * Math.sqrt(l2) * s, 1), -ang, 0, 2 * Math.PI);
    ctx.strokeStyle = "rgba(255,235,59,0.9)"; ctx.lineWidth = 1 * dpr; ctx.stroke();
    const yaw = p.yaw_rad, L = 12 * dpr;
    ctx.save(); ctx.translate(x, y); ctx.rotate(-yaw);
    ctx.beginPath(); ctx.moveTo(L, 0); ctx.lineTo(-0.6 * L, 0.55 * L); ctx.lineTo(-0.3 * L, 0); ctx.lineTo(-0.6 * L, -0.55 * L); ctx.closePath();
    ctx.fillStyle = "#ffeb3b"; ctx.strokeStyle = "#000"; ctx.lineWidth = 1 * dpr; ctx.fill(); ctx.stroke();
    ctx.restore();
  }
  S.stats.frames += 1;
  if (scanToStamp) {
    const drawn = scanToStamp;
    scanToStamp = null;
    if (!drawn.measured) {
      drawn.measured = true;
      // The next frame begins after this one was painted: an upper bound of the scan's time to the screen.
      requestAnimationFrame(() => {
        const ms = Date.now() - drawn.wall_s * 1000;
        const l = S.stats.scanLatencyMs;
        l.push(ms);
        if (l.length > 2000) l.shift();
      });
    }
  }
}

// ---------------------------------------------------------------- panels
function row(tbody, k, v, warn) {
  const tr = document.createElement("tr");
  const a = document.createElement("td"), b = document.createElement("td");
  a.textContent = k; b.textContent = v;
  if (warn) b.className = "warn";
  tr.append(a, b); tbody.append(tr);
}
const fmt = (v, d) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));
function updatePanel() {
  const tb = $("status").tBodies[0];
  tb.replaceChildren();
  const st = S.status, p = S.pose;
  if (st) {
    row(tb, "mode", st.ended ? `ended: ${st.ended}` : st.mode, !!st.ended);
    if (st.reason) row(tb, "why", st.reason);
    row(tb, "time", `${fmt(st.t_s, 1)} s`);
    row(tb, "real-time factor", st.realtime_factor === null ? "–" : `${fmt(st.realtime_factor, 2)}×`);
  }
  if (p) {
    const [a, , c] = p.cov_xy_m2;
    row(tb, "position", `${fmt(p.position_m[0], 2)}, ${fmt(p.position_m[1], 2)}, ${fmt(p.position_m[2], 2)} m`);
    row(tb, "yaw", `${fmt((p.yaw_rad * 180) / Math.PI, 1)}°`);
    row(tb, "std x, y, yaw", `${fmt(Math.sqrt(a) * 100, 1)}, ${fmt(Math.sqrt(c) * 100, 1)} cm, ${fmt((p.std_yaw_rad * 180) / Math.PI, 2)}°`);
  }
  if (st) {
    row(tb, "SLAM", `${st.slam}, ${st.slam_processed} scans, latency ${fmt(st.slam_latency_s, 2)} s`);
    row(tb, "corrections", `${st.corrections_applied} applied, ${st.corrections_skipped} skipped, last gap ${fmt(st.slam_disagreement_m === null ? null : st.slam_disagreement_m * 100, 1)} cm`);
    row(tb, "scan matches", `${st.matches_ok} ok, ${st.matches_failed} failed (run ${st.failed_run})`, st.failed_run > 0);
    row(tb, "reactive stops", String(st.reactive_stops));
    row(tb, "decision", st.decision || "–");
    row(tb, "faults", st.faults.length ? st.faults.join("; ") : "none", st.faults.length > 0);
    const ex = $("explore"), hd = $("hold");
    ex.textContent = `Explore: ${st.exploring ? "on" : "off"}`;
    ex.setAttribute("aria-pressed", String(st.exploring));
    hd.textContent = st.held ? "Resume" : "Hold";
    hd.setAttribute("aria-pressed", String(st.held));
  }
  const ol = $("goals");
  ol.replaceChildren();
  for (const g of S.plan ? S.plan.queued_goals_xy_m : []) {
    const li = document.createElement("li");
    li.textContent = `${fmt(g[0], 2)}, ${fmt(g[1], 2)} m`;
    ol.append(li);
  }
  const m = S.info;
  $("mission").textContent = m ? `mission ${m.mission_id}: ${m.world}, seed ${m.seed}${m.speed ? `, ${m.speed}× real time` : ", as fast as it flies"}` : "no mission";
  setControls();
}
function setControls() {
  const ended = !!(S.status && S.status.ended);
  for (const id of ["explore", "hold", "clear", "land"]) $(id).disabled = !S.canControl || !S.connected || ended;
  for (const id of ["world", "seed", "start"]) $(id).disabled = !S.canControl || !S.connected;
  $("viewonly").hidden = S.canControl;
}
function log(text, cls) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (cls) li.className = cls;
  const ul = $("log");
  ul.prepend(li);
  while (ul.children.length > 60) ul.lastChild.remove();
}

// ---------------------------------------------------------------- messages
function b64bytes(b64) {
  const s = atob(b64), out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out;
}
const GREY = new Uint8ClampedArray(256 * 4);
for (let b = 0; b < 256; b++) {
  // 255 p(occupied) -> grey level: free white, occupied black, unknown mid-grey.
  const g = 255 - b;
  GREY.set([g, g, g, 255], b * 4);
}
async function setTile(t, seq) {
  const info = S.info, n = info.tile_cells, key = `${t.row},${t.col}`;
  const stream = new Blob([b64bytes(t.cells_b64)]).stream().pipeThrough(new DecompressionStream("deflate"));
  const cells = new Uint8Array(await new Response(stream).arrayBuffer());
  if (S.info !== info) return;  // a new mission started meanwhile
  const have = S.tiles.get(key);
  if (have && have.seq > seq) return;
  const img = new ImageData(n, n);
  for (let r = 0; r < n; r++) {
    const dst = (n - 1 - r) * n * 4;  // rows grow with y, the canvas's grow down
    for (let c = 0; c < n; c++) img.data.set(GREY.subarray(cells[r * n + c] * 4, cells[r * n + c] * 4 + 4), dst + c * 4);
  }
  const cv = have && have.canvas ? have.canvas : new OffscreenCanvas(n, n);
  cv.getContext("2d").putImageData(img, 0, 0);
  S.tiles.set(key, {row: t.row, col: t.col, canvas: cv, seq});
  S.stats.tilesDecoded += 1;
  dirty();
}

function onMessage(m) {
  switch (m.type) {
    case "welcome":
      S.canControl = m.can_control;
      S.worlds = m.worlds;
      fillWorlds();
      break;
    case "mission_info":
      if (!S.info || S.info.mission_id !== m.mission_id) {
        S.tiles.clear(); S.trail = []; S.pose = S.scan = S.plan = S.status = null; S.extent = null;
        view.user = false;
        log(`mission ${m.mission_id}: ${m.world}, seed ${m.seed}`);
      }
      S.info = m;
      $("seed").value = String(m.seed);
      $("world").value = m.world;
      break;
    case "map_update":
      if (!S.info || m.mission_id !== S.info.mission_id) return;
      if (m.reset) S.tiles.clear();
      S.extent = m.extent_xy_m;
      S.stats.mapSeq = m.seq;
      for (const t of m.tiles) setTile(t, m.seq);
      break;
    case "trail":
      if (!S.info || m.mission_id !== S.info.mission_id) return;
      if (m.start <= S.trail.length) { S.trail.length = m.start; S.trail.push(...m.xy_m); }
      break;
    case "vehicle_state": S.pose = m; break;
    case "scan": {
      // (N, 3) int16 little-endian centimetres, (x, y) relative to the laser (protocol.encode_points).
      const b = b64bytes(m.points_b64), v = new DataView(b.buffer), n = Math.floor(b.length / 6);
      const ox = m.laser_pose_xyt[0], oy = m.laser_pose_xyt[1], pts = new Array(n);
      for (let i = 0; i < n; i++) pts[i] = [ox + v.getInt16(6 * i, true) / 100, oy + v.getInt16(6 * i + 2, true) / 100, v.getInt16(6 * i + 4, true) / 100];
      m.points_m = pts;
      S.scan = m;
      break;
    }
    case "plan": S.plan = m; break;
    case "status": S.status = m; break;
    case "command_result": {
      const what = S.pending.get(m.id);
      S.pending.delete(m.id);
      S.results.push(m);
      if (!m.accepted && what && what.type === "goal") S.refused.push({x: what.x_m, y: what.y_m, until: performance.now() + 4000});
      log(m.reason, m.accepted ? "accepted" : "refused");
      break;
    }
    default:
      return;
  }
  if (m.type !== "scan" && m.type !== "map_update") updatePanel();
  dirty();
}

// ---------------------------------------------------------------- the socket
let ws = null, retryMs = 500;
function connect() {
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${token ? `?token=${encodeURIComponent(token)}` : ""}`;
  ws = new WebSocket(url);
  ws.onopen = () => { S.connected = true; retryMs = 500; $("conn").textContent = "connected"; $("conn").className = "good"; setControls(); };
  ws.onmessage = (ev) => {
    let m;
    try { m = JSON.parse(ev.data); } catch (e) { return; }
    if (m.v !== PROTOCOL) { log(`protocol version ${m.v}: this page speaks ${PROTOCOL}`, "refused"); return; }
    S.stats.messages[m.type] = (S.stats.messages[m.type] || 0) + 1;
    S.stats.bytes[m.type] = (S.stats.bytes[m.type] || 0) + ev.data.length;
    onMessage(m);
  };
  ws.onclose = () => {
    S.connected = false;
    $("conn").textContent = "reconnecting"; $("conn").className = "bad";
    setControls();
    setTimeout(connect, retryMs);
    retryMs = Math.min(retryMs * 2, 5000);
  };
}
// Drop the connection (tests use it to check that a reconnect gets the current state).
S.disconnect = () => { if (ws) ws.close(); };

function send(type, fields) {
  if (!ws || ws.readyState !== WebSocket.OPEN) { log("not connected", "refused"); return -1; }
  const id = S.nextId++;
  const msg = {v: PROTOCOL, type, id, ...fields};
  S.pending.set(id, msg);
  ws.send(JSON.stringify(msg));
  return id;
}
S.send = send;

function fillWorlds() {
  const sel = $("world"), cur = sel.value;
  sel.replaceChildren();
  for (const w of S.worlds) { const o = document.createElement("option"); o.value = w; o.textContent = w; sel.append(o); }
  if (S.info) sel.value = S.info.world; else if (cur) sel.value = cur;
}

// ---------------------------------------------------------------- input
let press = null;
canvas.addEventListener("pointerdown", (e) => { press = {x: e.clientX, y: e.clientY, cx: view.cx, cy: view.cy, moved: false}; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener("pointermove", (e) => {
  if (!press) return;
  const dx = e.clientX - press.x, dy = e.clientY - press.y;
  if (!press.moved && Math.hypot(dx, dy) < 5) return;
  press.moved = true; view.user = true;
  view.cx = press.cx - dx / view.scale; view.cy = press.cy + dy / view.scale;
  dirty();
});
canvas.addEventListener("pointerup", (e) => {
  const p = press; press = null;
  if (!p || p.moved) return;
  if (!S.canControl) { log("view only: no session token", "refused"); return; }
  const [x, y] = clientToWorld(e.clientX, e.clientY);
  send("goal", {x_m: Math.round(x * 1000) / 1000, y_m: Math.round(y * 1000) / 1000});
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const [wx, wy] = clientToWorld(e.clientX, e.clientY);
  const k = Math.exp(-e.deltaY * 0.0015);
  view.scale = Math.min(Math.max(view.scale * k, 2), 800); view.user = true;
  const [nx, ny] = clientToWorld(e.clientX, e.clientY);
  view.cx += wx - nx; view.cy += wy - ny;
  dirty();
}, {passive: false});
$("fit").onclick = () => { view.user = false; dirty(); };
$("explore").onclick = () => send("set_exploring", {on: !(S.status && S.status.exploring)});
$("hold").onclick = () => send("hold", {on: !(S.status && S.status.held)});
$("clear").onclick = () => send("clear_goals", {});
$("land").onclick = () => send("land", {});
$("start").onclick = () => send("new_mission", {world: $("world").value, seed: Math.max(0, parseInt($("seed").value, 10) || 0)});
window.addEventListener("resize", resize);

resize();
setControls();
connect();
