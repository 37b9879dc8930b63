// Encore dashboard: live run progress over server-sent events, and confirmations. No build step.
(function () {
  "use strict";

  var encore = (window.encore = { events: 0, loadedAt: Date.now() + ":" + Math.random(), streams: [] });
  var KINDS = { done: "good", running: "running", queued: "idle" };

  function badge(text, kind) {
    var span = document.createElement("span");
    span.className = "badge " + (kind || "");
    span.textContent = text;
    return span;
  }

  function outcome(e) {
    if (e.state === "failed") return badge("infrastructure", "bad");
    if (e.state !== "done") return badge(e.state, e.state === "leased" ? "running" : "idle");
    if (e.success === null || e.success === undefined) return badge("finished", "");  // not shown to this key
    return e.success ? badge("success", "good") : badge("failure", "bad");
  }

  function fixed(value, digits) {
    return value === null || value === undefined ? "-" : Number(value).toFixed(digits);
  }

  function setField(root, name, value) {
    root.querySelectorAll('[data-field="' + name + '"]').forEach(function (el) {
      if (value instanceof Node) {
        el.replaceChildren(value.cloneNode(true));
      } else {
        el.textContent = value;
      }
    });
  }

  function callsText(calls) {
    var families = (calls && calls.by_family) || {};
    return Object.keys(families).sort().map(function (k) { return k + " " + families[k]; }).join(", ");
  }

  function updateRun(run) {
    document.querySelectorAll('[data-run="' + run.id + '"]').forEach(function (root) {
      if (root.matches("tr[data-seed]")) return;
      setField(root, "state", badge(run.state, KINDS[run.state]));
      setField(root, "progress", run.finished + "/" + run.total);
      root.querySelectorAll('[data-field="meter"] .meter > span').forEach(function (bar) {
        bar.style.width = (run.total ? (100 * run.finished) / run.total : 0).toFixed(1) + "%";
      });
      if (run.successes !== null && run.successes !== undefined) setField(root, "successes", String(run.successes));
      if (run.state === "done" && root.dataset.reloadWhenDone && !root.dataset.reloading) {
        root.dataset.reloading = "1";
        window.setTimeout(function () { window.location.reload(); }, 300);
      }
    });
    (run.episodes || []).forEach(function (e) {
      var finished = e.state === "done" || e.state === "failed";
      document.querySelectorAll('tr[data-run="' + run.id + '"][data-seed="' + e.seed + '"]').forEach(function (row) {
        setField(row, "outcome", outcome(e));
        setField(row, "exit", e.exit_reason || "");
        setField(row, "steps", e.steps === null ? "-" : String(e.steps));
        setField(row, "sim", fixed(e.sim_time, 2));
        setField(row, "wall", fixed(e.wall_time, 2));
        setField(row, "calls", callsText(e.calls));
        if (finished && !row.querySelector('[data-field="media"] a')) {
          var a = document.createElement("a");
          a.href = "/runs/" + run.id + "/episodes/" + e.seed + "#video";
          a.textContent = "\u25B6 episode";
          setField(row, "media", a);
        }
      });
      document.querySelectorAll('[data-run="' + run.id + '"][data-reload-when-seed="' + e.seed + '"]').forEach(
        function (root) {
          if (finished && !root.dataset.reloading) {
            root.dataset.reloading = "1";
            window.setTimeout(function () { window.location.reload(); }, 300);
          }
        });
    });
  }

  function listen(url) {
    if (!window.EventSource) return;
    var source = new EventSource(url);
    encore.streams.push(source);
    source.addEventListener("run", function (message) {
      encore.events += 1;
      document.body.dataset.events = String(encore.events);
      try {
        updateRun(JSON.parse(message.data));
      } catch (err) {
        console.error(err);
      }
    });
    source.addEventListener("end", function () {
      source.close();
      document.body.dataset.streamEnded = "1";
    });
  }

  document.addEventListener("submit", function (event) {
    var form = event.target;
    if (form.dataset && form.dataset.confirm && !window.confirm(form.dataset.confirm)) event.preventDefault();
  });

  // Start frames a worker is still rendering: ask again until the frame is there, then show it.
  document.querySelectorAll("img[data-pending]").forEach(function (img) {
    var src = img.getAttribute("src");
    function poll(delay) {
      fetch(src, { cache: "no-store", credentials: "same-origin" }).then(function (response) {
        if (response.status === 202) setTimeout(function () { poll(Math.min(delay * 2, 30000)); }, delay);
        else if (response.ok) { img.src = src + "?rendered=1"; delete img.dataset.pending; }
      });
    }
    setTimeout(function () { poll(2000); }, 2000);
  });

  document.querySelectorAll("[data-events]").forEach(function (el) {
    el.dataset.events.split(",").forEach(function (url) {
      if (url) listen(url);
    });
  });
})();
