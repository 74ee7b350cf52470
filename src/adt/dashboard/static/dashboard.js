/* adt dashboard: the admin token (kept in this tab's sessionStorage only), messages, and the
   admin actions, each sent to the server's own API with the token as a Bearer header. */
"use strict";
(function () {
  var KEY = "adt-dashboard-token";

  function token() {
    try { return window.sessionStorage.getItem(KEY) || ""; } catch (e) { return ""; }
  }

  function showToken() {
    var state = document.getElementById("token-state");
    if (state) { state.textContent = token() ? "token set (this tab)" : "read-only"; }
  }

  function toast(text, isError) {
    var box = document.getElementById("toast");
    if (!box) { return; }
    box.textContent = text;
    box.className = "show" + (isError ? " error" : "");
    window.clearTimeout(toast.timer);
    toast.timer = window.setTimeout(function () { box.className = ""; }, isError ? 12000 : 5000);
  }

  /* fetch(path) on this server's API; resolves to the JSON answer, rejects with an Error
     whose message is the server's one line and its status. */
  function api(method, path, body) {
    var headers = {"Accept": "application/json"};
    var t = token();
    if (t) { headers["Authorization"] = "Bearer " + t; }
    if (body !== undefined) { headers["Content-Type"] = "application/json"; }
    return window.fetch(path, {
      method: method, headers: headers, credentials: "omit",
      body: body === undefined ? undefined : JSON.stringify(body)
    }).then(function (res) {
      return res.text().then(function (text) {
        var data = null;
        try { data = text ? JSON.parse(text) : null; } catch (e) { data = null; }
        if (!res.ok) {
          var why = (data && (data.error || data.detail)) || text || res.statusText;
          if (typeof why !== "string") { why = JSON.stringify(why); }
          var hint = "";
          if (res.status === 401) { hint = t ? " (the token typed above is not accepted)" : " (type an admin token at the top)"; }
          if (res.status === 403 && t) { hint = " (this token's role may not do it)"; }
          var err = new Error("refused, " + res.status + ": " + why + hint);
          err.status = res.status;
          throw err;
        }
        return data;
      });
    });
  }

  function done(text) {
    toast(text, false);
    window.setTimeout(function () { window.location.reload(); }, 900);
  }

  function failed(err) { toast(err.message || String(err), true); }

  function moveAlias(alias, ref, onlyIfAt, who) {
    var body = {ref: ref, only_if_at: onlyIfAt};
    if (who) { body.who = who; }
    return api("PUT", "/v1/aliases/" + encodeURIComponent(alias), body)
      .then(function (v) { done(alias + " now points at " + v.name); }, failed);
  }

  function onClick(ev) {
    var el = ev.target.closest("[data-action]");
    if (!el) { return; }
    var action = el.getAttribute("data-action");
    if (action === "move-alias") {
      var at = el.getAttribute("data-only-if-at");
      var who = document.getElementById("rollback-who");
      moveAlias(el.getAttribute("data-alias"), el.getAttribute("data-ref"),
                at === "" ? null : parseInt(at, 10), who ? who.value.trim() : "");
    } else if (action === "cancel-job" || action === "retry-job") {
      var id = el.getAttribute("data-job");
      var verb = action === "cancel-job" ? "cancel" : "retry";
      api("POST", "/v1/jobs/" + encodeURIComponent(id) + "/" + verb)
        .then(function (job) { done("job " + job.id + " is " + job.state); }, failed);
    } else if (action === "stop-rollout") {
      var rollout = el.getAttribute("data-rollout");
      api("POST", "/v1/rollouts/" + encodeURIComponent(rollout) + "/stop")
        .then(function (r) { done("rollout " + r.id + " is " + r.state + ": the canary trucks are back on " + (r.incumbent || "the incumbent")); }, failed);
    }
  }

  function onMoveForm(ev) {
    ev.preventDefault();
    var form = ev.target;
    var alias = form.elements["alias"].value.trim();
    var data = document.getElementById("aliases-data");
    var now = data ? JSON.parse(data.textContent) : {};
    var at = Object.prototype.hasOwnProperty.call(now, alias) ? now[alias] : null;
    moveAlias(alias, form.getAttribute("data-ref"), at, form.elements["who"].value.trim());
  }

  document.addEventListener("DOMContentLoaded", function () {
    showToken();
    var form = document.getElementById("token-form");
    if (form) {
      form.addEventListener("submit", function (ev) {
        ev.preventDefault();
        var input = document.getElementById("token-input");
        var t = input.value.trim();
        input.value = "";
        try {
          if (t) { window.sessionStorage.setItem(KEY, t); } else { window.sessionStorage.removeItem(KEY); }
        } catch (e) { toast("this browser keeps no session storage: the token cannot be kept", true); }
        showToken();
        if (t) { toast("token kept for this tab only; the server checks it on each action", false); }
      });
      document.getElementById("token-forget").addEventListener("click", function () {
        try { window.sessionStorage.removeItem(KEY); } catch (e) { /* nothing kept */ }
        showToken();
        toast("token forgotten", false);
      });
    }
    document.addEventListener("click", onClick);
    var move = document.getElementById("move-form");
    if (move) { move.addEventListener("submit", onMoveForm); }
  });

  window.adt = {api: api, toast: toast, token: token};
})();
