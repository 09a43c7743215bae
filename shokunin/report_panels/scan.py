"""The scan workflow's panel: each decision's predicted gain (its ``decision`` events) beside the
coverage its view reached (its ``coverage`` figures)."""

from __future__ import annotations

from shokunin.report_panels import figure_values, panel


@panel("predicted gain of each decision", order=50)
def decisions(run):
    """A scan's decisions: the gain each predicted for the view it chose, beside the coverage
    (sim) that view's capture reached."""
    import plotly.graph_objects as go

    decisions = [e for e in run.events if e["event"] == "decision" and e.get("gain") is not None]
    if not decisions:
        return None
    steps = list(range(1, len(decisions) + 1))
    figure = go.Figure()
    figure.add_bar(x=steps, y=[e["gain"] for e in decisions], name="predicted gain",
                   text=[e.get("method", "") for e in decisions])  # fmt: skip
    coverage = [v for v in figure_values(run, "coverage") if isinstance(v, (int, float))]
    if len(coverage) > 1:  # the first capture is before any decision
        figure.add_scatter(x=steps, y=coverage[1 : len(steps) + 1], name="coverage after it (sim)",
                           mode="lines+markers", yaxis="y2")  # fmt: skip
    figure.update_layout(
        xaxis_title="decision", yaxis={"title": "predicted gain"},
        yaxis2={"title": "coverage", "overlaying": "y", "side": "right", "range": [0, 1]},
    )  # fmt: skip
    return figure
