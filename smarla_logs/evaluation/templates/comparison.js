// The monitors side by side, from the JSON the page embeds (evaluation/comparison.py's).
"use strict";
const C = JSON.parse(document.getElementById("report-data").textContent);
const HAVE_PLOTLY = typeof Plotly !== "undefined";
const CONFIG = {displaylogo: false, responsive: true};
const PALETTE = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#7f7f7f"];

function plot(id, traces, layout) {
  if (!HAVE_PLOTLY) return;
  Plotly.react(id, traces, Object.assign({margin: {l: 60, r: 20, t: 40, b: 50}}, layout), CONFIG);
}

function mean(text) {  // "12.4 [10.0-15.0]" -> 12.4
  const value = parseFloat(String(text));
  return Number.isFinite(value) ? value : null;
}

document.getElementById("no-plotly").hidden = HAVE_PLOTLY;
document.getElementById("comparison-intro").textContent = C.intro;
const table = document.createElement("table");
table.id = "monitors";
const columns = C.table.length ? Object.keys(C.table[0]) : [];
const head = document.createElement("tr");
columns.forEach((name) => {
  const th = document.createElement("th");
  th.textContent = name;
  head.appendChild(th);
});
const thead = document.createElement("thead");
thead.appendChild(head);
const tbody = document.createElement("tbody");
C.table.forEach((row) => {
  const tr = document.createElement("tr");
  tr.dataset.monitor = row.monitor;
  columns.forEach((name) => {
    const td = document.createElement("td");
    td.textContent = row[name] === null || row[name] === undefined ? "" : String(row[name]);
    tr.appendChild(td);
  });
  tbody.appendChild(tr);
});
table.append(thead, tbody);
document.getElementById("comparison-table-wrap").replaceChildren(table);
const names = C.table.map((row) => row.monitor);
plot("comparison-caught", [
  {type: "bar", name: "recall %", x: names, y: C.table.map((r) => mean(r["recall %"])),
    marker: {color: "#2e7d32"}},
  {type: "bar", name: "episode left at the alarm %", x: names,
    y: C.table.map((r) => mean(r["episode left %"])), marker: {color: "#1f77b4"}},
  {type: "bar", name: "false alarms %", x: names,
    y: C.table.map((r) => mean(r["false alarms %"])), marker: {color: "#c62828"}},
], {
  barmode: "group",
  title: {text: "caught, how early, false alarms (mean over seeds)", font: {size: 13}},
  yaxis: {title: {text: "%"}}, legend: {orientation: "h", y: -0.25},
});
plot("comparison-auc", C.auc.map((line, k) => ({x: line.x, y: line.y, name: line.label,
  mode: "lines", line: {color: PALETTE[k % PALETTE.length], width: 2}})), {
  title: {text: "per-step ROC AUC of each monitor's running-max score", font: {size: 13}},
  xaxis: {title: {text: "step t"}}, yaxis: {title: {text: "ROC AUC"}, range: [0.3, 1.02]},
  legend: {orientation: "h", y: -0.3},
});
if (C.signals.length) {
  document.getElementById("comparison-gains-wrap").hidden = false;
  const shown = C.signals.slice().reverse();
  plot("comparison-gains", [{type: "bar", orientation: "h", x: shown.map((g) => 100 * g.share),
    y: shown.map((g) => g.name), marker: {color: "#1f77b4"}}], {
    margin: {l: 170, r: 20, t: 20, b: 50},
    xaxis: {title: {text: "share of split gain (%), mean over seeds"}},
  });
}
