// Tuning studies: the list with a launch form, and one study live (fitness against trial with
// the best so far, the best trials' parameters, parameter importance, the Pareto front).
import { drawBars, drawXY } from "./study_charts.js";
import { humanise, named, showKeys, titleUnit, word } from "./words.js";

const ACTIVE = ["queued", "running"];
const BLUE = "#1f6feb", RED = "#d9480f", GREY = "#98a2b3", GREEN = "#12b76a";

const EXAMPLE = {
  title: "Vasarhelyi: faster without collisions",
  base: "paper_vasarhelyi",
  overrides: { "sim.end_time": 20, "swarm.nb_agents": 10 },
  objective: "vasarhelyi2018",
  seeds: [1, 2],
  trials: 24,
  sampler: "cmaes",
  sampler_seed: 0,
  batch: 4,
  params: {
    "vasarhelyi.p_rep": [0.005, 0.3],
    "vasarhelyi.c_fric": { low: 0.005, high: 0.5, log: true },
    "swarm.d_ref": [8.0, 40.0],
  },
};

// The note of each study's "Open best in the viewer", kept across the page's refreshes while
// its run runs.
const bestNotes = new Map();
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

const fmt = (v, digits = 4) => (v === null || v === undefined ? "–" : +(+v).toPrecision(digits));
const badge = (h, state) => h("span", { class: `status ${state}` }, state);
// An objective ("vasarhelyi2018", "order.mean") in words.
const objective = (name) => (showKeys() ? name : humanise(name));

// ui: {main, api, h, schedule(fn, ms)} from app.js
export async function studiesView(ui) {
  const { main, api, h, schedule } = ui;
  const form = h("form", { class: "study-launch", id: "study-launch" },
    h("label", {}, "Study (the body of a swarmlab tune file, as JSON)",
      h("textarea", { name: "spec", spellcheck: "false" }, JSON.stringify(EXAMPLE, null, 2))),
    h("button", { type: "submit", id: "study-button" }, "Start study"),
    h("div", { class: "error", id: "study-error" }));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const errorBox = document.getElementById("study-error");
    errorBox.textContent = "";
    let body;
    try { body = JSON.parse(form.spec.value); } catch (err) { errorBox.textContent = `not JSON: ${err.message}`; return; }
    try {
      const study = await api("/api/studies", { method: "POST", body });
      location.hash = `#/studies/${study.id}`;
    } catch (err) {
      errorBox.textContent = err.message;
    }
  });
  const launch = showKeys() ? h("section", {}, h("h2", {}, "Start a tuning study"), form)
    : h("p", { class: "note", id: "study-note" }, "A tuning study starts from a tune file: tick ",
      h("b", {}, "Show config keys"), " to write one here, or tune the live swarm in the viewer's ",
      h("b", {}, "Tune the swarm"), " folder.");
  const table = h("tbody");
  async function refresh() {
    const { items } = await api("/api/studies");
    table.replaceChildren(...items.map((s) => h("tr", { "data-study": s.id },
      h("td", {}, h("a", { href: `#/studies/${s.id}` }, named(s.title))), h("td", {}, badge(h, s.state)),
      h("td", {}, word(s.sampler)), h("td", {}, `${s.trials_done} / ${s.trials_total}`),
      h("td", {}, fmt(s.best_value)), h("td", {}, new Date(s.created * 1000).toLocaleString()))));
    if (items.some((s) => ACTIVE.includes(s.state))) schedule(refresh, 1500);
  }
  main.replaceChildren(
    launch,
    h("section", {}, h("h2", {}, "Studies"), h("table", { id: "studies" },
      h("thead", {}, h("tr", {}, ["Study", "State", "Sampler", "Trials", "Best", "Created"].map((c) => h("th", {}, c)))),
      table)));
  await refresh();
}

function bestSoFar(trials, name) {
  let best = -Infinity;
  const x = [], y = [];
  for (const t of trials) {
    if (!t.values) continue;
    best = Math.max(best, t.values[name]);
    x.push(t.trial); y.push(best);
  }
  return { x, y };
}

export async function studyView(ui, id) {
  const { main, api, h, schedule } = ui;
  const study = await api(`/api/studies/${id}`);
  const names = study.objectives, first = names[0];
  const done = study.trials.filter((t) => t.values);
  const base = done.find((t) => t.trial === 0);
  const facts = h("div", { class: "facts" },
    h("span", {}, "state ", badge(h, study.state),
      ACTIVE.includes(study.state) ? h("progress", { max: study.trials_total, value: study.trials_done }) : ""),
    h("span", {}, "trials ", h("b", { id: "study-progress" }, `${study.trials_done} / ${study.trials_total}`)),
    h("span", {}, "sampler ", h("b", {}, `${word(study.sampler)} (seed ${study.spec.sampler_seed}, batch ${study.spec.batch})`)),
    h("span", {}, "from ", h("b", {}, named(study.spec.base))),
    h("span", {}, `${objective(first)}: base `, h("b", {}, fmt(base && base.values[first])),
      ", best ", h("b", { id: "study-best" }, fmt(study.best_value))));
  const charts = h("div", { class: "charts", id: "study-charts" });
  const trend = bestSoFar(study.trials, first);
  drawXY(charts, {
    id: "fitness", title: `${objective(first)} against trial (best so far in red)`, xLabel: "trial",
    yLabel: objective(first),
    points: done.map((t) => ({ x: t.trial, y: t.values[first], color: t.trial === 0 ? GREEN : BLUE,
      r: t.trial === 0 ? 5 : 3.5, label: `trial ${t.trial}: ${fmt(t.values[first])}` })),
    lines: [{ ...trend, color: RED, label: "best so far", step: true }],
    legend: [{ label: "trial", color: BLUE }, { label: "trial 0 (base)", color: GREEN },
      { label: "best so far", color: RED }],
  });
  const importance = Object.entries(study.importance).sort((a, b) => b[1] - a[1]);
  drawBars(charts, { id: "importance", title: `Parameter importance for ${objective(first)} (PED-ANOVA)`,
    bars: importance.map(([key, value]) => ({ label: titleUnit(key), value })) });
  if (names.length > 1) {
    const front = new Set(study.pareto.map((t) => t.trial));
    drawXY(charts, {
      id: "pareto", title: "Pareto front", xLabel: objective(names[0]), yLabel: objective(names[1]),
      points: done.map((t) => ({ x: t.values[names[0]], y: t.values[names[1]],
        color: front.has(t.trial) ? RED : GREY, r: front.has(t.trial) ? 5 : 3.5, label: `trial ${t.trial}` })),
      legend: [{ label: "Pareto front", color: RED }, { label: "other trials", color: GREY }],
    });
  }
  const ranked = [...done].sort((a, b) => b.values[first] - a.values[first]).slice(0, 8);
  const params = Object.keys(study.spec.params);
  const best = h("table", { id: "best-trials" },
    h("thead", {}, h("tr", {}, ["Trial", ...names.map(objective), ...params.map(titleUnit), "Where"]
      .map((c) => h("th", {}, c)))),
    h("tbody", {}, ranked.map((t) => h("tr", {}, h("td", {}, t.trial === 0 ? "0 (base)" : t.trial),
      names.map((n) => h("td", {}, fmt(t.values[n]))), params.map((p) => h("td", {}, fmt(t.params[p]))),
      h("td", {}, t.where || "")))));
  const toolbar = h("div", { class: "toolbar" },
    study.best_preset ? h("a", { href: `data:application/json,${encodeURIComponent(JSON.stringify(study.best_preset, null, 2))}`,
      download: `study-${id}-best.json` }, "best preset (JSON)") : "",
    study.best ? h("button", { id: "apply-best", onclick: async (event) => {
      const note = document.getElementById("apply-note");
      try {
        const applied = await api(`/api/studies/${id}/apply`, { method: "POST" });
        note.replaceChildren(`the live session flies trial ${applied.trial} from t = 0 · `,
          h("a", { href: applied.viewer_url, target: "_blank" }, "open the viewer"));
      } catch (err) { note.textContent = err.message; }
    } }, "Apply best to the live session") : "",
    h("span", { id: "apply-note" }),
    study.best ? h("button", { id: "best-run", disabled: bestNotes.get(id)?.dataset.busy === "1",
      title: "Run the best configuration as a stored run and replay it in the 3D viewer",
      onclick: () => openBest(ui, id) }, "Open best in the viewer") : "",
    bestNotes.get(id) || h("span", { id: "best-run-note" }),
    h("button", { class: "plain", onclick: async () => {
      await api(`/api/studies/${id}`, { method: "DELETE" }).catch((e) => alert(e.message));
      location.hash = "#/studies";
    } }, ACTIVE.includes(study.state) ? "Stop and delete study" : "Delete study"));
  main.replaceChildren(
    h("section", {}, h("h2", {}, named(study.title), ` · ${id}`), facts,
      study.error ? h("p", { class: "error" }, study.error) : "", toolbar),
    charts,
    h("section", {}, h("h2", {}, "Best trials"), best));
  if (ACTIVE.includes(study.state)) schedule(() => studyView(ui, id), 1500);
}

// "Open best in the viewer": run the best configuration as a stored run, follow it as the
// run's page does, then replay it in the viewer; the note links the viewer and the run's page.
async function openBest(ui, id) {
  const { api, h } = ui;
  const note = document.getElementById("best-run-note");
  bestNotes.set(id, note);
  const setBusy = (busy) => {
    note.dataset.busy = busy ? "1" : "";
    const button = document.getElementById("best-run");
    if (button) button.disabled = busy;
  };
  setBusy(true);
  let page = "";
  try {
    const run = await api(`/api/studies/${id}/best-run`, { method: "POST" });
    page = h("a", { href: `#/runs/${run.id}`, id: "best-run-page" }, "the run's page");
    const status = badge(h, run.status), bar = h("progress", { max: 1, value: 0 });
    note.replaceChildren(`trial ${run.trial} runs `, status, " ", bar, " · ", page);
    let state = run;
    while (ACTIVE.includes(state.status)) {
      await sleep(1000);
      state = await api(`/api/runs/${run.id}`);
      status.className = `status ${state.status}`;
      status.textContent = state.status;
      bar.value = state.status === "done" ? 1 : state.progress || 0;
    }
    if (state.status !== "done") {
      note.replaceChildren(`the run of trial ${run.trial} is ${state.status}`,
        state.error ? `: ${state.error}` : "", " · ", page);
      return;
    }
    const opened = await api(`/api/runs/${run.id}/open-in-viewer`, { method: "POST" });
    note.replaceChildren(`trial ${run.trial} replays in the viewer · `,
      h("a", { href: opened.viewer_url, target: "_blank", id: "best-run-viewer" }, "open the viewer"),
      " · ", page);
  } catch (err) {
    note.replaceChildren(err.message, page ? " · " : "", page);
  } finally {
    setBusy(false);
  }
}
