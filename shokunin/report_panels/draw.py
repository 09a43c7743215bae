"""The draw workflow's panel: the force along and across the pen over each stroke (its
``stroke_force`` events)."""

from __future__ import annotations

from shokunin.report_panels import panel


@panel("force along and across the pen, stroke by stroke", order=10)
def stroke_force(run):
    """A drawing's force along the pen and across it over each stroke (thesis Fig. 3.21), the
    commanded force and the slippages that stopped a stroke marked."""
    import numpy as np
    import plotly.graph_objects as go
    from plotly.colors import DEFAULT_PLOTLY_COLORS

    strokes = [e for e in run.events if e["event"] == "stroke_force" and e.get("sensor_t")]
    if not strokes:
        return None
    figure = go.Figure()
    for number, stroke in enumerate(strokes):
        colour = DEFAULT_PLOTLY_COLORS[stroke.get("stroke", number) % len(DEFAULT_PLOTLY_COLORS)]
        label = f"stroke {stroke.get('stroke')} ({stroke.get('pen')})"
        for key, dash, side in (("along_n", "solid", "along"), ("across_n", "dot", "across")):
            figure.add_scatter(
                x=np.asarray(stroke["sensor_t"], dtype=float),
                y=np.asarray(stroke.get(key, []), dtype=float),
                mode="lines",
                line={"color": colour, "dash": dash},
                name=f"{label}, {side}",
                legendgroup=label,
            )
    commanded = [s for s in strokes if s.get("commanded_n")]
    if commanded:
        figure.add_scatter(
            x=[x for s in commanded for x in (s["sensor_t"][0], s["sensor_t"][-1], None)],
            y=[y for s in commanded for y in (s["commanded_n"], s["commanded_n"], None)],
            mode="lines",
            line={"color": "#555", "dash": "dash", "width": 1},
            name="commanded",
        )
    slips = [s for s in strokes if s.get("slip") and s["slip"].get("sensor_t") is not None]
    if slips:
        figure.add_scatter(
            x=[s["slip"]["sensor_t"] for s in slips],
            y=[s["along_n"][-1] if s.get("along_n") else 0.0 for s in slips],
            mode="markers",
            marker={"symbol": "x", "size": 12, "color": "black"},
            name="slippage",
            text=[f"{s['slip'].get('kind')} at point {s['slip'].get('point')}" for s in slips],
        )
    figure.update_layout(xaxis_title="s (the sensor's clock)", yaxis_title="N")
    return figure
