"""What the build hands the tracker besides the database: its camera and its settings.

* ``camera.h5`` (schema ``colorglove.camera``): the ``[synth]`` camera, the very one
  ``synth`` renders with (``synth.camera_for``), so the tracker and the synthetic footage
  agree on intrinsics and frame size.  A ``camera.h5`` that ``calibrate-camera`` wrote (a
  real webcam) is never replaced: the build only rewrites a camera file it wrote itself
  (root attribute ``made_by`` = ``BUILD_CAMERA``).
* ``tracker.h5`` (schema ``colorglove.tracker_settings``): the ``[search]`` and ``[track]``
  settings (``colorglove.runtime.tracker.TrackerSettings``).  It depends on those two
  sections only, so editing them rewrites this one small file and nothing else, and
  ``Tracker.from_artifacts`` picks the new values up from its stored configuration.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from colorglove.pipeline import stages
from colorglove.runtime import artifacts as art
from colorglove.runtime.config import Config

log = logging.getLogger("colorglove")

#: The ``made_by`` root attribute of a camera.h5 the build wrote.
BUILD_CAMERA = "build: the [synth] camera"
#: The ``[synth]`` keys the camera is made of (``synth.camera_for``).
CAMERA_KEYS = ("width", "height", "focal_mm", "sensor_width_mm")


def written_by_build(path: Path | str) -> bool:
    """True when ``path`` is a camera.h5 this stage wrote (False for a calibrated or unreadable one)."""
    try:
        with art.open_artifact(path, "colorglove.camera", check_inputs=False) as a:
            return a.attrs.get("made_by") == BUILD_CAMERA
    except art.ArtifactError:
        return False


def write_camera(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Write camera.h5 from ``synth.camera_for(cfg)`` unless a calibrated camera is there; returns its path."""
    from colorglove.pipeline.stages.synth import camera_for

    path = art.default_path(artifacts, "colorglove.camera")
    if path.exists() and not written_by_build(path):
        log.info("%s is not the build's camera (calibrate-camera wrote it, or it is unreadable): kept", path)
        return path
    synth = cfg["synth"]
    p = stages.plan(cfg, artifacts, "colorglove.camera", extra={"synth_camera": {k: synth[k] for k in CAMERA_KEYS}},
                    overwrite=overwrite)
    if p.current:
        return p.out
    camera = camera_for(cfg)
    return art.write_artifact(p.out, "colorglove.camera", config=cfg, depends=p.depends,
                              datasets=camera.to_datasets(), attrs={"made_by": BUILD_CAMERA})


def write_settings(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> Path:
    """Write tracker.h5: the ``[search]`` and ``[track]`` settings the tracker loads by default."""
    from colorglove.runtime.tracker import TrackerSettings

    p = stages.plan(cfg, artifacts, "colorglove.tracker_settings", sections=TrackerSettings.SECTIONS,
                    overwrite=overwrite)
    if p.current:
        return p.out
    settings = TrackerSettings.from_config(cfg)
    # The datasets are for people and other tools; the tracker reads the stored configuration.
    datasets = {name: np.asarray(value) for name, value in settings.to_dict().items()}
    return art.write_artifact(p.out, "colorglove.tracker_settings", config=cfg, depends=p.depends, datasets=datasets)


def run(cfg: Config, artifacts: Path | str, *, overwrite: bool = False) -> tuple[Path, Path]:
    """Both files; returns (camera.h5, tracker.h5)."""
    return write_camera(cfg, artifacts, overwrite=overwrite), write_settings(cfg, artifacts, overwrite=overwrite)
