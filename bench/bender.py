"""The bending machine over CAN: a bend's round trip from a tree leaf through zenoh, the bender
driver, CANopen and the simulated drive back to SUCCESS, against the drive's own motion time and
against a bare canopen master commanding the same drive (no tree, no zenoh: what a user of
canopen alone would write); CAN frames per bend; the SDO round trip on python-can's virtual bus.

    python bench/bender.py [--bends 20] [--sdo 1000]

The cell runs at real time (``--rate 1``), so a bend takes its motion's wall time; the overhead is
the rest (the tree ticking at 200 Hz). Goals: overhead p99 under 20 ms per bend; no polling
faster than the drive's PDO rate (TPDO1's inhibit time, 5 ms). RESULT: ``bend_overhead_p50_s``,
``bend_overhead_p99_s``, ``canopen_overhead_p50_s`` (the bare master's),
``bend_time_ratio_vs_canopen`` (a bend's whole time, p50), ``frames_per_bend`` (the driver's
log, heartbeats and TPDOs included), ``sdo_rtt_p50_s``, ``sdo_rtt_p99_s``.
"""

from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
import uuid
from pathlib import Path

import can
import canopen
import numpy as np

from shokunin.cell import Cell
from shokunin.drivers import cia402
from shokunin.drivers.canbus import CanLink
from shokunin.drivers.stepper_drive import EDS, SimDrive
from shokunin.runtime.clock import STEP_S, SimClock
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree

ANGLE_DEG, SPEED_DEG_S = 10.0, 90.0  # each bend: 10° at 90°/s, one way then the other
TICK_HZ = 200.0  # the tree's tick rate (--tick-hz): a leaf's end is seen at the next tick


def motion_s(travel_deg: float, speed: float = SPEED_DEG_S) -> float:
    """The drive's own time for the move: its profile stepped alone, from the set-point to the
    target reached (no bus in the way)."""
    drive = SimDrive(CanLink("virtual", f"bench-{uuid.uuid4().hex}"))
    for word in (cia402.SHUTDOWN, cia402.SWITCH_ON_COMMAND, cia402.ENABLE):
        drive.control(word)
    drive.node.sdo[0x6060].raw = cia402.PROFILE_POSITION
    drive.node.sdo[0x6081].raw = round(speed * 100)
    drive.node.sdo[0x607A].raw = round(travel_deg * 100)
    drive.control(cia402.ENABLE | cia402.NEW_SETPOINT)
    steps = 0
    while not drive.at_target():
        drive.step(STEP_S)
        steps += 1
    drive.close()
    return steps * STEP_S


def percentiles(values: list[float]) -> tuple[float, float]:
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def through_the_tree(bends: int, motion: float, folder: Path) -> tuple[list[float], int]:
    """Bend leaves on the embedded cell at real time: each leaf's time less its motion's; the
    CAN frames of the bends (the log, less homing's)."""
    leaves = "".join(
        f"      - Bend: {{angle_deg: {ANGLE_DEG if k % 2 == 0 else 0.0}, speed_deg_s: {SPEED_DEG_S}}}\n"
        for k in range(bends)
    )
    (folder / "tree.yaml").write_text(
        "tree: bends\nparams: {scene: bend}\nroot:\n  Sequence:\n    children:\n      - HomeBender\n" + leaves
    )
    spec, journal, log = load_tree(folder / "tree.yaml"), folder / "journal.jsonl", folder / "bends.asc"
    cell = Cell.for_tree(spec, rate=1.0, can_log=str(log))
    result = run_tree(spec, journal_path=str(journal), stream=io.StringIO(), resources=cell, tick_hz=TICK_HZ)
    assert result.status == "SUCCESS", result.message
    events = [json.loads(line) for line in journal.read_text().splitlines()]
    started = {}
    overheads, homed_at = [], None
    for event in events:
        node = event.get("node", "")
        if event["event"] != "status":
            continue
        if node.endswith("HomeBender") and event["status"] == "SUCCESS":
            homed_at = event["t"]
        if "/Bend" in node and event["status"] == "RUNNING":
            started[node] = event["t"]
        elif "/Bend" in node and event["status"] == "SUCCESS":
            overheads.append(event["t"] - started[node] - motion)
    frames = [m.timestamp for m in can.ASCReader(str(log))]
    first = frames[0]
    after_homing = sum(1 for t in frames if t - first > homed_at)  # the log counts from its start, as the run does
    return overheads, after_homing // bends


def bare_canopen(bends: int, motion: float) -> list[float]:
    """The same bends by a canopen master alone: set-point in RPDO1, wait for TPDO1's target
    reached there; the simulated drive on its own real-time clock."""
    link = CanLink("virtual", f"bench-{uuid.uuid4().hex}")
    drive = SimDrive(link)
    clock = SimClock(STEP_S, 1.0)
    clock.every(STEP_S, drive.step)
    network = canopen.Network().connect(**link.options(), receive_own_messages=False)
    node = network.add_node(link.node, str(EDS))
    node.tpdo.read(from_od=True)
    node.rpdo.read(from_od=True)
    node.nmt.state = "OPERATIONAL"
    node.sdo[0x6060].raw = cia402.HOMING
    for word in (cia402.SHUTDOWN, cia402.SWITCH_ON_COMMAND, cia402.ENABLE, cia402.ENABLE | cia402.NEW_SETPOINT):
        node.sdo[0x6040].raw = word
    node.sdo[0x6040].raw = cia402.ENABLE  # bit 4 down again: the next set-point's edge
    while not node.sdo[0x6041].raw & cia402.HOMING_ATTAINED:
        time.sleep(0.01)
    node.sdo[0x6060].raw = cia402.PROFILE_POSITION
    node.sdo[0x6081].raw = round(SPEED_DEG_S * 100)
    tpdo, rpdo, overheads = node.tpdo[1], node.rpdo[1], []
    for k in range(bends):
        target = round(ANGLE_DEG * 100) if k % 2 == 0 else 0
        began = time.perf_counter()
        rpdo["Controlword"].raw, rpdo["Target position"].raw = cia402.ENABLE | cia402.NEW_SETPOINT, target
        rpdo.transmit()
        rpdo["Controlword"].raw = cia402.ENABLE
        rpdo.transmit()
        while True:
            tpdo.wait_for_reception(timeout=1.0)
            word, position = tpdo["Statusword"].raw, tpdo["Position actual value"].raw
            if word & cia402.TARGET_REACHED and position == target:
                break
        overheads.append(time.perf_counter() - began - motion)
    network.disconnect()
    clock.close()
    drive.close()
    return overheads


def sdo_round_trips(count: int) -> list[float]:
    link = CanLink("virtual", f"bench-{uuid.uuid4().hex}")
    drive = SimDrive(link)
    network = canopen.Network().connect(**link.options(), receive_own_messages=False)
    node = network.add_node(link.node, str(EDS))
    times = []
    for _ in range(count):
        began = time.perf_counter()
        assert node.sdo[0x6041].raw is not None
        times.append(time.perf_counter() - began)
    network.disconnect()
    drive.close()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bends", type=int, default=20)
    parser.add_argument("--sdo", type=int, default=1000)
    args = parser.parse_args()
    result: dict = {}
    rtt = sdo_round_trips(args.sdo)
    p50, p99 = percentiles(rtt)
    print(f"SDO upload round trip, virtual bus: p50 {p50 * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms ({args.sdo})")
    result["sdo_rtt_p50_s"], result["sdo_rtt_p99_s"] = round(p50, 5), round(p99, 5)
    motion = motion_s(ANGLE_DEG)
    with tempfile.TemporaryDirectory() as folder:
        tree, frames = through_the_tree(args.bends, motion, Path(folder))
    bare = bare_canopen(args.bends, motion)
    (t50, t99), (b50, b99) = percentiles(tree), percentiles(bare)
    print(f"{args.bends} bends of {ANGLE_DEG}° at {SPEED_DEG_S}°/s ({motion * 1e3:.0f} ms of motion each); beyond it:")
    print(f"  tree leaf, zenoh, driver, CAN, drive: p50 {t50 * 1e3:.1f} ms, p99 {t99 * 1e3:.1f} ms (goal p99 < 20 ms)")
    print(f"  canopen master alone:                p50 {b50 * 1e3:.1f} ms, p99 {b99 * 1e3:.1f} ms")
    ratio = (motion + t50) / (motion + b50)
    print(f"  a bend's time through the tree / canopen alone (p50): {ratio:.3f}; CAN frames a bend: {frames}")
    result.update(
        bend_overhead_p50_s=round(t50, 4),
        bend_overhead_p99_s=round(t99, 4),
        canopen_overhead_p50_s=round(b50, 4),
        bend_time_ratio_vs_canopen=round(ratio, 3),
        frames_per_bend=frames,
    )
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
