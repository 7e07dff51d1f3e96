// RAPID console views: the cover map (SVG), the camera frame with its detections, the
// nut-runner current, the step review, the agent chat, the runs and the report.
"use strict";

const Views = (() => {
  let K = null;  // the page's helpers (api, el, $, S, operatorName, showError, changed)
  const SVG = "http://www.w3.org/2000/svg";
  const COLOURS = {
    robot: "#2ea043", robot_retry: "#aac828", operator: "#286edc", failed: "#d22828",
    needs_human: "#e08a00", attempting: "#f5d000", skipped: "#8a6bbf", pending: "#969696",
  };
  const LEGEND = {
    robot: "robot, first try", robot_retry: "robot, after retries", operator: "operator",
    attempting: "attempting", failed: "failed", needs_human: "handed to the operator",
    skipped: "set aside", pending: "pending",
  };
  let mode = null;  // review click mode: "reject" | "add" | null
  let selectedPart = null;
  let shownAttempt = null;  // null: follow the attempt in progress

  function svg(tag, attrs = {}, ...children) {
    const e = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (k === "dataset") Object.assign(e.dataset, v);
      else e.setAttribute(k, v);
    }
    for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
    return e;
  }

  function colourKey(p) {
    if (p.state === "removed") return p.removed_by || "robot";
    return COLOURS[p.state] ? p.state : "pending";
  }

  function operatorOrComplain() {
    const name = K.operatorName();
    if (!name) K.showError("enter your name (operator) first: the action is recorded with it");
    return name;
  }
  function reason(fallback) {
    return K.$("review-reason").value.trim() || fallback;
  }

  // ---- the cover map ------------------------------------------------------------------------
  const MAP = { w: 1000, h: 600, pad: 20 };
  function mapScale(size) {
    const [L, W] = size;
    const s = Math.min((MAP.w - 2 * MAP.pad) / L, (MAP.h - 2 * MAP.pad) / W);
    return {
      s, L, W,
      x: (xb) => MAP.pad + (xb + L / 2) * s,
      y: (yb) => MAP.pad + (W / 2 - yb) * s,
      inv: (px, py) => [(px - MAP.pad) / s - L / 2, W / 2 - (py - MAP.pad) / s],
    };
  }

  function renderMap(S) {
    if (!S.status || !S.parts) return;
    const review = S.review && S.review.pending;
    const key = [S.parts, review, selectedPart, mode, (S.detections || {}).detections];
    if (!K.changed("map", key)) return;
    const map = K.$("cover-map");
    const m = mapScale(S.status.plan.pack_size_m);
    const kids = [svg("rect", { x: m.x(-m.L / 2), y: m.y(m.W / 2), width: m.L * m.s, height: m.W * m.s,
                                 class: "pack-outline", rx: 6 })];
    const reviewing = review ? new Set(review.part_ids) : new Set();
    for (const p of S.parts) {
      if (!p.fastener || !p.position_battery_m) continue;
      const [xb, yb] = p.position_battery_m;
      const k = colourKey(p);
      const c = svg("circle", {
        cx: m.x(xb).toFixed(1), cy: m.y(yb).toFixed(1), r: reviewing.has(p.id) ? 9 : 6,
        fill: COLOURS[k], class: `fastener who-${k} state-${p.state}${p.id === selectedPart ? " selected" : ""}${reviewing.has(p.id) ? " in-review" : ""}`,
        dataset: { part: p.id, state: p.state, who: p.removed_by || "", step: p.step },
      }, svg("title", {}, `${p.id} (${p.label}): ${p.state}${p.removed_by ? `, by ${LEGEND[p.removed_by]}` : ""}`));
      c.addEventListener("click", (ev) => { ev.stopPropagation(); onFastener(p); });
      kids.push(c);
    }
    map.replaceChildren(...kids);
    K.$("map-legend").replaceChildren(...Object.entries(LEGEND).map(([k, label]) =>
      K.el("span", { class: "key" }, K.el("i", { style: `background:${COLOURS[k]}` }), label)));
  }

  async function onFastener(p) {
    if (mode === "reject") {
      const det = ((S().detections || {}).detections || []).find((d) => d.part_id === p.id && !d.rejected);
      if (!det) { K.showError(`no detection matched to ${p.id} to reject`); return; }
      await rejectDetection(det.id);
      return;
    }
    selectedPart = p.id;
    renderMap(S());
    await showPart(p.id);
  }

  async function showPart(id) {
    try {
      const d = await K.api(`/api/parts/${encodeURIComponent(id)}`);
      const p = d.part;
      const box = K.$("part-detail");
      box.replaceChildren(
        K.el("h3", {}, p.id),
        K.el("p", {}, `${p.label} · ${p.kind} · step ${p.step} · `,
          K.el("strong", { class: `state-${p.state}` }, p.state),
          p.removed_by ? ` by ${LEGEND[p.removed_by]}` : "", ` · ${p.attempts} attempt(s) · source ${p.source}`),
        K.el("ol", { class: "history" }, ...d.history.map((e) => K.el("li", { dataset: { kind: e.kind } },
          `${new Date(e.ts * 1000).toLocaleTimeString()} `, K.el("span", { class: "kind" }, e.kind),
          e.actor ? ` (${e.actor})` : "",
          e.data && e.data.reason ? ` — ${e.data.reason}` : "",
          e.data && e.data.signature ? ` [${e.data.signature}]` : ""))),
        ...d.attempts.map((a) => {
          const b = K.el("button", { class: "show-attempt", dataset: { n: String(a.n) } },
            `attempt ${a.n}: ${a.signature || a.outcome || (a.ended_at ? "ended" : "in progress")}`);
          b.addEventListener("click", () => showAttempt(a.n));
          return b;
        }));
      K.showError(null);
    } catch (err) { K.showError(err); }
  }

  function mapClick(ev) {
    if (mode !== "add" || !S().status) return;
    const map = K.$("cover-map");
    const pt = map.createSVGPoint();
    pt.x = ev.clientX; pt.y = ev.clientY;
    const loc = pt.matrixTransform(map.getScreenCTM().inverse());
    const [xb, yb] = mapScale(S().status.plan.pack_size_m).inv(loc.x, loc.y);
    addFastener({ position: [Number(xb.toFixed(4)), Number(yb.toFixed(4))] });
  }

  // ---- the camera ---------------------------------------------------------------------------
  function renderCamera(S) {
    const cam = S.camera;
    const img = K.$("camera-frame");
    if (!cam || !cam.frame) {
      K.$("camera-info").textContent = cam && cam.attached ? "no frame yet" : "no device recording attached";
      return;
    }
    const f = cam.frame;
    K.$("camera-info").textContent = `frame ${f.index} at ${f.t_s.toFixed(1)} s (cell clock)`;
    if (img.dataset.index !== String(f.index)) {
      img.dataset.index = String(f.index);
      fetchFrame(img, f.index);
    }
    const overlay = K.$("camera-overlay");
    overlay.setAttribute("viewBox", `0 0 ${f.width} ${f.height}`);
    const dets = (S.detections || {}).detections || [];
    if (!K.changed("camera-dets", [dets, f.index, mode])) return;
    const kids = [];
    for (const d of dets) {
      if (!d.uv) continue;
      const [u0, v0, u1, v1] = d.box_uv || [d.uv[0] - 8, d.uv[1] - 8, d.uv[0] + 8, d.uv[1] + 8];
      const g = svg("g", { class: `detection${d.rejected ? " rejected" : ""}`, dataset: { detection: String(d.id), part: d.part_id || "" } },
        svg("rect", { x: u0.toFixed(1), y: v0.toFixed(1), width: Math.max(4, u1 - u0).toFixed(1), height: Math.max(4, v1 - v0).toFixed(1) }),
        svg("text", { x: u0.toFixed(1), y: (v0 - 3).toFixed(1) }, `${d.part_id || d.label} ${(d.score * 100).toFixed(0)}%`),
        svg("title", {}, `detection ${d.id}: ${d.label} ${d.score.toFixed(2)}${d.part_id ? ` -> ${d.part_id}` : " (unmatched)"}${d.rejected ? " (rejected)" : ""}`));
      g.addEventListener("click", (ev) => {
        ev.stopPropagation();
        if (mode === "reject" && !d.rejected) rejectDetection(d.id);
        else if (d.part_id) showPart(d.part_id);
      });
      kids.push(g);
    }
    overlay.replaceChildren(...kids);
  }

  async function fetchFrame(img, index) {
    // fetched with the token header (an <img src> cannot send it)
    try {
      const r = await fetch(`/api/camera/frame.jpg?i=${index}`, { headers: K.tokenHeaders() });
      if (!r.ok) return;
      const url = URL.createObjectURL(await r.blob());
      const old = img.src;
      img.src = url;
      img.hidden = false;
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    } catch (err) { K.showError(err); }
  }

  function cameraClick(ev) {
    if (mode !== "add" || !S().camera || !S().camera.frame) return;
    const overlay = K.$("camera-overlay");
    const pt = overlay.createSVGPoint();
    pt.x = ev.clientX; pt.y = ev.clientY;
    const loc = pt.matrixTransform(overlay.getScreenCTM().inverse());
    addFastener({ pixel: [Number(loc.x.toFixed(1)), Number(loc.y.toFixed(1))] });
  }

  // ---- the nut-runner current ---------------------------------------------------------------
  function plotTrace(trace, title) {
    const plot = K.$("current-plot");
    const W = 600, H = 220, P = 34;
    const kids = [svg("rect", { x: P, y: 8, width: W - P - 8, height: H - P - 8, class: "plot-frame" })];
    if (!trace || !trace.t_s || !trace.t_s.length) {
      kids.push(svg("text", { x: W / 2, y: H / 2, "text-anchor": "middle", class: "muted" },
        trace ? "no samples" : "no device recording attached"));
      plot.replaceChildren(...kids);
      return;
    }
    const t = trace.t_s, i = trace.current_a;
    const tmax = Math.max(1e-3, t[t.length - 1]), imax = Math.max(1, ...i) * 1.1;
    const x = (v) => P + (v / tmax) * (W - P - 8), y = (v) => H - P - (v / imax) * (H - P - 16);
    const d = t.map((tv, k) => `${k ? "L" : "M"}${x(tv).toFixed(1)},${y(i[k]).toFixed(1)}`).join("");
    kids.push(svg("path", { d, class: "trace" }));
    for (const frac of [0, 0.5, 1]) {
      kids.push(svg("text", { x: x(frac * tmax), y: H - P + 14, "text-anchor": "middle", class: "axis" }, `${(frac * tmax).toFixed(1)} s`));
      kids.push(svg("text", { x: P - 4, y: y(frac * imax / 1.1) + 4, "text-anchor": "end", class: "axis" }, `${(frac * imax / 1.1).toFixed(0)} A`));
    }
    kids.push(svg("text", { x: P + 6, y: 22, class: "plot-title" }, title));
    plot.replaceChildren(...kids);
  }

  function attemptTitle(a) {
    return `attempt ${a.n}: ${a.part_id} (${a.plan_step || a.strategy})` +
      (a.ended_at ? ` — ${a.signature || a.outcome}` : " — in progress");
  }

  function renderCurrent(S) {
    const cur = S.current;
    if (!cur) return;
    const a = cur.in_progress;
    K.$("current-info").textContent = a ? `attempt ${a.n} on ${a.part_id} in progress` :
      (cur.attempts.length ? `${cur.attempts.length} attempt(s)` : "no attempt yet");
    if (shownAttempt === null) {
      const last = cur.attempts[cur.attempts.length - 1];
      if (cur.trace && last) plotTrace(cur.trace, attemptTitle(last));
      else plotTrace(cur.live ? { t_s: [] } : null, "");
    }
    if (!K.changed("attempts", cur.attempts)) return;
    K.$("attempts").tBodies[0].replaceChildren(...cur.attempts.slice(-30).reverse().map((x) => {
      const tr = K.el("tr", { dataset: { n: String(x.n), part: x.part_id, signature: x.signature || "" } },
        K.el("td", {}, x.n), K.el("td", {}, x.part_id), K.el("td", {}, x.plan_step || x.strategy),
        K.el("td", { class: "signature" }, x.signature || (x.ended_at ? "" : "…")),
        K.el("td", {}, x.outcome || ""), K.el("td", { class: "num" }, x.profile ? fmt(x.profile.peak_a) : ""));
      tr.addEventListener("click", () => showAttempt(x.n));
      return tr;
    }));
  }
  function fmt(v) { return v === null || v === undefined ? "" : Number(v).toFixed(1); }

  async function showAttempt(n) {
    try {
      const d = await K.api(`/api/attempts/${n}/trace`);
      shownAttempt = n;
      plotTrace(d.trace, attemptTitle(d.attempt));
      K.$("current-plot").dataset.attempt = String(n);
      K.$("current-plot").dataset.signature = d.attempt.signature || "";
    } catch (err) { K.showError(err); }
  }

  // ---- the review ---------------------------------------------------------------------------
  function setMode(m) {
    mode = mode === m ? null : m;
    for (const b of document.querySelectorAll("button.mode")) b.classList.toggle("on", b.dataset.mode === mode);
    K.$("review-mode-hint").textContent = mode === "reject" ? "click a detection (frame) or a fastener (map)" :
      mode === "add" ? "click the place on the map or on the frame" : "";
    document.body.dataset.mode = mode || "";
    renderMap(S());
    renderCamera(S());
  }

  function renderReview(S) {
    const r = S.review;
    if (!r) return;
    const p = r.pending;
    K.$("review-state").textContent = !r.attached ? "off" : p ? `step ${p.step_id} waiting` : "idle";
    K.$("review-state").classList.toggle("hot", !!p);
    K.$("review-none").hidden = !!p;
    K.$("review-none").textContent = r.attached ? "No robot step is waiting for approval." :
      "Robot steps start without review (run with --review to approve each one).";
    K.$("review-open").hidden = !p;
    if (p) {
      K.$("review-step").textContent = p.step_id;
      const parts = (S.parts || []).filter((x) => x.step === p.step_id && x.fastener);
      const todo = parts.filter((x) => !["removed", "skipped"].includes(x.state));
      K.$("review-count").textContent = String(todo.length);
      if (K.changed("review-parts", parts)) {
        K.$("review-parts").replaceChildren(...parts.map((x) => K.el("li", { dataset: { part: x.id, state: x.state } },
          `${x.id} (${x.label}, ${x.source}) `, K.el("span", { class: `state-${x.state}` }, x.state))));
      }
    }
    if (K.changed("operator-actions", r.operator_actions)) {
      K.$("operator-actions").replaceChildren(...r.operator_actions.slice().reverse().map((e) =>
        K.el("li", { dataset: { kind: e.kind } }, `${new Date(e.ts * 1000).toLocaleTimeString()} `,
          K.el("span", { class: "kind" }, e.kind), e.part_id ? ` ${e.part_id}` : "",
          ` by ${e.actor}`, e.data && e.data.reason ? ` — ${e.data.reason}` : "")));
    }
  }

  async function rejectDetection(id) {
    const name = operatorOrComplain();
    if (!name) return;
    try {
      await K.api("/api/review/reject", { detection_id: id, operator: name, reason: reason("false detection") });
      setMode(null);
      K.showError(null);
    } catch (err) { K.showError(err); }
  }

  async function addFastener(where) {
    const name = operatorOrComplain();
    const p = S().review && S().review.pending;
    if (!name) return;
    if (!p) { K.showError("no step is waiting for review"); return; }
    try {
      await K.api("/api/review/add", { step: p.step_id, ...where, operator: name, reason: reason("missed by the scan") });
      setMode(null);
      K.showError(null);
    } catch (err) { K.showError(err); }
  }

  async function decide(what) {
    const name = operatorOrComplain();
    const p = S().review && S().review.pending;
    if (!name || !p) return;
    const body = what === "approve" ? { operator: name } : { operator: name, reason: reason("declined by the operator") };
    try { await K.api(`/api/review/${encodeURIComponent(p.step_id)}/${what}`, body); K.showError(null); }
    catch (err) { K.showError(err); }
  }

  // ---- the agent ----------------------------------------------------------------------------
  function renderChat(S) {
    const c = S.chat;
    if (!c) return;
    K.$("chat-model").textContent = c.attached ? `model ${c.model}${c.busy ? " · working…" : ""}` : "not attached";
    K.$("chat-input").disabled = !c.attached || c.busy;
    K.$("chat-send").disabled = !c.attached || c.busy;
    K.$("chat-panel").dataset.busy = c.busy ? "1" : "";
    if (!K.changed("chat", c.messages)) return;
    const log = K.$("chat-log");
    log.replaceChildren(...c.messages.map((m) => {
      let body = m.text;
      if (m.role === "tool_call") body = `${m.text}(${JSON.stringify(m.data.arguments)})`;
      const li = K.el("li", { class: `msg ${m.role}`, dataset: { role: m.role, id: String(m.id) } },
        K.el("span", { class: "role" }, m.role.replace("_", " ")), " ", K.el("span", { class: "text" }, body));
      if (m.role === "agent" && m.data) {
        li.append(K.el("div", { class: "muted" }, `${m.data.state} · ${m.data.steps} steps · ${m.data.tool_calls} tool calls · ${m.data.wall_s} s`));
      }
      if (m.role === "reconciliation") {
        li.classList.add(m.data.ok ? "ok" : "bad");
        for (const d of m.data.discrepancies || []) li.append(K.el("div", {}, `${d.part_id}: ${d.kind}`));
      }
      return li;
    }));
    log.scrollTop = log.scrollHeight;
  }

  async function sendChat(ev) {
    ev.preventDefault();
    const text = K.$("chat-input").value.trim();
    if (!text) return;
    try {
      const name = K.operatorName();
      await K.api("/api/chat", name ? { instruction: text, operator: name } : { instruction: text });
      K.$("chat-input").value = "";
      K.showError(null);
    } catch (err) { K.showError(err); }
  }

  // ---- runs and reports ---------------------------------------------------------------------
  function renderRuns(S) {
    const v = S.runs;
    if (!v || !K.changed("runs", v)) return;
    K.$("runs").tBodies[0].replaceChildren(...v.runs.slice().reverse().map((r) => K.el("tr", { dataset: { run: String(r.id) } },
      K.el("td", {}, `#${r.id}`), K.el("td", {}, r.status),
      K.el("td", {}, new Date(r.started_at * 1000).toLocaleString()), K.el("td", { class: "num" }, fmt(r.sim_time_s)),
      K.el("td", { class: "num" }, r.removed_by_robot), K.el("td", { class: "num" }, r.removed_by_operator),
      K.el("td", { class: "num" }, r.attempts), K.el("td", {}, r.log || ""))));
    const sel = K.$("events-run");
    const have = new Set([...sel.options].map((o) => o.value));
    for (const r of v.runs) if (!have.has(String(r.id))) sel.append(K.el("option", { value: String(r.id) }, `run ${r.id}`));
    const rep = K.$("report");
    if (v.report) {
      const d = v.report;
      const facts = [];
      for (const k of ["title", "status", "removed_by_robot", "removed_by_operator", "handed_to_operator", "sim_time_s", "wall_time_s"]) {
        if (d[k] !== undefined && typeof d[k] !== "object") facts.push(K.el("li", {}, `${k.replaceAll("_", " ")}: ${d[k]}`));
      }
      rep.replaceChildren(K.el("h3", {}, "Report"), K.el("ul", { class: "facts" }, ...facts),
        ...v.files.map((f) => K.el("a", { href: `/api/report/${f}`, class: "file" }, f)));
    }
    K.$("plots").replaceChildren(...v.plots.map((name) => {
      const img = K.el("img", { alt: name, class: "plot", dataset: { name } });
      (async () => {
        const r = await fetch(`/api/report/${encodeURIComponent(name)}`, { headers: K.tokenHeaders() });
        if (r.ok) img.src = URL.createObjectURL(await r.blob());
      })();
      return K.el("figure", {}, img, K.el("figcaption", {}, name));
    }));
  }

  function S() { return K.S; }

  return {
    init(kit) {
      K = kit;
      K.tokenHeaders = () => {
        const t = sessionStorage.getItem("rapid-token");
        return t ? { Authorization: `Bearer ${t}` } : {};
      };
      K.$("cover-map").addEventListener("click", mapClick);
      K.$("camera-overlay").addEventListener("click", cameraClick);
      K.$("review-mode-reject").addEventListener("click", () => setMode("reject"));
      K.$("review-mode-add").addEventListener("click", () => setMode("add"));
      K.$("review-approve").addEventListener("click", () => decide("approve"));
      K.$("review-decline").addEventListener("click", () => decide("decline"));
      K.$("chat-form").addEventListener("submit", sendChat);
      K.$("current-plot").addEventListener("dblclick", () => { shownAttempt = null; renderCurrent(S()); });
    },
    renderMap, renderCamera, renderCurrent, renderReview, renderChat, renderRuns,
  };
})();
