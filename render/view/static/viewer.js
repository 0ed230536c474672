// hsi-render view: the sequence page. Data: window.HSI_SEQUENCE (sequence.js, written by
// render/view/site.py). Images load lazily: the current frame and PRELOAD frames ahead.
"use strict";
(function () {
  const D = window.HSI_SEQUENCE;
  const $ = (id) => document.getElementById(id);
  const img = $("frame"), overlay = $("overlay"), slider = $("slider");
  const [W, H] = D.site_size;
  const [RW, RH] = D.render_size;
  const sx = W / RW, sy = H / RH;
  const PRELOAD = 16, CACHE_MAX = 600;
  const VISIBLE = 2, OCCLUDED = 1;  // keypoints.npz visibility codes (0: outside the image)
  const cache = new Map();
  const BLANK = "data:image/gif;base64,R0lGODlhAQABAAAAACw=";  // a 1x1 transparent stand-in for a missing file
  const overlays = {};
  const labels = new Map(D.labels.map((l) => [l.id, l]));
  let index = 0, channel = D.channels[0], playing = false, lastStep = 0;

  img.width = W; img.height = H; overlay.width = W; overlay.height = H;
  $("title").textContent = `${D.name}  ·  ${D.split}  ·  ${D.frames.length} frames @ ${D.fps} fps`;
  slider.max = String(D.frames.length - 1);

  function src(ch, t) { return `${ch}/${String(t).padStart(6, "0")}.${D.ext}`; }

  function image(ch, t) {
    const key = `${ch}/${t}`;
    let im = cache.get(key);
    if (!im) {
      im = new Image();
      im.src = src(ch, t);
      cache.set(key, im);
      if (cache.size > CACHE_MAX) cache.delete(cache.keys().next().value);
    }
    return im;
  }

  function preload(i) {
    for (let k = 1; k <= PRELOAD; k++) {
      const t = D.frames[(i + k) % D.frames.length];
      if (!absent(channel, t)) image(channel, t);
    }
  }

  // OpenCV pixel centres sit at integers; the canvas's pixel i spans [i, i + 1)
  const X = (x) => (x + 0.5) * sx, Y = (y) => (y + 0.5) * sy;

  function drawOverlay(t) {
    const ctx = overlay.getContext("2d");
    ctx.clearRect(0, 0, W, H);
    const o = D.overlays[String(t)] || {};
    if (overlays.boxes && o.boxes) {
      ctx.lineWidth = 1; ctx.font = "11px sans-serif";
      for (const [id, name, x0, y0, x1, y1] of o.boxes) {
        const colour = (labels.get(id) || {}).colour || "#fff";
        ctx.strokeStyle = colour;
        ctx.strokeRect((x0 + 0.5) * sx, (y0 + 0.5) * sy, (x1 - x0) * sx, (y1 - y0) * sy);
        ctx.fillStyle = colour;
        ctx.fillText(name, (x0 + 0.5) * sx + 2, (y0 + 0.5) * sy + 11);
      }
    }
    const people = o.people || [];
    // each person's marks in its label colour (one person: green visible, magenta occluded, as before)
    const several = people.length > 1;
    for (const p of people) {
      if (overlays.contact && p.contact) {
        ctx.fillStyle = several ? p.colour : "#ff3030";
        for (const [x, y] of p.contact) ctx.fillRect(X(x) - 1, Y(y) - 1, 2, 2);
      }
      if (overlays.keypoints && p.keypoints) {
        for (const [x, y, v] of p.keypoints) {
          if (v !== VISIBLE && v !== OCCLUDED) continue;
          ctx.beginPath(); ctx.arc(X(x), Y(y), 2.5, 0, 2 * Math.PI);
          if (!several) { ctx.fillStyle = v === VISIBLE ? "#00ff66" : "#ff00ff"; ctx.fill(); continue; }
          ctx.lineWidth = 1.5; ctx.strokeStyle = "#000"; ctx.stroke();  // dark rim: legible on any colour
          if (v === VISIBLE) { ctx.fillStyle = p.colour; ctx.fill(); }
          else { ctx.strokeStyle = p.colour; ctx.lineWidth = 1; ctx.stroke(); }
        }
      }
    }
    if (overlays.hands && people.length) {
      const f = (v) => (v === null ? "–" : `${Math.round(100 * v)}%`);
      ctx.font = "12px sans-serif"; ctx.fillStyle = "rgba(0,0,0,0.6)"; ctx.fillRect(0, 0, several ? 190 : 150, 18 * people.length);
      people.forEach((p, k) => {
        ctx.fillStyle = several ? p.colour : "#fff";
        ctx.fillText(`${several ? p.name : "hands"}  L ${f(p.hands[0])}  R ${f(p.hands[1])}`, 4, 13 + 18 * k);
      });
    }
  }

  function row(table, key, value) {
    const tr = table.insertRow();
    tr.insertCell().textContent = key;
    const cell = tr.insertCell();
    if (value !== null && typeof value === "object") {
      const pre = document.createElement("pre");
      const flat = JSON.stringify(value);
      pre.textContent = flat.length <= 60 ? flat : JSON.stringify(value, null, 1);
      cell.appendChild(pre);
    } else cell.textContent = value === null || value === undefined ? "–" : String(value);
  }

  function frameMeta(t) {
    const table = $("frame-meta");
    table.innerHTML = "";
    const o = D.overlays[String(t)] || {};
    row(table, "frame", t);
    row(table, "visible instances", (o.boxes || []).map((b) => b[1]).join(", "));
    for (const p of o.people || []) {
      const who = (o.people.length > 1 ? ` (${p.name})` : "");
      row(table, "hand visibility" + who, p.hands.map((v) => (v === null ? "–" : v.toFixed(2))).join(" / "));
      row(table, "contact vertices" + who, p.contact ? p.contact.length : null);
    }
    const visible = new Set((o.boxes || []).map((b) => b[0]));
    for (const tr of $("labels").tBodies[0].rows) tr.classList.toggle("current", visible.has(Number(tr.dataset.id)));
  }

  function renderMeta() {
    const table = $("render-meta");
    const m = D.meta;
    for (const key of ["spp", "seed", "variant", "resolution", "frames", "variation_drawn", "camera_effects", "spp_auto"]) {
      if (m[key] !== undefined && m[key] !== null) row(table, key, m[key]);
    }
    if (m.timings) {
      const t = {};
      for (const [k, v] of Object.entries(m.timings)) if (v && v.mean_s !== undefined) t[k] = `${(1000 * v.mean_s).toFixed(1)} ms`;
      row(table, "timings (mean per frame)", t);
    }
  }

  function labelTable() {
    const body = $("labels").tBodies[0];
    for (const l of D.labels) {
      const tr = body.insertRow();
      tr.dataset.id = l.id;
      const sw = document.createElement("span");
      sw.className = "swatch"; sw.style.background = l.colour; sw.title = l.colour;
      tr.insertCell().appendChild(sw);
      tr.insertCell().textContent = l.id; tr.insertCell().textContent = l.name; tr.insertCell().textContent = l.class;
    }
  }

  function unwrap(values) {
    const out = [];
    let offset = 0;
    values.forEach((v, i) => {
      if (i) { const d = v + offset - out[i - 1]; if (d > Math.PI) offset -= 2 * Math.PI; else if (d < -Math.PI) offset += 2 * Math.PI; }
      out.push(v + offset);
    });
    return out;
  }

  function drawPlan(t) {
    const plan = D.plan;
    const theta = $("theta").getContext("2d"), map = $("map").getContext("2d");
    for (const ctx of [theta, map]) { ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height); ctx.font = "11px sans-serif"; }
    if (!plan || !plan.theta) {
      theta.fillText(D.plan_missing ? "camera plan missing (see the warnings above)" : "fixed camera: no plan", 8, 16);
      return;
    }
    const th = unwrap(plan.theta).map((v) => (v * 180) / Math.PI);
    const lo = Math.min(...th) - 20, hi = Math.max(...th) + 20, n = th.length;
    const cw = theta.canvas.width, ch = theta.canvas.height;
    const px = (f) => 30 + ((cw - 40) * f) / Math.max(1, n - 1), py = (v) => ch - 14 - ((ch - 24) * (v - lo)) / (hi - lo);
    theta.strokeStyle = "#1f77b4"; theta.beginPath();
    th.forEach((v, f) => (f ? theta.lineTo(px(f), py(v)) : theta.moveTo(px(f), py(v)))); theta.stroke();
    const chosen = unwrap(plan.chosen_theta);
    plan.keyframes.forEach((k, i) => {  // the proposals that capture the hand, and the choice
      theta.fillStyle = "#9bd";
      plan.captures[i].forEach((c, p) => {
        if (!c) return;
        let a = (plan.proposal_angles[p] * 180) / Math.PI;
        while (a - (chosen[i] * 180) / Math.PI > 180) a -= 360;
        while (a - (chosen[i] * 180) / Math.PI < -180) a += 360;
        if (a >= lo && a <= hi) theta.fillRect(px(k) - 1, py(a) - 1, 2, 2);
      });
      theta.fillStyle = "#d62728"; theta.beginPath(); theta.arc(px(k), py((chosen[i] * 180) / Math.PI), 3, 0, 7); theta.fill();
    });
    theta.strokeStyle = "#000"; theta.beginPath(); theta.moveTo(px(t), 4); theta.lineTo(px(t), ch - 12); theta.stroke();
    theta.fillStyle = "#000"; theta.fillText("θ(t), deg — keyframe choice (red), capturing proposals (blue)", 30, 11);
    const m = plan.map;
    if (!m) return;
    const pts = [...m.outlines.flat(), ...m.human, ...m.camera];
    const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
    const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
    const mw = map.canvas.width, mh = map.canvas.height, s = Math.min((mw - 20) / (x1 - x0 || 1), (mh - 20) / (y1 - y0 || 1));
    const mx = (x) => 10 + (x - x0) * s, my = (y) => mh - 10 - (y - y0) * s;
    const path = (line, colour) => { map.strokeStyle = colour; map.beginPath(); line.forEach((p, i) => (i ? map.lineTo(mx(p[0]), my(p[1])) : map.moveTo(mx(p[0]), my(p[1])))); map.stroke(); };
    m.outlines.forEach((o) => path(o, "#aaa"));
    path(m.human, "#d62728"); path(m.camera, "#1f77b4");
    const f = Math.min(t, m.camera.length - 1);
    for (const [p, colour] of [[m.human[f], "#d62728"], [m.camera[f], "#1f77b4"]]) {
      map.fillStyle = colour; map.beginPath(); map.arc(mx(p[0]), my(p[1]), 4, 0, 7); map.fill();
    }
    map.fillStyle = "#000"; map.fillText("top-down: human (red), camera (blue)", 10, 12);
  }

  function warnings() {
    const box = $("missing");
    box.hidden = !(D.missing && D.missing.length);
    for (const line of D.missing || []) { const li = document.createElement("li"); li.textContent = line; box.appendChild(li); }
  }

  function legend() {
    const box = $("legend");
    box.innerHTML = "";
    if (channel === "depth" && D.legend) {
      const l = document.createElement("img"); l.src = D.legend; l.alt = "depth legend (m)"; box.appendChild(l);
    } else if (["instance", "semantic", "part", "contact", "amodal"].includes(channel)) {
      box.textContent = "colours: the label table's palette";
    }
  }

  function absent(ch, t) { return ((D.missing_frames || {})[ch] || []).includes(t); }

  function show(i) {
    index = Math.max(0, Math.min(D.frames.length - 1, i));
    const t = D.frames[index];
    const gone = absent(channel, t);  // its file is missing: say so, never show a blank as the frame
    img.src = gone ? BLANK : image(channel, t).src;
    img.dataset.frame = String(t);
    img.dataset.channel = channel;
    img.dataset.missing = gone ? "1" : "";
    slider.value = String(index);
    $("frame-label").textContent = `frame ${t}  (${index + 1} / ${D.frames.length})` + (gone ? `  · ${channel} missing` : "");
    drawOverlay(t); frameMeta(t); drawPlan(t);
    if (gone) {
      const ctx = overlay.getContext("2d");
      ctx.fillStyle = "rgba(120,0,0,0.75)"; ctx.fillRect(0, H / 2 - 14, W, 28);
      ctx.fillStyle = "#fff"; ctx.font = "14px sans-serif"; ctx.fillText(`${channel} of frame ${t} is missing`, 8, H / 2 + 5);
    }
    history.replaceState(null, "", `#frame=${t}&channel=${channel}`);
    preload(index);
  }

  function setChannel(name) {
    channel = name;
    for (const b of $("channels").children) b.classList.toggle("on", b.dataset.channel === name);
    legend();
    show(index);
  }

  function tick(now) {
    if (!playing) return;
    if (now - lastStep >= 1000 / D.fps) {
      const t = D.frames[(index + 1) % D.frames.length];
      if (absent(channel, t) || image(channel, t).complete) { lastStep = now; show((index + 1) % D.frames.length); }
    }
    requestAnimationFrame(tick);
  }

  function setPlaying(on) {
    playing = on;
    $("play").innerHTML = on ? "&#10074;&#10074;" : "&#9654;";
    if (on) requestAnimationFrame(tick);
  }

  for (const name of D.channels) {
    const b = document.createElement("button");
    b.textContent = name; b.dataset.channel = name;
    b.addEventListener("click", () => setChannel(name));
    $("channels").appendChild(b);
  }
  for (const box of document.querySelectorAll("#overlays input")) {
    overlays[box.dataset.overlay] = box.checked;
    box.addEventListener("change", () => { overlays[box.dataset.overlay] = box.checked; drawOverlay(D.frames[index]); });
  }
  slider.addEventListener("input", () => show(Number(slider.value)));
  $("play").addEventListener("click", () => setPlaying(!playing));
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" && ["text", "search", "number"].includes(e.target.type)) return;
    if (e.key === "ArrowRight") { show(index + 1); e.preventDefault(); }
    else if (e.key === "ArrowLeft") { show(index - 1); e.preventDefault(); }
    else if (e.key === " ") { setPlaying(!playing); e.preventDefault(); }
  });

  const params = new URLSearchParams(location.hash.slice(1));
  const start = D.frames.indexOf(Number(params.get("frame")));
  if (D.channels.includes(params.get("channel"))) channel = params.get("channel");
  labelTable(); renderMeta(); warnings();
  index = start >= 0 ? start : 0;
  setChannel(channel);
  // for tests and scripts: which frame and channel the page shows, and whether it has loaded
  window.hsiViewer = {
    show, setChannel,
    state: () => ({ frame: D.frames[index], channel, loaded: img.complete && img.naturalWidth > 0,
                    missing: img.dataset.missing === "1" }),
  };
})();
