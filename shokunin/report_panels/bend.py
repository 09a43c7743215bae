"""The bend workflow's panel: the springback of each bend (its ``bends_made`` figures, or the
result's)."""

from __future__ import annotations

from shokunin.report_panels import figure_values, panel


@panel("springback per bend", order=40)
def springback(run):
    """A bend run's springback: commanded, measured (× where skipped) and true (sim) per bend."""
    import plotly.graph_objects as go

    rows = [row for row in figure_values(run, "bends_made") if isinstance(row, dict)] or run.result.get("bends_made")
    if not rows:
        return None
    labels = [f"bend {row['bend']}" for row in rows]
    figure = go.Figure()
    figure.add_bar(x=labels, y=[row.get("springback_deg") for row in rows], name="measured springback, °")
    figure.add_bar(x=labels, y=[row.get("true_springback_deg") for row in rows], name="true springback (sim), °")
    figure.add_scatter(
        x=labels, y=[row.get("commanded_deg") for row in rows], name="commanded, °", mode="markers", yaxis="y2"
    )
    skipped = [label for label, row in zip(labels, rows, strict=True) if row.get("springback_deg") is None]
    if skipped:
        figure.add_scatter(x=skipped, y=[0.0] * len(skipped), mode="markers", marker={"symbol": "x"}, name="skipped")
    figure.update_layout(barmode="group", yaxis={"title": "springback, °"}, yaxis2={"overlaying": "y", "side": "right"})
    return figure
