// The whole report from the JSON the page embeds: the decisions at any threshold, every figure,
// the episode table and the chosen episode's curve (after charts.js: plot, monitorLines).
const D = JSON.parse(document.getElementById("report-data").textContent);
const E = D.episodes;
const F = D.figures;
const OWN = D.style.own;  // this monitor's colour on every chart of its page
const rows = E.id.map((id, i) => ({
  index: i,
  id: id,
  label: E.unsafe[i] ? "unsafe" : "safe",
  termination: E.termination[i],
  outcome: E.outcome[i],
  length: E.length[i],
  alarm: E.alarm[i],
  left: E.left[i],
  share: E.left[i] === null ? null : E.left[i] / E.length[i],
  peak: E.peak[i],
  file: D.files[E.file[i]],
}));
const byId = new Map(rows.map((row) => [String(row.id), row]));
let sortKey = "id";
let sortDirection = 1;
let selected = null;
let threshold = D.threshold;

function cell(value) {
  return value === null || value === undefined ? "" : String(value);
}

// Numbers as every surface shows them (smarla_logs/monitors/vocabulary.py): a rate or share
// in % with one decimal, a threshold with four, a count with its noun.
function percent(value) {
  return value === null || Number.isNaN(value) ? "" : `${(100 * value).toFixed(1)}%`;
}

function thresholdText(value) {
  return value === D.threshold ? D.threshold_text : value.toFixed(4);
}

function steps(count) {
  return `${count} ${count === 1 ? "step" : "steps"}`;
}

// This monitor's lines: its rule's first, in its colour; its other criteria (the paper's fixed
// thresholds) after it, each a grey and a dash.
function lines(list, extra) {
  return list.map((line, k) => {
    const other = D.style.criteria[(k - 1) % D.style.criteria.length];
    const style = k === 0 ? {color: OWN, width: 2} :
      {color: other.color, dash: other.dash, width: 2};
    return Object.assign({x: line.x, y: line.y, name: line.label, mode: "lines", line: style},
      extra || {});
  });
}

// -- the rule at any threshold: the same first-alarm decision as decisions.csv -------------------
function fires(value, at) {
  if (value === null || at === null) return false;
  return D.strict ? value > at : value >= at;
}

function decide(at) {
  // At the rule's own threshold its first alarms as computed in full precision (E.alarm);
  // at another, from the page's curves (rounded to 5 decimals).
  const counts = {TP: 0, FP: 0, FN: 0, TN: 0, unsafe: 0, safe: 0, atStart: 0, shares: []};
  D.curves.stat.forEach((values, i) => {
    const own = E.alarm[i] === null ? -1 : E.alarm[i];
    const first = at === D.threshold ? own : values.findIndex((value) => fires(value, at));
    const unsafe = E.unsafe[i];
    counts[unsafe ? "unsafe" : "safe"] += 1;
    if (first < 0) {
      counts[unsafe ? "FN" : "TN"] += 1;
      return;
    }
    counts[unsafe ? "TP" : "FP"] += 1;
    if (first === 0) counts.atStart += 1;
    if (unsafe) counts.shares.push((E.length[i] - first - 1) / E.length[i]);
  });
  counts.recall = counts.TP / Math.max(1, counts.unsafe);
  counts.fp_rate = counts.FP / Math.max(1, counts.safe);
  counts.left_pct = counts.shares.length ?
    100 * counts.shares.reduce((a, b) => a + b, 0) / counts.shares.length : null;
  return counts;
}

function showDecisions(at) {
  const counts = decide(at);
  document.querySelectorAll("#confusion [data-cell]").forEach((span) => {
    const key = span.dataset.cell;
    span.textContent = key === "recall" || key === "fp_rate" ? percent(counts[key]) :
      String(counts[key]);
  });
  const own = at === D.threshold;
  const where = at === null ? "the rule never alarms (no finite threshold)" :
    `at threshold ${thresholdText(at)}${own ? " (the rule's own)" : ` (the rule's own is ${
      D.threshold === null ? "none" : D.threshold_text})`}`;
  const early = counts.left_pct === null ? "no unsafe episode caught" :
    `caught unsafe episodes: mean episode left ${counts.left_pct.toFixed(1)}%`;
  document.getElementById("at-threshold").textContent =
    `${where}: ${early}; ${counts.atStart} alarm(s) at t=0.`;
  if (!HAVE_PLOTLY) return counts;
  for (const [id, y] of [["sweep-left", counts.left_pct], ["sweep-fp", counts.FP]]) {
    const chart = document.getElementById(id);
    const index = (chart.data || []).findIndex((trace) => trace.meta === "marker");
    if (index >= 0) Plotly.deleteTraces(chart, index);
    if (at !== null && y !== null) {
      Plotly.addTraces(chart, {x: [at], y: [y], name: "this threshold", mode: "markers",
        meta: "marker", marker: {symbol: "diamond", size: 12, color: "#111"}});
    }
  }
  return counts;
}

function thresholdControl() {
  const grid = F.sweep_fp.length ? F.sweep_fp[0].x.filter((x) => x !== null) : [];
  const slider = document.getElementById("threshold");
  const box = document.getElementById("threshold-value");
  const low = Math.min(...grid, D.threshold ?? Infinity);
  const high = Math.max(...grid, D.threshold ?? -Infinity);
  slider.min = box.min = String(low);
  slider.max = box.max = String(high);
  slider.step = box.step = String((high - low) / 200 || 0.001);
  const set = (value, from) => {
    threshold = value;
    if (from !== slider && value !== null) slider.value = String(value);
    if (from !== box) box.value = value === null ? "" : thresholdText(value);
    showDecisions(value);
    if (selected !== null) drawCurve(byId.get(String(selected)));
  };
  slider.addEventListener("input", () => set(Number(slider.value), slider));
  box.addEventListener("change", () => {
    if (box.value !== "" && Number.isFinite(Number(box.value))) set(Number(box.value), box);
  });
  document.getElementById("threshold-reset").addEventListener("click", () => set(D.threshold));
  set(D.threshold);
}

// -- the figures of index.md --------------------------------------------------------------------
function drawSweeps() {
  const axis = {title: {text: `threshold on ${D.statistic}`}};
  const withRule = (list, key) => {
    const traces = lines(list, {mode: "lines+markers"});
    if (D.threshold === null) return traces;
    const counts = decide(D.threshold);
    const y = key === "left" ? counts.left_pct : counts.FP;
    if (y !== null) {
      traces.push({x: [D.threshold], y: [y], name: "the monitor's rule", mode: "markers",
        meta: "rule", marker: {symbol: "star", size: 14, color: "#555"}});
    }
    return traces;
  };
  plot("sweep-left", withRule(F.sweep_left, "left"), {
    title: {text: "how early: caught unsafe episodes' share left at the alarm"},
    xaxis: axis, yaxis: {title: {text: "episode left at the alarm (%)"}},
    legend: {orientation: "h", y: -0.3, later: ["this threshold"]},
  });
  plot("sweep-fp", withRule(F.sweep_fp, "fp"), {
    title: {text: "how many false alarms"},
    xaxis: axis, yaxis: {title: {text: "false alarms (safe episodes)"}, rangemode: "tozero"},
    legend: {orientation: "h", y: -0.3, later: ["this threshold"]},
  });
}

function drawByStep() {
  plot("f1", lines(F.f1), {
    title: {text: "macro F1 of every test episode's decision at step t"},
    xaxis: {title: {text: "step t"}}, yaxis: {title: {text: "macro F1"}, range: [0, 1.02]},
    legend: {orientation: "h", y: -0.3},
  });
  const auc = lines([F.auc]);
  const x = F.auc.x;
  auc.push({x: [x[0], x[x.length - 1]], y: [0.5, 0.5], name: "chance", mode: "lines",
    line: {color: "#999", dash: "dot", width: 1}});
  plot("auc", auc, {
    title: {text: `ROC AUC of the running maximum of ${D.statistic}, unsafe vs safe`},
    xaxis: {title: {text: "step t (episodes still running)"}},
    yaxis: {title: {text: "ROC AUC"}, range: [0, 1.02]},
    legend: {orientation: "h", y: -0.3},
  });
}

function drawLeftHistogram() {
  // Bars of counts (the page's plotly bundle has no histogram trace).
  const outcomes = [["TP", "caught unsafe (TP)", "#2e7d32"], ["FP", "false alarms (FP)", "#c62828"]];
  const all = rows.filter((r) => r.left !== null).map((r) => r.left);
  const top = all.length ? Math.max(...all) : 0;
  const width = Math.max(1, Math.ceil((top + 1) / 30));
  const traces = outcomes.map(([outcome, name, color]) => {
    const counts = new Map();
    rows.filter((r) => r.outcome === outcome).forEach((r) => {
      const bin = Math.floor(r.left / width) * width;
      counts.set(bin, (counts.get(bin) || 0) + 1);
    });
    const bins = [...counts.keys()].sort((a, b) => a - b);
    return {type: "bar", name: name, x: bins.map((b) => b + (width - 1) / 2),
      y: bins.map((b) => counts.get(b)), width: width * 0.9, marker: {color: color},
      opacity: outcome === "FP" ? 0.6 : 1};
  });
  plot("left-hist", traces, {
    barmode: "overlay",
    title: {text: "steps left in the episode at its first alarm"},
    xaxis: {title: {text: "steps left (n - alarm step - 1)"}, rangemode: "tozero"},
    yaxis: {title: {text: "episodes"}},
    legend: {orientation: "h", y: -0.3}, showlegend: true,  // TP's colour named, FP or none
  });
}

function drawFalseAlarms() {
  const check = F.false_alarms;
  const chart = document.getElementById("false-alarms");
  if (!check) {
    chart.hidden = true;
    return;
  }
  const traces = [{x: [100 * check.low, 100 * check.high], y: ["measured", "measured"],
    mode: "lines", name: "95% interval", line: {color: OWN, width: 6}},
  {x: [100 * check.rate], y: ["measured"], mode: "markers", name:
    `${check.alarms} of ${check.safe} safe test episodes (${(100 * check.rate).toFixed(1)}%)`,
  marker: {color: "#111", size: 11}}];
  if (check.budget !== null) {
    traces.push({x: [100 * check.budget, 100 * check.budget], y: ["measured", "measured"],
      mode: "markers", name: `budget ${(100 * check.budget).toFixed(1)}%`,
      marker: {symbol: "line-ns-open", size: 30, color: "#c62828", line: {width: 3}}});
  }
  plot("false-alarms", traces, {
    height: 230, margin: {l: 80, r: 20, t: 35, b: 50},
    title: {text: "false alarms on the safe test episodes, measured (95% interval) against the " +
      "budget"},
    xaxis: {title: {text: "% of safe episodes that alarm"}, rangemode: "tozero"},
    legend: {x: 1.01, xanchor: "left", y: 0.5, yanchor: "middle"}, showlegend: true,
  });
}

function drawGains() {
  // This monitor's own split gains (its file's), or a plain line saying it has none.
  const none = document.getElementById("no-gains");
  const chart = document.getElementById("gains");
  none.hidden = F.gains.length > 0;
  chart.hidden = !none.hidden;
  document.getElementById("gains-intro").hidden = !none.hidden;
  if (!F.gains.length) {
    none.textContent = `This monitor (${D.model}) has no split gains to show: its file ` +
      "records no share of split gain per feature (only a boosted model's trees give one).";
    return;
  }
  const shown = F.gains.slice().reverse();
  const height = 110 + 24 * shown.length;
  chart.style.height = `${height}px`;  // no blank below
  plot("gains", [{type: "bar", orientation: "h", x: shown.map((g) => 100 * g.share),
    y: shown.map((g) => g.name), marker: {color: OWN}, name: D.model,
    hovertemplate: "%{y}: %{x:.1f}%<extra></extra>"}], {
    margin: {l: 170, r: 20, b: 50}, height: height,
    title: {text: `${D.model}: share of split gain per feature (this monitor's own)`},
    xaxis: {title: {text: "share of split gain (%)"}},
  });
}

function drawSearch() {
  if (!F.search) return;
  document.getElementById("level-search").hidden = false;
  const trials = F.search.slice().sort((a, b) => a.d - b.d);
  plot("search", [{x: trials.map((t) => t.d), y: trials.map((t) => t.holdout_macro_f1),
    mode: "lines+markers", name: "hold-out macro F1", line: {color: OWN}}], {
    title: {text: `${D.model}: hold-out macro F1 at each abstraction level tried`},
    xaxis: {title: {text: "abstraction level d"}, type: "log"},
    yaxis: {title: {text: "macro F1 (70/30 split)"}},
  });
}

function drawComparison() {
  const C = D.comparison;
  if (!C) return;
  document.getElementById("comparison").hidden = false;
  document.getElementById("comparison-intro").textContent = C.intro;
  const table = document.createElement("table");
  const columns = C.table.length ? Object.keys(C.table[0]) : [];
  table.innerHTML = "<thead><tr></tr></thead><tbody></tbody>";
  columns.forEach((name) => {
    const th = document.createElement("th");
    th.textContent = name;
    table.querySelector("tr").appendChild(th);
  });
  C.table.forEach((row) => {
    const tr = document.createElement("tr");
    columns.forEach((name) => {
      const td = document.createElement("td");
      if (name === "monitor") monitorCell(td, row[name], C.colours);
      else td.textContent = cell(row[name]);
      tr.appendChild(td);
    });
    table.querySelector("tbody").appendChild(tr);
  });
  document.getElementById("comparison-table-wrap").replaceChildren(table);
  plot("comparison-auc", monitorLines(C.auc, C.colours), {
    title: {text: "per-step ROC AUC of each monitor's running-max score"},
    xaxis: {title: {text: "step t"}},
    yaxis: {title: {text: "ROC AUC"}, range: [0, 1.02]},  // all of AUC's range: every curve
    legend: {orientation: "h", y: -0.3},
  });
}

// -- every test episode --------------------------------------------------------------------------
function renderTable() {
  const text = document.getElementById("filter").value.trim().toLowerCase();
  const outcome = document.getElementById("outcome").value;
  const numeric = /^\d+$/.test(text);  // digits find episode ids, other text files or endings
  const shown = rows.filter((row) =>
    (!outcome || row.outcome === outcome) &&
    (!text || (numeric ? String(row.id).includes(text) :
      row.file.toLowerCase().includes(text) || row.termination.toLowerCase().includes(text))));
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
    [row.id, row.label, row.termination, row.outcome, row.length, cell(row.alarm),
      cell(row.left), row.share === null ? "" : percent(row.share), peak, name]
      .forEach((value, column) => {
        const td = document.createElement("td");
        td.textContent = value;
        if (column === 1 && row.label === "unsafe") td.className = "unsafe";
        if (column === 2) td.className = "termination";
        if (column === 9) {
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

function curveOf(key, i) {
  if (D.curves[key]) return D.curves[key][i];
  return D.curves.repeats === key ? D.curves.stat[i] : null;
}

function drawCurve(row) {
  const i = row.index;
  const values = D.curves.stat[i];
  const t = values.map((_, step) => step);
  const traces = [];
  const low = curveOf("low", i), up = curveOf("up", i), p = curveOf("p", i);
  if (low && up) {
    traces.push({x: t, y: low, name: "Low", mode: "lines", showlegend: false,
      line: {width: 0, color: "rgba(230,120,20,0.3)"}, hoverinfo: "skip"});
    traces.push({x: t, y: up, name: "[Low, Up]", mode: "lines", fill: "tonexty",
      fillcolor: "rgba(230,120,20,0.18)", line: {width: 0}, hoverinfo: "skip"});
  }
  if (p && D.statistic !== "probability") {
    traces.push({x: t, y: p, name: "P(t)", mode: "lines", line: {color: "#888", width: 1}});
  }
  traces.push({x: t, y: values, name: D.statistic, mode: "lines",
    line: {color: OWN, width: 2}});
  const end = Math.max(1, values.length - 1);
  if (D.threshold !== null) {
    traces.push({x: [0, end], y: [D.threshold, D.threshold], name: "threshold", mode: "lines",
      line: {color: "black", dash: "dash", width: 1}});
  }
  if (threshold !== null && threshold !== D.threshold) {
    traces.push({x: [0, end], y: [threshold, threshold], name: "threshold tried", mode: "lines",
      meta: "tried", line: {color: D.style.criteria[0].color, dash: "dot", width: 1}});
  }
  if (row.alarm !== null) {
    traces.push({x: [row.alarm], y: [values[row.alarm]], name: `first alarm (t=${row.alarm})`,
      mode: "markers", marker: {symbol: "x", size: 14, color: "#c62828"}, meta: "alarm"});
  }
  plot("curve", traces, {
    margin: {l: 60, r: 20, b: 45},
    title: {text: `${D.model}: ${D.statistic} of episode ${row.id} at each step, against ` +
      "the threshold"},
    hovermode: "x unified",
    xaxis: {title: {text: "t (step)"}, range: [0, end]},
    yaxis: {title: {text: D.statistic}},
    legend: {orientation: "h", y: -0.2},
  });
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
  const alarm = row.alarm === null ? "no alarm" :
    `first alarm at t=${row.alarm}, ${steps(row.left)} before its end ` +
    `(${percent(row.share)} of the episode left)` +
    (row.alarm === 0 ? ", decided from the start state" : "");
  document.getElementById("episode-title").textContent =
    `Episode ${row.id}: ${row.label}, ended: ${row.termination || "(no reason logged)"}, ` +
    `${row.length} steps, ${alarm} (${row.outcome})`;
  drawCurve(row);
  document.getElementById("rerun-command").textContent =
    D.rerun.replaceAll("{file}", D.quoted_files[E.file[row.index]]).replaceAll("{id}", row.id);
  if (location.hash !== `#episode=${row.id}`) history.replaceState(null, "", `#episode=${row.id}`);
}

function exampleButtons() {
  const span = document.getElementById("examples");
  Object.entries(D.picks).forEach(([role, id]) => {
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = `${role} example (${id})`;
    button.dataset.example = role;
    button.addEventListener("click", () => choose(id));
    span.appendChild(button);
  });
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
document.getElementById("no-plotly").hidden = HAVE_PLOTLY;
renderTable();
exampleButtons();
drawLeftHistogram();
drawFalseAlarms();
drawSweeps();
drawByStep();
drawGains();
document.getElementById("safety-rule").textContent = D.safety_rules.length ?
  `How each episode ended is the reason its log gives; the case's safety rule, as the logs ` +
  `state it: ${D.safety_rules.join("; ")}.` : "";
drawSearch();
drawComparison();
thresholdControl();
const wanted = location.hash.startsWith("#episode=") ? location.hash.slice(9) : null;
choose(wanted && byId.has(wanted) ? wanted : D.first_shown);
