"""The shokunin command: exit codes, journal, signals, validate, show and nodes."""

import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import support
from support import tree_text

from shokunin.bus import BusClient, free_endpoint, open_session
from shokunin.cli import main
from shokunin.runtime.loader import load_tree
from shokunin.runtime.node import Action
from shokunin.runtime.registry import node_class, register
from shokunin.runtime.runner import run_tree

TESTS = Path(__file__).parent.parent  # support.py: the test nodes
CLI = "import sys, support; from shokunin.cli import main; sys.exit(main(sys.argv[1:]))"


def write(tmp_path, root, extra="", name="t.yaml"):
    path = tmp_path / name
    path.write_text(tree_text(root, extra))
    return str(path)


def journal(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


@pytest.mark.parametrize(
    "root,args,code,status",
    [
        ("AlwaysSuccess", [], 0, "SUCCESS"),
        ("AlwaysFailure", [], 1, "FAILURE"),
        ("AlwaysRunning", ["--timeout", "0.2"], 4, "TIMEOUT"),
        ("Sequence: {children: [{SetBlackboard: {output_key: n, value: x}}, {Increment: {key: n}}]}", [], 3, "FAULT"),
    ],
)
def test_run_exit_codes_and_result_event(tmp_path, root, args, code, status):
    log = tmp_path / "j.jsonl"
    assert main(["run", write(tmp_path, root), "--journal", str(log), *args]) == code
    events = journal(log)
    assert events[0]["event"] == "start" and events[-1]["event"] == "result"
    assert events[-1]["status"] == status
    times = [e["t"] for e in events]
    assert times == sorted(times)


def test_a_node_that_raises_is_named_in_the_result(tmp_path):
    log = tmp_path / "j.jsonl"
    main(
        [
            "run",
            write(
                tmp_path, "Sequence: {children: [{SetBlackboard: {output_key: n, value: x}}, {Increment: {key: n}}]}"
            ),
            "--journal",
            str(log),
        ]
    )
    assert journal(log)[-1]["message"].startswith("Sequence/Increment: PortError:")


def test_bad_input_exits_2_with_the_error(tmp_path, capsys):
    assert main(["run", write(tmp_path, "Sequnce: {children: [AlwaysSuccess]}")]) == 2
    assert "unknown node type 'Sequnce'" in capsys.readouterr().err
    assert main(["run", "no-such-tree"]) == 2
    assert main(["run", write(tmp_path, "AlwaysSuccess"), "--set", "novalue"]) == 2


def test_set_overrides_reach_the_tree(tmp_path):
    tree = write(
        tmp_path,
        "Sequence: {children: [{SetBlackboard: {output_key: n, value: '${n}'}},"
        " {Compare: {key: n, op: '==', value: 2}}]}",
        "params: {n: 1}\n",
    )
    assert main(["run", tree]) == 1
    assert main(["run", tree, "--set", "n=2"]) == 0


def test_async_failure_message_reaches_the_journal(tmp_path):
    log = tmp_path / "j.jsonl"
    assert main(["run", write(tmp_path, "SlowWork: {seconds: 0.01, fail: true}"), "--journal", str(log)]) == 1
    failure = [e for e in journal(log) if e["event"] == "status" and e["status"] == "FAILURE"]
    assert failure[0]["message"] == "RuntimeError: planner exploded"


def spawn(tmp_path, tree, log):
    env = dict(os.environ, PYTHONPATH=str(TESTS))
    return subprocess.Popen(
        [sys.executable, "-c", CLI, "run", tree, "--journal", str(log)],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def wait_for(log, predicate, limit_s=120.0):  # a loaded machine starts a process slowly
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if log.exists() and any(predicate(e) for e in journal(log)):
            return
        time.sleep(0.02)
    raise AssertionError(f"journal never showed the expected event: {log.read_text() if log.exists() else ''}")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_halts_the_tree_and_still_writes_the_result(tmp_path, signum):
    log = tmp_path / "j.jsonl"
    tree = write(tmp_path, "Parallel: {children: [{SlowWork: {name: plan, seconds: 60}}, {Wait: {seconds: 60}}]}")
    process = spawn(tmp_path, tree, log)
    wait_for(log, lambda e: e.get("node") == "Parallel/plan" and e.get("status") == "RUNNING")
    started = time.monotonic()
    process.send_signal(signum)
    process.send_signal(signum)  # impatient: a second signal must not lose the result
    assert process.wait(timeout=20) == 128 + signum
    assert time.monotonic() - started < 10
    events = journal(log)
    halted = {e["node"] for e in events if e["event"] == "status" and e["status"] == "INVALID"}
    assert {"Parallel/plan", "Parallel/Wait"} <= halted
    assert events[-1]["event"] == "result" and events[-1]["status"] == "INTERRUPTED"


def test_sigkill_leaves_a_journal_whose_every_line_parses(tmp_path):
    log = tmp_path / "j.jsonl"
    tree = write(
        tmp_path,
        "Repeat: {num_cycles: -1, child: {Sequence: {children: [{Increment: {key: n}}, {Log: {message: tick}}]}}}",
    )
    process = spawn(tmp_path, tree, log)
    wait_for(log, lambda e: e.get("event") == "log")
    time.sleep(0.3)
    process.kill()
    process.wait(timeout=10)
    lines = log.read_bytes().decode().splitlines()
    assert len(lines) > 10
    assert all(json.loads(line)["event"] for line in lines)
    assert log.read_bytes().endswith(b"\n")


def test_a_tick_s_events_reach_the_kernel_in_one_write_before_the_next_tick_starts(tmp_path, monkeypatch):
    import shokunin.runtime.journal as journal_module

    log = tmp_path / "j.jsonl"
    real_write, writes = os.write, []

    def kept(fd, data):
        writes.append(bytes(data))
        return real_write(fd, data)

    monkeypatch.setattr(journal_module.os, "write", kept)
    cycles = "Repeat: {num_cycles: 5, child: {Sequence: {children: [{Log: {message: tick}}, {Wait: {seconds: 0.02}}]}}}"
    assert main(["run", write(tmp_path, cycles), "--journal", str(log)]) == 0
    monkeypatch.undo()
    assert b"".join(writes) == log.read_bytes() and all(w.endswith(b"\n") for w in writes)  # whole lines
    logs = [w.count(b'"event":"log"') for w in writes]
    assert logs.count(1) == 5 and set(logs) == {0, 1}  # each tick's log in a write of its own
    events = journal(log)
    assert len(writes) == 1 + events[-1]["ticks"] + 1  # the start, one a tick, the result
    assert [e["t"] for e in events] == sorted(e["t"] for e in events)


def test_validate_prints_every_error_one_a_line(tmp_path, capsys):
    good = write(tmp_path, "AlwaysSuccess", name="good.yaml")
    bad = write(
        tmp_path, "Sequence: {children: [{Wait: {}}, {Retry: {attempts: 1, child: AlwaysSuccess}}]}", name="bad.yaml"
    )
    assert main(["validate", good]) == 0
    assert main(["validate", good, bad]) == 2
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"{good}: ok (1 nodes)"
    assert sum("bad.yaml:" in line for line in lines) == 3  # missing seconds, unknown attempts, missing num_attempts


def test_show_formats(tmp_path, capsys):
    tree = write(tmp_path, "Sequence: {name: top, children: [{Retry: {num_attempts: 2, child: AlwaysSuccess}}]}")
    assert main(["show", tree]) == 0
    ascii_text = capsys.readouterr().out
    assert 'Sequence "top"' in ascii_text and "└── Retry  num_attempts=2" in ascii_text
    assert main(["show", tree, "--format", "dot"]) == 0
    dot = capsys.readouterr().out
    assert dot.startswith('digraph "t" {') and "*" not in dot  # the tree's own name, plain labels
    assert 'n1 [label="top\\n(Sequence)"' in dot and 'n2 [label="Retry"' in dot and "n1 -> n2;" in dot
    assert main(["show", tree, "--format", "btcpp-xml"]) == 0
    assert '<RetryUntilSuccessful num_attempts="2">' in capsys.readouterr().out


def test_nodes_lists_every_node_with_its_ports(capsys):
    assert main(["nodes", "--json"]) == 0
    nodes = {n["type"]: n for n in json.loads(capsys.readouterr().out)}
    spec_nodes = {
        "Sequence",
        "ReactiveSequence",
        "Fallback",
        "ReactiveFallback",
        "Parallel",
        "Retry",
        "Repeat",
        "Timeout",
        "Inverter",
        "ForceSuccess",
        "ForceFailure",
        "RunOnce",
        "SubTree",
        "AlwaysSuccess",
        "AlwaysFailure",
        "AlwaysRunning",
        "Wait",
        "Sleep",
        "SetBlackboard",
        "Increment",
        "Compare",
        "Log",
    }
    assert spec_nodes <= set(nodes)
    assert nodes["Compare"]["kind"] == "condition"
    assert {p["name"]: (p["direction"], p["type"], p["default"]) for p in nodes["Parallel"]["ports"]} == {
        "success_count": ("in", "int", -1),
        "failure_count": ("in", "int", 1),
    }
    assert all(n["doc"] for n in nodes.values())
    assert main(["nodes"]) == 0
    assert "Retry (decorator):" in capsys.readouterr().out


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("stream_class,live", [(io.StringIO, False), (FakeTerminal, True)])
def test_progress_line_only_on_a_terminal(tmp_path, stream_class, live):
    stream = stream_class()
    spec = load_tree(
        write(tmp_path, "Sequence: {children: [{Wait: {name: settle, seconds: 0.3}}, {Log: {message: done}}]}")
    )
    assert run_tree(spec, stream=stream).status == "SUCCESS"
    out = stream.getvalue()
    assert ("running: Sequence/settle" in out) is live
    assert ("\033" in out) is live
    assert "Sequence/Log: done" in out and "result: SUCCESS" in out


def test_figures_cannot_overwrite_the_result_fields(tmp_path):
    log = tmp_path / "j.jsonl"
    figures = "Sequence: {children: [{Figure: {figure: status, value: great}}, {Figure: {figure: strokes, value: 3}}]}"
    tree = write(tmp_path, figures, extra="result: [figures]\n")
    assert main(["run", tree, "--journal", str(log)]) == 0
    result = journal(log)[-1]
    assert (result["status"], result["strokes"]) == ("SUCCESS", 3)


def test_an_unwritable_journal_is_bad_input(tmp_path, capsys):
    assert main(["run", write(tmp_path, "AlwaysSuccess"), "--journal", str(tmp_path / "no" / "j.jsonl")]) == 2
    assert "cannot write the journal" in capsys.readouterr().err


def test_every_node_is_set_up_before_the_first_tick_and_shut_down_at_the_end(tmp_path):
    support.Lifecycle.calls.clear()
    assert main(["run", write(tmp_path, "Lifecycle")]) == 0
    assert support.Lifecycle.calls == ["setup", "tick", "shutdown"]


@pytest.mark.parametrize(
    "root,args,status",
    [
        ("Timeout: {seconds: 0.2, child: AlwaysRunning}", ["--tick-hz", "1"], 1),
        ("AlwaysRunning", ["--tick-hz", "0.2", "--timeout", "0.3"], 4),
    ],
)
def test_deadlines_do_not_wait_for_the_next_tick_period(tmp_path, root, args, status):
    log = tmp_path / "j.jsonl"
    assert main(["run", write(tmp_path, root), "--journal", str(log), *args]) == status
    assert journal(log)[-1]["duration_s"] < 0.9


def test_a_fault_names_the_node_in_an_error_event(tmp_path):
    log = tmp_path / "j.jsonl"
    tree = write(
        tmp_path,
        "Sequence: {children: [{SetBlackboard: {output_key: op, value: '=~'}},"
        " {Compare: {key: op, op: '{op}', value: 1}}]}",
    )
    assert main(["run", tree, "--journal", str(log)]) == 3
    errors = [e for e in journal(log) if e["event"] == "error"]
    assert errors[0]["node"] == "Sequence/Compare" and "PortError" in errors[0]["message"]


def test_the_drivers_simulate_the_arm_named_and_refuse_an_unknown_one():
    endpoint = free_endpoint()
    drivers = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint, "--robot", "xarm7"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert "serving" in drivers.stdout.readline()
        client = BusClient(open_session(connect=[endpoint]))
        assert client.wait_alive("arm", 10.0)
        deadline = time.monotonic() + 10.0
        while (state := client.state("arm")) is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(state.message["q"]) == 7  # the xArm7, not the cell's UR3
        client.close()
        client.session.close()
    finally:
        drivers.kill()
        drivers.wait()
    refused = subprocess.run(
        [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint, "--robot", "ur5"],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2 and "--robot: unknown arm 'ur5'" in refused.stderr, refused.stderr


def test_show_draws_svg_through_graphviz_or_says_what_is_missing(tmp_path, capsysbinary, monkeypatch):
    tree = write(tmp_path, "Sequence: {name: top, children: [AlwaysSuccess]}")
    if shutil.which("dot"):
        assert main(["show", tree, "--format", "svg"]) == 0
        assert b"<svg" in capsysbinary.readouterr().out
    monkeypatch.setenv("PATH", str(tmp_path))  # no Graphviz here
    assert main(["show", tree, "--format", "png"]) == 2
    assert b"apt-get install graphviz" in capsysbinary.readouterr().err


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_show_writes_every_format_to_the_file_named_by_o(tmp_path, capsysbinary):
    tree = write(tmp_path, "Sequence: {name: top, children: [AlwaysSuccess]}")
    assert main(["show", tree, "--format", "svg", "-o", str(tmp_path / "t.svg")]) == 0
    svg = ET.parse(tmp_path / "t.svg").getroot()
    assert svg.tag == "{http://www.w3.org/2000/svg}svg"
    assert "top" in "".join(svg.itertext()) and "AlwaysSuccess" in "".join(svg.itertext())
    assert main(["show", tree, "--format", "png", "--output", str(tmp_path / "t.png")]) == 0
    assert (tmp_path / "t.png").read_bytes().startswith(PNG_SIGNATURE)
    assert main(["show", tree, "-o", str(tmp_path / "t.txt")]) == 0
    assert 'Sequence "top"' in (tmp_path / "t.txt").read_text()
    assert capsysbinary.readouterr().out == b""  # all went to the files
    assert main(["show", tree, "-o", str(tmp_path / "no" / "t.txt")]) == 2
    assert b"-o: cannot write" in capsysbinary.readouterr().err


def test_show_never_writes_a_png_to_a_terminal(tmp_path, capsysbinary, monkeypatch):
    tree = write(tmp_path, "AlwaysSuccess")
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True)
    assert main(["show", tree, "--format", "png"]) == 2
    out, err = capsysbinary.readouterr()
    assert out == b"" and b"png is binary: write it to a file with -o FILE" in err
    assert main(["show", tree, "--format", "svg"]) == 0  # text: it may
    assert b"<svg" in capsysbinary.readouterr().out
    monkeypatch.setattr(sys.stdout, "isatty", lambda: False)  # piped: the bytes go through
    assert main(["show", tree, "--format", "png"]) == 0
    assert capsysbinary.readouterr().out.startswith(PNG_SIGNATURE)


def test_show_without_graphviz_names_dot_and_how_to_install_it_and_writes_nothing(tmp_path, capsys, monkeypatch):
    tree = write(tmp_path, "AlwaysSuccess")
    monkeypatch.setenv("PATH", str(tmp_path))  # no `dot` here
    assert main(["show", tree, "--format", "png", "-o", str(tmp_path / "t.png")]) == 2
    assert "needs Graphviz's `dot` program" in capsys.readouterr().err
    assert not (tmp_path / "t.png").exists()
    assert main(["show", tree, "--format", "svg", "-o", str(tmp_path / "t.svg")]) == 2
    assert "apt-get install graphviz" in capsys.readouterr().err


def test_a_set_value_no_port_takes_is_bad_input_for_validate_and_run(tmp_path, capsys):
    tree = write(
        tmp_path, "Repeat: {num_cycles: '${n}', child: {Wait: {seconds: '${s}'}}}", "params: {n: 2, s: 0.01}\n"
    )
    assert main(["validate", tree, "--set", "s=.inf"]) == 2
    out = capsys.readouterr().out
    assert f"{tree}:4:" in out and "Repeat/Wait: port 'seconds': inf is not a finite number" in out
    assert main(["validate", tree, "--set", "n=-2"]) == 2
    assert "Repeat: num_cycles must be 0 or more, or -1 for forever (got -2)" in capsys.readouterr().out
    assert main(["run", tree, "--set", "s=.nan", "--timeout", "5"]) == 2  # not a wait that ends at the timeout
    assert "port 'seconds': nan is not a finite number" in capsys.readouterr().err
    assert main(["validate", tree, "--set", "n=-1"]) == 0  # BT.CPP's forever


def test_version_and_a_bare_command_say_what_shokunin_is(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["--version"])
    assert exited.value.code == 0 and capsys.readouterr().out.startswith("shokunin ")
    assert main([]) == 0 and "usage: shokunin" in capsys.readouterr().out


def test_a_failed_run_says_which_node_failed_and_why_and_figures_carry_their_units(tmp_path, capsys):
    failing = write(
        tmp_path,
        "Sequence: {children: [{Figure: {figure: planning_s, value: 1.5}}, {Compare: {key: n, op: '<', value: 3}}]}",
        extra="result: [figures]\n",
    )
    assert main(["run", failing]) == 1
    out = capsys.readouterr().out
    assert "result: FAILURE" in out and "Sequence/Compare: entry 'n' is not set" in out
    assert "  planning: 1.5 s" in out


def test_a_seed_out_of_range_is_bad_input(tmp_path, capsys):
    assert main(["run", write(tmp_path, "AlwaysSuccess"), "--seed", "-1"]) == 2
    assert "--seed must be a whole number" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--tick-hz", "--timeout", "--rate"])
@pytest.mark.parametrize("value", ["nan", "inf", "0", "-1", "fast"])
def test_a_bad_number_for_a_run_option_is_bad_input_not_a_hang(tmp_path, capsys, flag, value):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", write(tmp_path, "AlwaysSuccess"), flag, value])
    assert exit_info.value.code == 2
    assert f"argument {flag}:" in capsys.readouterr().err


def test_a_journal_is_appended_to_never_truncated(tmp_path):
    log = tmp_path / "j.jsonl"
    tree = write(tmp_path, "AlwaysSuccess")
    assert main(["run", tree, "--journal", str(log)]) == 0
    assert main(["run", tree, "--journal", str(log)]) == 0
    assert [e["event"] for e in journal(log)].count("start") == 2 and journal(log)[-1]["event"] == "result"


def test_a_journal_that_cannot_be_written_stops_the_run_with_one_clear_message(tmp_path, capsys):
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    assert main(["run", write(tmp_path, "Wait: {seconds: 30}"), "--journal", "/dev/full"]) == 3
    out = capsys.readouterr()
    assert "result: FAULT" in out.out and "cannot write the journal /dev/full: No space left on device" in out.out
    assert "Traceback" not in out.out + out.err


def test_a_disk_that_fills_mid_run_leaves_every_whole_line_and_no_torn_one(tmp_path, monkeypatch):
    import shokunin.runtime.journal as journal_module

    log = tmp_path / "j.jsonl"
    real_write, written = os.write, []

    def filling_disk(fd, data):  # 600 bytes fit, the write that crosses them is cut short, then ENOSPC
        room = 600 - sum(written)
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written.append(real_write(fd, bytes(data[:room])))
        return written[-1]

    monkeypatch.setattr(journal_module.os, "write", filling_disk)
    code = main(
        ["run", write(tmp_path, "Repeat: {num_cycles: -1, child: {Wait: {seconds: 0.001}}}"), "--journal", str(log)]
    )
    monkeypatch.undo()
    assert code == 3
    text = log.read_text()
    assert text.endswith("\n") and all(json.loads(line) for line in text.splitlines())  # whole lines only
    assert journal(log)[0]["event"] == "start"


NEVER_RETURNS = "Repeat: {num_cycles: 1000000000, child: AlwaysSuccess}"  # one tick of a billion cycles


def test_timeout_ends_a_run_whose_tick_never_returns(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "shokunin.cli", "run", write(tmp_path, NEVER_RETURNS), "--timeout", "0.5"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 4, run.stdout + run.stderr
    assert "still running after 0.5 s (a tick did not return within 1 s)" in run.stdout


class ImportsForEver(Action):
    """Test action: a tick that never returns, where the watchdog's Stuck comes out as another
    exception, as it does landing inside an extension's import."""

    def update(self):
        while True:
            try:
                time.sleep(0.01)
            except BaseException:
                raise ImportError("initialization failed") from None


if node_class("ImportsForEver") is None:
    register(ImportsForEver)


def test_a_tick_broken_off_inside_an_import_still_ends_as_stopped(tmp_path):
    """A slow machine's first tick may still be loading the nodes' libraries when the watchdog
    fires: the run ended FAULT, "ImportError: initialization failed", not as the timeout it was."""
    result = run_tree(load_tree(write(tmp_path, "ImportsForEver")), stream=io.StringIO(), timeout_s=0.2)
    assert result.status == "TIMEOUT", result.message
    assert result.message == "still running after 0.2 s (a tick did not return within 1 s)"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_a_run_whose_tick_never_returns(tmp_path, sig):
    process = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "run", write(tmp_path, NEVER_RETURNS), "--journal", str(tmp_path / "j")],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert "running tree" in process.stdout.readline()
    time.sleep(0.5)  # inside the tick
    process.send_signal(sig)
    out, _ = process.communicate(timeout=120)
    assert process.returncode == 128 + sig, out
    assert f"stopped by {sig.name} (a tick did not return" in out
    assert journal(tmp_path / "j")[-1]["status"] == "INTERRUPTED"
