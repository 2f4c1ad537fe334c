"""The hand-size clips: a scaled copy of the glove artifact plays the same motion at its size."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.pipeline.bench.accuracy import write_scaled_glove
from colorglove.runtime import artifacts as art
from colorglove.runtime.errors import InputError
from colorglove.runtime.glove import Glove

SECONDS = 0.2  # 6 frames


def test_a_scaled_glove_plays_the_same_motion_at_its_size(tiny_config, tiny_artifacts, tmp_path):
    from colorglove.pipeline.bench.evaluate import read_truth_keypoints, read_truth_poses
    from colorglove.pipeline.stages import synth

    src = art.default_path(tiny_artifacts, "colorglove.glove")
    path = write_scaled_glove(src, 1.1, tmp_path / "big" / "glove.h5")
    big, canonical = Glove.load(path), Glove.load(src)
    np.testing.assert_allclose(big.rest_keypoints, 1.1 * canonical.rest_keypoints)
    np.testing.assert_allclose(big.rest_vertices, 1.1 * canonical.rest_vertices, rtol=1e-6)
    assert (big.face_patch == canonical.face_patch).all() and (big.patch_color == canonical.patch_color).all()
    # written again: the same content hash, so clips made from it stay current
    first = art.read_content_hash(path)
    assert art.read_content_hash(write_scaled_glove(src, 1.1, path)) == first
    assert art.read_content_hash(write_scaled_glove(src, 0.9, tmp_path / "small" / "glove.h5")) != first

    a = synth.run(tiny_config, tiny_artifacts, tmp_path / "a", motion="medley", seconds=SECONDS,
                  seed_name="synth:medley:plain")
    b = synth.run(tiny_config, tmp_path / "big", tmp_path / "b", motion="medley", seconds=SECONDS,
                  seed_name="synth:medley:plain")
    ka, kb = read_truth_keypoints(a), read_truth_keypoints(b)
    np.testing.assert_allclose(kb - kb[:, :1], 1.1 * (ka - ka[:, :1]), atol=0.01)  # truth is rounded to 1 um
    np.testing.assert_allclose(read_truth_poses(a)[:, 3:], read_truth_poses(b)[:, 3:])  # same rotation, fingers
    with pytest.raises(InputError, match="hand scale"):
        write_scaled_glove(src, 0.0, tmp_path / "bad" / "glove.h5")
