// Small SVG time-series charts: lines, min/max bands and dashed reference lines.
// A null value breaks a line or a band (a metric undefined at that sample).

const SVG = "http://www.w3.org/2000/svg";
const W = 600, H = 230, M = { l: 52, r: 12, t: 40, b: 30 };
const LEGEND_ROW = 15;  // height of a row of the legend

function el(name, attrs = {}, parent = null) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

function niceTicks(lo, hi, count = 5) {
  const span = hi - lo;
  if (!(span > 1e-9 * Math.max(Math.abs(lo), Math.abs(hi))) || !Number.isFinite(span)) return [lo];
  const raw = span / count, mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((f) => f * mag).find((s) => span / s <= count) || raw;
  const ticks = [];
  const first = Math.ceil(lo / step);
  for (let k = 0; k <= 4 * count && (first + k) * step <= hi + step * 1e-9; k++) {
    ticks.push(+((first + k) * step).toPrecision(12));
  }
  return ticks;
}

// The legend's items in rows that fit the chart's width: [[{item, x}, ...], ...].
function legendRows(items) {
  const rows = [[]];
  let x = M.l;
  for (const item of items) {
    const width = 34 + 6.2 * item.label.length;
    if (x + width > W - M.r && rows.at(-1).length) { rows.push([]); x = M.l; }
    rows.at(-1).push({ item, x });
    x += width;
  }
  return rows;
}

function segments(x, ys) {
  // Runs of indices where every array in ys is finite.
  const out = []; let cur = [];
  for (let i = 0; i < x.length; i++) {
    if (ys.every((y) => y[i] !== null && Number.isFinite(y[i]))) cur.push(i);
    else if (cur.length) { out.push(cur); cur = []; }
  }
  if (cur.length) out.push(cur);
  return out;
}

/**
 * Draw a chart into `container`.
 * spec: {id, title, unit, lines: [{label, color, x, y, width}], bands: [{color, x, lo, hi}],
 *        refs: [{label, value, color}], yMin, yMax}
 */
export function drawChart(container, spec) {
  const lines = spec.lines || [], bands = spec.bands || [], refs = (spec.refs || []).filter(
    (r) => r.value !== null && Number.isFinite(r.value));
  const xs = [...lines, ...bands].flatMap((s) => s.x);
  const ys = [...lines.flatMap((s) => s.y), ...bands.flatMap((b) => [...b.lo, ...b.hi]),
    ...refs.map((r) => r.value)].filter((v) => v !== null && Number.isFinite(v));
  const legend = legendRows([...lines.filter((s) => s.legend !== false), ...refs]);
  const top = M.t + LEGEND_ROW * (legend.length - 1);  // room for every row of the legend
  const height = H + top - M.t, bottom = height - M.b;  // the chart grows by the extra rows
  const box = document.createElement("div");
  box.className = "chart";
  const svg = el("svg", { viewBox: `0 0 ${W} ${height}`, "data-chart": spec.id, role: "img" }, box);
  el("text", { x: M.l, y: 16, class: "title" }, svg).textContent =
    spec.title + (spec.unit ? ` [${spec.unit}]` : "");
  container.appendChild(box);
  if (!xs.length || !ys.length) {
    el("text", { x: W / 2, y: height / 2, "text-anchor": "middle" }, svg).textContent = "no data";
    return svg;
  }
  let x0 = Math.min(...xs), x1 = Math.max(...xs);
  let y0 = spec.yMin ?? Math.min(...ys), y1 = spec.yMax ?? Math.max(...ys);
  if (x1 === x0) x1 = x0 + 1;
  if (!(y1 - y0 > 1e-9 * Math.max(1, Math.abs(y0), Math.abs(y1)))) {
    const mid = Math.min(y0, y1); y0 = mid - 0.5; y1 = mid + 0.5;
  }
  const pad = (y1 - y0) * 0.05; if (spec.yMin === undefined) y0 -= pad; if (spec.yMax === undefined) y1 += pad;
  const sx = (v) => M.l + ((v - x0) / (x1 - x0)) * (W - M.l - M.r);
  const sy = (v) => bottom - ((v - y0) / (y1 - y0)) * (bottom - top);
  for (const t of niceTicks(y0, y1)) {
    el("line", { x1: M.l, x2: W - M.r, y1: sy(t), y2: sy(t), class: "grid" }, svg);
    el("text", { x: M.l - 6, y: sy(t) + 4, "text-anchor": "end" }, svg).textContent = +t.toPrecision(4);
  }
  for (const t of niceTicks(x0, x1, 8)) {
    el("text", { x: sx(t), y: bottom + 16, "text-anchor": "middle" }, svg).textContent = +t.toPrecision(4);
  }
  el("text", { x: W - M.r, y: height - 2, "text-anchor": "end" }, svg).textContent = "time [s]";
  el("line", { x1: M.l, x2: M.l, y1: top, y2: bottom, class: "axis" }, svg);
  el("line", { x1: M.l, x2: W - M.r, y1: bottom, y2: bottom, class: "axis" }, svg);
  for (const b of bands) {
    for (const seg of segments(b.x, [b.lo, b.hi])) {
      const pts = seg.map((i) => `${sx(b.x[i])},${sy(b.hi[i])}`)
        .concat(seg.slice().reverse().map((i) => `${sx(b.x[i])},${sy(b.lo[i])}`));
      el("polygon", { points: pts.join(" "), fill: b.color, "fill-opacity": 0.18, stroke: "none",
        class: "band" }, svg);
    }
  }
  for (const r of refs) {
    el("line", { x1: M.l, x2: W - M.r, y1: sy(r.value), y2: sy(r.value), stroke: r.color,
      class: "ref" }, svg);
  }
  for (const s of lines) {
    const d = segments(s.x, [s.y]).map((seg) =>
      seg.map((i, k) => `${k ? "L" : "M"}${sx(s.x[i]).toFixed(1)},${sy(s.y[i]).toFixed(1)}`).join("")).join("");
    el("path", { d, fill: "none", stroke: s.color, "stroke-width": s.width || 1.6, class: "series",
      "stroke-dasharray": s.dash || "none", "data-series": s.label }, svg);
  }
  legend.forEach((row, k) => row.forEach(({ item, x }) => {
    const y = 30 + LEGEND_ROW * k;
    const isRef = "value" in item;
    el("line", { x1: x, x2: x + 16, y1: y, y2: y, stroke: item.color, "stroke-width": 2,
      "stroke-dasharray": isRef ? "4 3" : item.dash || "none" }, svg);
    el("text", { x: x + 20, y: y + 4 }, svg).textContent = item.label;
  }));
  return svg;
}
