// Live view: polls /api/state and redraws the images, the figures and the world map.
"use strict";
const SCALE = 3;                      // canvas pixels per map cell (metre)
const STATE_MS = 250, MAP_MS = 500;   // polling periods
let track = [], rover = null, lastSeq = -1, lastMapSeq = -1, state = null;
const mapImage = new Image();
const $ = (id) => document.getElementById(id);

function toCanvas(x, y) { return [x * SCALE, (200 - y) * SCALE]; }  // north up

function draw() {
  const ctx = $("map").getContext("2d");
  ctx.imageSmoothingEnabled = false;
  ctx.fillStyle = "#000"; ctx.fillRect(0, 0, 600, 600);
  if (mapImage.complete && mapImage.naturalWidth) ctx.drawImage(mapImage, 0, 0, 600, 600);
  if (!state) return;
  if (track.length > 1) {
    ctx.strokeStyle = "rgba(255,255,255,0.8)"; ctx.lineWidth = 1; ctx.beginPath();
    track.forEach(([x, y], i) => { const [u, v] = toCanvas(x, y); i ? ctx.lineTo(u, v) : ctx.moveTo(u, v); });
    ctx.stroke();
  }
  const plan = state.plan;
  if (plan && plan.path && plan.path.length > 1) {
    ctx.strokeStyle = "#0ff"; ctx.lineWidth = 2; ctx.beginPath();
    plan.path.forEach(([x, y], i) => { const [u, v] = toCanvas(x, y); i ? ctx.lineTo(u, v) : ctx.moveTo(u, v); });
    ctx.stroke();
  }
  if (plan && plan.target) {
    const [u, v] = toCanvas(plan.target[0], plan.target[1]);
    ctx.strokeStyle = "#f0f"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.moveTo(u - 6, v); ctx.lineTo(u + 6, v); ctx.moveTo(u, v - 6); ctx.lineTo(u, v + 6); ctx.stroke();
  }
  for (const s of state.samples) {
    if (!s.located && !s.collected) continue;
    const [u, v] = toCanvas(s.x, s.y);
    ctx.beginPath(); ctx.arc(u, v, 5, 0, 2 * Math.PI);
    if (s.collected) { ctx.fillStyle = "#0f0"; ctx.fill(); } else { ctx.strokeStyle = "#ffdc00"; ctx.lineWidth = 2; ctx.stroke(); }
  }
  const [x, y, yaw] = state.pose, a = yaw * Math.PI / 180;
  const [u, v] = toCanvas(x, y);
  ctx.save(); ctx.translate(u, v); ctx.rotate(-a);        // canvas y is down: CCW yaw -> -a
  ctx.fillStyle = "#ff8c00"; ctx.beginPath();
  ctx.moveTo(10, 0); ctx.lineTo(-6, 6); ctx.lineTo(-3, 0); ctx.lineTo(-6, -6); ctx.closePath(); ctx.fill();
  ctx.restore();
}

function showFigures(s) {
  $("rover").textContent = s.rover + (s.completed ? " (mission complete)" : "");
  $("time").textContent = s.sim_time !== null ? s.sim_time.toFixed(1) + " s simulated"
                                               : s.time.toFixed(1) + " s elapsed";
  $("mapped").textContent = s.mapped.toFixed(1) + " %";
  $("fidelity").textContent = s.fidelity.toFixed(1) + " %";
  $("rocks").textContent = s.located + " / " + s.collected + " of " + s.to_find;
  $("mode").textContent = s.mode;
  $("speed").textContent = s.speed.toFixed(2) + " m/s";
  $("commands").textContent = s.throttle.toFixed(2) + " / " + s.brake.toFixed(1) + " / " + s.steer.toFixed(1) + " deg";
  $("pose").textContent = "(" + s.pose[0].toFixed(1) + ", " + s.pose[1].toFixed(1) + ") m, yaw " + s.pose[2].toFixed(0) + " deg";
  $("fps").textContent = s.fps.toFixed(1);
  $("telemetries").textContent = s.telemetries + " / " + s.bad_frames;
}

async function poll() {
  try {
    const query = "?since=" + (rover ? track.length : 0) + (rover ? "&rover=" + encodeURIComponent(rover) : "");
    const response = await fetch("/api/state" + query, {cache: "no-store"});
    const s = await response.json();
    if (s.rover) {
      if (s.rover !== rover || s.track_start !== track.length) { track = []; rover = s.rover; lastSeq = -1; }
      if (s.track_start === track.length) track = track.concat(s.track);
      state = s;
      if (s.seq !== lastSeq) {
        lastSeq = s.seq;
        const q = "?rover=" + encodeURIComponent(s.rover) + "&seq=" + s.seq;
        $("camera").src = "/api/camera.jpg" + q;
        $("vision").src = "/api/vision.jpg" + q;
        showFigures(s);
      }
      $("status").textContent = "live"; $("status").className = "status live";
    }
  } catch (err) {
    $("status").textContent = "server not answering"; $("status").className = "status";
  }
  draw();
  setTimeout(poll, STATE_MS);
}

function pollMap() {
  if (state && state.seq !== lastMapSeq) {
    lastMapSeq = state.seq;
    mapImage.src = "/api/map.png?rover=" + encodeURIComponent(state.rover) + "&seq=" + state.seq;
  }
  setTimeout(pollMap, MAP_MS);
}

mapImage.onload = draw;
poll();
pollMap();
