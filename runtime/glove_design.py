"""The one glove a person paints: its fixed, versioned design and how artifacts name it.

The design (``configs/glove_v1.json``, package data) is small and independent
of any mesh: 20 patch seeds on the rest-pose hand surface (mm, hand frame,
hand.scale 1.0), one colour per patch, and the ten colours' names and sRGB
values.  ``colorglove.pipeline.stages.design_glove`` realises it on whatever
mesh a preset builds (each triangle goes to its nearest seed over the
surface), so every preset, and every printed guide, shows the same glove.

An artifact names its glove with the root attribute ``glove``, JSON
``{"name", "version", "design_sha256"}``; ``design_sha256`` is
``design_hash(design)``, a SHA-256 over the patches' seeds and colours and the
palette.  glove.h5 files written before gloves were versioned have no such
attribute; ``glove_of_file`` recognises the one realisation they can match
(the default preset's canonical mesh, ``canonical.face_patch_sha256``) and
calls anything else an unversioned glove.

Runtime module: numpy, h5py and the standard library only.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from colorglove.runtime.errors import ColorgloveError

#: The glove this colorglove paints, tracks and prints (a file in ``configs/``).
CURRENT_DESIGN = "glove_v1.json"


class GloveMismatchError(ColorgloveError):
    """An artifact was made for another glove than the one it is used with."""


@dataclass(frozen=True)
class GloveId:
    """Which glove an artifact was made for.

    name, version: the design's; design_sha256: ``design_hash`` of it, or, for an
    unversioned legacy glove.h5, None and ``layout_sha256`` (its face_patch/patch_color).
    """

    name: str
    version: int
    design_sha256: str | None
    layout_sha256: str | None = None

    def __str__(self) -> str:
        if self.design_sha256 is None:
            return f"an unversioned glove (patch layout {str(self.layout_sha256)[:12]})"
        return f"glove {self.name} v{self.version} (design {self.design_sha256[:12]})"

    def to_json(self) -> str:
        return json.dumps({"name": self.name, "version": self.version, "design_sha256": self.design_sha256,
                           **({"layout_sha256": self.layout_sha256} if self.layout_sha256 else {})},
                          sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> GloveId:
        d = json.loads(text)
        return cls(str(d["name"]), int(d["version"]), d.get("design_sha256"), d.get("layout_sha256"))

    def same_glove(self, other: GloveId) -> bool:
        if self.design_sha256 is not None or other.design_sha256 is not None:
            return self.design_sha256 == other.design_sha256
        return self.layout_sha256 == other.layout_sha256


def design_path(name: str = CURRENT_DESIGN) -> Path:
    """The shipped design file (package data next to the presets)."""
    return Path(str(resources.files("colorglove").joinpath("configs", name)))


@lru_cache(maxsize=4)
def _load(path: str) -> str:
    return Path(path).read_text()


def load_design(path: Path | str | None = None) -> dict[str, Any]:
    """The design as a dict (see ``configs/glove_v1.json``); a fresh copy each call."""
    p = Path(path) if path is not None else design_path()
    if not p.is_file():
        raise ColorgloveError(f"glove design {p} does not exist")
    return json.loads(_load(str(p)))


def design_hash(design: dict[str, Any]) -> str:
    """SHA-256 over what makes the glove: patch seeds (0.01 mm), patch colours and the palette.

    Names, comments and the generator's bookkeeping are left out, so rewording the
    file does not make a new glove; moving a seed or recolouring a patch does.
    """
    core = {
        "patches": [[p["color"], [round(float(x), 2) for x in p["seed_mm"]]] for p in design["patches"]],
        "colors": [[c["label"], list(map(int, c["srgb"]))] for c in design["colors"]],
    }
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()


def design_id(design: dict[str, Any] | None = None) -> GloveId:
    """The ``GloveId`` of a design (default: the shipped one)."""
    d = load_design() if design is None else design
    return GloveId(str(d["name"]), int(d["version"]), design_hash(d))


def layout_hash(face_patch: np.ndarray, patch_color: np.ndarray) -> str:
    """SHA-256 of one realisation: face_patch as int16 and patch_color as uint8 bytes."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(face_patch, dtype=np.int16).tobytes())
    h.update(np.ascontiguousarray(patch_color, dtype=np.uint8).tobytes())
    return h.hexdigest()


def glove_of_file(f: Any) -> GloveId | None:
    """The glove an open h5py file was made for, or None when it does not say (and is not a glove.h5)."""
    value = f.attrs.get("glove")
    if value is not None:
        return GloveId.from_json(value.decode() if isinstance(value, bytes) else str(value))
    if str(f.attrs.get("schema", "")) != "colorglove.glove":
        return None
    layout = layout_hash(f["face_patch"][()], f["patch_color"][()])
    d = load_design()
    if layout == d["canonical"]["face_patch_sha256"]:
        return design_id(d)  # built before versioning, on the canonical mesh: it is this glove
    return GloveId("unversioned", 0, None, layout)


def glove_of_path(path: Path | str) -> GloveId | None:
    """``glove_of_file`` of a file on disk (None if it does not exist)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        return None
    with h5py.File(path, "r") as f:
        return glove_of_file(f)


def check_glove(artifacts: Path | str, files: dict[str, Path]) -> GloveId:
    """Refuse artifacts made for different gloves, or for another glove than this colorglove's.

    files: {what: path} of the artifacts a consumer loads (glove.h5 under "glove").
    Returns the glove's id.  Raises ``GloveMismatchError`` naming the file and both gloves.
    """
    shipped = design_id()
    glove_path = files["glove"]
    preset = "small" if Path(artifacts).name == "small" else "default"
    gid = glove_of_path(glove_path)
    if gid is None:
        raise GloveMismatchError(f"{glove_path}: not a glove artifact")
    if not gid.same_glove(shipped):
        raise GloveMismatchError(
            f"{Path(artifacts)} was built for {gid}, but this colorglove's glove (the one "
            f"`colorglove glove-guide` prints) is {shipped}; rebuild it with "
            f"`colorglove build-database -c {preset} -a {artifacts}` (-c: the preset it was built with)"
        )
    for what, path in files.items():
        other = glove_of_path(path) if what != "glove" else gid
        if other is not None and not other.same_glove(gid):
            raise GloveMismatchError(
                f"{path} ({what}) was made for {other}, but {glove_path} is {gid}; "
                f"rebuild it (or recalibrate, for colours) with this glove"
            )
    return gid
