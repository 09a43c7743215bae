"""The panels of a recording's bus channels (``shokunin run --record``): the force on the wrist,
the tool's path and the last capture. A journal alone has none of them."""

from __future__ import annotations

from shokunin.report_panels import panel

FT_STATE = "shokunin/sim/ft/state"
TCP, POINTS = "/arm/tcp", "/camera/points"
MAX_CLOUD_POINTS = 20_000  # a capture drawn in 3D is thinned to this many points


@panel("force on the wrist", order=20, channels=(FT_STATE,))
def force(run):
    """The F/T sensor's force over the run (along the sensor's z and across it), recoveries marked."""
    import numpy as np
    import plotly.graph_objects as go

    states = [m for m in run.channels.get(FT_STATE, []) if "force" in m and "t" in m]
    if not states:
        return None
    t = np.array([m["t"] for m in states], dtype=float)
    force = np.array([m["force"] for m in states], dtype=float)
    figure = go.Figure()
    figure.add_scatter(x=t, y=force[:, 2], name="along the sensor's z, N", mode="lines")
    figure.add_scatter(x=t, y=np.hypot(force[:, 0], force[:, 1]), name="across it (x, y), N", mode="lines")
    recoveries = [e for e in run.events if e["event"] == "recovery"]
    if recoveries:  # the journal's clock and the sensor's start together in a simulated run
        figure.add_scatter(
            x=[e["t"] for e in recoveries],
            y=[0.0] * len(recoveries),
            mode="markers",
            marker={"symbol": "diamond", "size": 11, "color": "#6a1b9a"},
            name="recovery",
            text=[e.get("kind", "") for e in recoveries],
        )
    figure.update_layout(xaxis_title="s", yaxis_title="N")
    return figure


@panel("the tool's path and the last capture", order=30, channels=(TCP, POINTS))
def scene_3d(run):
    """The tool's path (from its poses) and the last capture's points, in the world."""
    import base64

    import numpy as np
    import plotly.graph_objects as go
    from scipy.spatial.transform import Rotation

    poses = run.channels.get(TCP, [])
    clouds = run.channels.get(POINTS, [])
    if not poses and not clouds:
        return None
    figure = go.Figure()
    if clouds:
        cloud = clouds[-1]
        points = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3).astype(float)
        points = points[:: max(1, len(points) // MAX_CLOUD_POINTS)]
        position, orientation = cloud["pose"]["position"], cloud["pose"]["orientation"]
        world = Rotation.from_quat([orientation[a] for a in "xyzw"]).apply(points) + [position[a] for a in "xyz"]
        figure.add_scatter3d(
            x=world[:, 0], y=world[:, 1], z=world[:, 2], mode="markers", marker={"size": 1}, name="last capture"
        )
    if poses:
        path = np.array([[p["pose"]["position"][a] for a in "xyz"] for p in poses])
        figure.add_scatter3d(x=path[:, 0], y=path[:, 1], z=path[:, 2], mode="lines", name="tool")
    figure.update_layout(scene={"aspectmode": "data"}, height=600)
    return figure
