// What every page's charts share: one way to draw a chart, its title clear of Plotly's toolbar.
"use strict";
const HAVE_PLOTLY = typeof Plotly !== "undefined";
const CONFIG = {displaylogo: false, responsive: true};
const TOOLBAR = 34;  // px: the band at a chart's top where Plotly's toolbar (modebar) shows

// A chart drawn into element `id`; its title (if any) starts below the toolbar's band, so the
// toolbar, shown on hover, never covers it.
function plot(id, traces, layout) {
  if (!HAVE_PLOTLY) return;
  const margin = Object.assign({l: 60, r: 20, t: 40, b: 50}, layout.margin);
  const full = Object.assign({}, layout, {margin: margin});
  if (layout.title) {
    full.title = Object.assign({font: {size: 13}}, layout.title,
      {yref: "container", y: 1, yanchor: "top", pad: {t: TOOLBAR}});
    margin.t = Math.max(margin.t, TOOLBAR + 34);
  }
  if (layout.legend && layout.legend.orientation === "h" && layout.legend.y < 0) {
    full.legend = legendBelow(document.getElementById(id), traces, layout, margin);
  }
  Plotly.react(id, traces, full, CONFIG);
}

const UNDER_AXIS = 62;  // px under the plot that the x axis's tick labels and title take
const LEGEND_ROW = 20;  // px a row of a legend takes

// A horizontal legend under the x axis's title (a share of the plot's height would put it on
// the title in a short chart): its rows counted from its labels' lengths at this width, the
// bottom margin grown to hold them. legend.later: names of traces the page adds afterwards.
function legendBelow(element, traces, layout, margin) {
  const height = layout.height || element.clientHeight || 360;
  const width = (element.clientWidth || 600) - margin.l - margin.r;
  const names = traces.filter((t) => t.showlegend !== false && t.name).map((t) => t.name)
    .concat(layout.legend.later || []);
  // An entry: its swatch and gap, then ~6 px a character. Entries that do not fit on one row
  // are laid out by Plotly in columns as wide as the widest.
  const entries = names.map((name) => 50 + 6 * String(name).length);
  const perRow = Math.max(1, Math.floor(width / Math.max(1, ...entries)));
  const total = entries.reduce((a, b) => a + b, 0);
  const rows = total <= width ? 1 : Math.ceil(entries.length / perRow);
  margin.b = Math.max(margin.b, UNDER_AXIS + rows * LEGEND_ROW + 12);
  const legend = Object.assign({}, layout.legend, {x: 0, xanchor: "left", yanchor: "top",
    y: -UNDER_AXIS / Math.max(60, height - margin.t - margin.b)});
  delete legend.later;
  return legend;
}

// One line per monitor, each in its colour (the page's data: the same on every chart and page).
function monitorLines(list, colours) {
  return list.map((line) => ({x: line.x, y: line.y, name: line.label, mode: "lines",
    line: {color: colours[line.label], width: 2}}));
}

// A table cell naming a monitor, its colour beside the name (as its lines and bars are drawn).
function monitorCell(td, name, colours) {
  const swatch = document.createElement("span");
  swatch.className = "swatch";
  swatch.style.background = colours[name] || "transparent";
  td.replaceChildren(swatch, document.createTextNode(name));
}
