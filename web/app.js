// The runs dashboard: list and launch runs, one run's charts, two runs compared (paper Fig. 7).
import { drawChart } from "./charts.js";
import { studiesView, studyView } from "./studies.js";
import { humanise, loadLabels, named, setShowKeys, setting, showKeys, title, titleUnit, word } from "./words.js";

const main = document.getElementById("main");
const tokenInput = document.getElementById("token");
const keysSwitch = document.getElementById("show-keys");
const COLORS = ["#1f6feb", "#d9480f"];
const SERIES_COLORS = ["#1f6feb", "#12b76a", "#7a5af8"];  // several series of one run
const DASHES = [null, "6 3", "2 2"];  // several series of each of two runs
const STATUSES = ["queued", "running", "done", "failed", "cancelled", "interrupted"];
let timer = null;

tokenInput.value = localStorage.getItem("swarmlab-token") || "";
tokenInput.addEventListener("change", () => localStorage.setItem("swarmlab-token", tokenInput.value));
keysSwitch.checked = showKeys();
keysSwitch.addEventListener("change", () => { setShowKeys(keysSwitch.checked); route(); });

async function api(path, options = {}) {
  const headers = { ...(options.headers || {}) };
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  if (tokenInput.value) headers.Authorization = `Bearer ${tokenInput.value}`;
  const res = await fetch(path, { ...options, headers,
    body: options.body === undefined ? undefined : JSON.stringify(options.body) });
  const data = res.status === 204 ? null : await res.json().catch(() => null);
  if (!res.ok) {
    const detail = data && data.detail;
    const text = Array.isArray(detail)
      ? detail.map((d) => `${title(d.field || d.loc.join("."))}: ${d.msg}`).join("\n")
      : detail || res.statusText;
    const error = new Error(text); error.status = res.status; throw error;
  }
  return data;
}

function h(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined && v !== false) node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) node.append(c instanceof Node ? c : document.createTextNode(c ?? ""));
  return node;
}

const fmt = (v, digits = 3) => (v === null || v === undefined ? "–" : +(+v).toPrecision(digits));
const when = (iso) => (iso ? new Date(iso).toLocaleString() : "–");
// A run's name: its title, or its preset, and what it changed, so that runs of one preset differ.
const runName = (run, fallback) => {
  const changes = Object.entries(run.overrides || {}).map(([k, v]) => setting(k, v));
  const base = named(run.title || run.preset || fallback);
  return changes.length ? `${base} · ${changes.join(", ")}` : base;
};
const drones = (n) => `${n} ${n === 1 ? "drone" : "drones"}`;
const badge = (status) => h("span", { class: `status ${status}` }, status);

function parseValue(text) {
  try { return JSON.parse(text); } catch { return text; }
}

// ------------------------------------------------------------------ list and launch

// The caller's role: the audience sees published runs and no control that would be refused.
const access = api("/api/access").catch(() => ({ role: null }));
const isPresenter = async () => (await access).role === "presenter";
const isAudience = async () => (await access).role === "audience";
const STUDIES_FOR_PRESENTER = "Studies are the presenter's: the runs they publish show on the Runs page.";

// The audience is not shown the links it would be refused (Studies, API docs).
access.then(({ role }) => {
  for (const link of document.querySelectorAll(".presenter-only")) link.hidden = role === "audience";
});

async function listView() {
  const presenter = await isPresenter();
  const presets = presenter ? await api("/api/presets") : [];
  const presetName = (p) => (showKeys() ? `${p.name} (${p.algorithm}, ${p.nb_agents})`
    : `${p.title || humanise(p.name)} (${word(p.algorithm)}, ${drones(p.nb_agents)})`);
  const field = (key, attrs) => h("label", {}, titleUnit(key), h("input", { name: key, type: "number", ...attrs }));
  const launch = h("form", { class: "launch", id: "launch" },
    h("label", { class: "wide" }, "Preset", h("select", { name: "preset" },
      presets.map((p) => h("option", { value: p.name }, presetName(p))))),
    field("swarm.nb_agents", { min: 1 }),
    field("sim.end_time", { min: 0, step: "any" }),
    field("sim.seed", { min: 0 }),
    h("label", {}, title("swarm.algorithm"), h("select", { name: "swarm.algorithm" },
      h("option", { value: "" }, "as in the preset"),
      ["vasarhelyi", "olfati_saber"].map((name) => h("option", { value: name }, word(name))))),
    field("realism.delay", { min: 0, step: "any", placeholder: "0" }),
    field("realism.gps_sigma", { min: 0, step: "any", placeholder: "0" }),
    field("realism.packet_loss", { min: 0, max: 1, step: "any", placeholder: "0" }),
    showKeys() ? h("textarea", { name: "extra", placeholder: "more settings by key, one per line: swarm.v_ref=4" }) : "",
    h("button", { type: "submit", id: "launch-button" }, "Launch run"),
    h("div", { class: "error", id: "launch-error" }));
  const placeholders = () => {
    const p = presets.find((x) => x.name === launch.preset.value);
    launch["swarm.nb_agents"].placeholder = p ? p.nb_agents : "";
    launch["sim.end_time"].placeholder = p ? p.end_time : "";
  };
  launch.preset.addEventListener("change", placeholders); placeholders();
  launch.addEventListener("submit", async (event) => {
    event.preventDefault();
    const overrides = {};
    for (const key of ["swarm.nb_agents", "sim.end_time", "sim.seed", "swarm.algorithm",
      "realism.delay", "realism.gps_sigma", "realism.packet_loss"]) {
      const value = launch[key].value.trim();
      if (value) overrides[key] = parseValue(value);
    }
    for (const line of (launch.extra ? launch.extra.value : "").split("\n")) {
      const at = line.indexOf("=");
      if (at > 0) overrides[line.slice(0, at).trim()] = parseValue(line.slice(at + 1).trim());
    }
    const errorBox = document.getElementById("launch-error");
    errorBox.textContent = "";
    try {
      const run = await api("/api/runs", { method: "POST", body: { preset: launch.preset.value, overrides } });
      location.hash = `#/runs/${run.id}`;
    } catch (err) {
      errorBox.textContent = err.status === 429 ? `Queue full: ${err.message}` : err.message;
    }
  });

  const state = { status: "", offset: 0, limit: 25, selected: new Set() };
  const table = h("tbody");
  const pager = h("span");
  const compare = h("button", { class: "plain", disabled: true, onclick: () => {
    const [a, b] = [...state.selected]; location.hash = `#/compare/${a}/${b}`;
  } }, "Compare selected (2)");
  const filter = h("select", { onchange: () => { state.status = filter.value; state.offset = 0; refresh(); } },
    h("option", { value: "" }, "every status"), STATUSES.map((s) => h("option", { value: s }, s)));
  const prev = h("button", { class: "plain", onclick: () => { state.offset = Math.max(0, state.offset - state.limit); refresh(); } }, "‹ newer");
  const next = h("button", { class: "plain", onclick: () => { state.offset += state.limit; refresh(); } }, "older ›");

  async function refresh() {
    const query = new URLSearchParams({ limit: state.limit, offset: state.offset });
    if (state.status) query.set("status", state.status);
    const page = await api(`/api/runs?${query}`);
    table.replaceChildren(...page.items.map((run) => h("tr", { "data-run": run.id },
      h("td", {}, h("input", { type: "checkbox", checked: state.selected.has(run.id), onchange: (e) => {
        if (e.target.checked) state.selected.add(run.id); else state.selected.delete(run.id);
        compare.disabled = state.selected.size !== 2;
      } })),
      h("td", { class: "name" }, h("a", { href: `#/runs/${run.id}` }, runName(run, run.id.slice(0, 8)))),
      h("td", {}, badge(run.status), run.status === "running" ? ` ${Math.round(run.progress * 100)}%` : ""),
      h("td", {}, word(run.algorithm)), h("td", {}, run.nb_agents), h("td", {}, fmt(run.end_time)),
      h("td", {}, fmt(run.wall_seconds)), h("td", {}, when(run.created_at)))));
    pager.textContent = `${page.total ? state.offset + 1 : 0}–${state.offset + page.items.length} of ${page.total}`;
    prev.disabled = state.offset === 0; next.disabled = state.offset + page.items.length >= page.total;
    clearTimeout(timer);
    if (page.items.some((r) => r.status === "queued" || r.status === "running")) timer = setTimeout(refresh, 1500);
  }

  main.replaceChildren(
    presenter ? h("section", {}, h("h2", {}, "Launch a run"), launch)
      : h("p", { class: "note", id: "audience-note" },
        "You are watching: these are the runs the presenter published."),
    h("section", {}, h("h2", {}, "Runs"),
      h("div", { class: "toolbar" }, filter, compare, prev, pager, next),
      h("table", { id: "runs" }, h("thead", {}, h("tr", {}, ["", "Run", "Status", "Algorithm", "Drones",
        "Duration [s]", "Computed in [s]", "Created"].map((c) => h("th", {}, c)))), table)));
  await refresh();
}

// ------------------------------------------------------------------ charts of runs

const METRIC_SERIES = ["order", "connectivity", "union", "safety_agents", "safety_obstacles",
  "dist_nbr_min", "dist_nbr_mean", "dist_nbr_max", "speed_min", "speed_mean", "speed_max",
  "accel_min", "accel_mean", "accel_max", "dist_obs_min"];

const metricsOf = (id) => api(`/api/runs/${id}/metrics?series=${METRIC_SERIES.join(",")}&max_points=1500`);

function refsOf(runs, build) {
  // Reference lines of each run; a value shared by both runs is drawn once.
  const perRun = runs.map((run) => build(run.config));
  const out = [];
  perRun.forEach((refs, k) => refs.forEach((ref, j) => {
    const shared = perRun.every((other) => other[j].value === ref.value);
    if (shared && k > 0) return;
    out.push(shared ? ref : { ...ref, label: `${ref.label} (${"AB"[k]})` });
  }));
  return out;
}

function fig7(container, runs, series) {
  // Paper Fig. 7 panels: distance and speed as min/mean/max bands with reference lines,
  // then order and connectivity; one colour per run.
  const tag = (k) => (runs.length > 1 ? `${"AB"[k]}: ` : "");
  const banded = (id, title, unit, base, refs) => drawChart(container, {
    id, title, unit,
    bands: series.map((s, k) => ({ color: COLORS[k], x: s.time, lo: s[`${base}_min`], hi: s[`${base}_max`] })),
    lines: series.map((s, k) => ({ label: `${tag(k)}mean`, color: COLORS[k], x: s.time, y: s[`${base}_mean`], width: 2 })),
    refs: refsOf(runs, refs),
  });
  banded("distance", "Distance between neighbours (min / mean / max)", "m", "dist_nbr", (c) => [
    { label: title("swarm.d_ref"), value: c.swarm.d_ref, color: "#12b76a" },
    { label: `2 × ${title("swarm.r_coll")}`, value: 2 * c.swarm.r_coll, color: "#f04438" }]);
  banded("speed", "Speed (min / mean / max)", "m/s", "speed", (c) => [
    { label: title("swarm.v_ref"), value: c.swarm.v_ref, color: "#12b76a" },
    { label: title("swarm.max_v"), value: c.swarm.max_v, color: "#f04438" }]);
  // names: the series, each with the words of its legend ({safety_agents: "drones"})
  const plain = (id, heading, names, opts = {}) => drawChart(container, {
    id, title: heading, ...opts,
    lines: series.flatMap((s, k) => Object.entries(names).map(([name, label], j) => ({
      label: `${tag(k)}${label}`, x: s.time, y: s[name], width: 2,
      color: runs.length > 1 ? COLORS[k] : SERIES_COLORS[j], dash: runs.length > 1 ? DASHES[j] : null,
    }))),
  });
  plain("order", "Order", { order: "order" }, { yMax: 1 });
  plain("connectivity", "Connectivity λ2/N", { connectivity: "connectivity" });
  return plain;
}

async function runView(id) {
  const presenter = await isPresenter();
  const run = await api(`/api/runs/${id}`);
  const active = run.status === "queued" || run.status === "running";
  const facts = h("div", { class: "facts" },
    h("span", {}, "status ", badge(run.status), active ? h("progress", { max: 1, value: run.progress }) : ""),
    h("span", {}, "algorithm ", h("b", {}, word(run.algorithm))), h("span", {}, "drones ", h("b", {}, run.nb_agents)),
    h("span", {}, "duration ", h("b", {}, `${fmt(run.end_time)} s`)), h("span", {}, "seed ", h("b", {}, run.seed)),
    h("span", {}, "computed in ", h("b", {}, `${fmt(run.wall_seconds)} s`)),
    h("span", {}, "real-time factor ", h("b", {}, fmt(run.real_time_factor))),
    h("span", {}, "version ", h("b", {}, run.version || "–")), h("span", {}, "created ", h("b", {}, when(run.created_at))));
  const links = !presenter ? "" : h("div", { class: "toolbar" },
    viewerLink(run, "Open in 3D viewer", "viewer-link"),
    ["csv", "npz", "json"].map((f) => h("a", { href: `/api/runs/${id}/export?format=${f}` }, `export ${f}`)),
    h("button", { class: "plain", onclick: async () => {
      await api(`/api/runs/${id}`, { method: "DELETE" }).catch((e) => alert(e.message));
      location.hash = active ? `#/runs/${id}` : "#/"; if (active) route();
    } }, active ? "Cancel run" : "Delete run"));
  const charts = h("div", { class: "charts", id: "charts" });
  main.replaceChildren(h("section", {}, h("h2", {}, runName(run, "Run"), ` · ${id}`), facts,
    run.error ? h("p", { class: "error" }, run.error) : "", links), charts);
  clearTimeout(timer);
  if (active) { timer = setTimeout(() => runView(id), 1000); return; }
  try {
    const series = await metricsOf(id);
    const plain = fig7(charts, [run], [series]);
    plain("safety", "Safety", { safety_agents: "between drones", safety_obstacles: "from obstacles" }, { yMax: 1 });
    plain("union", "Union", { union: "union" }, { yMax: 1 });
    drawChart(charts, { id: "accel", title: "Acceleration (min / mean / max)", unit: "m/s²",
      bands: [{ color: COLORS[0], x: series.time, lo: series.accel_min, hi: series.accel_max }],
      lines: [{ label: "mean", color: COLORS[0], x: series.time, y: series.accel_mean, width: 2 }],
      refs: [{ label: title("swarm.max_a"), value: run.config.swarm.max_a, color: "#f04438" }] });
    drawChart(charts, { id: "obstacles", title: "Distance to the nearest obstacle", unit: "m",
      lines: [{ label: "min", color: COLORS[0], x: series.time, y: series.dist_obs_min }],
      refs: [{ label: "0", value: 0, color: "#f04438" }] });
  } catch (err) {
    charts.append(h("p", { class: "error" }, err.message));
  }
}

async function compareView(a, b) {
  const runs = await Promise.all([a, b].map((id) => api(`/api/runs/${id}`)));
  const series = await Promise.all([a, b].map(metricsOf));
  const charts = h("div", { class: "charts", id: "charts" });
  main.replaceChildren(h("section", {}, h("h2", {}, "Comparison"),
    h("div", { class: "facts" }, runs.map((run, k) => h("span", {},
      h("b", { style: `color:${COLORS[k]}` }, `${"AB"[k]}: `),
      h("a", { href: `#/runs/${run.id}` }, runName(run, run.id.slice(0, 8))),
      ` (${word(run.algorithm)}, ${drones(run.nb_agents)}) `,
      viewerLink(run, "3D viewer"))))), charts);
  fig7(charts, runs, series);
}

// The viewer shows the run once the server has switched it to a replay of it.
function viewerLink(run, text, id = null) {
  return h("a", { href: run.viewer_url, target: "_blank", id, onclick: async (event) => {
    event.preventDefault();
    const tab = window.open("", "_blank");
    try {
      const { viewer_url: url } = await api(`/api/runs/${run.id}/open-in-viewer`, { method: "POST" });
      if (tab) tab.location = url; else location.href = url;
    } catch (err) {
      if (tab) tab.close();
      alert(err.message);
    }
  } }, text);
}

// ------------------------------------------------------------------ routing

// What the study views (studies.js) need: the page, the API, the DOM builder, the poll timer.
const studyUi = { main, api, h, schedule: (fn, ms) => { clearTimeout(timer); timer = setTimeout(fn, ms); } };

async function route() {
  clearTimeout(timer);
  await labelsLoaded;
  const parts = location.hash.replace(/^#\/?/, "").split("/").filter(Boolean);
  try {
    if (parts[0] === "runs" && parts[1]) await runView(parts[1]);
    else if (parts[0] === "compare" && parts[2]) await compareView(parts[1], parts[2]);
    else if (parts[0] === "studies" && await isAudience()) main.replaceChildren(
      h("p", { id: "audience-studies" }, STUDIES_FOR_PRESENTER));
    else if (parts[0] === "studies" && parts[1]) await studyView(studyUi, parts[1]);
    else if (parts[0] === "studies") await studiesView(studyUi);
    else await listView();
  } catch (err) {
    main.replaceChildren(h("p", { class: "error" }, err.message));
  }
}

const labelsLoaded = loadLabels(api);
window.addEventListener("hashchange", route);
route();
