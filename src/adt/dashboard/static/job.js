/* A job's page: while the job is queued or running, its state, times, outputs and log tail
   are fetched again every half second (from /ui/data/jobs/ID, what the page was rendered from). */
"use strict";
(function () {
  var POLL_MS = 500;

  function set(id, text) {
    var el = document.getElementById(id);
    if (el && el.textContent !== text) { el.textContent = text; }
  }

  function update(s) {
    var j = s.job;
    var state = document.getElementById("job-state");
    state.textContent = j.state;
    state.className = "badge " + j.state;
    set("job-attempts", String(j.attempts));
    set("job-created", s.created);
    set("job-started", s.started);
    set("job-finished", s.finished);
    set("job-waited", s.waited);
    set("job-ran", s.ran);
    set("job-error", j.error || "");
    set("job-inputs", JSON.stringify(j.inputs, null, 2));
    set("job-outputs", JSON.stringify(j.outputs, null, 2));
    var log = document.getElementById("job-log");
    var text = s.log.length ? s.log.join("\n") + "\n" : "";
    if (log.textContent !== text) {
      var atEnd = log.scrollTop + log.clientHeight >= log.scrollHeight - 4;
      log.textContent = text;
      if (atEnd) { log.scrollTop = log.scrollHeight; }
    }
    set("log-count", s.log_lines + " lines" + (s.log_lines > s.log.length ? ", the last " + s.log.length + " shown" : ""));
    document.getElementById("cancel-button").hidden = !(j.state === "queued" || j.state === "running");
    document.getElementById("retry-button").hidden = !(j.state === "failed" || j.state === "cancelled");
    set("job-live", s.final ? "" : "updating");
    document.getElementById("job").setAttribute("data-final", s.final ? "true" : "false");
  }

  function poll(id) {
    window.fetch("/ui/data/jobs/" + encodeURIComponent(id), {headers: {"Accept": "application/json"}})
      .then(function (res) { if (!res.ok) { throw new Error("job " + id + ": " + res.status); } return res.json(); })
      .then(function (s) {
        update(s);
        if (!s.final) { window.setTimeout(function () { poll(id); }, POLL_MS); }
      })
      .catch(function (err) {
        set("job-live", "not updating: " + err.message + " (retrying)");
        window.setTimeout(function () { poll(id); }, 5 * POLL_MS);
      });
  }

  document.addEventListener("DOMContentLoaded", function () {
    var box = document.getElementById("job");
    if (box && box.getAttribute("data-final") !== "true") {
      window.setTimeout(function () { poll(box.getAttribute("data-job-id")); }, POLL_MS);
    }
  });
})();
