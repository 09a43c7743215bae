"""A cell waiting for a lost device (``Cell.lost``) is woken by the loss itself, or by the bus
closing, not at the end of its wait; with none lost it waits as long as it is told."""

import threading
import time

import pytest

from shokunin.cell import Cell
from shokunin.runtime.clock import STEP_S


@pytest.fixture
def cell():
    cell = Cell(rate=10.0)  # its clock steps the drivers on its own, at 10 × real time
    _ = cell.bus  # the embedded drivers, on the bus
    yield cell
    cell.close()


def test_a_wait_for_a_lost_device_ends_when_one_is_lost(cell):
    assert cell.lost(0.0) == []
    began = time.monotonic()

    def step(dt):  # the gripper's, raising 0.2 s from now
        if time.monotonic() - began > 0.2:
            raise RuntimeError("boom")

    cell.clock.every(STEP_S, step, "gripper")
    assert cell.lost(10.0)[0] == "gripper"  # its step raised (and then its liveliness goes)
    assert 0.2 <= time.monotonic() - began < 1.5
    assert cell.lost_reasons == {"gripper": "RuntimeError: boom"}


def test_a_wait_with_no_device_lost_lasts_as_long_as_it_was_told(cell):
    began = time.monotonic()
    assert cell.lost(0.3) == []
    assert 0.3 <= time.monotonic() - began < 1.0


def test_a_wait_ends_when_the_bus_closes(cell):
    threading.Timer(0.1, cell.close).start()
    began = time.monotonic()
    assert cell.lost(10.0) == []
    assert time.monotonic() - began < 2.0


def test_a_cell_whose_bus_never_opened_does_not_wait():
    began = time.monotonic()
    assert Cell(rate=10.0).lost(10.0) == []
    assert time.monotonic() - began < 0.5
