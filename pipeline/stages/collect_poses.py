"""Stage `collect-poses`: the collection of natural finger configurations.

Generated sources (``colorglove.pipeline.authoring.pose_library``: ASL letters and their
variations, gestures and grasps, physiological jiggling, transitions) plus
every fitted real sequence given (``fit-keypoints`` artifacts, e.g. the STB
motion), with out-of-limit and self-intersecting poses rejected and counted.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config, seed_for

log = logging.getLogger("colorglove")


def run(
    cfg: Config, artifacts: Path | str, *, fitted: list[Path | str] | None = None, overwrite: bool = False
) -> Path:
    """Write pose_collection.h5.  ``fitted``: fitted-poses artifacts to add as real motion
    (default: ``stb_poses.h5`` in the artifacts folder when it exists)."""
    from colorglove.pipeline.authoring.pose_library import collect
    from colorglove.runtime.glove import Glove

    folder = Path(artifacts)
    if fitted is None:
        default = art.default_path(folder, "colorglove.fitted_poses")
        fitted = [default] if default.exists() else []
    extra_hashes = {str(Path(f).resolve()): art.read_content_hash(f) for f in fitted}
    p = stages.plan(cfg, folder, "colorglove.pose_collection", inputs={"glove": "colorglove.glove"},
                    sections=("poses",), extra={"fitted": extra_hashes}, overwrite=overwrite)
    if p.current:
        return p.out
    sequences = {}
    for f in fitted:
        with art.open_artifact(f, "colorglove.fitted_poses") as a:
            sequences[Path(f).stem.removesuffix("_poses")] = a["poses"][:, 6:26]
    glove = Glove.load(p.inputs["glove"])
    rng = np.random.default_rng(seed_for(cfg, "collect-poses"))
    pc = collect(rng, n_total=cfg["poses"]["n_collection"], extra_sequences=sequences, skeleton=glove.skeleton)
    comp = pc.composition()
    log.info("collected %d configurations: %s; rejected %s", len(pc.finger_configs),
             ", ".join(f"{k} {v}" for k, v in comp.items()), dict(pc.rejected))
    art.write_artifact(
        p.out, "colorglove.pose_collection", config=cfg, inputs=p.inputs, depends=p.depends,
        datasets={"finger_configs": pc.finger_configs.astype(np.float32), "source": np.asarray(pc.source, dtype=str)},
        attrs={"composition": json.dumps(comp), "rejected": json.dumps(dict(pc.rejected)),
               "rejected_by_source": json.dumps({k: dict(v) if isinstance(v, dict) else v
                                                 for k, v in pc.rejected_by_source.items()})},
    )
    return p.out
