// hsi-render view: the dataset page. Data: window.HSI_DATASET (dataset.js beside this page).
// Filter syntax: words match the name, view, split or classes; key:value matches a field
// (split:train); key>n, key<n, key=n compare numbers (frames>100, contact>0, hands<0.5, spp=8).
// Frame terms pick frames: contact:NAME (a class touched), class:NAME (a class visible),
// action:NAME, frame>n / frame<n, visible>x (the first person's hand visibility); a sequence
// with frame terms lists its matching frames, which open in the player as a playlist.
"use strict";
(function () {
  const rows = window.HSI_DATASET.sequences;
  const $ = (id) => document.getElementById(id);
  const body = $("sequences").tBodies[0];
  const ALIASES = { contact: "contact_frames", hands: "hand_visibility", name: "sequence", class: "classes" };
  let sortKey = "sequence", sortDir = 1;

  $("title").textContent = `hsi-render dataset: ${window.HSI_DATASET.root} (${rows.length} sequences)`;
  for (const split of [...new Set(rows.map((r) => r.split).filter((s) => s))].sort()) {
    const o = document.createElement("option"); o.value = split; o.textContent = split; $("split").appendChild(o);
  }

  function value(r, key) {
    const v = r[ALIASES[key] || key];
    return Array.isArray(v) ? (key === "failures" ? v.length : v.join(" ")) : v;
  }

  const FRAME_KEYS = { contact: "contact", class: "classes", action: "actions", frame: "frame", visible: "hands" };

  function isFrameTerm(token) {
    const m = token.match(/^(\w+)(>=|<=|>|<|=|:)(.+)$/);
    return !!m && m[1] in FRAME_KEYS && (m[2] === ":" ? m[1] !== "frame" : m[1] === "frame" || m[1] === "visible");
  }

  function frameMatches(f, token) {
    const [, key, op, raw] = token.match(/^(\w+)(>=|<=|>|<|=|:)(.+)$/);
    const v = f[FRAME_KEYS[key]];
    if (op === ":") return (Array.isArray(v) ? v : [v]).some((x) => String(x ?? "").toLowerCase().includes(raw.toLowerCase()));
    if (v === null || v === undefined) return false;
    const a = Number(v), b = Number(raw);
    return { ">": a > b, "<": a < b, ">=": a >= b, "<=": a <= b, "=": a === b }[op];
  }

  function matchingFrames(r, frameTerms) {
    return (r.frame_rows || []).filter((f) => frameTerms.every((t) => frameMatches(f, t))).map((f) => f.frame);
  }

  function totals(shown, frameTerms) {
    const frames = shown.reduce((n, r) => n + (r.frames || 0), 0);
    const splits = {};
    for (const r of shown) splits[r.split || "none"] = (splits[r.split || "none"] || 0) + (r.frames || 0);
    const contact = shown.reduce((n, r) => n + (r.contact_frames || 0), 0);
    const matching = frameTerms.length ? shown.reduce((n, r) => n + matchingFrames(r, frameTerms).length, 0) : null;
    $("totals").textContent = `${shown.length} sequences · ${frames} frames (` +
      Object.entries(splits).map(([k, v]) => `${k} ${v}`).join(", ") + `) · ${contact} contact frames` +
      (matching === null ? "" : ` · ${matching} frames match`);
  }

  function matches(r, token) {
    const cmp = token.match(/^(\w+)(>=|<=|>|<|=|:)(.+)$/);
    if (cmp) {
      const [, key, op, raw] = cmp;
      const v = value(r, key);
      if (op === ":") return String(v ?? "").toLowerCase().includes(raw.toLowerCase());
      const a = Number(v), b = Number(raw);
      if (v === null || v === undefined || Number.isNaN(a)) return false;
      return { ">": a > b, "<": a < b, ">=": a >= b, "<=": a <= b, "=": a === b }[op];
    }
    const text = [r.sequence, r.key, r.view, r.split, ...(r.classes || [])].join(" ").toLowerCase();
    return text.includes(token.toLowerCase());
  }

  function cell(tr, text) { const td = tr.insertCell(); td.textContent = text; return td; }

  // the keys a term may name: the rows' own fields, their aliases, the frame terms'
  const KNOWN = new Set([...rows.flatMap((r) => Object.keys(r)), ...Object.keys(ALIASES), ...Object.keys(FRAME_KEYS)]);

  function unknownKeys(terms) {
    return terms.map((t) => (t.match(/^(\w+)(>=|<=|>|<|=|:)(.+)$/) || [])[1]).filter((k) => k && !KNOWN.has(k));
  }

  function draw() {
    const all = $("filter").value.trim().split(/\s+/).filter(Boolean);
    const unknown = unknownKeys(all);  // a typo'd key matched nothing, silently: say so instead
    $("query-error").hidden = !unknown.length;
    $("query-error").textContent = unknown.length ? `unknown key ${unknown.map((k) => `'${k}'`).join(", ")}: ` +
      `known keys are ${[...KNOWN].filter((k) => !["url", "thumbnail", "frame_rows", "key"].includes(k)).sort().join(", ")}` : "";
    const frameTerms = all.filter(isFrameTerm), tokens = all.filter((t) => !isFrameTerm(t));
    const split = $("split").value;
    const shown = rows.filter((r) => (!split || r.split === split) && tokens.every((t) => matches(r, t)) &&
      (!frameTerms.length || matchingFrames(r, frameTerms).length > 0));
    shown.sort((a, b) => {
      const x = value(a, sortKey), y = value(b, sortKey);
      if (x === y) return 0;
      if (x === null || x === undefined) return 1;
      if (y === null || y === undefined) return -1;
      return (typeof x === "number" && typeof y === "number" ? x - y : String(x).localeCompare(String(y))) * sortDir;
    });
    body.innerHTML = "";
    for (const r of shown) {
      const tr = body.insertRow();
      tr.dataset.key = r.key || r.sequence;
      if (r.failures.length) tr.classList.add("failed");
      const name = r.view ? `${r.sequence} / ${r.view}` : r.sequence;
      const thumb = tr.insertCell();
      if (r.thumbnail && r.url) {
        const a = document.createElement("a"); a.href = r.url;
        const im = document.createElement("img"); im.className = "thumb"; im.src = r.thumbnail; im.alt = name; im.loading = "lazy";
        a.appendChild(im); thumb.appendChild(a);
      }
      if (r.url) {
        const a = document.createElement("a");
        a.href = r.url; a.textContent = name;
        tr.insertCell().appendChild(a);
      } else cell(tr, name);  // failed before anything was rendered: nothing to open
      cell(tr, r.split ?? "–"); cell(tr, r.frames); cell(tr, (r.classes || []).join(", "));
      cell(tr, r.contact_frames ?? "–"); cell(tr, r.hand_visibility === null ? "–" : r.hand_visibility.toFixed(2));
      cell(tr, r.spp ?? "–");
      cell(tr, [...r.failures, ...(r.missing || []).map((m) => `⚠ ${m}`)].join("; "));
      const play = tr.insertCell();
      if (frameTerms.length && r.url) {
        const hits = matchingFrames(r, frameTerms);
        const a = document.createElement("a"); a.className = "playlist";
        a.href = `${r.url}#frame=${hits[0]}&playlist=${hits.join(",")}`; a.textContent = `▶ ${hits.length} frames`;
        a.dataset.frames = hits.join(","); play.appendChild(a);
      }
      if ((r.missing || []).length) tr.classList.add("incomplete");
    }
    $("count").textContent = `${shown.length} of ${rows.length}`;
    totals(shown, frameTerms);
    for (const th of $("sequences").tHead.rows[0].cells) {
      th.classList.toggle("sorted-asc", th.dataset.key === sortKey && sortDir > 0);
      th.classList.toggle("sorted-desc", th.dataset.key === sortKey && sortDir < 0);
    }
  }

  for (const th of $("sequences").tHead.rows[0].cells) {
    th.addEventListener("click", () => {
      sortDir = th.dataset.key === sortKey ? -sortDir : 1;
      sortKey = th.dataset.key;
      draw();
    });
  }
  $("filter").addEventListener("input", draw);
  $("split").addEventListener("change", draw);
  const params = new URLSearchParams(location.hash.slice(1));
  if (params.get("filter")) $("filter").value = params.get("filter");
  draw();
})();
