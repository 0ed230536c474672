// hsi-render view: the sequence page. Data: window.HSI_SEQUENCE (sequence.js, written by
// render/view/site.py); per frame, on demand, its per-pixel readout data (probe/<frame>.js,
// render/view/probe.py). Images load lazily: the current frame and PRELOAD frames ahead.
// One view transform (scale, offset) places every channel image and overlay: the images by
// CSS (pixelated), the overlay canvas in screen pixels so its marks stay legible at any zoom.
"use strict";
(function () {
  const D = window.HSI_SEQUENCE;
  const $ = (id) => document.getElementById(id);
  const img = $("frame"), second = $("second"), blend = $("blend"), overlay = $("overlay"), slider = $("slider");
  const viewport = $("viewport"), stage = $("stage"), strip = $("strip");
  const [W, H] = D.site_size;
  const [RW, RH] = D.render_size;
  const sx = W / RW, sy = H / RH;   // site pixels per render pixel
  const GAP = 8;                    // site pixels between the two images side by side
  const PRELOAD = 16, CACHE_MAX = 600, PROBES_MAX = 6, PROBE_DELAY_MS = 120;
  const VISIBLE = 2, OCCLUDED = 1;  // keypoints.npz visibility codes (0: outside the image)
  const BLANK = "data:image/gif;base64,R0lGODlhAQABAAAAACw=";  // a 1x1 transparent stand-in for a missing file
  const cache = new Map(), probes = new Map(), probeWaiting = new Map();
  const overlays = {};
  const labels = new Map(D.labels.map((l) => [l.id, l]));
  const classes = new Map((D.classes || []).map((c) => [c.id, c]));
  const parts = new Map((D.parts || []).map((p) => [p.id, p]));
  const structure = new Set(D.labels.filter((l) => (D.structure_classes || []).includes(l.class)).map((l) => l.id));
  const params = new URLSearchParams(location.hash.slice(1));
  const playlist = (params.get("playlist") || "").split(",").filter((v) => v !== "").map(Number)
    .filter((t) => D.frames.includes(t));
  const FRAMES = playlist.length ? playlist : D.frames;  // a dataset query's frames, or every frame
  let index = 0, channel = D.channels[0], other = D.channels.find((c) => c !== channel) || channel;
  let mode = "single", opacity = 0.5, playing = false, lastStep = 0;
  let view = { s: 1, tx: 0, ty: 0 }, fitted = true, hover = null, pinned = null, drag = null, probeTimer = null;
  let urlTimer = null;

  $("title").textContent = `${D.name}  ·  ${D.split}  ·  ${D.frames.length} frames @ ${D.fps} fps` +
    (playlist.length ? `  ·  playlist of ${playlist.length}` : "");
  slider.max = String(FRAMES.length - 1);
  for (const im of [img, second, blend]) { im.width = W; im.height = H; }
  second.style.left = `${W + GAP}px`;

  // ---- images -------------------------------------------------------------------------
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

  function absent(ch, t) { return ((D.missing_frames || {})[ch] || []).includes(t); }

  function preload(i) {
    for (let k = 1; k <= PRELOAD; k++) {
      const t = FRAMES[(i + k) % FRAMES.length];
      for (const ch of mode === "single" ? [channel] : [channel, other]) if (!absent(ch, t)) image(ch, t);
    }
  }

  // ---- the view transform ---------------------------------------------------------------
  function contentWidth() { return mode === "side" ? 2 * W + GAP : W; }

  function layout() {
    const aside = document.querySelector("aside");
    const room = Math.max(320, window.innerWidth - (aside ? aside.offsetWidth : 0) - 60);
    const vw = Math.round(room);
    const vh = Math.round(Math.max(200, Math.min(window.innerHeight - 330, (vw * H) / contentWidth())));
    viewport.style.width = `${vw}px`; viewport.style.height = `${vh}px`;
    overlay.width = vw; overlay.height = vh;
    strip.width = vw;  // (assigning a size clears a canvas: the strip is drawn again)
    if (fitted) fit(); else apply();
    drawStrip();
  }

  function fit() {
    const vw = overlay.width, vh = overlay.height, cw = contentWidth();
    const s = Math.min(vw / cw, vh / H);
    view = { s, tx: (vw - cw * s) / 2, ty: (vh - H * s) / 2 };
    fitted = true;
    apply();
  }

  function zoomAt(factor, cx, cy) {
    const s = Math.max(0.05, Math.min(64, view.s * factor));
    view = { s, tx: cx - ((cx - view.tx) * s) / view.s, ty: cy - ((cy - view.ty) * s) / view.s };
    fitted = false;
    apply();
  }

  function apply() {
    stage.style.transform = `translate(${view.tx}px, ${view.ty}px) scale(${view.s})`;
    clearTimeout(urlTimer);
    if (!playing) urlTimer = setTimeout(updateUrl, PROBE_DELAY_MS);
    $("zoom-label").textContent = `${(view.s / sx).toFixed(view.s / sx < 10 ? 2 : 1)}× render pixels`;
    drawOverlay(FRAMES[index]);
  }

  // render pixel (OpenCV: centres at integers) -> screen; the second image's copy shifted by its offset
  const X = (x, shift = 0) => view.tx + view.s * ((x + 0.5) * sx + shift);
  const Y = (y) => view.ty + view.s * (y + 0.5) * sy;

  // mx, my: a mouse position in whole CSS pixels, the top-left corner of the screen pixel under
  // the cursor; the browser draws there the render pixel under that screen pixel's centre (+0.5)
  function pixelAt(mx, my) {
    let x = (mx + 0.5 - view.tx) / view.s, y = (my + 0.5 - view.ty) / view.s;
    let side = 0;
    if (mode === "side" && x >= W + GAP) { x -= W + GAP; side = 1; }
    const px = Math.floor(x / sx), py = Math.floor(y / sy);
    if (px < 0 || py < 0 || px >= RW || py >= RH || (mode === "side" && x >= W)) return null;
    return { x: px, y: py, side };
  }

  // ---- readout data -----------------------------------------------------------------------
  const DTYPES = { f4: Float32Array, u1: Uint8Array, u2: Uint16Array, u4: Uint32Array, f2: null };

  let HALF = null;  // float16 bits -> value, all 65,536 of them, made once
  function halfTable() {
    if (HALF) return HALF;
    HALF = new Float32Array(65536);
    for (let bits = 0; bits < 65536; bits++) {
      const sign = bits & 0x8000 ? -1 : 1, e = (bits >> 10) & 0x1f, f = bits & 0x3ff;
      HALF[bits] = e === 0 ? sign * 2 ** -14 * (f / 1024) : e === 31 ? (f ? NaN : sign * Infinity)
        : sign * 2 ** (e - 15) * (1 + f / 1024);
    }
    return HALF;
  }

  async function inflate(b64, dtype) {
    const text = atob(b64), raw = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) raw[i] = text.charCodeAt(i);
    const stream = new Blob([raw]).stream().pipeThrough(new DecompressionStream("deflate"));
    const buffer = await new Response(stream).arrayBuffer();
    if (dtype === "f2") {
      const u = new Uint16Array(buffer), table = halfTable(), out = new Float32Array(u.length);
      for (let i = 0; i < u.length; i++) out[i] = table[u[i]];
      return out;
    }
    return new DTYPES[dtype](buffer);
  }

  window.HSI_PROBE = async (t, data) => {
    const fields = {};
    for (const [name, [dtype, channels, b64]] of Object.entries(data.fields)) {
      fields[name] = { values: await inflate(b64, dtype), channels };
    }
    probes.set(t, { width: data.width, height: data.height, fields });
    if (probes.size > PROBES_MAX) probes.delete(probes.keys().next().value);
    (probeWaiting.get(t) || []).forEach((done) => done());
    probeWaiting.delete(t);
    if (t === FRAMES[index]) { showReadout(); drawOverlay(t); }
  };

  function loadProbe(t) {
    if (!D.readout || probes.has(t) || probeWaiting.has(t)) return;
    probeWaiting.set(t, []);
    const script = document.createElement("script");
    script.src = `probe/${String(t).padStart(6, "0")}.js`;
    script.onload = () => script.remove();
    script.onerror = () => { script.remove(); probeWaiting.delete(t); };
    document.head.appendChild(script);
  }

  function value(probe, name, x, y) {
    const f = probe && probe.fields[name];
    if (!f) return null;
    const i = (y * probe.width + x) * f.channels;
    return f.channels === 1 ? f.values[i] : Array.from(f.values.subarray(i, i + f.channels));
  }

  function named(id, table) {
    if (!id) return "none";
    const e = table.get(id);
    return e ? `${id} ${e.name}${e.class ? ` (${e.class})` : ""}` : String(id);
  }

  function nearestJoint(mx, my) {
    const o = D.overlays[String(FRAMES[index])] || {};
    let best = null;
    for (const p of o.people || []) {
      (p.keypoints || []).forEach(([x, y, v], j) => {
        if (v !== VISIBLE && v !== OCCLUDED) return;
        const d = Math.hypot(X(x) - mx, Y(y) - my);
        if (d <= 8 && (!best || d < best.d)) best = { d, joint: D.skeleton.joints[j], person: p.name, visible: v === VISIBLE };
      });
    }
    return best;
  }

  // the readout's values, numbers as the EXR holds them (depth and flow float32, ids exact)
  function readoutValues(t, at) {
    const probe = probes.get(t);
    if (!probe) return null;
    const { x, y } = at;
    const depth = value(probe, "depth", x, y), flow = value(probe, "flow", x, y);
    const normal = value(probe, "normal", x, y), rgb = value(probe, "rgb", x, y);
    return {
      x, y, depth, instance: value(probe, "instance", x, y), semantic: value(probe, "semantic", x, y),
      part: value(probe, "part", x, y), contact: value(probe, "contact", x, y),
      body_person: value(probe, "body_person", x, y), flow, normal, rgb,
    };
  }

  function readoutText(v) {
    const f3 = (a) => a.map((c) => (Number.isFinite(c) ? c.toFixed(3) : "–")).join(", ");
    const lines = [`pixel (${v.x}, ${v.y})`];
    if (v.depth !== null) lines.push(`depth ${Number.isFinite(v.depth) ? `${v.depth.toPrecision(9)} m` : "∞ (nothing hit)"}`);
    if (v.instance !== null) lines.push(`instance ${named(v.instance, labels)}`);
    if (v.semantic !== null) lines.push(`semantic ${v.semantic ? `${v.semantic} ${(classes.get(v.semantic) || {}).name || ""}` : "none"}`);
    if (v.part !== null) lines.push(`part ${v.part ? `${v.part} ${(parts.get(v.part) || {}).name || ""}` : "none"}`);
    if (v.contact !== null) lines.push(`contact ${named(v.contact, labels)}`);
    if (v.body_person) lines.push(`body of ${named(v.body_person, labels)}`);
    if (v.flow !== null) lines.push(`flow ${Number.isFinite(v.flow[0]) ? `(${v.flow[0].toFixed(3)}, ${v.flow[1].toFixed(3)}) px` : "none"}`);
    if (v.normal !== null) lines.push(`normal (${f3(v.normal)})`);
    if (v.rgb !== null) lines.push(`RGB linear (${f3(v.rgb)})`);
    return lines.join("  ·  ");
  }

  function showReadout() {
    const t = FRAMES[index];
    const box = $("readout");
    if (pinned) {
      const v = readoutValues(t, pinned);
      $("pinned").hidden = false;
      $("pinned").textContent = `pinned: ${v ? readoutText(v) : "loading…"}`;
    } else $("pinned").hidden = true;
    if (!hover || !hover.at) { box.innerHTML = '<span class="hint">hover the image for the pixel\'s values</span>'; return; }
    if (!D.readout) { box.textContent = `pixel (${hover.at.x}, ${hover.at.y}) · rendered without readout data (view --no-readout)`; return; }
    const v = readoutValues(t, hover.at);
    const joint = hover.joint ? `joint ${hover.joint.joint} of ${hover.joint.person} (${hover.joint.visible ? "visible" : "occluded"})  ·  ` : "";
    box.textContent = v ? joint + readoutText(v) : `pixel (${hover.at.x}, ${hover.at.y}) · loading…`;
  }

  // ---- overlays ---------------------------------------------------------------------------
  function drawOverlay(t) {
    const ctx = overlay.getContext("2d");
    ctx.clearRect(0, 0, overlay.width, overlay.height);
    const o = D.overlays[String(t)] || {};
    const copies = mode === "side" ? [0, W + GAP] : [0];
    const r = Math.max(2, Math.min(7, 1.2 * view.s * sx));  // marks grow with the zoom, within bounds
    for (const shift of copies) {
      ctx.lineWidth = 1.5; ctx.font = "11px sans-serif";
      for (const [id, name, x0, y0, x1, y1] of o.boxes || []) {
        if (!(structure.has(id) ? overlays.structure : overlays.boxes)) continue;  // floor, walls, ceiling: on request
        const colour = (labels.get(id) || {}).colour || "#fff";
        ctx.strokeStyle = colour; ctx.fillStyle = colour;
        ctx.strokeRect(X(x0, shift), Y(y0), view.s * (x1 - x0) * sx, view.s * (y1 - y0) * sy);
        ctx.fillText(name, X(x0, shift) + 2, Y(y0) + 11);
      }
      const people = o.people || [];
      const several = people.length > 1;  // one person: green visible, magenta occluded, as before
      for (const p of people) {
        if (overlays.contact && p.contact) {
          ctx.fillStyle = several ? p.colour : "#ff3030";
          for (const [x, y] of p.contact) ctx.fillRect(X(x, shift) - r / 2, Y(y) - r / 2, r, r);
        }
        if (overlays.keypoints && p.keypoints) {
          const kp = p.keypoints, shown = (j) => kp[j][2] === VISIBLE || kp[j][2] === OCCLUDED;
          if (overlays.skeleton) {
            ctx.lineWidth = Math.max(1, r / 2.5); ctx.strokeStyle = several ? p.colour : "rgba(255,255,255,0.8)";
            ctx.beginPath();
            for (const [j, parent] of D.skeleton.bones) {  // SMPL-X's kinematic tree
              if (!shown(j) || !shown(parent)) continue;
              ctx.moveTo(X(kp[j][0], shift), Y(kp[j][1])); ctx.lineTo(X(kp[parent][0], shift), Y(kp[parent][1]));
            }
            ctx.stroke();
          }
          for (const [x, y, v] of kp) {
            if (v !== VISIBLE && v !== OCCLUDED) continue;
            ctx.beginPath(); ctx.arc(X(x, shift), Y(y), r, 0, 2 * Math.PI);
            if (!several) { ctx.fillStyle = v === VISIBLE ? "#00ff66" : "#ff00ff"; ctx.fill(); continue; }
            ctx.lineWidth = 1.5; ctx.strokeStyle = "#000"; ctx.stroke();  // dark rim: legible on any colour
            if (v === VISIBLE) { ctx.fillStyle = p.colour; ctx.fill(); }
            else { ctx.strokeStyle = p.colour; ctx.lineWidth = 1; ctx.stroke(); }
          }
        }
      }
    }
    const people = o.people || [];
    if (overlays.hands && people.length) {
      const f = (v) => (v === null ? "–" : `${Math.round(100 * v)}%`);
      const several = people.length > 1;
      ctx.font = "12px sans-serif"; ctx.fillStyle = "rgba(0,0,0,0.6)"; ctx.fillRect(0, 0, several ? 190 : 150, 18 * people.length);
      people.forEach((p, k) => {
        ctx.fillStyle = several ? p.colour : "#fff";
        ctx.fillText(`${several ? p.name : "hands"}  L ${f(p.hands[0])}  R ${f(p.hands[1])}`, 4, 13 + 18 * k);
      });
    }
    if (pinned) {
      ctx.strokeStyle = "#ffd400"; ctx.lineWidth = 2;
      const w = Math.max(4, view.s * sx);
      ctx.strokeRect(X(pinned.x - 0.5), Y(pinned.y - 0.5), w, Math.max(4, view.s * sy));
    }
    if (absent(channel, t)) {
      ctx.fillStyle = "rgba(120,0,0,0.75)"; ctx.fillRect(0, overlay.height / 2 - 14, overlay.width, 28);
      ctx.fillStyle = "#fff"; ctx.font = "14px sans-serif";
      ctx.fillText(`${channel} of frame ${t} is missing`, 8, overlay.height / 2 + 5);
    }
  }

  // ---- the timeline strip: contact per instance, actions, hand visibility, keyframes --------
  const TL = D.timeline || { contact: [], actions: [], keyframes: [] };
  const ROW = 9, LABEL = 110;
  function stripRows() {
    const rows = [];
    const people = (D.overlays[String(D.frames[0])] || {}).people || [];
    if (people.length) rows.push({ kind: "hands", label: "hands (L/R)" });
    for (const c of TL.contact) rows.push({ kind: "contact", label: `contact ${c.name}`, colour: c.colour, frames: c.frames, id: c.id });
    for (const a of TL.actions) rows.push({ kind: "action", label: a.name, colour: "#555", frames: a.frames });
    if (TL.keyframes.length) rows.push({ kind: "keyframes", label: "plan keyframes", colour: "#d62728", frames: TL.keyframes });
    rows.forEach((r, k) => { r.y = 2 + k * ROW; r.h = ROW - 2; });
    return rows;
  }
  const ROWS = stripRows();
  strip.height = Math.max(10, 4 + ROWS.length * ROW);
  const frameX = (i) => LABEL + ((strip.width - LABEL) * (i + 0.5)) / FRAMES.length;

  let stripBackground = null;  // the rows drawn once (per size); each frame adds only its cursor
  function drawStrip() {
    const ctx = strip.getContext("2d");
    if (!stripBackground || stripBackground.width !== strip.width) {
      stripBackground = document.createElement("canvas");
      stripBackground.width = strip.width; stripBackground.height = strip.height;
      drawStripRows(stripBackground.getContext("2d"));
    }
    ctx.clearRect(0, 0, strip.width, strip.height);
    ctx.drawImage(stripBackground, 0, 0);
    ctx.strokeStyle = "#000"; ctx.beginPath(); ctx.moveTo(frameX(index), 0); ctx.lineTo(frameX(index), strip.height); ctx.stroke();
  }

  function drawStripRows(ctx) {
    ctx.font = "8px sans-serif";
    const cw = Math.max(1, (strip.width - LABEL) / FRAMES.length);
    const at = new Map(FRAMES.map((t, i) => [t, i]));
    for (const r of ROWS) {
      ctx.fillStyle = "#333"; ctx.fillText(r.label.slice(0, 24), 2, r.y + r.h);
      if (r.kind === "hands") {
        FRAMES.forEach((t, i) => {
          const p = ((D.overlays[String(t)] || {}).people || [])[0];
          const v = p ? p.hands : [null, null];
          [0, 1].forEach((s) => {
            if (v[s] === null) return;
            const g = Math.round(255 * (1 - v[s]));
            ctx.fillStyle = `rgb(${g},${g},${g})`;
            ctx.fillRect(frameX(i) - cw / 2, r.y + (s * r.h) / 2, cw, r.h / 2);
          });
        });
        continue;
      }
      ctx.fillStyle = r.colour;
      for (const t of r.frames) if (at.has(t)) ctx.fillRect(frameX(at.get(t)) - cw / 2, r.y, cw, r.h);
    }
  }

  // ---- legends ------------------------------------------------------------------------------
  function swatches(box, entries) {
    for (const e of entries) {
      const item = document.createElement("span"); item.className = "item";
      const sw = document.createElement("span"); sw.className = "swatch"; sw.style.background = e.colour;
      item.appendChild(sw); item.appendChild(document.createTextNode(` ${e.name}`)); box.appendChild(item);
    }
  }

  function depthBar(box) {
    const [lo, hi] = D.depth_range_m || [0, 1];
    const BAR = 280, LEFT = 14;
    const c = document.createElement("canvas"); c.width = BAR + 2 * LEFT + 20; c.height = 30; c.id = "depth-bar";
    const ctx = c.getContext("2d"), n = D.depth_colours.length;
    for (let x = 0; x < BAR; x++) {  // colour i of n is depth lo + (hi - lo) i / (n - 1): the preview's own steps
      ctx.fillStyle = D.depth_colours[Math.round(((x + 0.5) / BAR) * (n - 1))];
      ctx.fillRect(LEFT + x, 0, 1, 14);
    }
    ctx.fillStyle = "#222"; ctx.font = "10px sans-serif";
    for (let k = 0; k <= 4; k++) {
      const x = LEFT + (BAR * k) / 4; ctx.fillRect(Math.min(x, LEFT + BAR - 1), 14, 1, 4);
      const v = lo + ((hi - lo) * k) / 4, text = `${v.toFixed(v < 10 ? 2 : 1)}`;
      ctx.textAlign = k === 0 ? "left" : k === 4 ? "right" : "center";  // the end labels stay on the canvas
      ctx.fillText(text, k === 0 ? Math.max(0, x - 4) : k === 4 ? Math.min(c.width, x + 4) : x, 28);
    }
    box.appendChild(c); box.appendChild(document.createTextNode(" planar depth, m (black: nothing hit)"));
  }

  function legendFor(ch, box) {
    const t = FRAMES[index], o = D.overlays[String(t)] || {};
    const seen = new Set((o.boxes || []).map((b) => b[0]));
    box.dataset.legend = ch;
    if (ch === "depth") depthBar(box);
    else if (ch === "instance" || ch === "amodal") {
      swatches(box, D.labels.filter((l) => seen.has(l.id)).map((l) => ({ colour: l.colour, name: `${l.id} ${l.name}` })));
      if (ch === "amodal") box.appendChild(document.createTextNode("  (hidden parts at half strength)"));
    } else if (ch === "semantic") {
      const present = new Set(D.labels.filter((l) => seen.has(l.id)).map((l) => l.class));
      swatches(box, (D.classes || []).filter((c) => present.has(c.name)).map((c) => ({ colour: c.colour, name: `${c.id} ${c.name}` })));
    } else if (ch === "part") swatches(box, (D.parts || []).map((p) => ({ colour: p.colour, name: `${p.id} ${p.name}` })));
    else if (ch === "contact") {
      const touched = new Set((o.people || []).flatMap((p) => p.contact_ids || []));
      box.appendChild(document.createTextNode(touched.size ? "touched instance's colour over the dimmed RGB: "
        : "no contact on this frame"));
      swatches(box, D.labels.filter((l) => touched.has(l.id)).map((l) => ({ colour: l.colour, name: `${l.id} ${l.name}` })));
    } else if (ch === "flow") {
      const wheel = document.createElement("img"); wheel.src = `${D.assets || "../../assets/"}flow_wheel.png`; wheel.width = 48; wheel.height = 48;
      box.appendChild(wheel);
      const scale = o.flow_scale;
      box.appendChild(document.createTextNode(` forward flow: hue = direction, full colour = ${scale ? scale.toFixed(2) : "–"} px (the frame's 99th percentile); white = 0`));
    } else if (ch === "normal") box.appendChild(document.createTextNode("camera-frame normal: R = x (right), G = y (down), B = z (away); mid-grey = 0"));
    else box.appendChild(document.createTextNode("sRGB image"));
  }

  let legendKey = null;
  function legend() {
    const box = $("legend");
    const o = D.overlays[String(FRAMES[index])] || {};
    const key = JSON.stringify([channel, mode, other, (o.boxes || []).map((b) => b[0]), o.flow_scale,
      (o.people || []).map((p) => p.contact_ids)]);
    if (key === legendKey) return;  // the same legend: leave the DOM alone (scrubbing)
    legendKey = key;
    box.innerHTML = "";
    const shown = mode === "single" ? [channel] : [channel, other];
    for (const ch of [...new Set(shown)]) {
      const div = document.createElement("div"); div.className = "legend";
      const title = document.createElement("b"); title.textContent = `${ch}: `; div.appendChild(title);
      legendFor(ch, div); box.appendChild(div);
    }
  }

  // ---- side panel -----------------------------------------------------------------------------
  function row(table, key, value) {
    const tr = table.insertRow();
    tr.insertCell().textContent = key;
    const cell = tr.insertCell();
    if (value !== null && typeof value === "object") cell.appendChild(compact(value));
    else cell.textContent = value === null || value === undefined ? "–" : String(value);
  }

  function compact(value) {  // a short line, the details collapsed beneath it
    const flat = JSON.stringify(value);
    if (flat.length <= 50) { const s = document.createElement("span"); s.textContent = flat; return s; }
    const details = document.createElement("details");
    const summary = document.createElement("summary");
    const keys = Array.isArray(value) ? `${value.length} entries` : Object.keys(value).slice(0, 4).join(", ") +
      (Object.keys(value).length > 4 ? ", …" : "");
    summary.textContent = keys;
    details.appendChild(summary);
    const table = document.createElement("table");
    for (const [k, v] of Object.entries(value)) row(table, k, v);
    details.appendChild(table);
    return details;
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
      row(table, "contact vertices" + who, p.contact_count ?? null);
    }
    const visible = new Set((o.boxes || []).map((b) => b[0]));
    for (const tr of $("labels").tBodies[0].rows) tr.classList.toggle("current", visible.has(Number(tr.dataset.id)));
  }

  function renderMeta() {
    const table = $("render-meta");
    const m = D.meta;
    for (const key of ["spp", "seed", "variant", "resolution", "frames", "variation_drawn", "camera_effects", "spp_auto", "denoise"]) {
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

  function niceStep(range, count) {
    const raw = range / Math.max(1, count), p = 10 ** Math.floor(Math.log10(raw));
    return [1, 2, 5, 10].map((k) => k * p).find((s) => s >= raw) || raw;
  }

  let planCache = null;  // the charts drawn once; each frame adds only its markers
  function drawPlan(t) {
    const theta = $("theta").getContext("2d"), map = $("map").getContext("2d");
    if (!planCache) planCache = drawPlanBackground();
    for (const [ctx, bg] of [[theta, planCache.theta], [map, planCache.map]]) {
      ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
      if (bg) ctx.drawImage(bg, 0, 0);
    }
    const g = planCache.geometry;
    if (!g) return;
    const ft = Math.max(0, t - D.frames[0]);
    theta.strokeStyle = "#000"; theta.beginPath(); theta.moveTo(g.px(ft), g.T); theta.lineTo(g.px(ft), g.bottom); theta.stroke();
    const m = D.plan.map;
    if (!m || !g.mx) return;
    const f = Math.min(ft, m.camera.length - 1);
    for (const [p, colour] of [[m.human[f], "#d62728"], [m.camera[f], "#1f77b4"]]) {
      map.fillStyle = colour; map.beginPath(); map.arc(g.mx(p[0]), g.my(p[1]), 4, 0, 7); map.fill();
    }
  }

  function drawPlanBackground() {
    const plan = D.plan;
    const canvases = ["theta", "map"].map((id) => {
      const c = document.createElement("canvas"); c.width = $(id).width; c.height = $(id).height; return c;
    });
    const theta = canvases[0].getContext("2d"), map = canvases[1].getContext("2d");
    for (const ctx of [theta, map]) ctx.font = "10px sans-serif";
    if (!plan || !plan.theta) {
      theta.fillText(D.plan_missing ? "camera plan missing (see the warnings above)" : "fixed camera: no plan", 8, 16);
      return { theta: canvases[0], map: canvases[1], geometry: null };
    }
    const th = unwrap(plan.theta).map((v) => (v * 180) / Math.PI);
    const lo = Math.min(...th) - 20, hi = Math.max(...th) + 20, n = th.length;
    const cw = theta.canvas.width, ch = theta.canvas.height, L = 40, B = 28, T = 16;
    const px = (f) => L + ((cw - L - 10) * f) / Math.max(1, n - 1), py = (v) => ch - B - ((ch - B - T) * (v - lo)) / (hi - lo);
    const geometry = { px, T, bottom: ch - B };
    theta.strokeStyle = "#888"; theta.fillStyle = "#444"; theta.lineWidth = 1;
    theta.beginPath(); theta.moveTo(L, T); theta.lineTo(L, ch - B); theta.lineTo(cw - 10, ch - B); theta.stroke();
    const ys = niceStep(hi - lo, 4);
    for (let v = Math.ceil(lo / ys) * ys; v <= hi; v += ys) {
      theta.fillRect(L - 4, py(v), 4, 1); theta.fillText(`${Math.round(v)}°`, 4, py(v) + 3);
    }
    const fs = niceStep(n, 5);
    for (let f = 0; f < n; f += fs) {
      theta.fillRect(px(f), ch - B, 1, 4); theta.fillText(String(D.frames[0] + f), px(f) - 6, ch - B + 14);
    }
    theta.fillText("frame", cw - 40, ch - 4); theta.fillText("θ (deg)", 4, 10);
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
    theta.fillStyle = "#000"; theta.fillText("keyframe choice (red), capturing proposals (blue)", L + 60, 10);
    const m = plan.map;
    if (!m) return { theta: canvases[0], map: canvases[1], geometry };
    const pts = [...m.outlines.flat(), ...m.human, ...m.camera];
    const xs = pts.map((p) => p[0]), yv = pts.map((p) => p[1]);
    const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...yv), y1 = Math.max(...yv);
    const mw = map.canvas.width, mh = map.canvas.height, s = Math.min((mw - 50) / (x1 - x0 || 1), (mh - 40) / (y1 - y0 || 1));
    const mx = (x) => 40 + (x - x0) * s, my = (y) => mh - 24 - (y - y0) * s;
    geometry.mx = mx; geometry.my = my;
    map.strokeStyle = "#888"; map.fillStyle = "#444";
    map.beginPath(); map.moveTo(40, 14); map.lineTo(40, mh - 24); map.lineTo(mw - 6, mh - 24); map.stroke();
    const step = niceStep(Math.max(x1 - x0, y1 - y0), 4);
    for (let v = Math.ceil(x0 / step) * step; v <= x1; v += step) { map.fillRect(mx(v), mh - 24, 1, 4); map.fillText(v.toFixed(1), mx(v) - 8, mh - 10); }
    for (let v = Math.ceil(y0 / step) * step; v <= y1; v += step) { map.fillRect(36, my(v), 4, 1); map.fillText(v.toFixed(1), 4, my(v) + 3); }
    map.fillText("x (m)", mw - 34, mh - 2); map.fillText("y (m)", 4, 10);
    const path = (line, colour) => { map.strokeStyle = colour; map.beginPath(); line.forEach((p, i) => (i ? map.lineTo(mx(p[0]), my(p[1])) : map.moveTo(mx(p[0]), my(p[1])))); map.stroke(); };
    m.outlines.forEach((o) => path(o, "#aaa"));
    path(m.human, "#d62728"); path(m.camera, "#1f77b4");
    map.fillStyle = "#000"; map.fillText("top-down: human (red), camera (blue)", 60, 10);
    return { theta: canvases[0], map: canvases[1], geometry };
  }

  function warnings() {
    const box = $("missing");
    box.hidden = !(D.missing && D.missing.length);
    for (const line of D.missing || []) { const li = document.createElement("li"); li.textContent = line; box.appendChild(li); }
  }

  // ---- showing a frame ------------------------------------------------------------------------
  function show(i) {
    index = Math.max(0, Math.min(FRAMES.length - 1, i));
    const t = FRAMES[index];
    const gone = absent(channel, t);  // its file is missing: say so, never show a blank as the frame
    img.src = gone ? BLANK : image(channel, t).src;
    second.hidden = mode !== "side"; blend.hidden = mode !== "blend";
    if (mode !== "single") {
      const im = absent(other, t) ? BLANK : image(other, t).src;
      (mode === "side" ? second : blend).src = im;
      blend.style.opacity = String(opacity);
    }
    img.dataset.frame = String(t);
    img.dataset.channel = channel;
    img.dataset.missing = gone ? "1" : "";
    slider.value = String(index);
    if (document.activeElement !== $("frame-box")) $("frame-box").value = String(t);
    $("frame-label").textContent = `frame ${t}  (${index + 1} / ${FRAMES.length})` + (gone ? `  · ${channel} missing` : "");
    drawOverlay(t); frameMeta(t); drawPlan(t); drawStrip(); legend();
    clearTimeout(probeTimer);  // the readout's data once the player rests on a frame, not while scrubbing
    if (!playing) probeTimer = setTimeout(() => loadProbe(t), PROBE_DELAY_MS);
    showReadout();
    clearTimeout(urlTimer);  // the address once the player rests (replaceState per frame cost 42 % under load)
    if (!playing) urlTimer = setTimeout(updateUrl, PROBE_DELAY_MS);
    preload(index);
  }

  function updateUrl() {
    history.replaceState(null, "", `#frame=${FRAMES[index]}&channel=${channel}` +
      (playlist.length ? `&playlist=${playlist.join(",")}` : "") +
      (fitted ? "" : `&zoom=${view.s.toFixed(4)}&tx=${view.tx.toFixed(1)}&ty=${view.ty.toFixed(1)}`));
  }

  function setChannel(name) {
    channel = name;
    for (const b of $("channels").children) b.classList.toggle("on", b.dataset.channel === name);
    show(index);
  }

  function setMode(name, secondChannel, alpha) {
    mode = name;
    if (secondChannel) other = secondChannel;
    if (alpha !== undefined) opacity = Number(alpha);
    $("mode").value = mode; $("second-channel").value = other; $("opacity").value = String(opacity);
    layout(); show(index);
  }

  function tick(now) {
    if (!playing) return;
    if (now - lastStep >= 1000 / D.fps) {
      const t = FRAMES[(index + 1) % FRAMES.length];
      if (absent(channel, t) || image(channel, t).complete) { lastStep = now; show((index + 1) % FRAMES.length); }
    }
    requestAnimationFrame(tick);
  }

  function setPlaying(on) {
    playing = on;
    $("play").innerHTML = on ? "&#10074;&#10074;" : "&#9654;";
    if (on) requestAnimationFrame(tick); else { loadProbe(FRAMES[index]); updateUrl(); }
  }

  // ---- controls -------------------------------------------------------------------------------
  for (const name of D.channels) {
    const b = document.createElement("button");
    b.textContent = name; b.dataset.channel = name;
    b.addEventListener("click", () => setChannel(name));
    $("channels").appendChild(b);
    const o = document.createElement("option"); o.value = name; o.textContent = name; $("second-channel").appendChild(o);
  }
  for (const box of document.querySelectorAll("#overlays input")) {
    overlays[box.dataset.overlay] = box.checked;
    box.addEventListener("change", () => { overlays[box.dataset.overlay] = box.checked; drawOverlay(FRAMES[index]); });
  }
  $("mode").addEventListener("change", () => setMode($("mode").value));
  $("second-channel").addEventListener("change", () => setMode(mode, $("second-channel").value));
  $("opacity").addEventListener("input", () => { opacity = Number($("opacity").value); blend.style.opacity = String(opacity); });
  slider.addEventListener("input", () => show(Number(slider.value)));
  $("play").addEventListener("click", () => setPlaying(!playing));
  $("fit").addEventListener("click", () => { fit(); show(index); });
  $("zoom-in").addEventListener("click", () => zoomAt(1.5, overlay.width / 2, overlay.height / 2));
  $("zoom-out").addEventListener("click", () => zoomAt(1 / 1.5, overlay.width / 2, overlay.height / 2));
  viewport.addEventListener("wheel", (e) => {
    e.preventDefault();
    const rect = viewport.getBoundingClientRect();
    zoomAt(e.deltaY < 0 ? 1.25 : 0.8, e.clientX - rect.left, e.clientY - rect.top);
  }, { passive: false });
  for (const im of [img, second, blend]) im.draggable = false;
  viewport.addEventListener("dragstart", (e) => e.preventDefault());  // the browser's own image drag stole the pan
  viewport.addEventListener("mousedown", (e) => {
    if (e.button !== 0) return;
    e.preventDefault();  // no text selection or image drag: the drag is the pan
    drag = { x: e.clientX, y: e.clientY, tx: view.tx, ty: view.ty, moved: false };
  });
  window.addEventListener("mouseup", (e) => {
    if (drag && !drag.moved && viewport.contains(e.target)) {  // a click: pin (or unpin) the pixel
      const rect = viewport.getBoundingClientRect();
      const at = pixelAt(e.clientX - rect.left, e.clientY - rect.top);
      pinned = at && !(pinned && pinned.x === at.x && pinned.y === at.y) ? at : null;
      showReadout(); drawOverlay(FRAMES[index]);
    }
    drag = null;
  });
  viewport.addEventListener("mousemove", (e) => {
    const rect = viewport.getBoundingClientRect();
    const mx = e.clientX - rect.left, my = e.clientY - rect.top;
    if (drag && !(e.buttons & 1)) drag = null;  // released outside the window: no pan follows the mouse
    if (drag && (drag.moved || Math.hypot(e.clientX - drag.x, e.clientY - drag.y) > 3)) {
      drag.moved = true; fitted = false;
      view.tx = drag.tx + e.clientX - drag.x; view.ty = drag.ty + e.clientY - drag.y;
      apply();
    }
    hover = { at: pixelAt(mx, my), joint: nearestJoint(mx, my) };
    if (hover.at) loadProbe(FRAMES[index]);
    showReadout();
  });
  viewport.addEventListener("mouseleave", () => { hover = null; showReadout(); });
  strip.addEventListener("click", (e) => {
    const rect = strip.getBoundingClientRect();
    const x = ((e.clientX - rect.left) * strip.width) / rect.width;
    if (x < LABEL) return;
    show(Math.floor(((x - LABEL) * FRAMES.length) / (strip.width - LABEL)));
  });
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" && ["text", "search", "number"].includes(e.target.type)) return;
    if (e.target.tagName === "SELECT") return;
    if (e.key === "ArrowRight") { show(index + 1); e.preventDefault(); }
    else if (e.key === "ArrowLeft") { show(index - 1); e.preventDefault(); }
    else if (e.key === " ") { setPlaying(!playing); e.preventDefault(); }
    else if (e.key === "+" || e.key === "=") zoomAt(1.5, overlay.width / 2, overlay.height / 2);
    else if (e.key === "-") zoomAt(1 / 1.5, overlay.width / 2, overlay.height / 2);
    else if (e.key === "0") { fit(); show(index); }
    else if (e.key === "Home") { show(0); e.preventDefault(); }
    else if (e.key === "End") { show(FRAMES.length - 1); e.preventDefault(); }
    else if (e.key === "?") $("keys").hidden = !$("keys").hidden;
    else if (e.key === "Escape") $("keys").hidden = true;
  });
  $("frame-box").addEventListener("change", () => {  // a frame number: that frame, or the nearest shown
    const want = Number($("frame-box").value);
    if (!Number.isFinite(want)) return;
    let best = 0;
    FRAMES.forEach((t, i) => { if (Math.abs(t - want) < Math.abs(FRAMES[best] - want)) best = i; });
    show(best);
  });
  $("help").addEventListener("click", () => { $("keys").hidden = !$("keys").hidden; });
  window.addEventListener("resize", layout);

  const start = FRAMES.indexOf(Number(params.get("frame")));
  if (D.channels.includes(params.get("channel"))) channel = params.get("channel");
  labelTable(); renderMeta(); warnings();
  index = start >= 0 ? start : 0;
  layout();
  if (params.get("zoom")) {  // a deep link's view: zoom and pan
    const s = Number(params.get("zoom")), tx = Number(params.get("tx") || 0), ty = Number(params.get("ty") || 0);
    if (s > 0 && Number.isFinite(tx) && Number.isFinite(ty)) { view = { s, tx, ty }; fitted = false; apply(); }
  }
  setChannel(channel);

  // for tests and scripts: the frame, channel, view and readout the page shows
  function screenOf(x, y, side = 0) {  // a render pixel's centre in page coordinates
    const rect = viewport.getBoundingClientRect();
    return { x: rect.left + X(x, side ? W + GAP : 0), y: rect.top + Y(y) };
  }
  window.hsiViewer = {
    show, setChannel, setMode, fit,
    setView: (s, tx, ty) => { view = { s, tx, ty }; fitted = false; apply(); },
    zoomAround: (x, y, factor) => { const p = screenOf(x, y); const rect = viewport.getBoundingClientRect(); zoomAt(factor, p.x - rect.left, p.y - rect.top); },
    screenOf,
    readout: () => { const t = FRAMES[index]; const at = hover && hover.at; return at ? readoutValues(t, at) : null; },
    readoutText: () => $("readout").textContent,
    view: () => ({ ...view }),
    probeLoaded: (t) => probes.has(t === undefined ? FRAMES[index] : t),
    timeline: () => ({ label: LABEL, width: strip.width, frames: FRAMES.slice(),
                       rows: ROWS.map((r) => ({ kind: r.kind, label: r.label, y: r.y, h: r.h, id: r.id, frames: r.frames })) }),
    state: () => ({ frame: FRAMES[index], channel, mode, other, loaded: img.complete && img.naturalWidth > 0 &&
                    (mode === "single" || (mode === "side" ? second : blend).complete),
                    missing: img.dataset.missing === "1", scale: view.s, playlist: playlist.slice() }),
  };
})();
