"""Chaining the pipeline's stages into a database.

``build_database`` runs every offline stage in order, each skipping work
whose output is current, and returns the per-stage time and peak memory.
The colour table and the tracking priors need footage: the build renders
short synthetic training clips (seeded apart from any test clip) into
``ARTIFACTS/training/`` and calibrates on them; a user with a real glove
re-runs ``calibrate-colors`` on their own labelled frames instead.  The build also writes
the tracker's ``camera.h5`` (the camera ``synth`` renders with, unless ``calibrate-camera``
wrote one) and ``tracker.h5`` (its ``[search]`` / ``[track]`` settings:
``colorglove.pipeline.stages.tracker_setup``).  The applications'
own stages (the finger-spelling letter library) follow in ``colorglove.apps.build``.
"""

from __future__ import annotations

import logging
from pathlib import Path

from colorglove.pipeline import stages
from colorglove.runtime.config import Config
from colorglove.runtime.errors import InputError

log = logging.getLogger("colorglove")

#: Synthetic clips the build trains colours and priors on: (motion, background), each
#: ``synth.training_seconds`` long and seeded apart from every test clip.  Medleys,
#: because they hold every kind of motion (the temporal prior learned on slow
#: clips alone let fast motion lag).
TRAINING_CLIPS = (("medley", "plain"), ("medley", "cluttered"))


def build_database(
    cfg: Config, artifacts: Path | str, *, stb: Path | str | None = None, overwrite: bool = False,
    cluster: str | None = None,
) -> dict[str, stages.StageStats]:
    """Every stage in order; returns {stage: StageStats}.

    ``cluster`` (``colorglove.pipeline.cluster.parse_cluster``; None: ``local``) runs the chunked
    stages (render, features); one cluster serves both and is started only if one has work.
    """
    from colorglove.pipeline.cluster import Session
    from colorglove.pipeline.stages import (
        calibrate_colors,
        collect_poses,
        design_glove,
        features,
        index_codes,
        learn_priors,
        render,
        rerank,
        sample_poses,
        synth,
        tracker_setup,
        train_codes,
    )

    folder = Path(artifacts)
    session = Session(cluster, default_workers=cfg["render"]["workers"], platform=cfg["render"]["platform"],
                      code_modules=(render.__name__, features.__name__))
    if stb is not None and not Path(stb).is_file():
        # Checked before design-glove, not minutes later when fit-keypoints reads it.
        raise InputError(f"keypoint file {stb} does not exist")
    stats: dict[str, stages.StageStats] = {}
    with stages.measured("design-glove", stats):
        design_glove.run(cfg, folder, overwrite=overwrite)
    if stb is not None:
        from colorglove.pipeline.stages import fit_keypoints

        with stages.measured("fit-keypoints", stats):
            fit_keypoints.run(cfg, folder, stb, overwrite=overwrite)
    with stages.measured("collect-poses", stats):
        collect_poses.run(cfg, folder, overwrite=overwrite)
    with stages.measured("sample-poses", stats):
        sample_poses.run(cfg, folder, overwrite=overwrite)
    with session:
        with stages.measured("render", stats):
            render.run(cfg, folder, overwrite=overwrite, cluster=session)
        with stages.measured("features", stats):
            features.run(cfg, folder, overwrite=overwrite, cluster=session)
    with stages.measured("rerank-store", stats):
        rerank.run(cfg, folder, overwrite=overwrite)  # what the tracker re-ranks against (not features.h5)
    with stages.measured("train-codes", stats):
        train_codes.run(cfg, folder, overwrite=overwrite)
    with stages.measured("index-codes", stats):
        index_codes.run(cfg, folder, overwrite=overwrite)  # flat up to index.flat_max_entries, else an inverted file
    with stages.measured("tracker-setup", stats):
        tracker_setup.run(cfg, folder, overwrite=overwrite)  # camera.h5 (synth's camera), tracker.h5
    clips = []
    with stages.measured("synth-training", stats):
        for motion, background in TRAINING_CLIPS:
            clips.append(synth.run(cfg, folder, folder / "training" / f"{motion}-{background}", motion=motion,
                                   background=background, seconds=cfg["synth"]["training_seconds"],
                                   seed_name=f"training:{motion}:{background}", overwrite=overwrite))
    with stages.measured("calibrate-colors", stats):
        calibrate_colors.run(cfg, folder, clips, overwrite=overwrite)
    with stages.measured("learn-priors", stats):
        learn_priors.run(cfg, folder, clips, overwrite=overwrite)
    return stats
