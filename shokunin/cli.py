"""The ``shokunin`` command: run, validate, show and list nodes (docs/running.md)."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import threading
from pathlib import Path

from shokunin.cell import Cell, check_cell
from shokunin.faults import load_faults
from shokunin.runtime import registry
from shokunin.runtime.context import DEFAULT_SEED
from shokunin.runtime.document import read_yaml
from shokunin.runtime.errors import LoadError, ShokuninError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import EXIT_CODES, RunStatus, run_tree
from shokunin.runtime.show import BINARY, FORMATS, render
from shokunin.security import is_loopback, load_security

EXIT_BAD_INPUT = EXIT_CODES["BAD_INPUT"]
PEER_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")  # a peer of `shokunin certs`: its files' names


def _parse_sets(pairs: list[str]) -> dict:
    """``--set k=v`` pairs; ``v`` is read as YAML (``n=2`` is the number 2, ``p=[0, 1]`` a list)."""
    overrides = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise LoadError.single(f"--set {pair}", "expected --set NAME=VALUE")
        try:  # through the tree files' own guards: aliases, depth, size
            value = read_yaml(text, f"--set {key}").plain() if text.strip() else text
        except LoadError as exc:
            raise LoadError.single(f"--set {pair}", f"value is not valid YAML: {exc}") from None
        overrides[key] = value
    return overrides


def _cmd_run(args: argparse.Namespace) -> int:
    tree = load_tree(args.tree, _parse_sets(args.set), args.subtrees)
    check_cell(tree)
    faults = load_faults(args.faults) if args.faults else None
    if faults is not None and args.connect:
        raise LoadError.single("--faults", "with --connect, give the fault file to `shokunin drivers --faults`")
    if args.rate is not None and args.connect:
        raise LoadError.single("--rate", "with --connect, give the rate to `shokunin drivers --rate`")
    if args.security and not args.connect:
        raise LoadError.single("--security", "is for --connect: embedded drivers share this process, not a network")
    if args.can_log and args.connect:
        raise LoadError.single("--can-log", "with --connect, give it to `shokunin drivers --can-log`")
    if args.engine and args.connect:
        raise LoadError.single("--engine", "with --connect, give it to `shokunin drivers --engine`")
    security = load_security(args.security) if args.security else None
    cell = Cell.for_tree(
        tree,
        connect=tuple(args.connect),
        faults=faults,
        rate=args.rate,
        security=security,
        can_log=args.can_log,
        engine=args.engine,
    )
    return run_tree(
        tree,
        journal_path=args.journal,
        tick_hz=args.tick_hz,
        timeout_s=args.timeout,
        resources=cell,
        seed=args.seed,
        record_path=args.record,
        live_port=args.live,
    ).exit_code


def _cmd_drivers(args: argparse.Namespace) -> int:
    """Serve the simulated drivers until SIGINT or SIGTERM."""
    from shokunin.drivers.host import DriverHost
    from shokunin.scene import check_arm

    if args.rate <= 0:
        raise LoadError.single("--rate", f"must be positive, got {args.rate}")
    if args.robot is not None:
        check_arm(args.robot, "--robot")
    security = load_security(args.security) if args.security else None
    open_to = [endpoint for endpoint in args.listen if not is_loopback(endpoint)]
    if open_to and security is None and not args.insecure:
        raise LoadError.single(
            "--listen",
            f"{', '.join(open_to)} can be reached from other machines: give --security FILE "
            "(docs/bus.md#security; `shokunin certs DIR` makes one) or, on a network you trust, --insecure",
        )
    stop = _stop_on_signals()
    can = _can_link(args) if args.can_interface else None
    host = DriverHost(
        args.listen,
        scene=args.scene,
        rate=args.rate,
        faults=load_faults(args.faults) if args.faults else None,
        arm=args.robot,
        seed=args.seed,
        security=security,
        can=can,
        can_log=args.can_log,
        record=args.record,
        engine=args.engine,
    )
    _serve(stop, f"drivers serving on {', '.join(args.listen)}", host.close, lambda: bool(host.failures))
    for device, error in host.failures:  # a driver whose step raised: its clients saw it lost
        print(f"driver lost: {device} ({error})", file=sys.stderr)
    return EXIT_CODES[RunStatus.FAULT] if host.failures else 0


def _stop_on_signals() -> threading.Event:
    """An event SIGINT and SIGTERM set (set up before what they stop starts)."""
    import signal

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def _serve(stop: threading.Event, message: str, close, failed=lambda: False) -> None:
    """Say ``message`` and serve until ``stop`` or ``failed()``, then ``close()``."""
    print(message, flush=True)
    try:
        while not stop.wait(0.1) and not failed():
            pass
    finally:
        close()


def _can_link(args: argparse.Namespace):
    from shokunin.drivers.canbus import CanLink

    link = CanLink(args.can_interface, args.can_channel, args.can_node)
    return link.check("--can-interface/--can-channel/--can-node")


def _cmd_drive_sim(args: argparse.Namespace) -> int:
    """The bending machine's drive, simulated, as a process of its own on a CAN bus."""
    import math

    import numpy as np

    from shokunin.drivers.stepper_drive import SimDrive
    from shokunin.runtime.clock import STEP_S, SimClock

    link = _can_link(args)
    faults = load_faults(args.faults) if args.faults else None
    stop = _stop_on_signals()
    angle = math.radians(np.random.default_rng((args.seed, 23)).uniform(-30.0, 30.0))  # as the last run left it

    def report(fault) -> None:
        print(f"fault: bender {fault.kind} at {fault.fired_at:.3f} s", flush=True)

    drive = SimDrive(link, angle=angle, faults=faults, report=report)
    clock = SimClock(STEP_S, args.rate)
    if faults is not None:
        faults.start(clock)
    clock.every(STEP_S, drive.step, "drive")

    def close() -> None:
        clock.close()
        drive.close()

    _serve(
        stop, f"drive serving node {link.node} on {link.interface} {link.channel}", close, lambda: bool(clock.failures)
    )
    for device, error in clock.failures:  # its step raised: the drive's heartbeat stopped with it
        print(f"{device} lost: {error}", file=sys.stderr)
    return EXIT_CODES[RunStatus.FAULT] if clock.failures else 0


def _cmd_conformance(args: argparse.Namespace) -> int:
    """Check running drivers against the bus contract (shokunin.conformance)."""
    from shokunin.conformance import run

    security = load_security(args.security) if args.security else None
    devices = [device for device in (args.devices or "").split(",") if device]
    return run(args.connect, security, args.cell, devices or None, args.motion)


def _cmd_certs(args: argparse.Namespace) -> int:
    """Make a cell's keys and security files (shokunin.pki)."""
    try:
        from shokunin.pki import PEERS, make_cell_keys
    except ImportError as exc:
        raise ShokuninError(f"shokunin certs needs {exc.name}: pip install 'shokunin[secure]'") from None
    peers = tuple(args.peer or PEERS)
    for peer in peers:  # each names files in the folder: nothing may lead out of it
        if not PEER_NAME.fullmatch(peer):
            raise LoadError.single("--peer", f"{peer!r}: a peer is named by letters, digits, '_' and '-'")
    folder = make_cell_keys(args.folder, peers, tuple(args.host or ("localhost", "127.0.0.1")))
    print(f"wrote the cell's CA, certificates, passwords and security files to {folder}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    code = 0
    for tree_arg in args.trees:
        try:
            tree = load_tree(tree_arg, _parse_sets(args.set), args.subtrees)
            check_cell(tree)
        except LoadError as exc:
            print(exc)
            code = EXIT_BAD_INPUT
        else:
            print(f"{tree_arg}: ok ({sum(1 for _ in tree.root.walk())} nodes)")
    return code


def _cmd_show(args: argparse.Namespace) -> int:
    """The tree printed, or written to ``-o``; a PNG is never written to a terminal, which it would garble."""
    if args.format in BINARY and args.output is None and sys.stdout.isatty():
        raise LoadError.single("--format", f"{args.format} is binary: write it to a file with -o FILE")
    shown = render(load_tree(args.tree, _parse_sets(args.set), args.subtrees), args.format)
    if args.output is not None:
        try:
            Path(args.output).write_bytes(shown if isinstance(shown, bytes) else shown.encode())
        except OSError as exc:
            raise LoadError.single("-o", f"cannot write {args.output}: {exc.strerror or exc}") from None
    elif isinstance(shown, bytes):  # an SVG or PNG drawing
        sys.stdout.flush()
        sys.stdout.buffer.write(shown)
    else:
        sys.stdout.write(shown)
    return 0


LIVE_PORT = 8765  # `run --live`'s port when it names none


def _port(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a port is a whole number, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port lies in 0 to 65535, got {port}")
    return port


def _cmd_report(args: argparse.Namespace) -> int:
    """A run's recording or journal as one web page."""
    from shokunin.report import load_run, render

    source = Path(args.run)
    if not source.is_file():
        raise LoadError.single(args.run, "no such recording or journal")
    try:
        run = load_run(source)
    except ValueError as exc:
        raise LoadError.single(args.run, str(exc)) from None
    output = Path(args.output) if args.output else source.with_suffix(".html")
    page = render(run)
    try:
        output.write_text(page)
    except OSError as exc:
        raise LoadError.single(f"-o {output}", f"cannot write the report: {exc.strerror}") from None
    print(f"report: {output}")
    return 0


def nodes_markdown(nodes: list[dict]) -> str:
    """The node catalogue as the Markdown of docs/nodes.md."""
    lines = [
        "# Node catalogue",
        "",
        "Every node type a tree may use, with its ports. Generated by `shokunin nodes --markdown`;",
        "a test keeps this file equal to that output.",
    ]
    for kind in ("control", "decorator", "subtree", "action", "condition"):
        lines += ["", f"## {kind.capitalize()}s" if kind != "subtree" else "## SubTree"]
        for node in (n for n in nodes if n["kind"] == kind):
            lines += ["", f"### {node['type']}", "", node["doc"].replace("\n", " ").replace("  ", " ")]
            if node["ports"]:
                lines += ["", "| port | direction | type | default | meaning |", "| --- | --- | --- | --- | --- |"]
                for port in node["ports"]:
                    default = "required" if port["required"] else f"`{json.dumps(port['default'])}`"
                    lines.append(
                        f"| `{port['name']}` | {port['direction']} | {port['type']} | {default} | {port['doc']} |"
                    )
    return "\n".join(lines) + "\n"


def _cmd_nodes(args: argparse.Namespace) -> int:
    nodes = registry.catalogue()
    if args.json:
        print(json.dumps(nodes, indent=2))
        return 0
    if args.markdown:
        sys.stdout.write(nodes_markdown(nodes))
        return 0
    for node in nodes:
        summary = node["doc"].split("\n\n")[0].replace("\n", " ")
        print(f"{node['type']} ({node['kind']}): {summary}")
        for port in node["ports"]:
            default = "" if port["required"] else f" = {port['default']!r}"
            print(f"    {port['direction']:<5} {port['name']}: {port['type']}{default}  {port['doc']}")
    return 0


def positive(most: float):
    """An argument type: a finite number in (0, ``most``]; anything else is exit 2 with a message."""

    def number(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not 0 < value <= most:  # false for NaN too
            raise argparse.ArgumentTypeError(f"must be a finite number above 0 and at most {most:g}, got {text}")
        return value

    return number


def with_engine(command: argparse.ArgumentParser) -> None:
    """``--engine``: whose physics the simulated drivers step (docs/engines.md)."""
    from shokunin.scene import ENGINES

    command.add_argument(
        "--engine", choices=ENGINES, help="the simulated cell's physics (default: the scene's engine, else native)"
    )


def with_can(command: argparse.ArgumentParser, required: bool) -> None:
    """The options naming a bending machine's drive on a CAN bus (docs/bender.md)."""
    from shokunin.drivers.canbus import INTERFACES, MULTICAST_CHANNEL

    command.add_argument(
        "--can-interface",
        choices=INTERFACES,
        default="udp_multicast" if required else None,
        help="python-can interface of the drive's bus" + ("" if required else " (default: a simulated drive)"),
    )
    command.add_argument(
        "--can-channel", default=MULTICAST_CHANNEL, help=f"e.g. can0, vcan0 or {MULTICAST_CHANNEL} (udp_multicast)"
    )
    command.add_argument("--can-node", type=int, default=5, help="the drive's CANopen node id (default 5)")


def rate(text: str) -> float | None:
    """``--rate``: ``max`` (None: as fast as the computation allows, in lockstep) or a speed."""
    return None if text == "max" else positive(1000.0)(text)


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="shokunin", description="Behavior trees for skilled robot manipulation.")
    top.add_argument("--version", action="version", version=f"shokunin {_version()}")
    commands = top.add_subparsers(dest="command")

    def with_sets(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="K=V", help="override a tree parameter")
        p.add_argument(
            "--subtrees",
            action="append",
            default=[],
            metavar="DIR",
            help="a folder subtree files may also come from (besides the tree's own and the built-in trees)",
        )
        with_nodes(p)

    def with_nodes(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--nodes",
            action="append",
            default=[],
            metavar="MODULE",
            help="import MODULE first: its nodes become usable (besides those of installed plug-ins)",
        )

    run = commands.add_parser("run", help="load, validate and tick a tree until it stops")
    run.add_argument("tree", help="a tree file, or a built-in tree's name")
    with_sets(run)
    run.add_argument("--journal", metavar="FILE", help="write the run journal (JSON Lines)")
    run.add_argument(
        "--record", metavar="FILE", help="record the run as MCAP: the journal, every bus message, the tree"
    )
    run.add_argument(
        "--live",
        nargs="?",
        const=LIVE_PORT,
        type=_port,
        metavar="PORT",
        help=f"follow the run in a browser at http://127.0.0.1:PORT/ (default {LIVE_PORT})",
    )
    run.add_argument("--tick-hz", type=positive(1000.0), default=50.0, help="tick rate, up to 1000 (default 50)")
    run.add_argument("--timeout", type=positive(1e9), metavar="S", help="halt and exit 4 after S seconds")
    run.add_argument("--faults", metavar="FILE", help="inject the faults of FILE into the embedded drivers")
    run.add_argument(
        "--rate",
        type=rate,
        metavar="R",
        help="run the embedded simulation R times faster than real time (1: real time, for watching; "
        "default max: as fast as it computes, the same run on any machine)",
    )
    run.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="use drivers served there (e.g. tcp/127.0.0.1:7447) instead of embedded ones",
    )
    run.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help=f"seed of every random generator of the run (default {DEFAULT_SEED}; in the journal's start event)",
    )
    run.add_argument(
        "--security", metavar="FILE", help="with --connect: TLS, password and access control (docs/bus.md)"
    )
    run.add_argument("--can-log", metavar="FILE", help="record the bending machine's CAN frames (.asc, .blf, .csv…)")
    with_engine(run)
    run.set_defaults(func=_cmd_run)

    drivers = commands.add_parser("drivers", help="serve the simulated drivers on the bus")
    drivers.add_argument("--listen", action="append", required=True, metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    drivers.add_argument("--scene", default="cylinder", help="scene file or shipped scene: the arm and the true world")
    drivers.add_argument(
        "--robot",
        help="the arm on the scene's base: ur3, xarm7 or panda (default: the scene's; a tree "
        "connecting here sets the same `robot`)",
    )
    drivers.add_argument("--rate", type=positive(1000.0), default=1.0, help="simulated time per real second")
    drivers.add_argument("--faults", metavar="FILE", help="inject the faults of FILE")
    drivers.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the simulated sensors' noise")
    drivers.add_argument("--security", metavar="FILE", help="TLS, passwords and access control (docs/bus.md)")
    drivers.add_argument(
        "--insecure", action="store_true", help="listen beyond this machine without --security (a trusted network)"
    )
    with_can(drivers, required=False)
    drivers.add_argument("--can-log", metavar="FILE", help="record every CAN frame (.asc, .blf, .log or .csv)")
    drivers.add_argument("--record", metavar="FILE", help="record the drivers' side of the bus, both ways, as MCAP")
    with_engine(drivers)
    drivers.set_defaults(func=_cmd_drivers)

    drive_sim = commands.add_parser("drive-sim", help="serve the bending machine's simulated drive on a CAN bus")
    with_can(drive_sim, required=True)
    drive_sim.add_argument("--rate", type=positive(1000.0), default=1.0, help="simulated time per real second")
    drive_sim.add_argument("--faults", metavar="FILE", help="inject the bender faults of FILE")
    drive_sim.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of where the roller stands at power-on")
    drive_sim.set_defaults(func=_cmd_drive_sim)

    conformance = commands.add_parser("conformance", help="check running drivers against the bus contract")
    conformance.add_argument(
        "--connect", action="append", required=True, metavar="ENDPOINT", help="where the drivers are"
    )
    conformance.add_argument("--security", metavar="FILE", help="TLS, password and access control (docs/bus.md)")
    conformance.add_argument("--cell", default="sim", help="the cell of the keys shokunin/<cell>/... (default sim)")
    conformance.add_argument(
        "--devices", metavar="A,B", help="devices to check, e.g. arm,gripper,ft,camera,bender (default: those alive)"
    )
    conformance.add_argument(
        "--motion", action="store_true", help="also move the arm (a small move, a stop, the lease, a lost client)"
    )
    conformance.set_defaults(func=_cmd_conformance)

    certs = commands.add_parser("certs", help="make a cell's CA, certificates, passwords and security files")
    certs.add_argument("folder", help="where to write them (ca.pem, <peer>.pem/.key/.password/.yaml, users.txt)")
    certs.add_argument("--peer", action="append", metavar="NAME", help="a peer (default: drivers, runner, viewer)")
    certs.add_argument(
        "--host",
        action="append",
        metavar="NAME",
        help="a name or address peers listen on, checked by TLS (default: localhost, 127.0.0.1)",
    )
    certs.set_defaults(func=_cmd_certs)

    validate = commands.add_parser("validate", help="load and check trees without running them")
    validate.add_argument("trees", nargs="+", metavar="tree")
    with_sets(validate)
    validate.set_defaults(func=_cmd_validate)

    report = commands.add_parser("report", help="a run's recording (.mcap) or journal as one web page")
    report.add_argument("run", help="the run's --record file (.mcap) or --journal file")
    report.add_argument("-o", "--output", metavar="FILE", help="the page to write (default: RUN with .html)")
    report.set_defaults(func=_cmd_report)

    show = commands.add_parser("show", help="print a tree, or write it to a file")
    show.add_argument("tree")
    show.add_argument(
        "--format",
        choices=FORMATS,
        default="ascii",
        help="ascii (default), dot (Graphviz text), svg or png (drawn by Graphviz), btcpp-xml (Groot2)",
    )
    show.add_argument("-o", "--output", metavar="FILE", help="write it to FILE instead of the standard output")
    with_sets(show)
    show.set_defaults(func=_cmd_show)

    nodes = commands.add_parser("nodes", help="list every registered node with its ports")
    formats = nodes.add_mutually_exclusive_group()
    formats.add_argument("--json", action="store_true", help="print the catalogue as JSON")
    formats.add_argument("--markdown", action="store_true", help="print the catalogue as docs/nodes.md")
    with_nodes(nodes)
    nodes.set_defaults(func=_cmd_nodes)
    return top


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("shokunin")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    top = parser()
    args = top.parse_args(argv)
    if args.command is None:  # bare `shokunin`: what it can do
        top.print_help()
        return 0
    if not 0 <= getattr(args, "seed", 0) < 2**32 - 1:
        print("--seed must be a whole number from 0 to 2**32 - 2", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        for module in getattr(args, "nodes", []):
            registry.load_nodes(module)
        return args.func(args)
    except (LoadError, ShokuninError) as exc:  # bad input, or a tool the command needs is missing
        print(exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


def console() -> None:
    """The console script: once ``main`` has returned, everything it opened is closed (the
    journal, the recording, the bus, the drivers), so the process ends at once with its exit code.
    The interpreter's own finalisation would add 0.5–2 s to every exit with PyTorch loaded (a
    halted scan's SIGTERM took 0.5–0.9 s past its work), and under a native library that a halted
    action is still inside (Open3D) it aborts the process (exit 134) after the result was written."""
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    console()
