"""The whole build: the pipeline's database, then every application's own stages.

``colorglove build-database`` runs this: the offline pipeline
(``colorglove.pipeline.build.build_database``) knows nothing of the applications, and
each application that needs artifacts of its own (finger spelling: ``letters.h5`` and
``letter_model.h5``) adds its
stage here, after the database it reads.
"""

from __future__ import annotations

from pathlib import Path

from colorglove.pipeline import stages
from colorglove.pipeline.build import build_database
from colorglove.runtime.config import Config


def build_all(
    cfg: Config, artifacts: Path | str, *, stb: Path | str | None = None, overwrite: bool = False,
    cluster: str | None = None,
) -> dict[str, stages.StageStats]:
    """The database and the applications' artifacts, each stage skipped when current; returns
    {stage: StageStats} in build order.  ``cluster``: where the chunked stages run
    (``colorglove.pipeline.cluster.parse_cluster``; None: ``local``)."""
    from colorglove.apps.fingerspell.build import write_letter_library
    from colorglove.apps.fingerspell.real_signers import write_letter_model

    stats = build_database(cfg, artifacts, stb=stb, overwrite=overwrite, cluster=cluster)
    with stages.measured("letter-library", stats):
        write_letter_library(cfg, artifacts, overwrite=overwrite)
    with stages.measured("letter-model", stats):
        write_letter_model(cfg, artifacts, overwrite=overwrite)
    return stats
