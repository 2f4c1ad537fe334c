"""The bench report's ``sdk`` section: what each live output costs per frame (``live_bench``)."""

from __future__ import annotations


def section(ctx) -> None:
    """Per-frame cost of ``--show``'s drawing, VMC and WebSocket (the window itself is not opened:
    the bench runs without a display)."""
    from colorglove.apps.sdk.live_bench import measure_live_costs

    ctx.report["sdk"] = {"live_costs": measure_live_costs(60 if ctx.quick else 300, display=False)}
