"""``shokunin report``: a run's recording or journal as one web page, loaded in a real browser
(headless Chromium through Selenium): no console errors, the tree's nodes with the statuses the
journal gives them, the recoveries on the nodes that made them, plots with the run's data."""

import io
import json
import subprocess
import sys

import pytest
from support import needs_browser

from shokunin.cell import Cell
from shokunin.report import load_run, render
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree


def load(browser, page):
    """The page in the browser: its console errors, its nodes' statuses, its plots' point counts."""
    browser.get(page.as_uri())
    errors = [entry for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]
    nodes = browser.execute_script(
        "return Object.fromEntries(Array.from(document.querySelectorAll('[data-node]'))"
        ".map(e => [e.dataset.node, [e.dataset.status, Number(e.dataset.recoveries)]]))"
    )
    plots = browser.execute_script(
        "return Object.fromEntries(Array.from(document.querySelectorAll('.js-plotly-plot'))"
        ".map(e => [e.id, e._fullData.map(t => [t.name, (t.x || []).length])]))"
    )
    return errors, nodes, plots


def last_endings(events) -> dict[str, str]:
    """Each node's last SUCCESS or FAILURE in the journal (else its last status)."""
    endings: dict[str, str] = {}
    for event in events:
        if event["event"] == "status":
            if event["status"] in ("SUCCESS", "FAILURE") or endings.get(event["node"]) not in ("SUCCESS", "FAILURE"):
                endings[event["node"]] = event["status"]
    return endings


@pytest.fixture(scope="module")
def draw(tmp_path_factory):
    folder = tmp_path_factory.mktemp("draw")
    spec = load_tree("draw", {})
    run_tree(
        spec,
        journal_path=str(folder / "run.jsonl"),
        record_path=str(folder / "run.mcap"),
        stream=io.StringIO(),
        resources=Cell.for_tree(spec, rate=None),
    )
    return folder


@needs_browser
def test_a_draw_run_s_report_shows_its_tree_its_timeline_the_force_and_the_tool_in_3d(draw, browser):
    page = draw / "report.html"
    done = subprocess.run(
        [sys.executable, "-m", "shokunin.cli", "report", str(draw / "run.mcap"), "-o", str(page)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    events = [json.loads(line) for line in (draw / "run.jsonl").read_text().splitlines()]
    errors, nodes, plots = load(browser, page)
    assert errors == []
    assert {path: status for path, (status, _) in nodes.items()} == last_endings(events)
    assert nodes["draw"][0] == "SUCCESS"
    assert all(count > 1000 for _, count in plots["plot-force on the wrist"])  # 250 Hz of the run
    three_d = dict(plots["plot-the tool's path and the last capture"])
    assert three_d["tool"] > 1000 and three_d["last capture"] > 1000
    (stroke,) = [e for e in events if e["event"] == "stroke_force"]
    by_stroke = dict(plots["plot-force along and across the pen, stroke by stroke"])
    assert by_stroke["stroke 0 (black), along"] == by_stroke["stroke 0 (black), across"] == len(stroke["sensor_t"])
    (picture,) = [e for e in events if e["event"] == "geometry"]
    drawn = dict(plots[f"plot-{picture['title']}"])
    assert drawn["true trace (sim)"] == len(picture["points"]["true trace (sim)"])
    assert drawn["goal"] == len(picture["lines"]["goal"][0]) + 1  # the line, and the break after it
    assert drawn["surface"] == len(picture["meshes"]["surface"]["vertices"])
    named = {e["node"] for e in events if e["event"] == "status"}
    done = {e["node"] for e in events if e["event"] == "status" and e["status"] == "SUCCESS"}
    assert dict(plots["plot-timeline"])["SUCCESS"] >= len(
        [n for n in done if not any(other.startswith(n + "/") for other in named)]
    )  # a bar for each leaf that ended well (a decorator whose child failed, "not stuck", is no leaf)


BEND_JOURNAL = [
    {"t": 0.0, "event": "start", "tree": "bend", "file": "bend.yaml", "params": {"shape": "pentagon"}, "seed": 0},
    {"t": 0.1, "event": "status", "node": "bend", "status": "RUNNING"},
    {"t": 0.2, "event": "status", "node": "bend/Press", "status": "RUNNING"},
    {"t": 2.0, "event": "status", "node": "bend/Press", "status": "FAILURE", "message": "stalled"},
    {"t": 2.1, "event": "recovery", "node": "bend/Press", "kind": "bender_reset"},
    {"t": 2.2, "event": "status", "node": "bend/Press", "status": "INVALID"},
    {"t": 2.3, "event": "status", "node": "bend/Press", "status": "RUNNING"},
    {"t": 4.0, "event": "status", "node": "bend/Press", "status": "SUCCESS"},
    {"t": 4.05, "event": "figure", "node": "bend/Press", "name": "drag_fed_mm", "value": 0.6},
    {"t": 4.06, "event": "figure", "node": "bend/Press", "name": "drag_fed_mm", "value": 0.5},
    {"t": 4.07, "event": "figure", "node": "bend/Press", "name": "plan", "value": {"not": "a number"}},
    {
        "t": 4.08,
        "event": "geometry",
        "node": "bend/FinalShape",
        "title": "the bent wire against the goal",
        "figures": {"rmse_mm": 0.5},
        "lines": {"goal (fitted)": [[[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0]]]},
        "points": {"wire as seen": [[0, 0.001, 0], [0.05, 0.001, 0], [0.1, 0.05, 0.001], [0.1, 0.1, 0]]},
    },
    {"t": 4.09, "event": "geometry", "node": "bend/Odd", "title": "edited by hand", "points": {"x": [[0, 1]]}},
    {"t": 4.1, "event": "status", "node": "bend", "status": "SUCCESS"},
    {
        "t": 4.2,
        "event": "result",
        "status": "SUCCESS",
        "duration_s": 4.2,
        "ticks": 9,
        "bends_made": [
            {"bend": 3, "commanded_deg": 78.7, "springback_deg": 5.7, "true_springback_deg": 6.6},
            {"bend": 2, "commanded_deg": 78.7, "springback_deg": None, "true_springback_deg": 6.7},
        ],
    },
]


@needs_browser
def test_a_journal_s_report_marks_the_recovery_and_plots_each_bend_s_springback(tmp_path, browser):
    journal = tmp_path / "bend.jsonl"
    journal.write_text("".join(json.dumps(e) + "\n" for e in BEND_JOURNAL))
    page = tmp_path / "bend.html"
    page.write_text(render(load_run(journal)))
    errors, nodes, plots = load(browser, page)
    assert errors == []
    assert nodes == {"bend": ["SUCCESS", 0], "bend/Press": ["SUCCESS", 1]}  # reset, pressed again
    springback = dict(plots["plot-springback per bend"])
    assert springback["measured springback, °"] == springback["true springback (sim), °"] == 2
    assert springback["skipped"] == 1  # the second bend's update
    assert dict(plots["plot-drag_fed_mm step by step"])["drag_fed_mm"] == 2  # from its figure events
    assert not [name for name in plots if "plan" in name]  # not a number: no plot
    assert dict(plots["plot-the bent wire against the goal"]) == {"goal (fitted)": 4, "wire as seen": 4}
    missing = browser.find_elements("css selector", "p.missing")
    assert len(missing) == 1 and missing[0].text.startswith("cannot draw it from this run's data: ValueError")
    markers = dict(plots["plot-timeline"])
    assert markers["recovery"] == 1 and markers["FAILURE"] == 1 and markers["SUCCESS"] == 1


def test_a_report_of_what_is_not_a_run_is_refused_naming_the_file(tmp_path):
    not_a_run = tmp_path / "notes.jsonl"
    not_a_run.write_text("hello\n")
    for source, says in ((not_a_run, "notes.jsonl:1: not a journal line"), (tmp_path / "none.mcap", "no such")):
        done = subprocess.run(
            [sys.executable, "-m", "shokunin.cli", "report", str(source)], capture_output=True, text=True
        )
        assert done.returncode == 2 and says in done.stderr + done.stdout, done.stderr
        assert not source.with_suffix(".html").exists()


def test_a_journal_line_that_is_not_an_event_is_refused_naming_its_line(tmp_path):
    journal = tmp_path / "odd.jsonl"
    journal.write_text(json.dumps(BEND_JOURNAL[0]) + "\n" + json.dumps({"event": "status"}) + "\n5\n")
    with pytest.raises(ValueError, match=r"odd.jsonl:2: not a journal line \(an event has a number 't'\)"):
        load_run(journal)
    journal.write_text(json.dumps(BEND_JOURNAL[0]) + "\n5\n")
    with pytest.raises(ValueError, match=r"odd.jsonl:2: not a journal line \(an event is an object"):
        load_run(journal)


def test_a_report_that_cannot_be_written_is_refused_naming_the_file(tmp_path):
    journal = tmp_path / "bend.jsonl"
    journal.write_text("".join(json.dumps(e) + "\n" for e in BEND_JOURNAL))
    output = tmp_path / "missing" / "report.html"
    command = [sys.executable, "-m", "shokunin.cli", "report", str(journal), "-o", str(output)]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 2 and f"-o {output}" in done.stderr + done.stdout, done.stderr
