"""A run followed live in the browser (``shokunin run ... --live [PORT]``): a page served on
127.0.0.1 that shows the tree with each node's status as the run ticks, the latest journal
events, the force on the wrist as the F/T sensor reports it, and the workflow's running plots:
each number a node adds to a list figure (a scan's coverage per view, a bend's drag fed) as
it comes, and each bend's springback (measured, true where simulated, commanded).

The page gets what happens over one server-sent-event stream: every journal event as it is
written (a page opened late is sent those before it first), and the wrench at most LIVE_HZ.
Nothing is polled. Each page has a bounded queue of its own; a page that does not keep up loses
its oldest messages, and a closed one is forgotten, so no browser can hold up or stop the run.
"""

from __future__ import annotations

import functools
import http.server
import json
import queue
import threading
from typing import Any

import orjson

from shokunin.report import STATUS_COLOURS

LIVE_HZ = 10.0  # the most wrench messages a second a page is sent
QUEUE = 2_000  # messages a page may fall behind by before it loses the oldest
HISTORY = 20_000  # journal events kept for a page opened late


class LiveView:
    """Serves the live page on 127.0.0.1:``port`` (0: a free port; ``port`` says which) until
    :meth:`close`. ``event`` and ``message`` are the journal's and the bus's sinks; ``clock`` (s)
    paces the wrench."""

    def __init__(self, port: int, clock):
        self.clock = clock
        self.start = clock()
        self._lock = threading.Lock()
        self._pages: list[queue.Queue] = []
        self._history: list[bytes] = []
        self._wrench_at = -float("inf")
        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", port), self._handler())
        self._server.daemon_threads = True
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, name="live-view", daemon=True)
        self._thread.start()

    @functools.cached_property
    def page(self) -> bytes:
        """The page, plotly's script inlined: built when first asked for."""
        from plotly.offline import get_plotlyjs

        return PAGE.replace("/*PLOTLY*/", get_plotlyjs()).encode()

    def event(self, event: str, /, **fields: Any) -> None:
        """A journal event (``t`` from the view's start, as the journal has it), to every page."""
        record = {"t": round(self.clock() - self.start, 6), "event": event}
        record.update((k, v) for k, v in fields.items() if k not in record)
        self._send({**record, "stream": "journal"}, keep=True)

    def message(self, key: str, message: dict[str, Any]) -> None:
        """A bus message: the F/T sensor's, at most LIVE_HZ, to every page."""
        if not key.endswith("/ft/state") or "force" not in message:
            return
        now = self.clock()
        if now - self._wrench_at < 1.0 / LIVE_HZ:
            return
        self._wrench_at = now
        self._send({"stream": "wrench", "t": message.get("t"), "force": message["force"]}, keep=False)

    def close(self) -> None:
        self._send(None, keep=False)
        self._server.shutdown()
        self._server.server_close()

    def _send(self, item: dict[str, Any] | None, keep: bool) -> None:
        data = None if item is None else orjson.dumps(item, default=str)
        with self._lock:
            if keep and data is not None:
                self._history.append(data)
                del self._history[:-HISTORY]
            pages = list(self._pages)
        for page in pages:
            _put(page, data)

    def _follow(self) -> tuple[queue.Queue, list[bytes]]:
        page: queue.Queue = queue.Queue(QUEUE)
        with self._lock:
            self._pages.append(page)
            return page, list(self._history)

    def _leave(self, page: queue.Queue) -> None:
        with self._lock:
            if page in self._pages:
                self._pages.remove(page)

    def _handler(self):
        view = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # the run's console is the run's
                pass

            def do_GET(self) -> None:  # noqa: N802 - http.server's name
                if self.path == "/":
                    self._page()
                elif self.path == "/events":
                    self._events()
                else:
                    self.send_error(404)

            def _page(self) -> None:
                body = view.page
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def _events(self) -> None:
                page, history = view._follow()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "text/event-stream")
                    self.send_header("Cache-Control", "no-cache")
                    self.end_headers()
                    for data in history:
                        self.wfile.write(b"data: " + data + b"\n\n")
                    self.wfile.flush()
                    while (data := page.get()) is not None:
                        self.wfile.write(b"data: " + data + b"\n\n")
                        self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):  # the page was closed
                    pass
                finally:
                    view._leave(page)

        return Handler


def _put(page: queue.Queue, data: bytes | None) -> None:
    """Queue ``data`` for a page, losing its oldest when it is full: never waits."""
    while True:
        try:
            page.put_nowait(data)
            return
        except queue.Full:
            try:
                page.get_nowait()
            except queue.Empty:
                pass


PAGE = (
    """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>shokunin live</title><link rel="icon" href="data:,">
<style>
body { font-family: sans-serif; margin: 1.5em; }
ul.tree, ul.tree ul { list-style: none; padding-left: 1.2em; }
.badge { display: inline-block; min-width: 5.5em; color: white; border-radius: 3px; padding: 0 4px; margin-right: 6px; }
#events { font-family: monospace; font-size: 12px; max-height: 20em; overflow: auto; }
</style>
<script>/*PLOTLY*/</script></head><body>
<h1 id="title">shokunin live</h1>
<p id="result">running</p>
<h2>tree</h2><ul class="tree" id="tree"></ul>
<h2>force on the wrist</h2><div id="force" style="height: 300px"></div>
<div id="springback-section" hidden><h2>springback per bend</h2><div id="springback" style="height: 300px"></div></div>
<div id="figures"></div>
<h2>latest events</h2><div id="events"></div>
<script>
const colours = """
    + json.dumps(STATUS_COLOURS)
    + """;
Plotly.newPlot("force", [{x: [], y: [], name: "along z, N"}, {x: [], y: [], name: "across, N"}],
               {margin: {t: 10}, xaxis: {title: "s"}});
function springback(row) {
  const section = document.getElementById("springback-section");
  if (section.hidden) {
    section.hidden = false;
    Plotly.newPlot("springback", ["measured", "true (sim)", "commanded"].map(
      (name, i) => ({x: [], y: [], name: name + ", °", type: i < 2 ? "bar" : "scatter", mode: "markers"})),
      {margin: {t: 10}, barmode: "group"});
  }
  const label = "bend " + row.bend;
  Plotly.extendTraces("springback", {x: [[label], [label], [label]],
    y: [[row.springback_deg], [row.true_springback_deg], [row.commanded_deg]]}, [0, 1, 2]);
}
function figure(name, value) {
  if (name === "bends_made" && value && typeof value === "object") return springback(value);
  if (typeof value !== "number") return;
  let plot = document.querySelector(`[data-figure="${CSS.escape(name)}"]`);
  if (!plot) {
    const heading = document.createElement("h2");
    heading.textContent = name + " step by step";
    plot = document.createElement("div");
    plot.dataset.figure = name;
    plot.style.height = "250px";
    document.getElementById("figures").append(heading, plot);
    Plotly.newPlot(plot, [{x: [], y: [], mode: "lines+markers", name: name}],
                   {margin: {t: 10}, xaxis: {title: "step"}});
  }
  Plotly.extendTraces(plot, {x: [[plot.data[0].x.length + 1]], y: [[value]]}, [0]);
}
function node(path) {
  let item = document.querySelector(`[data-node="${CSS.escape(path)}"]`);
  if (item) return item;
  const cut = path.lastIndexOf("/");
  const parent = cut < 0 ? null : node(path.slice(0, cut));
  item = document.createElement("li");
  item.dataset.node = path;
  item.innerHTML = '<span class="badge"></span><span class="name"></span><ul></ul>';
  item.querySelector(".name").textContent = path.slice(cut + 1);
  (parent ? parent.querySelector(":scope > ul") : document.getElementById("tree")).appendChild(item);
  return item;
}
const stream = new EventSource("/events");
stream.onmessage = (message) => {
  const item = JSON.parse(message.data);
  if (item.stream === "wrench") {
    const [x, y, z] = item.force;
    Plotly.extendTraces("force", {x: [[item.t], [item.t]], y: [[z], [Math.hypot(x, y)]]}, [0, 1], 2000);
    return;
  }
  if (item.event === "start") document.getElementById("title").textContent = "shokunin live: " + item.tree;
  if (item.event === "figure") figure(item.name, item.value);
  if (item.event === "status" && item.node) {
    const element = node(item.node);
    element.dataset.status = item.status;
    const badge = element.querySelector(".badge");
    badge.textContent = item.status;
    badge.style.background = colours[item.status] || "#757575";
  }
  if (item.event === "result") {
    const why = item.message ? " - " + item.message : "";
    document.getElementById("result").textContent = "ended: " + item.status + why;
    stream.close();
  }
  const line = document.createElement("div");
  line.textContent = `${item.t}  ${item.event}  ${item.node || ""} ${item.status || item.kind || ""}`;
  const events = document.getElementById("events");
  events.prepend(line);
  while (events.childNodes.length > 50) events.removeChild(events.lastChild);
};
</script></body></html>
"""
)
