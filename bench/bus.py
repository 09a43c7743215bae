"""Request/reply round trip through shokunin's bus against a raw zenoh ``get`` to the same
queryable, in one run; the rate at which a client receives a published state stream; and the
simulated camera's capture time at 1032 × 772 (the cylinder scene, through the bus, and the ray
casting alone).

    python bench/bus.py [--requests 2000] [--captures 10]

Goal: ratio <= 1.3, p50 well under 1 ms on loopback.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from shokunin.bus import BusClient, DriverEndpoint, free_endpoint, open_session, points_from_reply
from shokunin.drivers.host import DriverHost


def percentiles(times: list[float]) -> tuple[float, float]:
    return float(np.percentile(times, 50)), float(np.percentile(times, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=2000)
    parser.add_argument("--captures", type=int, default=10)
    args = parser.parse_args()
    endpoint = free_endpoint()
    server, client_session = open_session(listen=[endpoint]), open_session(connect=[endpoint])
    driver = DriverEndpoint(server, "arm", {"echo": lambda request: {"echo": request}})
    client = BusClient(client_session)
    client.wait_alive("arm", 5.0)
    time.sleep(0.2)
    message = {"q": [0.1, -1.2, 1.4, -1.8, -1.57, 0.0]}
    ours, raw = [], []
    for _ in range(100):  # warm up both paths
        client.request("arm", "echo", message)
        list(client_session.get("shokunin/sim/arm/echo", payload=json.dumps(message), timeout=1.0))
    for _ in range(args.requests):  # interleaved, so both see the same machine
        start = time.perf_counter()
        client.request("arm", "echo", message)
        ours.append(time.perf_counter() - start)
        start = time.perf_counter()
        reply = list(client_session.get("shokunin/sim/arm/echo", payload=json.dumps(message), timeout=1.0))[0]
        json.loads(reply.ok.payload.to_string())
        raw.append(time.perf_counter() - start)
    (p50, p99), (raw_p50, raw_p99) = percentiles(ours), percentiles(raw)
    print(
        f"request/reply: shokunin p50 {p50 * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us; "
        f"raw zenoh p50 {raw_p50 * 1e6:.0f} us, p99 {raw_p99 * 1e6:.0f} us; ratio {p50 / raw_p50:.2f} (goal <= 1.3)"
    )

    received = []
    subscriber = client_session.declare_subscriber(
        "shokunin/sim/arm/state", lambda sample: received.append(time.monotonic())
    )
    client.state("arm")
    time.sleep(0.3)
    count, start = 5000, time.monotonic()
    for i in range(count):
        driver.publish("state", {"seq": i, **message})
    time.sleep(0.5)
    arrived = [t for t in received if t >= start]
    state_hz = (len(arrived) - 1) / (arrived[-1] - arrived[0]) if len(arrived) > 1 else 0.0
    print(
        f"state stream: {len(arrived)} of {count} received at {state_hz:.0f} Hz; "
        f"latest seq {client.state('arm').message['seq']}"
    )
    subscriber.undeclare()
    client.close()
    driver.close()
    client_session.close()
    server.close()
    capture_s, cast_s, points = capture_times(args.captures)
    print(f"camera: capture over the bus {capture_s:.3f} s median ({points} points), ray casting alone {cast_s:.3f} s")
    print(
        "RESULT "
        + json.dumps(
            {
                "rtt_p50_s": round(p50, 7),
                "rtt_p99_s": round(p99, 7),
                "raw_zenoh_p50_s": round(raw_p50, 7),
                "rtt_ratio_vs_raw_zenoh": round(p50 / raw_p50, 3),
                "state_hz": round(state_hz, 1),
                "capture_s": round(capture_s, 4),
                "capture_cast_only_s": round(cast_s, 4),
                "capture_points": points,
            }
        )
    )


def capture_times(captures: int) -> tuple[float, float, int]:
    """Median seconds of a full-frame capture through the bus, and of the cloud computation alone."""
    endpoint = free_endpoint()
    host = DriverHost([endpoint], scene="cylinder")
    client = BusClient(open_session(connect=[endpoint]))
    client.wait_alive("camera", 5.0)
    through_bus, alone, points = [], [], 0
    for _ in range(captures):
        start = time.perf_counter()
        points = len(points_from_reply(client.request("camera", "capture", timeout_s=10.0)))
        through_bus.append(time.perf_counter() - start)
        start = time.perf_counter()
        host.camera.cloud()
        alone.append(time.perf_counter() - start)
    client.close()
    client.session.close()
    host.close()
    return float(np.median(through_bus)), float(np.median(alone)), points


if __name__ == "__main__":
    main()
