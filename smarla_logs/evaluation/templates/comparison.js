// The monitors side by side, from the JSON the page embeds (evaluation/comparison.py's), each
// monitor in its own colour on every chart (after charts.js: plot, monitorLines).
const C = JSON.parse(document.getElementById("report-data").textContent);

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
    if (name === "monitor") monitorCell(td, row[name], C.colours);
    tr.appendChild(td);
  });
  tbody.appendChild(tr);
});
table.append(thead, tbody);
document.getElementById("comparison-table-wrap").replaceChildren(table);
const names = C.table.map((row) => row.monitor);
// Per measure a group of bars, one per monitor in its colour (as on the AUC chart beside).
// The table's columns by what they hold (comparison.py: their names are the vocabulary's).
const measures = [[C.columns.recall, "recall"], [C.columns.left, "episode left at the alarm"],
  [C.columns.false_alarms, "false alarms"]];
plot("comparison-caught", C.table.map((row) => ({type: "bar", name: row.monitor,
  x: measures.map(([, label]) => label), y: measures.map(([column]) => mean(row[column])),
  marker: {color: C.colours[row.monitor]}})), {
  barmode: "group",
  title: {text: "caught, how early, false alarms (%, mean over seeds)"},
  yaxis: {title: {text: "%"}, rangemode: "tozero"}, legend: {orientation: "h", y: -0.2},
});
plot("comparison-auc", monitorLines(C.auc, C.colours), {
  title: {text: "per-step ROC AUC of each monitor's running-max score"},
  xaxis: {title: {text: "step t"}},
  yaxis: {title: {text: "ROC AUC"}, range: [0, 1.02]},  // all of AUC's range: every curve
  legend: {orientation: "h", y: -0.3},
});
if (C.signals.length) {
  const seeds = C.seeds === 1 ? "one seed" : `mean over ${C.seeds} seeds`;
  document.getElementById("comparison-gains-wrap").hidden = false;
  document.getElementById("comparison-gains-title").textContent =
    `Which signals carry the ${C.signals_of}'s warning`;
  const shown = C.signals.slice().reverse();
  plot("comparison-gains", [{type: "bar", orientation: "h", x: shown.map((g) => 100 * g.share),
    y: shown.map((g) => g.name), name: C.signals_of, marker: {color: C.colours[C.signals_of]},
    hovertemplate: "%{y}: %{x:.1f}%<extra></extra>"}], {
    margin: {l: 170, r: 20, b: 50},
    title: {text: `${C.signals_of}: share of split gain per feature (${seeds})`},
    xaxis: {title: {text: "share of split gain (%)"}},
  });
}
