// The labelling page: fetch a pair, play both clips in step, send answers, undo.
"use strict";
const $ = (id) => document.getElementById(id);
const left = $("left-video"), right = $("right-video");
let annotator = localStorage.getItem("pbrl-annotator") || "";
let pair = null, busy = false, pollTimer = null, undoAfter = false, lastOk = "";

function nonce() {
  if (window.crypto && crypto.randomUUID) return crypto.randomUUID();
  const b = new Uint8Array(16); crypto.getRandomValues(b);
  return Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
}

function say(text, error = false) {
  const s = $("status"); s.textContent = text; s.className = error ? "error" : "";
  if (!error) lastOk = text;
}

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  const res = await fetch(path, { credentials: "same-origin", ...opts });
  const data = await res.json().catch(() => ({ error: res.statusText }));
  if (!res.ok) throw new Error(data.error || res.statusText);
  return data;
}

function showProgress(p, training) {
  $("progress").textContent =
    `Round ${p.round}: ${p.labelled_round} / ${p.asked_round} labelled · ` +
    `total ${p.labelled_total} / ${p.asked_total} · ${annotator}: ${p.mine ?? 0}` +
    (p.failed ? ` · ${p.failed} could not be rendered and are never shown` : "");
  const t = $("training");
  const failure = training && training.render_error ? ` Last render error: ${training.render_error}.` : "";
  if (training && training.waiting) {
    t.textContent = "Training is waiting for your labels." + failure; t.className = "waiting";
  } else {
    t.textContent = (training && training.state ? training.state : "") + failure; t.className = "";
  }
}

function setButtons(enabled) {
  for (const b of document.querySelectorAll("#buttons button[data-choice]")) {
    b.disabled = !enabled;
  }
}

async function loadNext() {
  clearTimeout(pollTimer);
  const data = await api(`/api/next?annotator=${encodeURIComponent(annotator)}`);
  showProgress(data.progress, data.training);
  if (!data.pair) {
    pair = null; setButtons(false); delete $("pair").dataset.key;
    left.removeAttribute("src"); right.removeAttribute("src"); left.load(); right.load();
    $("info").textContent = "No pair is waiting; this page checks again every 2 seconds.";
    pollTimer = setTimeout(() => nextAfter(lastOk), 2000);  // keeps the last confirmation
    return;
  }
  if (pair && pair.key === data.pair.key) return;
  pair = data.pair;
  const info = pair.info || {};
  $("info").textContent = `Pair ${pair.key.slice(0, 8)} · round ${pair.round} · ` +
    `${info.steps ?? "?"} steps` + (info.note ? ` · ${info.note}` : "");
  left.src = pair.videos[0]; right.src = pair.videos[1];
  left.currentTime = 0; right.currentTime = 0;
  setButtons(true);
  $("pair").dataset.key = pair.key;
  // Not awaited: a clip that is slow to start must not hold the keys back.
  left.play().catch(() => {}); right.play().catch(() => {});
}

// Keep the right clip on the left clip's clock; both loop together.
function sync() {
  if (!pair) return;
  const fps = (pair.info && pair.info.fps) || 20;
  const steps = (pair.info && pair.info.steps) || 0;
  if (!right.seeking && Math.abs(right.currentTime - left.currentTime) > 0.15) {
    right.currentTime = left.currentTime;
  }
  const k = Math.min(steps, Math.floor(left.currentTime * fps) + 1);
  $("left-step").textContent = `step ${k} / ${steps}`;
  $("right-step").textContent = `step ${k} / ${steps}`;
}
left.addEventListener("timeupdate", sync);
left.addEventListener("seeked", () => { right.currentTime = left.currentTime; });

// Fetch the next pair once `done` (what the server confirmed) is shown. A failure to fetch never
// takes the confirmation back: it is said beside it, and the fetch is tried again every 2 s.
async function nextAfter(done, doneIsError = false, retried = false) {
  try {
    await loadNext();
    if (retried) say(done, doneIsError);
  } catch (e) {
    say(`${done} Could not fetch the next pair (${e.message}); trying again in 2 seconds.`.trim(),
      true);
    clearTimeout(pollTimer);
    pollTimer = setTimeout(() => nextAfter(done, doneIsError, true), 2000);
  }
}

async function answer(choice) {
  if (busy || !pair) return;
  busy = true; setButtons(false); say("Saving…");
  delete $("pair").dataset.key;
  try {
    let data;
    try {
      data = await api("/api/label", { pair: pair.key, choice, annotator, nonce: nonce() });
    } catch (e) {
      say(`Not saved: ${e.message}`, true); setButtons(true);
      if (/already labelled|being labelled|no pair/.test(e.message)) {
        pair = null; await nextAfter(`Not saved: ${e.message}`, true);
      }
      return;
    }
    const done = `Saved: ${choice}.`;
    say(done);
    showProgress(data.progress, null);
    pair = null;
    await nextAfter(done);
  } finally {
    busy = false;
    if (undoAfter) { undoAfter = false; undo(); }
  }
}

async function undo() {
  if (busy) { undoAfter = true; return; }  // U pressed while an answer is being sent
  busy = true; say("Undoing…");
  delete $("pair").dataset.key;
  try {
    let data;
    try {
      data = await api("/api/undo", { annotator, nonce: nonce() });
    } catch (e) { say(`Not undone: ${e.message}`, true); return; }
    const done = `Undone: your ${data.undone.choice} on pair ${data.undone.key.slice(0, 8)}.`;
    say(done);
    pair = null;
    await nextAfter(done);
  } finally { busy = false; }
}

for (const b of document.querySelectorAll("#buttons button[data-choice]")) {
  b.addEventListener("click", () => answer(b.dataset.choice));
}
$("btn-undo").addEventListener("click", undo);
document.addEventListener("keydown", (ev) => {
  if (ev.target instanceof HTMLInputElement || $("main").hidden) return;
  const keys = { ArrowLeft: "left", ArrowRight: "right", ArrowDown: "equal", s: "skip", S: "skip" };
  if (ev.key in keys) { ev.preventDefault(); answer(keys[ev.key]); }
  else if (ev.key === "u" || ev.key === "U") { ev.preventDefault(); undo(); }
});

function start(name) {
  annotator = name; localStorage.setItem("pbrl-annotator", name);
  $("annotator").value = name; $("main").hidden = false;
  nextAfter("");
}
$("who").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const name = $("annotator").value.trim();
  if (!name) return;
  start(name);
  $("annotator").blur();  // Enter in the name field: the keys answer from now on
});
// The token came in the URL; the server keeps it in a cookie, so drop it from the address bar.
if (location.search.includes("token=")) history.replaceState(null, "", location.pathname);
if (annotator) start(annotator);
