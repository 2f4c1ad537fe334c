"""The bench on a built larger database (``--large-artifacts``): the build script's per-stage record, the
``scale`` section's real rows, Figure 8 on it and the tracking clips at both sizes; and ``build_scaling``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from colorglove.pipeline.authoring.motions import MOTIONS
from colorglove.pipeline.bench import cluster_scaling, coverage, scale
from colorglove.pipeline.bench.report import run_bench
from colorglove.runtime.errors import InputError

REPO = Path(__file__).resolve().parents[2]
BUILD_SCRIPT = REPO / "docs" / "scale-bench" / "build_1m.py"


def test_build_cost_sums_the_stages_and_keeps_the_workers_peaks(tmp_path):
    (tmp_path / scale.BUILD_STATS).write_text(json.dumps({
        "runs": [{"commit": "abc", "stages": {}}, {"commit": "def", "stages": {}, "finished": "2026-01-01T00:00:00Z"}],
        "stages": {"render": {"seconds": 100.0, "peak_mb": 900.0, "peak_mb_worker": 440.0},
                   "train-codes": {"seconds": 20.5, "peak_mb": 3000.0, "peak_mb_worker": None}}}))
    cost = scale.build_cost(tmp_path)
    assert cost["build_s"] == 120.5 and cost["build_stage_s"] == {"render": 100.0, "train-codes": 20.5}
    assert cost["build_peak_mb_worker"] == {"render": 440.0} and cost["build_peak_mb"]["train-codes"] == 3000.0
    assert cost["build_commits"] == ["abc", "def"] and cost["build_finished"]
    missing = scale.build_cost(tmp_path / "nothing")
    assert missing["build_s"] is None and missing["build_stats"] is None


def test_the_markdown_compares_the_tracking_clips_at_both_sizes():
    clip = {"nn": {"mpjpe_mm": 20.0, "found_rate": 1.0}, "ik": {"mpjpe_mm": 15.0},
            "ik_smooth": {"mpjpe_mm": 14.0, "found_rate": 0.9}}
    better = {v: dict(m, mpjpe_mm=m["mpjpe_mm"] - 2.0) for v, m in clip.items()}
    r = {"database_size": 100, "coverage": [{"database_size": 100, "pose_nn_mm": 9.0, "image_nn": 50.0}],
         "scale": {"100": {"codes": "real", "tracking": {"rigid": clip}},
                   "1000": {"codes": "real", "tracking": {"rigid": better}, "build_stats": "x/build_stats.json",
                            "build_stage_s": {"render": 12.0}, "build_s": 12.0, "build_peak_mb_worker": {"render": 400.0},
                            "coverage": [{"database_size": 1000, "pose_nn_mm": 7.0, "image_nn": 40.0}]}}}
    md = "\n".join(scale.markdown(r))
    assert "| rigid | 20.0 | 18.0 | 14.0 | 12.0 | 0.90 | 0.90 |" in md
    assert "| render | 12 |  | 400 |" in md and "not finished" in md
    assert "| 1,000 | 1,000 | 7.0 / " in md and "| 100 | 100 | 9.0 / " in md
    assert scale.mean_tracking({"rigid": clip}, {"rigid": better})["ik"] == (15.0, 13.0)


def test_a_large_artifacts_folder_without_a_database_is_one_error(tmp_path, tiny_config):
    with pytest.raises(InputError, match="holds no database.h5"):
        run_bench(tiny_config, tmp_path / "out", artifacts=tmp_path, quick=True, sections=(("scale", scale.section_scale),),
                  large_artifacts=tmp_path / "none")


@pytest.fixture(scope="module")
def larger_artifacts(tmp_path_factory, tiny_overrides):
    """The tiny preset at twice the orientations (960 entries, the same glove), built by the 1M build's
    script so that its build_stats.json is the script's own; searched by an inverted file, as the
    million is."""
    folder = tmp_path_factory.mktemp("larger") / "artifacts"
    env = dict(os.environ, PYTHONPATH=str(REPO.parent))
    overrides = [o for o in tiny_overrides if not o.startswith(("poses.n_orientations", "poses.n_database",
                                                                "codes.pair_subset"))]
    subprocess.run([sys.executable, str(BUILD_SCRIPT), str(folder), "small", *overrides, "poses.n_orientations=24",
                    "poses.n_database=960", "codes.pair_subset=960", "index.kind=ivf"], check=True, env=env, cwd=folder.parent,
                   capture_output=True)
    return folder


@pytest.mark.slow
def test_the_build_script_keeps_every_stage_and_the_render_workers_peak(larger_artifacts):
    st = json.loads((larger_artifacts / scale.BUILD_STATS).read_text())
    assert st["runs"][0]["finished"] and len(st["runs"][0]["commit"]) == 40
    for name in ("design-glove", "render", "features", "rerank-store", "train-codes", "index-codes", "learn-priors"):
        assert st["stages"][name]["rebuilt"] and st["stages"][name]["seconds"] > 0, name
    # the render workers are separate processes: their sampled peak is theirs, not the build process's
    assert 50 < st["stages"]["render"]["peak_mb_worker"] < 4000


@pytest.mark.slow
def test_the_scale_section_measures_the_built_larger_database(tmp_path, tiny_config, tiny_artifacts, larger_artifacts):
    report = run_bench(tiny_config, tmp_path, artifacts=tiny_artifacts, quick=True, large_artifacts=larger_artifacts,
                       sections=(("coverage", coverage.section_coverage), ("scale", scale.section_scale)))
    assert report["errors"] == {}, report["errors"]
    sc = report["scale"]
    assert set(sc) == {"480", "960", "4800"}  # the built larger one, and the quick run's synthetic size
    big = sc["960"]
    assert big["codes"] == "real" and big["real_entries"] == 960 and big["artifacts"] == str(larger_artifacts)
    assert big["lookup_ms"] > 0 and 0.0 <= big["recall_at_shortlist"] <= 1.0 and big["rss_mb"] > 0
    # the tracker's own index, as index-codes chose and stored it
    assert big["index"] == "ivf" and big["index_params"]["nprobe"] >= 1 and 0 < big["index_recall"] <= 1.0
    assert big["build_s"] == pytest.approx(sum(big["build_stage_s"].values())) and big["build_finished"]
    assert big["build_peak_mb_worker"]["render"] > 0
    # Figure 8 on the larger database: its nested subsets, the held-out poses the coverage section used
    sizes = [c["database_size"] for c in big["coverage"]]
    assert sizes[-1] == 960 and sizes == sorted(sizes)
    pose = [c["pose_nn_mm"] for c in big["coverage"]]
    assert all(a >= b for a, b in zip(pose, pose[1:], strict=False))  # nested: never farther with more entries
    # the re-rank store's image distance is the DTs' (features.h5 is not needed at 1M)
    from colorglove.runtime.database import load_dts
    from colorglove.runtime.distance import distances_to, squared_distance_transforms
    from colorglove.runtime.rerank import RerankStore

    store = RerankStore.load(larger_artifacts / "rerank.h5")
    dts = load_dts(larger_artifacts / "features.h5")
    tiny = np.asarray(store.tiny_images())
    q = tiny[5]
    np.testing.assert_array_equal(store.distances(q, squared_distance_transforms(q)),
                                  distances_to(q, squared_distance_transforms(q), tiny, dts, np.arange(len(tiny))))
    # the tracking clips at both sizes, the same clips
    assert set(sc["480"]["tracking"]) == set(big["tracking"]) and len(big["tracking"]) == len(MOTIONS) + 1
    for n in ("480", "960"):
        for clip, runs in sc[n]["tracking"].items():
            assert set(runs) == {"nn", "ik", "ik_smooth"}, clip
        assert sc[n]["tracking_mean_mpjpe_mm"]["ik_smooth"] > 0
    md = (tmp_path / "report.md").read_text()
    assert "### Figure 8 continued" in md and "### Tracking the bench clips at 480 and 960" in md
    assert "### The 960-entry build, per stage" in md and (tmp_path / "coverage_large.png").is_file()
    assert json.loads((tmp_path / "report.json").read_text())["scale"]["960"]["codes"] == "real"


@pytest.mark.slow
def test_build_scaling_renders_on_one_and_two_workers_and_matches_the_build(tmp_path, tiny_config, tiny_artifacts):
    report = run_bench(tiny_config, tmp_path, artifacts=tiny_artifacts, quick=True,
                       sections=(("build_scaling", cluster_scaling.section),))
    assert report["errors"] == {}, report["errors"]
    b = report["build_scaling"]
    assert b["entries"] == 480 and set(b["median"]) == {"1", "2"}
    for m in b["median"].values():
        assert m["render_s"] > 0 and m["features_s"] > 0 and m["identical_to_source"]
        assert m["render_peak_mb_per_worker"] > 50
    assert len(b["runs"]) == 2 and not (tmp_path / "build-scaling").exists()
    assert "## Build scaling" in (tmp_path / "report.md").read_text()
