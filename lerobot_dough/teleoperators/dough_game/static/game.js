// Dough shaping game: draws the camera frames, the goal line and the last command, sends clicks.
"use strict";

const $ = (id) => document.getElementById(id);
const canvas = $("view");
const ctx = canvas.getContext("2d");
const params = new URLSearchParams(location.search);
const token = params.get("token");

let ws = null;
let state = null;
let frame = null; // ImageBitmap of the latest camera image
let frames = 0;
let cursor = null; // {x, y} normalised, while the mouse is over the image
let gamma = 0;
let lastScore = null;
let audio = null;
let reconnectDelay = 500;

function send(msg) {
  if (!ws || ws.readyState !== WebSocket.OPEN) { toast("not connected to the game server"); return; }
  ws.send(JSON.stringify(msg));
}

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const base = location.pathname.replace(/[^/]*$/, "");
  ws = new WebSocket(`${proto}://${location.host}${base}ws${token ? "?token=" + encodeURIComponent(token) : ""}`);
  ws.binaryType = "blob";
  ws.onopen = () => { reconnectDelay = 500; setStatus("connected"); };
  ws.onmessage = async (ev) => {
    if (typeof ev.data !== "string") {
      const bitmap = await createImageBitmap(ev.data);
      if (frame) frame.close();
      frame = bitmap;
      frames += 1;
      canvas.dataset.frames = String(frames);
      draw();
      return;
    }
    const msg = JSON.parse(ev.data);
    if (msg.type === "state") onState(msg);
    else if (msg.type === "error") toast(msg.message);
    else if (msg.type === "game_over") onGameOver(msg);
  };
  ws.onclose = (ev) => {
    setStatus(ev.code === 4401 ? "access denied: open the page with ?token=…" : "disconnected, retrying…");
    if (ev.code !== 4401 && ev.code !== 4403) {
      setTimeout(connect, reconnectDelay);
      reconnectDelay = Math.min(reconnectDelay * 2, 8000);
    }
  };
}

function onState(msg) {
  state = msg;
  const s = msg.session;
  $("turn").textContent = s ? s.turn : 0;
  $("total-score").textContent = s ? s.total_score.toFixed(2) : "0.00";
  if (s && s.mode !== "free") {
    $("running-score").textContent = s.running_score.toFixed(2);
    $("goal-label").textContent = s.finished ? "done" : `${s.goal_index + 1}/${msg.n_goals}: ${s.goal_name}`;
    scoreFeedback(s.running_score);
  } else {
    $("running-score").textContent = "–";
    $("goal-label").textContent = s ? "free practice" : "–";
    lastScore = null;
  }
  $("stage").classList.toggle("busy", msg.busy);
  const banner = $("banner");
  if (msg.outage) {
    banner.hidden = false;
    banner.textContent = `Robot unavailable: ${msg.outage}. Your recorded moves are saved; the game resumes when it is back.`;
  } else banner.hidden = true;
  const playing = msg.role === "player" && s && !s.finished;
  $("next-button").disabled = !playing || msg.busy;
  $("accept-button").hidden = !(s && s.mode === "correction");
  $("accept-button").disabled = !playing || msg.busy || !msg.proposal;
  $("mode-correction").hidden = !msg.correction_available;
  const g = msg.gripper;
  let text = msg.role === "watcher" ? (msg.controlled ? "watching: " : "free to play: ") : "";
  text += s ? `${s.player} · ` : "press Menu to start · ";
  if (g) text += `gripper x=${g[0].toFixed(2)} y=${g[1].toFixed(2)} γ=${g[2]} d=${g[3].toFixed(2)}`;
  if (msg.busy) text += " · moving…";
  setStatus(text);
  $("status").dataset.turn = s ? String(s.turn) : "0";
  draw();
}

function scoreFeedback(score) {
  if (lastScore !== null && Math.abs(score - lastScore) >= 0.005) {
    const up = score > lastScore;
    const el = $("running-score");
    const delta = $("score-delta");
    delta.textContent = `${up ? "+" : ""}${(score - lastScore).toFixed(2)}`;
    delta.className = `show ${up ? "up" : "down"}`;
    el.classList.add(up ? "up" : "down");
    setTimeout(() => { el.classList.remove("up", "down"); delta.className = ""; }, 900);
    beep(up ? 880 : 300, up ? 0.12 : 0.2);
  }
  lastScore = score;
}

function beep(freq, seconds) {
  if (!$("sound").checked) return;
  try {
    audio = audio || new (window.AudioContext || window.webkitAudioContext)();
    const osc = audio.createOscillator();
    const gain = audio.createGain();
    osc.frequency.value = freq;
    gain.gain.setValueAtTime(0.15, audio.currentTime);
    gain.gain.exponentialRampToValueAtTime(0.001, audio.currentTime + seconds);
    osc.connect(gain).connect(audio.destination);
    osc.start();
    osc.stop(audio.currentTime + seconds);
  } catch (e) { /* no audio device: the visual feedback remains */ }
}

function draw() {
  const W = canvas.width, H = canvas.height;
  if (frame) ctx.drawImage(frame, 0, 0, W, H);
  else { ctx.fillStyle = "#000"; ctx.fillRect(0, 0, W, H); }
  const s = state && state.session;
  if (s && s.goal_line) {
    // The goal line, dashed yellow-magenta (thesis 5.1.1): one dashed pass per colour, each shifted by a dash.
    // The style comes from the server (constants.py), which draws the same line into lerobot-eval's videos.
    const style = state.goal_line_style;
    ctx.lineWidth = style.width;
    ctx.setLineDash([style.dash, style.dash * (style.colors.length - 1)]);
    for (const [k, color] of style.colors.entries()) {
      ctx.strokeStyle = color;
      ctx.lineDashOffset = -k * style.dash;
      ctx.beginPath();
      s.goal_line.forEach(([x, y], i) => (i ? ctx.lineTo(x * W, y * H) : ctx.moveTo(x * W, y * H)));
      ctx.stroke();
    }
    ctx.setLineDash([]);
  }
  const last = state && (state.last_action || state.gripper);
  if (last) {
    const px = last[0] * W, py = last[1] * H;
    if (cursor) {
      ctx.strokeStyle = "#ffffff";
      ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(px, py); ctx.lineTo(cursor.x * W, cursor.y * H); ctx.stroke();
    }
    ctx.fillStyle = "rgba(150, 40, 200, 0.85)";
    ctx.strokeStyle = "#e2b6ff";
    ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(px, py, 9, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  }
  if (state && state.proposal) {
    const [x, y, g, d] = state.proposal;
    ctx.strokeStyle = "#ff9f1c";
    ctx.lineWidth = 3;
    ctx.setLineDash([6, 4]);
    ctx.beginPath(); ctx.arc(x * W, y * H, 14, 0, 2 * Math.PI); ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = "#ff9f1c";
    ctx.font = "14px system-ui";
    ctx.fillText(`policy γ=${g} d=${d.toFixed(2)}`, x * W + 18, y * H - 10);
  }
  if (cursor) {
    // The orientation that a click would command, as a short bar through the cursor.
    const cx = cursor.x * W, cy = cursor.y * H;
    const a = gamma * Math.PI / 2;
    ctx.strokeStyle = "rgba(255,255,255,0.8)";
    ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(cx - 12 * Math.cos(a), cy - 12 * Math.sin(a));
    ctx.lineTo(cx + 12 * Math.cos(a), cy + 12 * Math.sin(a)); ctx.stroke();
  }
}

function normalised(ev) {
  const r = canvas.getBoundingClientRect();
  const clamp = (v) => Math.min(1, Math.max(0, v));
  return { x: clamp((ev.clientX - r.left) / r.width), y: clamp((ev.clientY - r.top) / r.height) };
}

canvas.addEventListener("mousemove", (ev) => { cursor = normalised(ev); draw(); });
canvas.addEventListener("mouseleave", () => { cursor = null; draw(); });
canvas.addEventListener("click", (ev) => {
  const p = normalised(ev);
  const d = Number($("opening").value) / 100;
  send({ type: "click", x: p.x, y: p.y, gamma, d });
});

document.querySelectorAll("#orientation button").forEach((b) => b.addEventListener("click", () => {
  gamma = Number(b.dataset.gamma);
  document.querySelectorAll("#orientation button").forEach((o) => o.classList.toggle("selected", o === b));
  draw();
}));
$("opening").addEventListener("input", () => {
  $("opening-value").textContent = (Number($("opening").value) / 100).toFixed(2);
});
$("next-button").addEventListener("click", () => send({ type: "next" }));
$("accept-button").addEventListener("click", () => send({ type: "accept" }));

function openMenu() { loadLeaderboard(); if (!$("menu").open) $("menu").showModal(); }
$("menu-button").addEventListener("click", openMenu);
$("close-menu").addEventListener("click", () => $("menu").close());
$("stop-button").addEventListener("click", () => { send({ type: "stop" }); $("menu").close(); });
$("start-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const name = $("player-name").value.trim();
  if (!name) { toast("please enter your name"); return; }
  const mode = document.querySelector("input[name=mode]:checked").value;
  localStorage.setItem("dough-player", name);
  send({ type: "start", name, mode });
  $("survey-link").href = `survey?player=${encodeURIComponent(name)}`;
  $("menu").close();
  beep(660, 0.05);
});
$("close-game-over").addEventListener("click", () => $("game-over").close());

function onGameOver(msg) {
  $("final-score").textContent = msg.total_score.toFixed(2);
  $("final-rank").textContent = msg.rank ?? "–";
  $("final-survey").href = `survey?player=${encodeURIComponent(msg.player)}`;
  beep(523, 0.15); setTimeout(() => beep(784, 0.25), 160);
  $("game-over").showModal();
}

async function loadLeaderboard() {
  try {
    const r = await fetch("api/leaderboard?limit=10");
    const data = await r.json();
    const body = $("leaderboard").querySelector("tbody");
    body.replaceChildren(...data.entries.map((e) => {
      const tr = document.createElement("tr");
      for (const v of [e.rank, e.player, e.total_score.toFixed(2)]) {
        const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
      }
      return tr;
    }));
  } catch (e) { /* the leaderboard is optional */ }
}

let toastTimer = null;
function toast(text) {
  const t = $("toast");
  t.textContent = text;
  t.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { t.hidden = true; }, 4000);
}
function setStatus(text) { $("status").textContent = text; }

$("player-name").value = localStorage.getItem("dough-player") || "";
connect();
draw();
if (!params.has("nomenu")) openMenu();
