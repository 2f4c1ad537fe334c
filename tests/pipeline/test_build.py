import numpy as np

from colorglove.runtime import artifacts as art


def test_build_writes_every_artifact_and_skips_when_current(tiny_artifacts, tiny_config):
    from colorglove.pipeline.build import build_database

    for schema in ("colorglove.glove", "colorglove.pose_collection", "colorglove.database_poses",
                   "colorglove.database", "colorglove.features", "colorglove.codes", "colorglove.colors",
                   "colorglove.tracking_priors"):
        art.open_artifact(art.default_path(tiny_artifacts, schema), schema).close()
    before = {p.name: p.stat().st_mtime_ns for p in tiny_artifacts.glob("*.h5")}
    stats = build_database(tiny_config, tiny_artifacts)
    after = {p.name: p.stat().st_mtime_ns for p in tiny_artifacts.glob("*.h5")}
    assert before == after  # nothing rebuilt: every stage was current
    assert set(stats) >= {"design-glove", "render", "train-codes"}


def test_database_labels_are_palette_values(tiny_artifacts):
    with art.open_artifact(tiny_artifacts / "database.h5", "colorglove.database") as a:
        tiny = a["tiny"]
        visible = a["patch/visible"]
        vertex = a["patch/vertex"]
    assert tiny.max() <= 10
    assert np.all((vertex >= 0) == visible)
    assert visible.sum(axis=1).min() >= 3  # every view shows a few patches
