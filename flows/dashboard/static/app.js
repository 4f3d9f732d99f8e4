// The dashboard's little JavaScript: start runs from the dataset page's buttons, follow a run by
// polling /api/datasets/<name> until it ends, scrub a clip's frames, and point the Rerun
// viewer's iframe at the clip's recording (on this page's host, so it also works remotely).
"use strict";

const MARKS = { done: "✓", failed: "✗", pending: "·" };

function $(sel, el = document) { return el.querySelector(sel); }

async function postJSON(url) {
  const r = await fetch(url, { method: "POST", headers: { "Accept": "application/json" } });
  const body = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(body.error || `${r.status} ${r.statusText}`);
  return body;
}

function showRun(run) {
  const state = $("#run-state"), link = $("#run-link"), msg = $("#run-message");
  if (!state) return;
  state.textContent = run ? run.state : "none from the dashboard yet";
  state.className = "state " + (run ? run.state_type.toLowerCase() : "");
  if (run && run.url) { link.href = run.url; link.hidden = false; }
  if (msg) msg.textContent = run ? (run.message || run.error || "") : "";
}

function showDataset(d) {
  const p = $("#progress"), pt = $("#progress-text");
  if (d.progress && p) {
    p.max = d.progress.total_steps || 1; p.value = d.progress.finished_steps;
    pt.textContent = `${d.progress.finished_steps} / ${d.progress.total_steps} steps`;
  }
  for (const [k, n] of Object.entries(d.clip_states || {})) {
    const b = document.querySelector(`#states [data-count="${k}"]`);
    if (b) b.textContent = `${n} ${k}`;
  }
  let unknownClip = false;
  for (const [cid, c] of Object.entries(d.clips || {})) {
    const row = document.querySelector(`#clips tr[data-clip="${CSS.escape(cid)}"]`);
    if (!row) { unknownClip = true; continue; }
    const st = $('[data-cell="state"]', row);
    st.textContent = c.state; st.className = "state " + c.state;
    for (const [s, v] of Object.entries(c.steps)) {
      const cell = $(`[data-step="${s}"]`, row);
      if (cell) { cell.textContent = MARKS[v.status] || v.status; cell.className = "mark " + v.status; }
    }
  }
  return unknownClip;
}

function follow(name) {
  const section = $("#run");
  let seenActive = section.dataset.final === "false";
  let misses = 0;
  const tick = async () => {
    let d;
    try {
      const r = await fetch(`/api/datasets/${encodeURIComponent(name)}`);
      d = await r.json();
    } catch (e) { setTimeout(tick, 2000); return; }
    showRun(d.run);
    const grew = d.exists ? showDataset(d) : false;
    const active = d.run && !d.run.final;
    if (active) seenActive = true;
    // The page is server-rendered: reload it once to show new clips, failures and settings.
    if (grew || (d.exists && $("#clips") === null)) { location.reload(); return; }
    if (seenActive && d.run && d.run.final) { section.dataset.final = "true"; location.reload(); return; }
    // A run just created may not be visible for a moment: keep polling a while.
    if (!active && !seenActive && ++misses > 10) return;
    setTimeout(tick, 1500);
  };
  tick();
}

function setupDataset() {
  const section = $("#run");
  if (!section) return;
  const name = section.dataset.dataset;
  for (const id of ["resume", "retry-failed"]) {
    const b = document.getElementById(id);
    if (!b) continue;
    b.addEventListener("click", async () => {
      const err = $("#action-error");
      err.hidden = true;
      b.disabled = true;
      try {
        const run = await postJSON(b.dataset.action);
        showRun(run);
        section.dataset.final = "false";
        follow(name);
      } catch (e) {
        err.textContent = e.message; err.hidden = false;
      } finally {
        b.disabled = false;
      }
    });
  }
  const fresh = new URLSearchParams(location.search).has("run");
  if (section.dataset.final === "false" || fresh) follow(name);
}

function setupClip() {
  const scrub = $("#scrub");
  if (scrub) {
    const slider = $("#frame"), out = $("#frame-out"), base = scrub.dataset.base;
    slider.addEventListener("input", () => {
      out.textContent = slider.value;
      for (const kind of ["source", "composite"]) {
        const img = document.getElementById(`big-${kind}`);
        if (img) img.src = `${base}/${kind}/${slider.value}.jpg?w=480`;
      }
    });
  }
  const viewer = $("#viewer");
  if (viewer) {
    const rrd = `${location.origin}${viewer.dataset.rrd}`;
    const url = `${location.protocol}//${location.hostname}:${viewer.dataset.viewerPort}/?url=${encodeURIComponent(rrd)}&renderer=webgl`;
    viewer.src = url;
    const link = $("#viewer-link");
    if (link) link.href = url;
  }
}

// The clip page's Therblig boundary editor: move over the frames with the keyboard, mark the
// start and the end of the action and the dominant hand, save to the dataset's boundaries.json.
function setupBoundary() {
  const box = $("#boundary");
  if (!box) return;
  const n = parseInt(box.dataset.frames, 10) || 0, api = box.dataset.api;
  const st = { frame: 0, start: null, end: null, hand: null, clipHand: "", saved: true };
  const slider = $("#frame");
  const show = () => {
    $("#b-frame").textContent = st.frame;
    $("#b-start").textContent = st.start ?? "–";
    $("#b-end").textContent = st.end ?? "–";
    $("#b-hand").textContent = st.hand ? st.hand : `${st.clipHand} (clip)`;
    $("#b-state").textContent = st.saved ? (st.start === null ? "not set" : "saved") : "not saved (Enter saves)";
    const w = Math.max(n - 1, 1);
    const span = $("#bspan");
    if (st.start !== null && st.end !== null) {
      span.style.left = `${(100 * st.start) / w}%`; span.style.width = `${(100 * Math.max(st.end - st.start, 0.5)) / w}%`;
      span.hidden = false;
    } else span.hidden = true;
    $("#bcursor").style.left = `${(100 * st.frame) / w}%`;
    for (const img of box.querySelectorAll("#bstrip img")) {
      const t = parseInt(img.dataset.t, 10);
      img.classList.toggle("inside", st.start !== null && st.end !== null && t >= st.start && t <= st.end);
      img.classList.toggle("current", t === st.frame);
    }
  };
  const goto = (t) => {
    st.frame = Math.min(Math.max(t, 0), Math.max(n - 1, 0));
    if (slider) { slider.value = st.frame; slider.dispatchEvent(new Event("input")); }
    show();
  };
  const load = (b) => {
    st.clipHand = b.hand || "";
    const x = b.boundary;
    st.start = x ? x.start : null; st.end = x ? x.end : null; st.hand = x ? x.hand : null; st.saved = true;
    show();
  };
  const fail = (msg) => { const e = $("#b-error"); e.textContent = msg; e.hidden = !msg; };
  const send = async (body) => {
    fail("");
    try {
      const r = await fetch(api, { method: "POST", headers: { "Content-Type": "application/json", "Accept": "application/json" },
                                   body: JSON.stringify(body) });
      const out = await r.json().catch(() => ({}));
      if (!r.ok) throw new Error(out.error || out.detail || `${r.status} ${r.statusText}`);
      load(out);
    } catch (e) { fail(e.message); }
  };
  const save = () => {
    if (st.start === null || st.end === null) { fail("set the start (S) and the end (E) first"); return; }
    send({ start: st.start, end: st.end, hand: st.hand });
  };
  box.addEventListener("keydown", (ev) => {
    const k = ev.key, step = ev.shiftKey ? 10 : 1;
    const mark = () => { st.saved = false; show(); };
    if (k === "ArrowRight") goto(st.frame + step);
    else if (k === "ArrowLeft") goto(st.frame - step);
    else if (k === "Home") goto(0);
    else if (k === "End") goto(n - 1);
    else if (k === "s" || k === "S" || k === "[") { st.start = st.frame; if (st.end !== null && st.end < st.start) st.end = st.start; mark(); }
    else if (k === "e" || k === "E" || k === "]") { st.end = st.frame; if (st.start === null || st.start > st.end) st.start = st.start === null ? 0 : st.end; mark(); }
    else if (k === "l" || k === "L") { st.hand = "left"; mark(); }
    else if (k === "r" || k === "R") { st.hand = "right"; mark(); }
    else if (k === "c" || k === "C") { st.hand = null; mark(); }
    else if (k === "Enter") save();
    else return;
    ev.preventDefault();
  });
  for (const img of box.querySelectorAll("#bstrip img")) {
    img.addEventListener("click", () => { goto(parseInt(img.dataset.t, 10)); box.focus(); });
  }
  if (slider) slider.addEventListener("input", () => { st.frame = parseInt(slider.value, 10); show(); });
  $("#b-save").addEventListener("click", save);
  $("#b-clear").addEventListener("click", () => send({ clear: true }));
  fetch(api).then((r) => r.json()).then(load).catch((e) => fail(e.message));
}

document.addEventListener("DOMContentLoaded", () => { setupDataset(); setupClip(); setupBoundary(); });
