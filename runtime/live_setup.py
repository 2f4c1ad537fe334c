"""What a live run uses: which artifacts folder, which colour table, which camera for a frame size.

- **Artifacts folder.**  ``make demo`` builds ``artifacts/small``; the full build fills
  ``artifacts/``.  ``find_artifacts`` takes the folder a user named, or, when the user named
  none, the first of those two that holds a database, and otherwise says which command builds
  which database and how long it takes.
- **Colour table.**  The build calibrates colours on its own synthetic clips into
  ``colors.h5``; a user's ``calibrate-colors`` writes ``colors_user.h5`` beside it, which a
  build never touches and the tracker prefers.  The stages trained on synthetic footage
  (priors.h5, letters.h5) depend on ``colors.h5`` only, so they stay current after a user
  calibrates.
- **Camera.**  A frame of the calibrated size uses the calibration; any other size uses the
  documented default webcam (``colorglove.runtime.camera``) at that size: same lens and sensor
  width, so the same horizontal field of view, with a warning.  Frames are never resized.
"""

from __future__ import annotations

import logging
from pathlib import Path

from colorglove.runtime import artifacts as art
from colorglove.runtime.camera import DEFAULT_FOCAL_MM, DEFAULT_SENSOR_WIDTH_MM, Camera
from colorglove.runtime.errors import ColorgloveError

log = logging.getLogger("colorglove")

#: A user's own colour calibration, kept apart from the build's synthetic ``colors.h5``.
USER_COLORS_FILENAME = "colors_user.h5"
#: Where ``make demo`` and ``make build-database`` put their databases (relative to the working directory).
DEFAULT_FOLDERS = (Path("artifacts"), Path("artifacts/small"))


class NoDatabaseError(ColorgloveError):
    """No built database where one was looked for."""


def has_database(folder: Path | str) -> bool:
    """True when the folder holds a built database (glove, database, codes, colours).  rerank.h5 is
    not asked for: a folder built before it existed is still found, and the tracker then says
    which command writes it."""
    folder = Path(folder)
    return all(art.default_path(folder, s).is_file() for s in (
        "colorglove.glove", "colorglove.database", "colorglove.codes", "colorglove.colors"))


def find_artifacts(folder: Path | str | None) -> Path:
    """The artifacts folder to track with.

    folder: what the user passed with ``--artifacts``, or None to look in ``artifacts/`` and then
    ``artifacts/small``.  Raises ``NoDatabaseError`` saying which command builds which database.
    """
    if folder is not None:
        return Path(folder)
    for candidate in DEFAULT_FOLDERS:
        if has_database(candidate):
            if candidate != DEFAULT_FOLDERS[0]:  # the CLI's summary names the folder too
                log.debug("using the small database in %s (the full one in %s is not built)", candidate,
                         DEFAULT_FOLDERS[0])
            return candidate
    raise NoDatabaseError(
        "no built database in artifacts/ or artifacts/small/: `make demo` (or `colorglove build-database "
        "-c small -a artifacts/small`) builds the small one (4,000 entries, about 5 minutes on 2 cores); "
        "`make build-database` (or `colorglove build-database -a artifacts`) the full one (100,000 entries, "
        "about 30 minutes); or pass --artifacts FOLDER"
    )


def color_table_file(folder: Path | str) -> tuple[Path, str]:
    """(path, "user" or "synthetic"): the user's calibration if there is one, else the build's."""
    folder = Path(folder)
    user = folder / USER_COLORS_FILENAME
    if user.is_file():
        return user, "user"
    return art.default_path(folder, "colorglove.colors"), "synthetic"


_warned: set[tuple[int, int]] = set()


def camera_for_size(calibrated: Camera, width: int, height: int) -> Camera:
    """The camera of a (width x height) frame: the calibrated one at its own size, else the
    documented webcam at that size (f = 4 mm / 4.8 mm x width px), with a warning once per size."""
    if (width, height) == (calibrated.width, calibrated.height):
        return calibrated
    camera = Camera.from_lens(width, height, DEFAULT_FOCAL_MM, DEFAULT_SENSOR_WIDTH_MM)
    if (width, height) not in _warned:
        _warned.add((width, height))
        log.warning(
            "no camera calibration for %dx%d frames (calibrated: %dx%d): using the default webcam at that "
            "size, fx = fy = %.0f px; run `colorglove calibrate-camera` with this camera for accurate depth",
            width, height, calibrated.width, calibrated.height, camera.fx,
        )
    return camera
