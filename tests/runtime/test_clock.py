"""The run's clock: a simulated clock in lockstep with its participants, paced, and the runner,
Wait and Timeout on it."""

import json
import random
import threading
import time

import pytest
from support import tree_text

from shokunin.runtime.clock import SimClock
from shokunin.runtime.context import NoResources
from shokunin.runtime.journal import Journal
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree


@pytest.fixture()
def lockstep():
    clock = SimClock(0.002)
    yield clock
    clock.close()


def participants(clock, *bodies):
    """Threads that take part in the clock's time, all counted before any starts (as a tick
    starts its actions' workers): then run to their end."""

    def run(body):
        clock.adopt()
        try:
            body()
        finally:
            clock.leave()

    threads = [threading.Thread(target=run, args=(body,)) for body in bodies]
    for _ in threads:
        clock.join()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)


def test_lockstep_time_stands_still_while_a_participant_works_and_steps_every_device(lockstep):
    seen = []
    lockstep.every(0.002, lambda dt: seen.append(round(lockstep.steps * 0.002, 6)))
    lockstep.every(0.004, lambda dt: seen.append(("slow", dt)))
    marks = []

    def work():
        marks.append(lockstep.now())
        time.sleep(0.3)  # computing: however long it takes, no simulated time passes
        marks.append(lockstep.now())
        lockstep.sleep(1.0)
        marks.append(lockstep.now())

    participants(lockstep, work)
    assert marks == [0.0, 0.0, pytest.approx(1.0, abs=1e-9)]
    fast = [t for t in seen if not isinstance(t, tuple)]
    assert fast == [pytest.approx(0.002 * k) for k in range(1, 501)]  # every step, none skipped
    assert seen.count(("slow", 0.004)) == 250
    assert seen.index(("slow", 0.004)) == 2  # in the order added: the step of 4 ms, after the 2 ms one


def test_a_waiter_wakes_at_the_instant_an_event_is_set(lockstep):
    woke = []
    event = lockstep.event()

    def waiter():
        event.wait(100.0)
        woke.append(lockstep.now())

    def setter():
        lockstep.sleep(0.5)
        event.set()

    participants(lockstep, waiter, setter)
    assert woke == [pytest.approx(0.5, abs=1e-9)]


def test_the_timeline_does_not_depend_on_how_long_the_work_takes(lockstep):
    """Two participants sleeping and working in turns: the same interleaving whatever their
    computing takes in wall time."""

    def timeline(seed):
        rng = random.Random(seed)
        events = []
        lock = threading.Lock()

        def actor(name, pauses):
            for pause in pauses:
                time.sleep(rng.random() * 0.01)  # work of random length
                with lock:
                    events.append((name, round(lockstep.now(), 6)))
                lockstep.sleep(pause)

        start = lockstep.now()
        participants(lockstep, lambda: actor("a", [0.01, 0.03, 0.02] * 4), lambda: actor("b", [0.02, 0.005] * 6))
        return sorted((name, round(t - start, 6)) for name, t in events)

    assert timeline(1) == timeline(2)


def test_quiesce_returns_once_the_work_woken_at_the_same_instant_is_idle(lockstep):
    """The runner, woken with a worker, ticks only after the worker's computing: what it sees
    does not depend on which thread the CPU ran first."""
    done, seen = [], []

    def worker():
        lockstep.sleep(0.1)
        time.sleep(0.05)  # computing, woken at 0.1 s
        done.append(round(lockstep.now(), 6))
        lockstep.sleep(1.0)  # and waiting again

    def runner():
        lockstep.sleep(0.1)
        assert lockstep.quiesce(poll_s=10.0)
        seen.append(list(done))

    participants(lockstep, worker, runner)
    assert seen == [[0.1]]


def test_a_paced_clock_keeps_to_its_rate():
    clock = SimClock(0.002, rate=20.0)
    try:
        start_wall, start = time.monotonic(), clock.now()
        clock.sleep(1.0)
        simulated, wall = clock.now() - start, time.monotonic() - start_wall
        assert simulated >= 1.0 and simulated / wall <= 20.0 * 1.1  # never ahead of its rate; a load only slows it
    finally:
        clock.close()


class SimulatedOnly(NoResources):
    def __init__(self):
        self.clock = SimClock(0.002)

    def close(self):
        self.clock.close()


def test_wait_timeout_and_the_run_timeout_follow_the_simulated_clock(tmp_path):
    tree = tmp_path / "t.yaml"
    tree.write_text(tree_text("Timeout: {seconds: 5.0, child: {Wait: {seconds: 60.0}}}"))
    result = run_tree(load_tree(tree), resources=SimulatedOnly(), stream=open("/dev/null", "w"))
    assert result.status == "FAILURE" and result.duration_s == pytest.approx(5.0, abs=0.03)
    tree.write_text(tree_text("Wait: {seconds: 600.0}"))
    log = tmp_path / "j.jsonl"
    result = run_tree(load_tree(tree), journal_path=str(log), timeout_s=30.0, resources=SimulatedOnly())
    assert result.status == "TIMEOUT" and result.duration_s == pytest.approx(30.0, abs=0.03)
    assert json.loads(log.read_text().splitlines()[0])["clock"] == "max"


def test_a_fault_is_journaled_at_the_instant_it_fired_not_when_its_message_came(tmp_path, lockstep):
    journal = Journal(tmp_path / "j.jsonl", lockstep.now)
    with lockstep.participating():
        lockstep.sleep(0.5)
        journal.write("fault", at=0.25, kind="noise")  # fired at 0.25 s, told at 0.5 s
        journal.write("log", message="now")
    journal.close()
    lines = [json.loads(line) for line in (tmp_path / "j.jsonl").read_text().splitlines()]
    assert [(line["event"], line["t"]) for line in lines] == [("fault", 0.25), ("log", 0.5)]
    assert "at" not in lines[0]
