/* The dashboard's interactive plots (uPlot, served by adt): drag across a plot to zoom into
   that time span, double-click to zoom out again; the plots of one page move together. */
"use strict";
(function () {
  var COLORS = [["#d9480f", "rgba(217,72,15,0.18)"], ["#1f5fa8", "rgba(31,95,168,0.16)"]];
  var LABEL = "#1c2430";
  var charts = [];

  function width(el) { return Math.max(280, el.clientWidth || 800); }

  function syncX(chart) {
    /* a zoom of one plot zooms the others of the page to the same span */
    return function (u, key) {
      if (key !== "x" || syncX.busy) { return; }
      syncX.busy = true;
      charts.forEach(function (c) {
        if (c !== u && c.syncGroup === chart.syncGroup) {
          c.setScale("x", {min: u.scales.x.min, max: u.scales.x.max});
        }
      });
      syncX.busy = false;
    };
  }

  function make(el, opts, data, group) {
    el.textContent = "";
    opts.width = width(el);
    opts.cursor = {sync: {key: group}, drag: {x: true, y: false}};
    var holder = {syncGroup: group};
    opts.hooks = {setScale: [syncX(holder)]};
    var u = new window.uPlot(opts, data, el);
    u.syncGroup = group;
    charts.push(u);
    return u;
  }

  window.addEventListener("resize", function () {
    charts.forEach(function (u) { u.setSize({width: width(u.root.parentNode), height: u.height}); });
  });

  function metricChart() {
    var el = document.getElementById("metric-chart");
    var src = document.getElementById("metric-data");
    if (!el || !src || !window.uPlot) { return; }
    var d = JSON.parse(src.textContent);
    make(el, {
      height: 220,
      scales: {x: {time: false}},
      axes: [{label: "version"}, {label: "alpha MAE [deg]"}],
      series: [{label: "version"}, {label: "held-out alpha MAE [deg]", stroke: COLORS[1][0],
                spanGaps: true, points: {size: 6}}]
    }, [d.number, d.alpha_mae_deg], "metric");
  }

  function traceCharts() {
    var alphaEl = document.getElementById("alpha-chart");
    var vyEl = document.getElementById("vy-chart");
    var pick = document.getElementById("trace-dataset");
    var note = document.getElementById("trace-note");
    if (!alphaEl || !pick || !window.uPlot) { return; }
    var versions = alphaEl.getAttribute("data-versions").split(",");

    function draw() {
      var ds = pick.value;
      note.textContent = "loading " + ds + " …";
      Promise.all(versions.map(function (v) {
        return window.fetch("/ui/data/models/" + encodeURIComponent(v) + "/trace?dataset=" + encodeURIComponent(ds))
          .then(function (res) {
            return res.json().then(function (body) {
              if (!res.ok) { throw new Error(v + ": " + (body.error || res.status)); }
              return body;
            });
          });
      })).then(function (traces) {
        charts = charts.filter(function (c) { if (c.syncGroup === "trace") { c.destroy(); return false; } return true; });
        var first = traces[0];
        var same = traces.filter(function (t) { return t.t_s.length === first.t_s.length; });
        var aSeries = [{label: "t [s]"}, {label: "alpha (" + first.labels + ") [deg]", stroke: LABEL, width: 1}];
        var aData = [first.t_s, first.alpha_deg];
        var bands = [];
        same.forEach(function (t, i) {
          var c = COLORS[i % COLORS.length];
          var base = aData.length;
          aSeries.push({label: t.version + " alpha [deg]", stroke: c[0], width: 1.5, dash: [6, 3]});
          aSeries.push({label: t.version + " 95 % low", stroke: c[1], width: 0.5});
          aSeries.push({label: t.version + " 95 % high", stroke: c[1], width: 0.5});
          aData.push(t.mean_deg, t.lo_deg, t.hi_deg);
          bands.push({series: [base + 2, base + 1], fill: c[1]});
        });
        make(alphaEl, {height: 300, scales: {x: {time: false}}, bands: bands,
                       axes: [{label: "time [s]"}, {label: "sideslip alpha [deg]"}],
                       series: aSeries}, aData, "trace");
        var vSeries = [{label: "t [s]"}, {label: "v_y (" + first.labels + ") [m/s]", stroke: LABEL, width: 1}];
        var vData = [first.t_s, first.vy_mps];
        same.forEach(function (t, i) {
          vSeries.push({label: t.version + " vx tan(alpha) [m/s]", stroke: COLORS[i % COLORS.length][0], width: 1.5, dash: [6, 3]});
          vData.push(t.vy_pred_mps);
        });
        if (vyEl) {
          make(vyEl, {height: 220, scales: {x: {time: false}},
                      axes: [{label: "time [s]"}, {label: "lateral velocity [m/s]"}],
                      series: vSeries}, vData, "trace");
        }
        note.textContent = traces.map(function (t) {
          return t.version + ": " + t.rows + " rows, alpha MAE " + t.summary.alpha_mae_deg.toFixed(3) +
            " deg, " + (100 * t.summary.inside_band_share).toFixed(1) + " % inside its 95 % band" +
            (t.thinned_every > 1 ? " (every " + t.thinned_every + "th row drawn)" : "");
        }).join(" · ") + (same.length < traces.length ? " · labels differ: only " + first.version + " drawn" : "");
        alphaEl.setAttribute("data-drawn", ds);
      }).catch(function (err) {
        note.textContent = "no plot: " + err.message;
      });
    }

    pick.addEventListener("change", draw);
    draw();
  }

  /* the trucks page: one plot per figure, one line per truck, x the drives' end [s] */
  function fleetCharts() {
    var src = document.getElementById("fleet-data");
    if (!src || !window.uPlot) { return; }
    var d = JSON.parse(src.textContent);
    var palette = ["#1f5fa8", "#d9480f", "#2b8a3e", "#7048e8", "#c2255c", "#0b7285", "#e67700", "#495057"];
    var names = {};  /* a time -> the drives that ended then */
    d.series.forEach(function (s) {
      s.t.forEach(function (t, i) { names[t] = (names[t] ? names[t] + ", " : "") + s.label.split(" ")[0] + " " + s.drives[i]; });
    });
    d.metrics.forEach(function (m) {
      var el = document.getElementById("fleet-" + m.key);
      if (!el) { return; }
      var data = window.uPlot.join(d.series.map(function (s) { return [s.t, s[m.key]]; }));
      var series = [{label: "drive ended", value: function (u, v) {
        return v == null ? "" : new Date(v * 1000).toISOString().replace("T", " ").slice(0, 19) + "Z " + (names[v] || "");
      }}];
      d.series.forEach(function (s, i) {
        series.push({label: s.label, stroke: palette[i % palette.length], width: 1.5,
                     spanGaps: true, points: {size: 6}});
      });
      make(el, {height: 180, scales: {x: {time: true}},
                tzDate: function (ts) { return window.uPlot.tzDate(new Date(ts * 1000), "Etc/UTC"); },
                axes: [{label: "drive ended (UTC)"}, {label: m.label}], series: series}, data, "fleet");
      el.setAttribute("data-drawn", String(data[0].length));
    });
  }

  document.addEventListener("DOMContentLoaded", function () {
    fleetCharts();
    metricChart();
    traceCharts();
  });
  window.adtCharts = function () { return charts; };
})();
