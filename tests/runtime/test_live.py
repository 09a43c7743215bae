"""``shokunin run --live``: a page on 127.0.0.1 follows the run as it ticks, loaded in a real
browser (headless Chromium through Selenium); a page closed mid-run costs the run nothing. The
run keeps real time (``--rate 1``); its first wait is long enough for a browser slowed by a loaded
machine to see it running."""

import socket
import subprocess
import sys
import time

import pytest
from support import needs_browser

from shokunin.live import LiveView

TREE = """tree: slow
root:
  Sequence:
    children:
      - Wait: {name: first, seconds: 10.0}
      - Wait: {name: second, seconds: 3.0}
"""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def statuses(browser) -> dict[str, str]:
    return browser.execute_script(
        "return Object.fromEntries(Array.from(document.querySelectorAll('[data-node]'))"
        ".map(e => [e.dataset.node, e.dataset.status]))"
    )


def until(what, timeout_s: float = 30.0):
    """``what()`` once it is truthy, polled in wall time (the run keeps real time: --rate 1)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if found := what():
            return found
        time.sleep(0.1)
    raise AssertionError(f"not within {timeout_s} s")


@pytest.fixture()
def run(tmp_path):
    (tmp_path / "slow.yaml").write_text(TREE)
    port = free_port()
    command = [sys.executable, "-m", "shokunin.cli", "run", str(tmp_path / "slow.yaml"), "--rate", "1"]
    process = subprocess.Popen([*command, "--live", str(port)], stdout=subprocess.PIPE, text=True)
    assert f"live view: http://127.0.0.1:{port}/" in process.stdout.readline()
    yield process, f"http://127.0.0.1:{port}/"
    if process.poll() is None:
        process.kill()
    process.wait(10)


@needs_browser
def test_the_live_page_s_node_statuses_change_as_the_run_ticks(run, browser):
    process, url = run
    browser.get(url)
    until(lambda: statuses(browser).get("Sequence/first") == "RUNNING")
    assert "Sequence/second" not in statuses(browser)
    until(lambda: statuses(browser).get("Sequence/second") == "RUNNING", 60.0)
    assert statuses(browser)["Sequence/first"] == "SUCCESS"
    until(lambda: browser.find_element("id", "result").text.startswith("ended: SUCCESS"), 60.0)
    assert statuses(browser) == {"Sequence": "SUCCESS", "Sequence/first": "SUCCESS", "Sequence/second": "SUCCESS"}
    assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
    assert process.wait(60) == 0


@needs_browser
def test_a_page_closed_mid_run_costs_the_run_nothing(run, browser):
    process, url = run
    browser.get(url)
    until(lambda: statuses(browser).get("Sequence/first") == "RUNNING")
    browser.get("about:blank")  # the page goes: its stream closes
    assert process.wait(60) == 0  # neither held up nor stopped by the page that went
    assert "result: SUCCESS" in process.stdout.read()


def test_a_port_that_is_taken_is_refused_before_the_run_starts(tmp_path):
    (tmp_path / "slow.yaml").write_text(TREE)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run(
            [sys.executable, "-m", "shokunin.cli", "run", str(tmp_path / "slow.yaml"), "--live", str(port)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert done.returncode == 2 and f"--live {port}" in done.stderr + done.stdout
    assert "running tree" not in done.stdout


def plotted(browser) -> dict[str, list[list]]:
    """Each running plot's traces: their y values."""
    return browser.execute_script(
        "return Object.fromEntries(Array.from(document.querySelectorAll('[data-figure], #springback'))"
        ".filter(e => e.data).map(e => [e.dataset.figure || e.id, e.data.map(t => t.y)]))"
    )


@needs_browser
def test_the_live_page_plots_each_figure_and_each_bend_s_springback_as_they_come(browser):
    view = LiveView(0, time.monotonic)
    try:
        browser.get(f"http://127.0.0.1:{view.port}/")
        view.event("start", tree="scan")
        until(lambda: browser.find_element("id", "title").text == "shokunin live: scan")
        for coverage in (0.5, 0.8, 0.95):
            view.event("figure", node="scan/RegisterView", name="coverage", value=coverage)
        view.event("figure", node="scan/Register", name="registration", value={"fit": 0.9})  # not a number: no plot
        until(lambda: plotted(browser).get("coverage") == [[0.5, 0.8, 0.95]])
        assert browser.find_element("id", "springback-section").get_attribute("hidden") is not None
        for bend, measured in ((3, 5.7), (2, None)):  # bend 2's update skipped: no measured bar
            row = {"bend": bend, "commanded_deg": 78.7, "springback_deg": measured, "true_springback_deg": 6.6}
            view.event("figure", node="bend/Sequence/Bend", name="bends_made", value=row)
        until(lambda: len(plotted(browser).get("springback", [[]])[0]) == 2)
        assert plotted(browser) == {
            "coverage": [[0.5, 0.8, 0.95]],
            "springback": [[5.7, None], [6.6, 6.6], [78.7, 78.7]],
        }
        assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
    finally:
        view.close()
