// The episode table and the chosen episode's curve, from the JSON the report embeds.
"use strict";
const D = JSON.parse(document.getElementById("report-data").textContent);
const E = D.episodes;
const rows = E.id.map((id, i) => ({
  index: i,
  id: id,
  label: E.unsafe[i] ? "unsafe" : "safe",
  outcome: E.outcome[i],
  length: E.length[i],
  alarm: E.alarm[i],
  left: E.left[i],
  peak: E.peak[i],
  file: D.files[E.file[i]],
}));
const byId = new Map(rows.map((row) => [String(row.id), row]));
let sortKey = "id";
let sortDirection = 1;
let selected = null;

function cell(value) {
  return value === null || value === undefined ? "" : String(value);
}

function renderTable() {
  const text = document.getElementById("filter").value.trim().toLowerCase();
  const outcome = document.getElementById("outcome").value;
  const numeric = /^\d+$/.test(text);  // digits find episode ids, other text finds files
  const shown = rows.filter((row) =>
    (!outcome || row.outcome === outcome) &&
    (!text || (numeric ? String(row.id).includes(text) : row.file.toLowerCase().includes(text))));
  shown.sort((a, b) => {
    const x = a[sortKey], y = b[sortKey];
    if (x === y) return a.index - b.index;
    if (x === null) return 1;  // no alarm: last either way
    if (y === null) return -1;
    return (x < y ? -1 : 1) * sortDirection;
  });
  const body = document.querySelector("#episodes tbody");
  body.replaceChildren(...shown.map((row) => {
    const tr = document.createElement("tr");
    tr.dataset.episode = row.id;
    if (selected === row.id) tr.classList.add("selected");
    const peak = row.peak === null ? "" : row.peak.toFixed(4);
    const name = row.file.split(/[\\/]/).pop();  // the whole path on hover
    [row.id, row.label, row.outcome, row.length, cell(row.alarm), cell(row.left), peak, name]
      .forEach((value, column) => {
        const td = document.createElement("td");
        td.textContent = value;
        if (column === 1 && row.label === "unsafe") td.className = "unsafe";
        if (column === 7) {
          td.className = "file";
          td.title = row.file;
        }
        tr.appendChild(td);
      });
    tr.addEventListener("click", () => choose(row.id));
    return tr;
  }));
  document.getElementById("shown").textContent = `${shown.length} of ${rows.length} episodes`;
}

function drawCurve(row) {
  const i = row.index;
  const values = D.curves.stat[i];
  const t = values.map((_, step) => step);
  const traces = [];
  if (D.curves.low) {
    traces.push({x: t, y: D.curves.low[i], name: "Low", mode: "lines", showlegend: false,
      line: {width: 0, color: "rgba(230,120,20,0.3)"}, hoverinfo: "skip"});
    traces.push({x: t, y: D.curves.up[i], name: "[Low, Up]", mode: "lines", fill: "tonexty",
      fillcolor: "rgba(230,120,20,0.18)", line: {width: 0}, hoverinfo: "skip"});
  }
  if (D.curves.p) {
    traces.push({x: t, y: D.curves.p[i], name: "P(t)", mode: "lines",
      line: {color: "#888", width: 1}});
  }
  traces.push({x: t, y: values, name: D.statistic, mode: "lines",
    line: {color: "#e07b14", width: 2}});
  if (D.threshold !== null) {
    traces.push({x: [0, Math.max(1, values.length - 1)], y: [D.threshold, D.threshold],
      name: "threshold", mode: "lines", line: {color: "black", dash: "dash", width: 1}});
  }
  if (row.alarm !== null) {
    traces.push({x: [row.alarm], y: [values[row.alarm]], name: `first alarm (t=${row.alarm})`,
      mode: "markers", marker: {symbol: "x", size: 14, color: "#c62828"},
      meta: "alarm"});
  }
  const layout = {
    margin: {l: 60, r: 20, t: 10, b: 45},
    hovermode: "x unified",
    xaxis: {title: {text: "t (step)"}, range: [0, Math.max(1, values.length - 1)]},
    yaxis: {title: {text: D.statistic}},
    legend: {orientation: "h", y: 1.08},
  };
  Plotly.react("curve", traces, layout, {displaylogo: false, responsive: true});
}

function choose(id) {
  const row = byId.get(String(id));
  if (!row) return;
  selected = row.id;
  document.querySelectorAll("#episodes tbody tr").forEach((tr) => {
    const chosen = tr.dataset.episode === String(row.id);
    tr.classList.toggle("selected", chosen);
    const wrap = document.getElementById("episodes-wrap");  // the row in view, the page still
    const header = wrap.querySelector("thead").offsetHeight;
    if (chosen && (tr.offsetTop < wrap.scrollTop + header ||
                   tr.offsetTop + tr.offsetHeight > wrap.scrollTop + wrap.clientHeight)) {
      wrap.scrollTop = tr.offsetTop - header - wrap.clientHeight / 3;
    }
  });
  const alarm = row.alarm === null ? "no alarm" : `first alarm at t=${row.alarm}`;
  document.getElementById("episode-title").textContent =
    `Episode ${row.id}: ${row.label}, ${row.length} steps, ${alarm} (${row.outcome})`;
  drawCurve(row);
  document.getElementById("rerun-command").textContent =
    D.rerun.replaceAll("{file}", D.quoted_files[E.file[row.index]]).replaceAll("{id}", row.id);
  if (location.hash !== `#episode=${row.id}`) history.replaceState(null, "", `#episode=${row.id}`);
}

function drawLeftHistogram() {
  const left = (outcome) => rows.filter((r) => r.outcome === outcome).map((r) => r.left);
  const traces = [
    {x: left("TP"), type: "histogram", name: "caught unsafe (TP)", marker: {color: "#2e7d32"}},
    {x: left("FP"), type: "histogram", name: "false alarms (FP)", marker: {color: "#c62828"},
      opacity: 0.6},
  ];
  Plotly.newPlot("left-hist", traces, {
    barmode: "overlay",
    margin: {l: 50, r: 10, t: 30, b: 45},
    title: {text: "steps left in the episode at its first alarm", font: {size: 13}},
    xaxis: {title: {text: "steps left (n - alarm step - 1)"}},
    yaxis: {title: {text: "episodes"}},
    legend: {orientation: "h", y: -0.3},
  }, {displaylogo: false, responsive: true});
}

document.querySelectorAll("#episodes th").forEach((th) => th.addEventListener("click", () => {
  const key = th.dataset.key;
  sortDirection = key === sortKey ? -sortDirection : 1;
  sortKey = key;
  document.querySelectorAll("#episodes th").forEach((other) => other.removeAttribute("aria-sort"));
  th.setAttribute("aria-sort", sortDirection > 0 ? "ascending" : "descending");
  renderTable();
}));
document.getElementById("filter").addEventListener("input", renderTable);
document.getElementById("outcome").addEventListener("change", renderTable);
renderTable();
drawLeftHistogram();
const wanted = location.hash.startsWith("#episode=") ? location.hash.slice(9) : null;
choose(wanted && byId.has(wanted) ? wanted : D.first_shown);
