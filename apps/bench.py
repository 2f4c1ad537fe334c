"""The whole benchmark: the pipeline's sections, then every application's.

``colorglove bench`` runs this, so the pipeline's report runner
(``colorglove.pipeline.bench.report.run_bench``) never imports an application.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from colorglove.pipeline.bench import report
from colorglove.runtime.config import Config


def sections() -> tuple[tuple[str, object], ...]:
    """Every section in report order: the pipeline's, then the applications'."""
    from colorglove.apps.blocks import bench as blocks
    from colorglove.apps.fingerspell import bench as fingerspelling
    from colorglove.apps.fingerspell import real_bench
    from colorglove.apps.fingerspell import webcam_bench as webcam_letters
    from colorglove.apps.sdk import bench as sdk
    from colorglove.apps.walk import bench as walk
    from colorglove.pipeline.bench import confidence, faults, scale

    return (*report.SECTIONS, ("confidence", confidence.section), ("faults", faults.section),
            ("fingerspelling", fingerspelling.section),
            ("fingerspelling.real_signers", real_bench.section), ("webcam_letters", webcam_letters.section),
            ("walk", walk.section), ("blocks", blocks.section),
            ("sdk", sdk.section), ("scale", scale.section_scale))


def run(cfg: Config, out_dir: Path | str, *, artifacts: Path | str | None = None, quick: bool = False,
        only: Sequence[str] | None = None, large_artifacts: Path | str | None = None) -> dict:
    """``report.run_bench`` over every section, building with ``colorglove.apps.build.build_all``."""
    return report.run_bench(cfg, out_dir, artifacts=artifacts, quick=quick, only=only, sections=sections(),
                            build="colorglove.apps.build:build_all", large_artifacts=large_artifacts)
