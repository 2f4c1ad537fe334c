"""colorglove.runtime.glove_design: the one fixed glove, its hash, and refusing artifacts of another glove."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime.glove import PALETTE_RGB, GloveColor
from colorglove.runtime.glove_design import (
    GloveId,
    GloveMismatchError,
    check_glove,
    design_hash,
    design_id,
    glove_of_path,
    layout_hash,
    load_design,
)

#: The hash of configs/glove_v1.json.  A test failure here means the glove people paint
#: changed: that is a new design file with a new version, never an edit of this one.
GLOVE_V1_SHA256 = "0869ae83c8d8"


def test_the_shipped_glove_is_v1_and_has_not_changed():
    design = load_design()
    assert (design["name"], design["version"]) == ("colorglove", 1)
    assert design_hash(design).startswith(GLOVE_V1_SHA256)
    colors = [p["color"] for p in design["patches"]]
    assert len(colors) == 20 and np.all(np.bincount(colors, minlength=11)[1:] == 2)
    for c in design["colors"]:  # the palette the tracker, the renderer and the guide use
        assert c["srgb"] == PALETTE_RGB[c["label"]].tolist() and c["name"] == GloveColor(c["label"]).name.lower()


def test_the_hash_ignores_wording_but_not_seeds_or_colours():
    design = load_design()
    reworded = {**design, "about": "something else", "patches": [{**p, "region": "x"} for p in design["patches"]]}
    assert design_hash(reworded) == design_hash(design)
    moved = json.loads(json.dumps(design))
    moved["patches"][3]["seed_mm"][0] += 1.0
    assert design_hash(moved) != design_hash(design)
    recoloured = json.loads(json.dumps(design))
    recoloured["patches"][0]["color"], recoloured["patches"][1]["color"] = (
        recoloured["patches"][1]["color"], recoloured["patches"][0]["color"])
    assert design_hash(recoloured) != design_hash(design)


def _glove_file(path, face_patch, patch_color, glove: GloveId | None):
    attrs = {"glove": glove.to_json()} if glove is not None else {}
    return art.write_artifact(path, "colorglove.glove", config={}, attrs=attrs,
                              datasets={"face_patch": face_patch.astype(np.int16),
                                        "patch_color": patch_color.astype(np.uint8)})


def test_a_legacy_glove_file_is_recognised_only_by_its_canonical_layout(tmp_path):
    face_patch = np.arange(100) % 20
    colors = np.repeat(np.arange(1, 11), 2)
    _glove_file(tmp_path / "glove.h5", face_patch, colors, None)
    gid = glove_of_path(tmp_path / "glove.h5")
    assert gid.design_sha256 is None and gid.layout_sha256 == layout_hash(face_patch, colors)
    assert "unversioned glove" in str(gid) and not gid.same_glove(design_id())


def test_artifacts_of_another_glove_are_refused_naming_both(tmp_path):
    colors = np.repeat(np.arange(1, 11), 2)
    other = GloveId("colorglove", 0, "f" * 64)
    _glove_file(tmp_path / "glove.h5", np.zeros(10), colors, other)
    with pytest.raises(GloveMismatchError, match=r"was built for glove colorglove v0 \(design ffffffffffff\).*"
                       r"is glove colorglove v1 \(design " + GLOVE_V1_SHA256):
        check_glove(tmp_path, {"glove": tmp_path / "glove.h5"})
    # the folder's glove is this one, but the database was made for another
    _glove_file(tmp_path / "glove.h5", np.zeros(10), colors, design_id())
    db = art.write_artifact(tmp_path / "database.h5", "colorglove.database", config={}, datasets={"x": 1},
                            attrs={"glove": other.to_json()})
    with pytest.raises(GloveMismatchError, match=r"database\.h5 \(database\) was made for glove colorglove v0"):
        check_glove(tmp_path, {"glove": tmp_path / "glove.h5", "database": db})
    assert check_glove(tmp_path, {"glove": tmp_path / "glove.h5"}) == design_id()


def test_every_artifact_records_the_glove_of_its_inputs_and_mixing_gloves_is_refused(tmp_path):
    colors = np.repeat(np.arange(1, 11), 2)
    glove = _glove_file(tmp_path / "glove.h5", np.zeros(10), colors, design_id())
    out = art.write_artifact(tmp_path / "database_poses.h5", "colorglove.database_poses", config={},
                             datasets={"x": 1}, inputs={"glove": glove})
    assert glove_of_path(out) == design_id()
    feat = art.write_artifact(tmp_path / "features.h5", "colorglove.features", config={}, datasets={"x": 1},
                              inputs={"poses": out})  # two steps away from glove.h5
    with h5py.File(feat) as f:
        assert GloveId.from_json(f.attrs["glove"]) == design_id()
    other = _glove_file(tmp_path / "other.h5", np.zeros(10), colors, GloveId("colorglove", 0, "f" * 64))
    with pytest.raises(GloveMismatchError, match="inputs made for different gloves"):
        art.write_artifact(tmp_path / "codes.h5", "colorglove.codes", config={}, datasets={"x": 1},
                           inputs={"glove": other, "poses": out})
    assert not (tmp_path / "codes.h5").exists()
