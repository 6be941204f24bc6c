// mavquad view: draws the snapshots the server pushes over /ws (docs/view.md).
// Frames: NED from the server, each vehicle in its own local frame with origin_ned, where that frame's origin
// lies in the view's common frame (the reference vehicle's); drawn there as x = East, y = North, z = Up.
"use strict";

const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                 "#bcbd22", "#7f7f7f"];
const MODES = {1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"};
const ARM_M = 0.35;     // drawn arm length (m): the vehicle is drawn a little larger than life to be seen
const RENDER_MS = 100;  // redraw at most 10 times a second; snapshots arrive at 20 Hz
const TRUTH_COLOUR = "#6b7280";  // the true state beside the estimate (sim --view with noisy sensors)
const trails = {};      // "sysid" (estimate) or "sysid truth" -> [[e, n, u], ...] in the vehicle's own frame
const counts = {};      // same keys -> trail points held
let snap = null, selected = null, lastRender = 0, pending = false, epoch = -1;
let config = {tiles: null};  // from /config.json: the --tiles URL template, or null (no map, nothing fetched)
window.viewState = null;
window.viewFrames = 0;

const colour = (sysid) => PALETTE[(sysid - 1) % PALETTE.length];
const enu = (p) => (p ? [p[1], p[0], -p[2]] : null);
const shift = (v) => enu(v.origin_ned) || [0, 0, 0];  // the vehicle's frame in the common one, East North Up
const placer = (v) => { const o = shift(v); return (ned) => (ned ? [ned[1] + o[0], ned[0] + o[1], o[2] - ned[2]] : null); };
const xyz = (pts, o = [0, 0, 0]) => ({x: pts.map((p) => p[0] + o[0]), y: pts.map((p) => p[1] + o[1]),
                                      z: pts.map((p) => p[2] + o[2])});

function rot(att, v) {  // body FRD vector -> NED, ZYX Euler (roll, pitch, yaw)
  const [r, p, y] = att, [cr, sr, cp, sp, cy, sy] = [Math.cos(r), Math.sin(r), Math.cos(p), Math.sin(p),
                                                      Math.cos(y), Math.sin(y)];
  const [x, yy, z] = v;
  return [cy * cp * x + (cy * sp * sr - sy * cr) * yy + (cy * sp * cr + sy * sr) * z,
          sy * cp * x + (sy * sp * sr + cy * cr) * yy + (sy * sp * cr - cy * sr) * z,
          -sp * x + cp * sr * yy + cp * cr * z];
}

function body(v) {  // arms, rotor discs (radius by speed) and a nose line, as one 3-D polyline per part
  const o = v.origin_ned || [0, 0, 0], c = [v.ned[0] + o[0], v.ned[1] + o[1], v.ned[2] + o[2]];
  const att = v.att || [0, 0, 0], arms = {x: [], y: [], z: []}, discs = {x: [], y: [], z: []};
  const add = (t, ned) => { const p = enu(ned); t.x.push(p[0]); t.y.push(p[1]); t.z.push(p[2]); };
  const gap = (t) => { t.x.push(null); t.y.push(null); t.z.push(null); };
  const at = (b) => { const d = rot(att, b); return [c[0] + d[0], c[1] + d[1], c[2] + d[2]]; };
  const rotors = v.rotors || [0, 0, 0, 0];
  for (let i = 0; i < 4; i++) {
    const a = Math.PI / 4 + i * Math.PI / 2, hub = [ARM_M * Math.cos(a), ARM_M * Math.sin(a), 0];
    add(arms, c); add(arms, at(hub)); gap(arms);
    const rad = 0.04 + 0.16 * Math.min(1, Math.abs(rotors[i] || 0));
    for (let k = 0; k <= 16; k++) {
      const b = 2 * Math.PI * k / 16;
      add(discs, at([hub[0] + rad * Math.cos(b), hub[1] + rad * Math.sin(b), -0.03]));
    }
    gap(discs);
  }
  add(arms, c); add(arms, at([ARM_M * 1.6, 0, 0]));
  return {arms, discs};
}

function fenceLines(v, inclusion) {  // the inclusion or the exclusion zones, one closed line each, on the ground
  const out = {x: [], y: [], z: []}, place = placer(v), ground = shift(v)[2];
  for (const f of (v.fence || []).filter((f) => f.inclusion === inclusion)) {
    let pts = [];
    if (f.kind === "polygon") pts = f.vertices.filter(Boolean).map(place);
    else if (f.centre) {
      const c = place(f.centre);
      for (let k = 0; k <= 48; k++) {
        const b = 2 * Math.PI * k / 48;
        pts.push([c[0] + f.radius_m * Math.sin(b), c[1] + f.radius_m * Math.cos(b), 0]);
      }
    }
    if (f.kind === "polygon" && pts.length) pts.push(pts[0]);
    if (!pts.length) continue;
    for (const p of pts) { out.x.push(p[0]); out.y.push(p[1]); out.z.push(ground); }
    out.x.push(null); out.y.push(null); out.z.push(null);
  }
  return out;
}

function traces(v, three) {
  const col = colour(v.sysid), lost = v.lost, t = [], id = v.sysid, o = shift(v), place = placer(v);
  const kind = three ? "scatter3d" : "scatter";
  const drop = (o) => { if (!three) delete o.z; return o; };
  const trail = xyz(trails[id] || [], o);
  t.push(drop({type: kind, mode: "lines", name: `trail ${id}`, ...trail, showlegend: false, hoverinfo: "skip",
               line: {color: col, width: three ? 4 : 2, dash: lost ? "dot" : "solid"}}));
  if (v.truth) t.push(...truthTraces(v, three, kind, drop));
  const wps = (v.mission || []).filter((m) => m.ned);
  const mp = xyz(wps.map((m) => place(m.ned)));
  t.push(drop({type: kind, mode: "lines+markers+text", name: `mission ${id}`, ...mp, showlegend: false,
               text: wps.map((m) => String(m.seq)), textposition: "top center",
               line: {color: col, width: 2, dash: "dash"},
               marker: {size: three ? 5 : 8, symbol: three ? "circle" : "circle-open",
                        color: wps.map((m) => (m.reached ? "#16a34a" : col))}}));
  const home = place(v.home_ned);
  t.push(drop({type: kind, mode: "markers", name: `home ${id}`, x: [home[0]], y: [home[1]], z: [home[2]],
               showlegend: false, marker: {size: three ? 6 : 11, symbol: three ? "square" : "square-open", color: col},
               hovertext: `home ${id}`}));
  const fence = fenceLines(v, true), holes = fenceLines(v, false);  // solid: stay inside; filled, dashed: keep out
  if (fence.x.length) t.push(drop({type: kind, mode: "lines", name: `fence ${id}`, ...fence, showlegend: false,
                                   hoverinfo: "skip", line: {color: "#b91c1c", width: 3}}));
  if (holes.x.length) {
    t.push(drop({type: kind, mode: "lines", name: `fence-exclusion ${id}`, ...holes, showlegend: false,
                 hoverinfo: "skip", line: {color: "#b91c1c", width: 2, dash: three ? "solid" : "dash"},
                 ...(three ? {} : {fill: "toself", fillcolor: "rgba(185,28,28,0.15)"})}));
  }
  const rally = (v.rally || []).filter(Boolean).map(place);
  if (rally.length) t.push(drop({type: kind, mode: "markers", name: `rally ${id}`, ...xyz(rally), showlegend: false,
                                 marker: {size: three ? 5 : 9, symbol: "diamond", color: "#7c3aed"}}));
  if (v.ned) {
    const p = place(v.ned);
    if (three) {
      const b = body(v);
      t.push({type: kind, mode: "lines", name: `body ${id}`, ...b.arms, showlegend: false, hoverinfo: "skip",
              line: {color: lost ? "#9ca3af" : "#111827", width: 6}});
      t.push({type: kind, mode: "lines", name: `rotors ${id}`, ...b.discs, showlegend: false, hoverinfo: "skip",
              line: {color: col, width: 3}});
    }
    t.push(drop({type: kind, mode: "markers", name: `vehicle ${id}`, x: [p[0]], y: [p[1]], z: [p[2]],
                 showlegend: true, legendgroup: String(id),
                 marker: {size: three ? 4 : 10, color: lost ? "#9ca3af" : col, symbol: three ? "circle" : "triangle-up",
                          line: {color: "#111827", width: 1}},
                 hovertext: `sys ${id} ${v.mode}`}));
  }
  return t;
}

function truthTraces(v, three, kind, drop) {  // the true path and position: thin grey, beside the estimate
  const id = v.sysid, p = placer(v)(v.truth.ned), out = [];
  out.push(drop({type: kind, mode: "lines", name: `truth ${id}`, ...xyz(trails[`${id} truth`] || [], shift(v)),
                 showlegend: false, hoverinfo: "skip", line: {color: TRUTH_COLOUR, width: three ? 2 : 1}}));
  if (p) {
    out.push(drop({type: kind, mode: "markers", name: `truth-vehicle ${id}`, x: [p[0]], y: [p[1]], z: [p[2]],
                   showlegend: false, hovertext: `sys ${id} truth (estimate off by ${v.truth.pos_err_m.toFixed(2)} m)`,
                   marker: {size: three ? 4 : 9, color: TRUTH_COLOUR, symbol: "circle-open"}}));
  }
  return out;
}

function bounds(vehicles) {  // equal-scale box around everything, at least 6 m wide and 3 m high
  let lo = [Infinity, Infinity, 0], hi = [-Infinity, -Infinity, 2];
  const grow = (p) => { if (!p) return; for (let i = 0; i < 3; i++) { lo[i] = Math.min(lo[i], p[i]); hi[i] = Math.max(hi[i], p[i]); } };
  for (const v of vehicles) {
    const o = shift(v), place = placer(v);
    for (const p of trails[v.sysid] || []) grow([p[0] + o[0], p[1] + o[1], p[2] + o[2]]);
    grow(place(v.ned)); grow(place(v.home_ned));
    (v.mission || []).forEach((m) => grow(place(m.ned))); (v.rally || []).forEach((r) => grow(place(r)));
    for (const f of v.fence || []) {
      if (f.kind === "polygon") f.vertices.forEach((p) => grow(place(p)));
      else if (f.centre) { const c = place(f.centre), r = f.radius_m; grow([c[0] - r, c[1] - r, o[2]]); grow([c[0] + r, c[1] + r, o[2]]); }
    }
  }
  if (!isFinite(lo[0])) { lo = [-3, -3, 0]; hi = [3, 3, 3]; }
  const span = Math.max(6, hi[0] - lo[0], hi[1] - lo[1]) * 1.15, mid = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2];
  const zspan = Math.max(3, hi[2] - Math.min(0, lo[2])) * 1.1;
  return {x: [mid[0] - span / 2, mid[0] + span / 2], y: [mid[1] - span / 2, mid[1] + span / 2],
          z: [Math.min(0, lo[2]), Math.min(0, lo[2]) + zspan], ratio: {x: 1, y: 1, z: Math.max(0.25, zspan / span)}};
}

// ---- the --tiles map under the plan view: slippy-map tiles as Plotly layout images, placed in metres
const EARTH_M = 6378137, TILE_MAX_ZOOM = 19, TILES_MAX = 25;
function tileImages(vs, b) {
  if (!config.tiles) return [];
  const ref = vs.find((v) => v.sysid === selected && v.home_geo) || vs.find((v) => v.home_geo);
  if (!ref) return [];
  const [lat0, lon0] = ref.home_geo, [he, hn] = placer(ref)(ref.home_ned), k = Math.PI / 180, c0 = Math.cos(lat0 * k);
  const toLat = (n) => lat0 + (n - hn) / EARTH_M / k, toLon = (e) => lon0 + (e - he) / (EARTH_M * c0) / k;
  const toN = (lat) => hn + (lat - lat0) * k * EARTH_M, toE = (lon) => he + (lon - lon0) * k * EARTH_M * c0;
  const span = Math.max(b.x[1] - b.x[0], b.y[1] - b.y[0]);  // about 1.5 tiles across the plan
  const z = Math.max(0, Math.min(TILE_MAX_ZOOM, Math.floor(Math.log2(2 * Math.PI * EARTH_M * c0 * 1.5 / span))));
  const n = 2 ** z;
  const tx = (lon) => Math.floor((lon + 180) / 360 * n);
  const ty = (lat) => Math.floor((1 - Math.log(Math.tan(lat * k) + 1 / Math.cos(lat * k)) / Math.PI) / 2 * n);
  const lonOf = (x) => x / n * 360 - 180, latOf = (y) => Math.atan(Math.sinh(Math.PI * (1 - 2 * y / n))) / k;
  const ce = (b.x[0] + b.x[1]) / 2, cn = (b.y[0] + b.y[1]) / 2;  // cover a square of 2 spans: the plan's aspect
  const x0 = tx(toLon(ce - span)), x1 = tx(toLon(ce + span)), y0 = ty(toLat(cn + span)), y1 = ty(toLat(cn - span));
  const out = [];
  for (let x = x0; x <= x1; x++) {
    for (let y = y0; y <= y1 && out.length < TILES_MAX; y++) {
      const w = toE(lonOf(x)), e = toE(lonOf(x + 1)), north = toN(latOf(y)), south = toN(latOf(y + 1));
      const url = config.tiles.replace("{z}", z).replace("{x}", ((x % n) + n) % n).replace("{y}", y);
      out.push({source: url, xref: "x", yref: "y", x: w, y: north, sizex: e - w, sizey: north - south,
                xanchor: "left", yanchor: "top", sizing: "stretch", layer: "below", opacity: 0.85});
    }
  }
  return out;
}

function tileCredit() {
  if (!config.tiles) return [];
  const host = new URL(config.tiles.replace(/\{[xyz]\}/g, "0")).host;
  const text = host.endsWith("openstreetmap.org") ? "© OpenStreetMap contributors" : `map: ${host}`;
  return [{text, xref: "paper", yref: "paper", x: 1, y: 0, xanchor: "right", yanchor: "bottom", showarrow: false,
           font: {size: 9}, bgcolor: "rgba(255,255,255,0.7)"}];
}

function render() {
  pending = false;
  lastRender = performance.now();
  if (!snap) return;
  const vs = snap.vehicles, b = bounds(vs);
  const t3 = [], t2 = [];
  for (const v of vs) { t3.push(...traces(v, true)); t2.push(...traces(v, false)); }
  Plotly.react("scene", t3, {
    uirevision: "keep", margin: {l: 0, r: 0, t: 0, b: 0}, showlegend: true, legend: {x: 0, y: 1},
    scene: {aspectmode: "manual", aspectratio: b.ratio,
            xaxis: {title: {text: "East (m)"}, range: b.x}, yaxis: {title: {text: "North (m)"}, range: b.y},
            zaxis: {title: {text: "Up (m)"}, range: b.z}, camera: {eye: {x: -1.3, y: -1.5, z: 0.9}}},
  }, {displaylogo: false, responsive: true});
  Plotly.react("plan", t2, {
    uirevision: "keep", margin: {l: 40, r: 8, t: 8, b: 32}, showlegend: false,
    xaxis: {title: {text: "East (m)"}, range: b.x, zeroline: false},
    yaxis: {title: {text: "North (m)"}, range: b.y, scaleanchor: "x", zeroline: false},
    images: tileImages(vs, b), annotations: tileCredit(),
  }, {displaylogo: false, responsive: true, staticPlot: false});
  attitude(vs.find((v) => v.sysid === selected) || vs[0]);
  panels(vs);
  replay(snap.status);
}

function attitude(v) {
  const cv = document.getElementById("attitude"), g = cv.getContext("2d"), w = cv.width, h = cv.height;
  const att = (v && v.att) || [0, 0, 0], pitchPx = (att[1] * 180 / Math.PI) * (h / 90);
  g.save(); g.clearRect(0, 0, w, h);
  g.beginPath(); g.arc(w / 2, h / 2, w / 2 - 2, 0, 2 * Math.PI); g.clip();
  g.translate(w / 2, h / 2); g.rotate(-att[0]); g.translate(0, pitchPx);
  g.fillStyle = "#60a5fa"; g.fillRect(-w, -2 * h, 2 * w, 2 * h);
  g.fillStyle = "#a16207"; g.fillRect(-w, 0, 2 * w, 2 * h);
  g.strokeStyle = "#fff"; g.lineWidth = 1;
  for (let d = -30; d <= 30; d += 10) {
    if (!d) continue;
    const y = -d * h / 90; g.beginPath(); g.moveTo(-20, y); g.lineTo(20, y); g.stroke();
  }
  g.lineWidth = 2; g.beginPath(); g.moveTo(-w, 0); g.lineTo(w, 0); g.stroke();
  g.restore();
  g.strokeStyle = "#111827"; g.lineWidth = 3; g.beginPath();
  g.moveTo(w / 2 - 40, h / 2); g.lineTo(w / 2 - 12, h / 2); g.moveTo(w / 2 + 12, h / 2); g.lineTo(w / 2 + 40, h / 2);
  g.stroke(); g.fillStyle = "#111827"; g.fillRect(w / 2 - 2, h / 2 - 2, 4, 4);
  const deg = (r) => (r * 180 / Math.PI).toFixed(1).padStart(6);
  const hdg = ((att[2] * 180 / Math.PI) % 360 + 360) % 360;
  document.getElementById("attitude-text").textContent = v
    ? `sys ${v.sysid}\nroll  ${deg(att[0])}°\npitch ${deg(att[1])}°\nhdg   ${hdg.toFixed(0).padStart(4)}°`
    : "no vehicle";
}

const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]));
const fmt = (x, d, u) => (x === null || x === undefined ? "–" : `${Number(x).toFixed(d)}${u}`);

function panels(vs) {
  const box = document.getElementById("vehicles");
  for (const v of vs) {
    let el = box.querySelector(`.vehicle[data-sysid="${v.sysid}"]`);
    if (!el) {
      el = document.createElement("div");
      el.className = "vehicle"; el.dataset.sysid = v.sysid; el.dataset.colour = colour(v.sysid);
      el.style.setProperty("--colour", colour(v.sysid));
      el.addEventListener("click", () => { selected = v.sysid; render(); });
      box.appendChild(el);
    }
    el.classList.toggle("lost", v.lost); el.classList.toggle("selected", v.sysid === selected);
    el.dataset.lost = v.lost ? "1" : "0"; el.dataset.mode = v.mode; el.dataset.ended = v.flight_ended ? "1" : "0";
    const total = v.mission_total ?? (v.mission || []).length, seq = v.mission_seq;
    const done = total ? (v.mission || []).filter((m) => m.reached).length : 0;
    const pct = total ? Math.round(100 * done / total) : 0;
    el.dataset.progress = `${done}/${total}`;
    const state = v.lost ? `<span class="badge lost">LOST ${v.silent_s.toFixed(0)} s</span>`
      : `<span class="badge ${v.armed ? "armed" : "ok"}">${v.armed ? "armed" : "disarmed"}</span>` +
        (v.flight_ended ? ' <span class="badge ended">flight ended</span>' : "");
    const sim = simulator(v, snap.status);
    el.innerHTML = `<h3><span style="color:${colour(v.sysid)}">■</span> system ${v.sysid}
        <span class="mode">${esc(v.mode)}</span> ${state}</h3>
      <dl><dt>landed</dt><dd class="landed">${esc(v.landed)}</dd>
      <dt>autopilot</dt><dd>${esc(v.autopilot)}</dd>
      <dt>battery</dt><dd>${fmt(v.battery_pct, 0, " %")} · ${fmt(v.battery_v, 2, " V")}</dd>
      <dt>GPS</dt><dd>${v.gps_fix === null ? "–" : esc(MODES[v.gps_fix] || `fix ${v.gps_fix}`)} · ${v.gps_sats ?? "–"} sats</dd>
      <dt>position</dt><dd>${v.ned ? `N ${v.ned[0].toFixed(1)} E ${v.ned[1].toFixed(1)} alt ${(-v.ned[2]).toFixed(1)} m` : "–"}</dd>
      <dt>mission</dt><dd class="progress-text">${total ? `item ${seq ?? "–"} of ${total}, ${done} reached` : "none"}
        <div class="progress"><div style="width:${pct}%"></div></div></dd>${sim}</dl>
      <ul class="texts">${(v.texts || []).slice().reverse().map((t) =>
        `<li class="${t.severity <= 3 ? "sev-crit" : t.severity <= 4 ? "sev-warn" : ""}">${esc(t.text)}</li>`).join("")}</ul>`;
  }
  const link = document.getElementById("link");
  const live = vs.filter((v) => !v.lost).length;
  link.textContent = vs.length ? `${live}/${vs.length} vehicles` : "no vehicle yet";
  link.className = "badge " + (vs.length && live === vs.length ? "ok" : vs.length ? "lost" : "");
}

function simulator(v, status) {  // what only sim --view knows: model, rotors, wind, the estimate against the truth
  const ex = v.extra || {};
  if (!ex.sim) return "";
  let out = `<dt>simulator</dt><dd>${esc(ex.model)} model, ${esc(ex.airframe)}; t ${fmt(ex.t_sim_s, 1, " s")}
    ×${esc(status.speedup)}</dd><dt>rotors</dt><dd>${(ex.rotor_rad_s || []).map((w) => w.toFixed(0)).join(" ")} rad/s</dd>`;
  const [wn, we, wd] = ex.wind_m_s || [0, 0, 0], speed = Math.hypot(wn, we, wd);
  if (speed > 0) {  // the air's velocity; named, as weather is, by the direction it comes from
    const from = ((Math.atan2(-we, -wn) * 180 / Math.PI) + 360) % 360;
    out += `<dt>wind</dt><dd class="wind">${speed.toFixed(1)} m/s from ${from.toFixed(0)}°` +
      (Math.abs(wd) >= 0.05 ? `, ${wd < 0 ? "up" : "down"} ${Math.abs(wd).toFixed(1)} m/s` : "") + "</dd>";
  }
  if (v.truth) {
    out += `<dt>estimate</dt><dd class="estimate-error">off by ${v.truth.pos_err_m.toFixed(2)} m, ` +
      `${v.truth.att_err_deg.toFixed(1)}°, ${v.truth.vel_err_m_s.toFixed(2)} m/s <span class="truth-key">(grey: truth)</span></dd>`;
  }
  return out;
}

function replay(st) {
  const box = document.getElementById("replay");
  if (!st || st.source !== "replay") return;
  box.hidden = false;
  document.getElementById("source").textContent = `replay: ${st.file}`;
  const slider = document.getElementById("slider"), speed = document.getElementById("speed");
  if (!speed.options.length) {
    for (const s of st.speeds) speed.add(new Option(`${s}×`, s, s === 1, s === st.speed));
  }
  slider.max = st.duration_s;
  if (document.activeElement !== slider) slider.value = st.position_s;
  document.getElementById("play").textContent = st.playing ? "pause" : "play";
  document.getElementById("clock").textContent = `${st.position_s.toFixed(1)} / ${st.duration_s.toFixed(1)} s` +
    (st.ended ? " (end)" : "");
  box.dataset.ended = st.ended ? "1" : "0";
}

function merge(key, part) {  // the new trail points of a frame (or all of them, when the server resent them)
  const pts = part.trail.map(enu);
  if (counts[key] !== part.trail_from || !trails[key]) trails[key] = pts; else trails[key].push(...pts);
  if (trails[key].length > 3000) trails[key].splice(0, trails[key].length - 3000);
  counts[key] = part.trail_count;
}

let ws = null;
function send(obj) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(obj)); }

function connect() {
  ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onmessage = (ev) => {
    const s = JSON.parse(ev.data);
    if (s.epoch !== epoch) { epoch = s.epoch; for (const k of Object.keys(trails)) { delete trails[k]; delete counts[k]; } }
    for (const v of s.vehicles) {
      merge(String(v.sysid), v);
      if (v.truth) merge(`${v.sysid} truth`, v.truth);
    }
    snap = s; window.viewState = s; window.viewFrames++;
    if (s.status && s.status.source !== "replay") {
      document.getElementById("source").textContent = s.status.source === "sim"
        ? `in the simulator (×${s.status.speedup})` : `MAVLink ${s.status.address}`;
    }
    if (!pending) { pending = true; setTimeout(render, Math.max(0, RENDER_MS - (performance.now() - lastRender))); }
  };
  ws.onclose = () => {
    document.getElementById("link").textContent = "server gone; reconnecting";
    document.getElementById("link").className = "badge lost";
    setTimeout(connect, 1000);
  };
}

document.getElementById("play").addEventListener("click", () => send({play: !(snap && snap.status.playing)}));
document.getElementById("speed").addEventListener("change", (e) => send({speed: Number(e.target.value)}));
document.getElementById("slider").addEventListener("input", (e) => send({seek: Number(e.target.value)}));
fetch("/config.json").then((r) => r.json()).then((c) => { config = c; }).catch(() => {}).finally(connect);
