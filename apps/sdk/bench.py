"""The bench report's ``sdk`` section: what each live output costs per frame (``live_bench``)."""

from __future__ import annotations


def section(ctx) -> None:
    """Per-frame cost of ``--show`` (drawing; the window, SDL's and OpenCV's, each in a child process on
    an Xvfb of its own, OpenCV's with the GUI OpenCV beside the environment; or an entry saying why it
    could not run), VMC and WebSocket."""
    from colorglove.apps.sdk.live_bench import measure_live_costs

    ctx.report["sdk"] = {"live_costs": measure_live_costs(60 if ctx.quick else 300, display=True)}
