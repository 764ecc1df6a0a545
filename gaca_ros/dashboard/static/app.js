// The live fleet page: polls /api/snapshot and draws robots, routes, tasks, events.
// Plain JavaScript and SVG: nothing is loaded from anywhere but this server.
"use strict";
const SVG = "http://www.w3.org/2000/svg";
const POLL_MS = 250;
let shown = -1;

function el(tag, attrs, text) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

function bounds(snap) {
  const xs = [], ys = [];
  for (const r of snap.robots) for (const p of r.points) { xs.push(p[0]); ys.push(p[1]); }
  for (const t of snap.tasks) if (t.position) { xs.push(t.position[0]); ys.push(t.position[1]); }
  const m = snap.map;
  if (m) {
    xs.push(m.origin[0], m.origin[0] + m.width * m.resolution);
    ys.push(m.origin[1], m.origin[1] + m.height * m.resolution);
  }
  if (!xs.length) return [0, 0, 10, 10];
  const pad = 2;
  return [Math.min(...xs) - pad, Math.min(...ys) - pad,
          Math.max(...xs) + pad, Math.max(...ys) + pad];
}

function draw(snap) {
  const [x0, y0, x1, y1] = bounds(snap);
  const svg = document.getElementById("floor");
  // y up, as in frame map: flip with a transform on each layer
  svg.setAttribute("viewBox", `${x0} ${-y1} ${x1 - x0} ${y1 - y0}`);
  const scale = Math.max(x1 - x0, y1 - y0) / 60;
  const layers = ["map-layer", "route-layer", "task-layer", "robot-layer"]
    .map((id) => { const g = document.getElementById(id); g.replaceChildren(); return g; });
  const [mapLayer, routeLayer, taskLayer, robotLayer] = layers;
  const m = snap.map;
  if (m && m.occupied) {
    for (const [c, r] of m.occupied) {
      mapLayer.appendChild(el("rect", {class: "wall", x: m.origin[0] + c * m.resolution,
        y: -(m.origin[1] + (r + 1) * m.resolution), width: m.resolution,
        height: m.resolution}));
    }
  }
  for (const r of snap.robots) {
    if (r.points.length > 1) {
      routeLayer.appendChild(el("polyline", {class: "route", "stroke-width": 0.15 * scale,
        points: r.points.map((p) => `${p[0]},${-p[1]}`).join(" ")}));
    }
  }
  for (const t of snap.tasks) {
    if (!t.position) continue;
    const g = el("g", {class: "task", "data-task": t.id});
    g.appendChild(el("circle", {class: t.status, cx: t.position[0], cy: -t.position[1],
                                r: 0.45 * scale}));
    g.appendChild(el("title", {}, `${t.id}: ${t.status}`));
    taskLayer.appendChild(g);
  }
  for (const r of snap.robots) {
    const [x, y] = r.pose;
    const g = el("g", {class: "robot-mark", "data-robot": r.id});
    g.appendChild(el("rect", {class: `robot ${r.state}`, x: x - 0.6 * scale,
      y: -y - 0.6 * scale, width: 1.2 * scale, height: 1.2 * scale,
      "stroke-width": 0.1 * scale}));
    const label = el("text", {class: "label", x: x + 0.8 * scale, y: -y - 0.8 * scale}, `${r.id}`);
    label.style.fontSize = `${1.4 * scale}px`;
    g.appendChild(label);
    robotLayer.appendChild(g);
  }
  const robots = document.getElementById("robots");
  robots.replaceChildren(...snap.robots.map((r) => {
    const li = document.createElement("li");
    li.dataset.robot = r.id;
    li.textContent = `robot ${r.id}: ${r.state}, ${r.route.length} task(s)` +
      (r.route.length ? ` (${r.route.join(", ")})` : "");
    return li;
  }));
  const body = document.querySelector("#tasks tbody");
  body.replaceChildren(...snap.tasks.map((t) => {
    const tr = document.createElement("tr");
    tr.dataset.task = t.id;
    tr.dataset.status = t.status;
    for (const v of [t.id, t.status, t.robot ?? "", t.finish == null ? "" : t.finish.toFixed(1)]) {
      const td = document.createElement("td");
      td.textContent = v;
      tr.appendChild(td);
    }
    tr.children[1].className = t.status;
    return tr;
  }));
  const events = document.getElementById("events");
  events.replaceChildren(...snap.events.map((e) => {
    const li = document.createElement("li");
    const what = e.task ? ` ${e.task}` : "";
    const who = e.robot !== undefined ? ` robot ${e.robot}` : "";
    li.textContent = `t=${Number(e.time).toFixed(1)} ${e.event}${what}${who}`;
    return li;
  }));
  document.getElementById("heard").textContent =
    `${snap.robots.length} robot(s), ${snap.tasks.length} task(s)`;
}

async function poll() {
  try {
    const reply = await fetch("/api/snapshot", {cache: "no-store"});
    const snap = await reply.json();
    if (snap.version !== shown) { draw(snap); shown = snap.version; }
  } catch (err) {
    document.getElementById("heard").textContent = `no answer from the dashboard (${err})`;
  }
  setTimeout(poll, POLL_MS);
}

async function send(path, form) {
  const data = Object.fromEntries(new FormData(form).entries());
  for (const k of ["x", "y", "robot"]) if (data[k] !== undefined && data[k] !== "") data[k] = Number(data[k]);
  const reply = await fetch(path, {method: "POST", body: JSON.stringify(data)});
  const answer = await reply.json();
  document.getElementById("form-answer").textContent =
    answer.error ? `refused: ${answer.error}` : `sent ${answer.id}`;
}

document.getElementById("submit-form").addEventListener("submit", (ev) => {
  ev.preventDefault(); send("/api/tasks", ev.target);
});
document.getElementById("cancel-form").addEventListener("submit", (ev) => {
  ev.preventDefault(); send("/api/cancel", ev.target);
});
poll();
