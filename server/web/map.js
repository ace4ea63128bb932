// The web map: a top-down plot of the global map kept live from the change
// feed (GET /v1/events), a robots panel (GET /v1/robots) and a text search
// (POST /v1/query), for the map the picker chose (GET /v1/maps; `?map=NAME`,
// whose routes are under /v1/maps/NAME). Plain DOM and SVG: no framework,
// no build step, no CDN.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
// Colour-blind-safe palette (Okabe-Ito), then a few more.
const PALETTE = ["#0072b2", "#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00", "#f0e442", "#000000", "#7f3c8d", "#11a579"];

const state = {
  nodes: new Map(), // global id -> MapNodeView
  edges: new Map(), // "a-b" -> [a, b]
  hits: new Set(), // global ids the last search returned
  best: null, // its first result
  colours: new Map(), // robot -> colour
  sequence: 0,
};

const $ = (id) => document.getElementById(id);

// With auth on, the page needs a token: open it as /?token=TOKEN once; the
// token is kept for the tab (sessionStorage) and taken out of the address bar.
const TOKEN = (() => {
  const params = new URLSearchParams(location.search);
  const given = params.get("token");
  if (given) {
    sessionStorage.setItem("cograph-token", given);
    params.delete("token");
    const rest = params.toString();
    history.replaceState(null, "", location.pathname + (rest ? `?${rest}` : ""));
  }
  return given || sessionStorage.getItem("cograph-token");
})();

// The map shown: `?map=NAME` (default: the map of the routes under /v1).
const MAP = new URLSearchParams(location.search).get("map") || "default";
// Where its routes are.
const ROUTES = MAP === "default" ? "/v1" : `/v1/maps/${encodeURIComponent(MAP)}`;

// The picker lists the deployment's maps; choosing one opens the page on it.
async function pickMaps() {
  const picker = $("map-picker");
  const r = await api("/v1/maps").catch(() => null);
  const names = r && r.ok ? (await r.json()).maps.map((m) => m.name) : [MAP];
  if (!names.includes(MAP)) names.push(MAP);
  picker.replaceChildren(...names.map((name) => {
    const o = document.createElement("option");
    o.value = name;
    o.textContent = name;
    o.selected = name === MAP;
    return o;
  }));
  picker.addEventListener("change", () => {
    const params = new URLSearchParams(location.search);
    if (picker.value === "default") params.delete("map"); else params.set("map", picker.value);
    const rest = params.toString();
    location.assign(location.pathname + (rest ? `?${rest}` : ""));
  });
}

function api(path, options = {}) {
  const headers = { ...(options.headers || {}) };
  if (TOKEN) headers.authorization = `Bearer ${TOKEN}`;
  return fetch(path, { ...options, headers });
}

function colourOf(robot) {
  if (!state.colours.has(robot)) {
    state.colours.set(robot, PALETTE[state.colours.size % PALETTE.length]);
  }
  return state.colours.get(robot);
}

// Robots of a node, most members first.
function robotsOf(node) {
  const count = new Map();
  for (const m of node.members) count.set(m.robot, (count.get(m.robot) || 0) + 1);
  return [...count.entries()].sort((a, b) => b[1] - a[1] || a[0].localeCompare(b[0])).map((e) => e[0]);
}

function apply(change) {
  if (change.snapshot) {
    state.nodes.clear();
    state.edges.clear();
  }
  for (const n of change.upserted) state.nodes.set(n.id, n);
  for (const id of change.removed) state.nodes.delete(id);
  for (const [a, b] of change.added_edges) state.edges.set(`${a}-${b}`, [a, b]);
  for (const [a, b] of change.removed_edges) state.edges.delete(`${a}-${b}`);
  state.sequence = change.sequence;
  scheduleRender();
  scheduleRobots();
}

let renderPending = false;
function scheduleRender() {
  if (renderPending) return;
  renderPending = true;
  requestAnimationFrame(() => {
    renderPending = false;
    render();
  });
}

function bounds() {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const n of state.nodes.values()) {
    const [x, y] = n.position;
    const [sx, sy] = n.size;
    x0 = Math.min(x0, x - sx / 2); x1 = Math.max(x1, x + sx / 2);
    y0 = Math.min(y0, y - sy / 2); y1 = Math.max(y1, y + sy / 2);
  }
  if (!Number.isFinite(x0)) return { x0: -5, y0: -5, x1: 5, y1: 5 };
  const pad = Math.max(0.5, 0.04 * Math.max(x1 - x0, y1 - y0));
  return { x0: x0 - pad, y0: y0 - pad, x1: x1 + pad, y1: y1 + pad };
}

function render() {
  const b = bounds();
  // The world group flips y, so the viewBox spans -y1 .. -y0.
  $("map").setAttribute("viewBox", `${b.x0} ${-b.y1} ${b.x1 - b.x0} ${b.y1 - b.y0}`);
  const edges = $("edges");
  edges.replaceChildren();
  for (const [a, c] of state.edges.values()) {
    const na = state.nodes.get(a), nc = state.nodes.get(c);
    if (!na || !nc) continue;
    const line = document.createElementNS(SVG, "line");
    line.setAttribute("class", "edge");
    line.setAttribute("x1", na.position[0]); line.setAttribute("y1", na.position[1]);
    line.setAttribute("x2", nc.position[0]); line.setAttribute("y2", nc.position[1]);
    edges.append(line);
  }
  const nodes = $("nodes");
  nodes.replaceChildren();
  const rings = $("rings");
  rings.replaceChildren();
  const ids = [...state.nodes.keys()].sort((p, q) => p - q);
  for (const id of ids) {
    const n = state.nodes.get(id);
    const [x, y] = n.position;
    const [sx, sy] = n.size;
    const robots = robotsOf(n);
    const rect = document.createElementNS(SVG, "rect");
    rect.setAttribute("x", x - sx / 2); rect.setAttribute("y", y - sy / 2);
    rect.setAttribute("width", Math.max(sx, 0.02)); rect.setAttribute("height", Math.max(sy, 0.02));
    rect.setAttribute("fill", colourOf(robots[0]));
    rect.setAttribute("stroke", robots.length > 1 ? colourOf(robots[1]) : "#1d2330");
    rect.classList.add("node");
    if (robots.length > 1) rect.classList.add("shared");
    if (state.hits.has(id)) rect.classList.add("hit");
    rect.dataset.nodeId = id;
    rect.dataset.label = n.label;
    rect.dataset.robots = robots.join(" ");
    nodes.append(rect);
    if (state.hits.has(id)) {
      const ring = document.createElementNS(SVG, "circle");
      ring.setAttribute("class", id === state.best ? "ring best" : "ring");
      ring.setAttribute("cx", x); ring.setAttribute("cy", y);
      ring.setAttribute("r", Math.max(sx, sy) / 2 + 0.35);
      ring.dataset.nodeId = id;
      rings.append(ring);
    }
  }
  const width = b.x1 - b.x0;
  $("scale").textContent = `${width.toFixed(1)} m across · x right, y up, global frame`;
  const robotsSeen = new Set();
  for (const n of state.nodes.values()) for (const m of n.members) robotsSeen.add(m.robot);
  $("summary").textContent = `${state.nodes.size} objects · ${state.edges.size} edges · ${robotsSeen.size} robots · change ${state.sequence}`;
}

// Robots panel: refreshed after changes, at most every 300 ms.
let robotsTimer = null;
function scheduleRobots() {
  if (robotsTimer) return;
  robotsTimer = setTimeout(async () => {
    robotsTimer = null;
    try {
      const r = await api(`${ROUTES}/robots`);
      if (r.ok) renderRobots((await r.json()).robots);
    } catch (_) {
      // The change feed reports the connection state; a missed refresh is redone on the next change.
    }
  }, 300);
}

function formatBytes(n) {
  if (n < 1024) return `${n} B`;
  if (n < 1024 * 1024) return `${(n / 1024).toFixed(1)} KB`;
  return `${(n / 1024 / 1024).toFixed(2)} MB`;
}

function renderRobots(robots) {
  const body = $("robots").tBodies[0];
  body.replaceChildren();
  for (const r of robots) {
    const tr = document.createElement("tr");
    tr.dataset.robot = r.robot;
    const name = document.createElement("td");
    const swatch = document.createElement("span");
    swatch.className = "swatch";
    swatch.style.background = colourOf(r.robot);
    name.append(swatch, r.robot);
    const cell = (text, cls) => {
      const td = document.createElement("td");
      td.textContent = text;
      if (cls) td.className = cls;
      return td;
    };
    const a = r.alignment;
    // A robot pending again after a withdrawal says so: its nodes left the map.
    const withdrawn = a.state === "pending" && a.last_decision === "withdrawn";
    const conflicts = a.conflicts ? ` −${a.conflicts}` : "";
    tr.append(
      name,
      cell(String(r.version)),
      cell(withdrawn ? "withdrawn" : a.state, a.state === "pending" ? "pending" : ""),
      cell(`${a.inliers}/${a.matched_pairs}${conflicts}`),
      cell(formatBytes(r.bytes_received)),
    );
    body.append(tr);
  }
  scheduleRender();
}

async function search(text) {
  const error = $("search-error");
  error.hidden = true;
  const list = $("results");
  list.replaceChildren();
  const r = await api(`${ROUTES}/query`, {
    method: "POST",
    headers: { "content-type": "application/json" },
    body: JSON.stringify({ text, k: 5 }),
  });
  const body = await r.json();
  if (!r.ok) {
    error.textContent = body.error ? body.error.message : `error ${r.status}`;
    error.hidden = false;
    state.hits = new Set();
    state.best = null;
    scheduleRender();
    return;
  }
  state.hits = new Set(body.results.map((h) => h.node));
  state.best = body.results.length ? body.results[0].node : null;
  for (const h of body.results) {
    const li = document.createElement("li");
    li.dataset.nodeId = h.node;
    const p = h.position.map((v) => v.toFixed(2)).join(", ");
    li.innerHTML = `<strong></strong> <span class="score"></span><br><small></small>`;
    li.querySelector("strong").textContent = h.label;
    li.querySelector(".score").textContent = h.score.toFixed(3);
    li.querySelector("small").textContent = `node ${h.node} at (${p}) · ${h.members.map((m) => m.robot).join(", ")}`;
    list.append(li);
  }
  scheduleRender();
}

function tooltip(event) {
  const tip = $("tooltip");
  const target = event.target;
  if (!(target instanceof SVGRectElement) || !target.dataset.nodeId) {
    tip.hidden = true;
    return;
  }
  const n = state.nodes.get(Number(target.dataset.nodeId));
  if (!n) return;
  const size = n.size.map((v) => v.toFixed(2)).join(" × ");
  tip.textContent = `${n.label} · node ${n.id} · ${size} m · ${target.dataset.robots}`;
  const box = $("plot").getBoundingClientRect();
  tip.style.left = `${event.clientX - box.left + 12}px`;
  tip.style.top = `${event.clientY - box.top + 12}px`;
  tip.hidden = false;
}

function connect() {
  const status = $("status");
  // EventSource cannot set headers: the token goes as access_token.
  const events = new EventSource(TOKEN ? `${ROUTES}/events?access_token=${encodeURIComponent(TOKEN)}` : `${ROUTES}/events`);
  events.addEventListener("open", () => {
    status.dataset.state = "live";
    status.textContent = "live";
  });
  events.addEventListener("change", (e) => apply(JSON.parse(e.data)));
  // EventSource reconnects by itself; the server then sends a fresh snapshot.
  events.addEventListener("error", async () => {
    status.dataset.state = events.readyState === EventSource.CLOSED ? "down" : "connecting";
    status.textContent = events.readyState === EventSource.CLOSED ? "disconnected" : "reconnecting…";
    // A refused token closes the feed for good: say so rather than retry.
    const probe = await api(`${ROUTES}/robots`).catch(() => null);
    if (probe && (probe.status === 401 || probe.status === 403)) {
      events.close();
      status.dataset.state = "down";
      status.textContent = "needs a token: open /?token=TOKEN";
    }
  });
}

$("search").addEventListener("submit", (e) => {
  e.preventDefault();
  const text = $("query").value.trim();
  if (text) search(text);
});
$("map").addEventListener("mousemove", tooltip);
$("map").addEventListener("mouseleave", () => { $("tooltip").hidden = true; });
pickMaps();
connect();
scheduleRobots();
render();
