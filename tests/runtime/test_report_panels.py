"""The report's panels (shokunin.report_panels): a plug-in's module registers its own picture as
shokunin's workflows do, and the page escapes whatever a run's journal says."""

import json
import os
import subprocess
import sys
import textwrap

import pytest
from support import needs_browser

from shokunin.report import load_run, render
from shokunin.report_panels import panel, panels, unregister

PEN_LIFTS = "pen lifts per stroke"


@panel(PEN_LIFTS, order=45)  # between the springback (40) and the decisions (50)
def pen_lifts(run):
    """A plug-in's panel, registered as this module is imported."""
    import plotly.graph_objects as go

    lifts = [e for e in run.events if e["event"] == "pen_lift"]
    if not lifts:
        return None
    return go.Figure(go.Bar(x=[e["stroke"] for e in lifts], y=[e["count"] for e in lifts], name="lifts"))


@pytest.fixture(scope="module", autouse=True)
def plug_in():
    yield
    unregister(PEN_LIFTS)


EVIL = "<script>window.ran='node'"  # a node's name: no '/' (its path's separator)
JOURNAL = [
    {"t": 0.0, "event": "start", "tree": "draw", "params": {"note": "<b>bold</b>"}, "seed": 0},
    {"t": 0.1, "event": "status", "node": "draw", "status": "RUNNING"},
    {"t": 0.2, "event": "status", "node": f"draw/{EVIL}", "status": "RUNNING"},
    {"t": 0.5, "event": "status", "node": f"draw/{EVIL}", "status": "SUCCESS"},
    {"t": 0.6, "event": "recovery", "node": f"draw/{EVIL}", "kind": "<img src=x onerror=window.ran='kind'>"},
    {"t": 0.7, "event": "pen_lift", "stroke": 0, "count": 2},
    {"t": 0.8, "event": "pen_lift", "stroke": 1, "count": 1},
    {"t": 0.9, "event": "geometry", "title": "<script>window.ran='title'</script>", "points": {"p": [[0, 0, 0]]}},
    {"t": 1.0, "event": "status", "node": "draw", "status": "SUCCESS"},
    {
        "t": 1.1,
        "event": "result",
        "status": "SUCCESS",
        "message": "<script>window.ran='message'</script>",
        "bends_made": [{"bend": 1, "commanded_deg": 80.0, "springback_deg": 5.0}],
    },
]


@pytest.fixture
def journal(tmp_path):
    path = tmp_path / "run.jsonl"
    path.write_text("".join(json.dumps(e) + "\n" for e in JOURNAL))
    return path


def test_a_panel_registered_by_a_plug_in_module_gets_its_section_in_its_order(journal):
    assert PEN_LIFTS in [p.title for p in panels()]
    page = render(load_run(journal))
    assert f"<h2>{PEN_LIFTS}</h2>" in page and 'id="plot-pen lifts per stroke"' in page
    assert page.index("<h2>springback per bend</h2>") < page.index(f"<h2>{PEN_LIFTS}</h2>")
    geometry = page.index("<h2>&lt;script&gt;window.ran=&#39;title&#39;")  # a geometry event's (60)
    assert page.index(f"<h2>{PEN_LIFTS}</h2>") < geometry


def test_a_panel_with_no_data_for_the_run_has_no_section_and_one_whose_data_is_wrong_says_why(journal):
    others = [e for e in JOURNAL if e["event"] != "pen_lift"]
    journal.write_text("".join(json.dumps(e) + "\n" for e in others))
    assert f"<h2>{PEN_LIFTS}</h2>" not in render(load_run(journal))
    journal.write_text("".join(json.dumps(e) + "\n" for e in [*others, {"t": 2.0, "event": "pen_lift", "stroke": 0}]))
    page = render(load_run(journal))
    missing = "<p class='missing'>cannot draw it from this run&#39;s data: KeyError: &#39;count&#39;</p>"
    assert f"<h2>{PEN_LIFTS}</h2>{missing}" in page


def test_a_plug_in_s_panel_of_a_built_in_s_title_replaces_it(journal):
    from shokunin.report_panels import bend

    title = "springback per bend"
    panel(title, order=40)(lambda run: "the plug-in's own")
    try:
        assert "<h2>springback per bend</h2><p class='missing'>the plug-in&#39;s own</p>" in render(load_run(journal))
    finally:
        panel(title, order=40)(bend.springback)
    assert 'id="plot-springback per bend"' in render(load_run(journal))


def test_a_panel_reads_the_recording_s_channels_it_names(tmp_path):
    import time

    from shokunin.recording import Recording

    recording = Recording(tmp_path / "run.mcap", time.monotonic)
    recording.event("start", tree="draw")
    for lifted in (True, False, True):
        recording.message("shokunin/sim/pen/state", {"lifted": lifted})
        recording.message("shokunin/sim/other/state", {"x": 1})
    recording.event("result", status="SUCCESS")
    recording.close()
    seen = {}

    def pen(run):
        seen.update(run.channels)
        return f"{sum(m['lifted'] for m in run.channels['shokunin/sim/pen/state'])} lifts"

    panel("the pen's state", channels=("shokunin/sim/pen/state",))(pen)
    try:
        page = render(load_run(tmp_path / "run.mcap"))
    finally:
        unregister("the pen's state")
    assert "<h2>the pen&#39;s state</h2><p class='missing'>2 lifts</p>" in page
    assert "shokunin/sim/other/state" not in seen  # what no panel names is not read


def test_what_the_journal_says_is_escaped_on_the_page(journal):
    page = render(load_run(journal))
    assert "<script>window" not in page and "<img" not in page and "<b>" not in page  # (plotly's JSON escapes < too)
    assert "<li data-node='draw/&lt;script&gt;window.ran=&#39;node&#39;'" in page
    assert "</span>&lt;script&gt;window.ran=&#39;node&#39;<span class='time'>" in page  # the node's name
    assert "<td>&lt;script&gt;window.ran=&#39;message&#39;&lt;/script&gt;</td>" in page
    assert "<span class='recovery'>⟲ &lt;img src=x onerror=window.ran=&#39;kind&#39;&gt;</span>" in page
    assert "<td>{&#34;note&#34;: &#34;&lt;b&gt;bold&lt;/b&gt;&#34;}</td>" in page  # the params


@needs_browser
def test_the_browser_shows_what_the_journal_says_as_text(journal, tmp_path, browser):
    page = tmp_path / "run.html"
    page.write_text(render(load_run(journal)))
    browser.get(page.as_uri())
    assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
    nodes = browser.execute_script(
        "return Array.from(document.querySelectorAll('[data-node]')).map(e => e.dataset.node)"
    )
    assert nodes == ["draw", f"draw/{EVIL}"]
    assert browser.execute_script("return [window.ran, document.querySelectorAll('img, b').length]") == [None, 0]
    headings = [h.text for h in browser.find_elements("css selector", "h2")]
    assert "<script>window.ran='title'</script>" in headings and PEN_LIFTS in headings
    plots = browser.execute_script("return Array.from(document.querySelectorAll('.js-plotly-plot')).map(e => e.id)")
    assert "plot-_script_window.ran='title'_/script_" in plots  # drawn: its id has nothing HTML or JS would read


def test_a_plug_in_named_by_an_entry_point_draws_on_the_report_shokunin_writes(journal, tmp_path):
    site = tmp_path / "site"
    info = site / "lift_panels-0.1.dist-info"  # an installed plug-in, as pip leaves it
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lift-panels\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[shokunin.report_panels]\nlifts = lift_panels\n")
    (site / "lift_panels.py").write_text(
        textwrap.dedent(
            """
            from shokunin.report_panels import panel

            @panel("lifts, from a plug-in")
            def lifts(run):
                import plotly.graph_objects as go
                return go.Figure(go.Bar(y=[e["count"] for e in run.events if e["event"] == "pen_lift"]))
            """
        )
    )
    output = tmp_path / "page.html"
    done = subprocess.run(
        [sys.executable, "-m", "shokunin.cli", "report", str(journal), "-o", str(output)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(site), *sys.path])},
    )
    assert done.returncode == 0, done.stderr
    page = output.read_text()
    assert page.rindex("<h2>") == page.index("<h2>lifts, from a plug-in</h2>")  # a plug-in's come last
