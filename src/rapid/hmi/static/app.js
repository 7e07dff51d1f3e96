// RAPID operator console: the views arrive pushed by the console (Server-Sent Events on
// /api/stream); the page acts only through the API: the operator channel (answers), the run
// control, the safety policy (confirmations), the step review and the agent's chat.
"use strict";

const MAX_EVENTS = 300;
// the operator token, when the console requires one: given once as ?token=..., kept for the tab
const TOKEN = (() => {
  const params = new URLSearchParams(location.search);
  const t = params.get("token");
  if (t) {
    sessionStorage.setItem("rapid-token", t);
    params.delete("token");
    history.replaceState(null, "", location.pathname + (params.size ? `?${params}` : "") + location.hash);
  }
  return sessionStorage.getItem("rapid-token");
})();
const S = {};  // the latest of each view
let lastSeq = null;
const rendered = {};  // what each table shows now: re-rendered only when it changes
function changed(key, data) {
  const text = JSON.stringify(data);
  if (rendered[key] === text) return false;
  rendered[key] = text;
  return true;
}
let partsStep = "";
const answeredIds = new Set();  // answered here: a view that still lists them must not revive them
const $ = (id) => document.getElementById(id);
// who is at the console: sent with answers, confirmations and review actions
const operatorName = () => $("operator-name").value.trim();
$("operator-name").value = sessionStorage.getItem("rapid-operator") || "";
$("operator-name").addEventListener("change", () => {
  sessionStorage.setItem("rapid-operator", operatorName());
});

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k === "dataset") Object.assign(e.dataset, v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

async function api(path, body) {
  const headers = TOKEN ? { Authorization: `Bearer ${TOKEN}` } : {};
  const init = body === undefined ? { headers } : {
    method: "POST", headers: { ...headers, "Content-Type": "application/json" },
    body: JSON.stringify(body),
  };
  const r = await fetch(path, init);
  const data = await r.json();
  if (!r.ok) throw new Error(data.error || `${r.status} ${r.statusText}`);
  return data;
}

function showError(err) {
  const box = $("error");
  if (err) { box.textContent = String(err.message || err); box.hidden = false; }
  else box.hidden = true;
}

// ---- status, steps -------------------------------------------------------------------------
function fmt(x, digits = 1) { return x === null || x === undefined ? "–" : Number(x).toFixed(digits); }

function renderStatus(s) {
  S.status = s;
  $("plan-name").textContent = `${s.plan.name} (${s.plan.id})`;
  $("run-status").textContent = s.run ? `#${s.run.id} ${s.run.status}` : "none";
  $("run-sim").textContent = s.run ? `${fmt(s.run.sim_time_s, 0)} s` : "–";
  const ctl = s.control;
  $("control-state").textContent = ctl.attached ? ctl.state : "view only";
  $("btn-pause").disabled = !ctl.attached || ctl.state !== "running";
  $("btn-resume").disabled = !ctl.attached || ctl.state !== "paused";
  $("btn-stop").disabled = !ctl.attached || ctl.state === "stopped";
  if (s.error) showError(`console: ${s.error}`);
  if (changed("steps", [s.steps, s.safety])) {
    const body = $("steps").tBodies[0];
    body.replaceChildren(...s.steps.map((st) => {
      const c = st.counts;
      const total = Object.values(c).reduce((a, b) => a + b, 0);
      const removed = c.removed || 0;
      const pending = c.pending || 0;
      const pct = total ? (100 * removed) / total : 0;
      const t = st.times || {};
      return el("tr", { dataset: { step: st.id } },
        el("td", {}, st.id), el("td", {}, st.name), el("td", {}, st.actor),
        el("td", {}, st.hazards.join(", ")),
        el("td", { class: "confirmed" }, confirmationCell(st, s.safety.attached)),
        el("td", {}, el("div", { class: "bar", title: `${removed} of ${total}` },
          el("div", { style: `width:${pct.toFixed(1)}%` }))),
        el("td", { class: "num pending" }, pending), el("td", { class: "num removed" }, removed),
        el("td", { class: "num" }, total - removed - pending),
        el("td", { class: "num wall" }, fmt(t.wall_s)), el("td", { class: "num sim" }, fmt(t.sim_s)));
    }));
    const sel = $("parts-step");
    if (sel.options.length === 1) {
      for (const st of s.steps) sel.append(el("option", { value: st.id }, `${st.id} ${st.name}`));
    }
    const plan = $("events-plan");
    if (plan.options.length === 1) plan.append(el("option", { value: s.plan.id }, s.plan.id));
  }
  $("chat-model").textContent = s.chat.attached ? (S.chat ? S.chat.model : "") : "not attached";
}

// a hazardous step: who confirmed it, or a button to confirm it (the robot waits for it)
function confirmationCell(st, attached) {
  if (!st.hazards.length) return "–";
  if (st.confirmation) return `by ${st.confirmation.operator}`;
  if (!attached) return "no";
  const button = el("button", { class: "confirm-step" }, "Confirm");
  button.addEventListener("click", async () => {
    const name = operatorName();
    if (!name) { showError("enter your name (operator) first"); return; }
    if (!confirm(`Step ${st.id}: are ${st.hazards.join(", ")} under control (pack isolated, PPE on)?`)) return;
    try { await api(`/api/steps/${encodeURIComponent(st.id)}/confirm`, { operator: name }); showError(null); }
    catch (err) { showError(err); }
  });
  return button;
}

// ---- operator requests --------------------------------------------------------------------
function renderRequests(r) {
  const list = $("requests");
  const open = new Set(r.pending.map((q) => String(q.id)));
  for (const li of [...list.children]) if (!open.has(li.dataset.id)) li.remove();
  for (const q of r.pending) {
    if (answeredIds.has(q.id)) continue;
    if (list.querySelector(`[data-id="${q.id}"]`)) continue;  // keep what is being typed
    const input = el("input", { class: "answer-text", placeholder: "or say what happened" });
    const done = el("button", { class: "primary answer-done" }, "Done");
    const send = el("button", { class: "answer-send" }, "Send");
    const hv = q.confirmation;  // a hazardous step's confirmation: recorded under the name
    const item = el("li", { class: hv ? "request hazard" : "request", dataset: { id: String(q.id) } },
      el("div", { class: "instruction" }, q.instruction), done, " ", input, " ", send);
    const reply = async (text) => {
      const name = operatorName();
      if (hv && !name) { showError("enter your name (operator) first: a confirmation is recorded with it"); return; }
      done.disabled = send.disabled = true;
      try {
        await api(`/api/requests/${q.id}`, name ? { answer: text, operator: name } : { answer: text });
        answeredIds.add(q.id);
        item.remove();
        showError(null);
      }
      catch (err) { showError(err); done.disabled = send.disabled = false; }
    };
    done.addEventListener("click", () => reply(hv ? "yes" : "done"));
    if (hv) done.textContent = "Confirm (yes)";
    send.addEventListener("click", () => reply(input.value));
    list.append(item);
  }
  const n = r.pending.filter((q) => !answeredIds.has(q.id)).length;
  $("requests-count").textContent = n;
  $("requests-count").classList.toggle("hot", n > 0);
  $("requests-none").hidden = n > 0;
  if (!r.attached) $("requests-none").textContent = "No operator channel (view only).";
  $("answered").replaceChildren(...r.answered.slice().reverse().map(
    (q) => el("li", {}, `${q.instruction} → ${q.answer}${q.operator ? ` (${q.operator})` : ""}`)));
}

// ---- events -------------------------------------------------------------------------------
const eventFilter = () => ({ run: $("events-run").value, plan: $("events-plan").value,
                             kind: $("events-kind").value.trim() });
function eventShown(e) {
  const f = eventFilter();
  if (f.run && String(e.run_id) !== f.run) return false;
  if (f.plan && e.plan_id !== f.plan) return false;
  if (f.kind && !(e.kind === f.kind || (f.kind.endsWith(".") && e.kind.startsWith(f.kind)))) return false;
  return true;
}
function eventItem(e) {
  const when = new Date(e.ts * 1000).toLocaleTimeString();
  return el("li", { dataset: { seq: String(e.seq), kind: e.kind } },
    `${when} `, el("span", { class: "kind" }, e.kind),
    e.part_id ? ` ${e.part_id}` : "", e.actor ? ` (${e.actor})` : "",
    e.run_id !== null ? el("span", { class: "muted" }, ` run ${e.run_id}`) : "");
}
function renderEvents(events) {
  const list = $("events");
  for (const e of events) {
    if (lastSeq !== null && e.seq <= lastSeq) continue;  // already shown
    if (eventShown(e)) list.prepend(eventItem(e));
  }
  while (list.children.length > MAX_EVENTS) list.lastChild.remove();
  if (events.length) lastSeq = Math.max(lastSeq || 0, events[events.length - 1].seq);
}
async function reloadEvents() {
  const f = eventFilter();
  const q = new URLSearchParams({ limit: String(MAX_EVENTS) });
  if (f.run) q.set("run", f.run);
  if (f.plan) q.set("plan", f.plan);
  if (f.kind) q.set("kind", f.kind);
  try {
    const data = await api(`/api/events?${q}`);
    $("events").replaceChildren(...data.events.slice().reverse().map(eventItem));
    lastSeq = Math.max(lastSeq || 0, data.last_seq);
  } catch (err) { showError(err); }
}
for (const id of ["events-run", "events-plan"]) $(id).addEventListener("change", reloadEvents);
$("events-kind").addEventListener("change", reloadEvents);

// ---- parts --------------------------------------------------------------------------------
function renderParts(data) {
  S.parts = data.parts;
  const shown = data.parts.filter((p) => !partsStep || p.step === partsStep);
  if (changed("parts", [partsStep, shown])) {
    $("parts").tBodies[0].replaceChildren(...shown.map((p) => el("tr", { dataset: { part: p.id } },
      el("td", {}, p.id), el("td", {}, p.step), el("td", {}, p.label),
      el("td", { class: `state state-${p.state}` }, p.state), el("td", { class: "num" }, p.attempts),
      el("td", {}, p.source), el("td", { class: "by" }, p.removed_by || ""))));
  }
  Views.renderMap(S);
  Views.renderReview(S);
}
$("parts-step").addEventListener("change", (e) => { partsStep = e.target.value; if (S.parts) renderParts({ parts: S.parts }); });

// ---- control ------------------------------------------------------------------------------
async function control(action) {
  try { await api("/api/control", { action }); showError(null); }
  catch (err) { showError(err); }
}
$("btn-pause").addEventListener("click", () => control("pause"));
$("btn-resume").addEventListener("click", () => control("resume"));
$("btn-stop").addEventListener("click", () => {
  if (confirm("Stop the run? The current motion ends at once.")) control("stop");
});

// ---- the stream ---------------------------------------------------------------------------
const HANDLERS = {
  status: renderStatus,
  parts: renderParts,
  requests: renderRequests,
  review: (v) => { S.review = v; Views.renderReview(S); },
  detections: (v) => { S.detections = v; Views.renderCamera(S); Views.renderMap(S); },
  camera: (v) => { S.camera = v; Views.renderCamera(S); },
  current: (v) => { S.current = v; Views.renderCurrent(S); },
  runs: (v) => { S.runs = v; Views.renderRuns(S); },
  chat: (v) => { S.chat = v; Views.renderChat(S); },
  events: renderEvents,
};

function connect() {
  const q = new URLSearchParams();
  if (TOKEN) q.set("token", TOKEN);
  if (lastSeq !== null) q.set("since", String(lastSeq));
  const source = new EventSource(`/api/stream${q.size ? `?${q}` : ""}`);
  for (const [name, fn] of Object.entries(HANDLERS)) {
    source.addEventListener(name, (msg) => {
      try { fn(JSON.parse(msg.data)); } catch (err) { showError(err); }
    });
  }
  source.addEventListener("open", () => { $("live-state").textContent = "on"; });
  source.addEventListener("error", async () => {
    $("live-state").textContent = "reconnecting";
    if (source.readyState === EventSource.CLOSED) {
      // refused (a missing token, a foreign origin): say why, and try again a little later
      try { await api("/api/status"); } catch (err) { showError(err); }
      setTimeout(connect, 2000);
    }
  });
}

async function start() {
  try {
    const [status, events] = await Promise.all([api("/api/status"), api(`/api/events?limit=100`)]);
    renderStatus(status);
    renderEvents(events.events);
    lastSeq = events.last_seq;
    showError(null);
  } catch (err) {
    showError(err);
  }
  connect();
}
Views.init({ api, el, $, S, operatorName, showError, changed });
start();
