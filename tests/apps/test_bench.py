"""The quick benchmark on the tiny session database writes every required key, the report and its plots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colorglove.apps import bench as full_bench
from colorglove.pipeline.authoring.motions import MOTIONS
from colorglove.pipeline.bench import context, coverage, tracking

REQUIRED = [
    "schema", "schema_version", "git_commit", "preset", "database_size", "code_bits",
    "retrieval.bits", "retrieval.mean_rank", "retrieval.std_rank", "retrieval.recall_at_300",
    "retrieval.lookup_ms", "retrieval.bruteforce_ms", "retrieval.speedup",
    "timing.frame_ms_median", "timing.frame_ms_p95", "memory.runtime_rss_mb", "memory.tracking_rss_mb",
]
#: May be null: modules another issue adds, and data that may be absent.
NULLABLE = ["timing.pipelined_fps", "timing.pipelined_latency_ms", "fingerspelling.letter_accuracy"]
BUILD_STAGES = ["design-glove", "collect-poses", "sample-poses", "render", "features", "train-codes",
                "calibrate-colors", "learn-priors"]
TRACK_KEYS = ["mpjpe_mm", "wrist_mm", "depth_mm", "jitter_mm", "reprojection", "found_rate", "fingertip_mm",
              "joint_angle_deg", "per_joint_mm"]
#: Issue 19's clips: hands 10% off the model (tracked as is and told their size); STB with its true motion.
SIZE_RUNS = ["medley-hand90", "medley-hand90-told", "medley-hand110", "medley-hand110-told"]
PLOTS = ["coverage.png", "retrieval.png", "figure11.png", "tracking_truth.png", "tracking_per_joint.png", "timing.png",
         "render_rss.png", "contact_sheet.png"]


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory, tiny_config, tiny_artifacts):
    out = tmp_path_factory.mktemp("bench")
    return out, full_bench.run(tiny_config, out, artifacts=tiny_artifacts, quick=True)


def test_quick_bench_writes_every_required_key(quick_report):
    out, report = quick_report
    assert report["errors"] == {}, report["errors"]
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk == report
    assert on_disk["schema"] == "colorglove.bench" and on_disk["schema_version"] == context.SCHEMA_VERSION
    for key in REQUIRED:
        assert context.get_path(on_disk, key) is not None, key
    for key in NULLABLE:
        context.get_path(on_disk, key)  # present, possibly null
    for stage in BUILD_STAGES:
        assert on_disk["build"]["seconds"][stage] >= 0.0, stage
        assert on_disk["build"]["peak_mb"][stage] > 0.0, stage
    assert on_disk["database_size"] == 480
    for stage in ("normalize", "search", "ik", "total"):
        assert on_disk["timing"]["stage_ms"][stage] > 0.0, stage


def test_tracking_has_every_motion_variant_and_metric(quick_report):
    _, report = quick_report
    stb = ["stb", "stb-real", "stb-real-cluttered"] if tracking.STB_FILE.is_file() else []
    runs = list(MOTIONS) + ["medley-cluttered"] + SIZE_RUNS + stb
    for run in runs:
        for variant in ("nn", "ik", "ik_smooth", "refined"):
            m = report["tracking"][run][variant]
            for key in TRACK_KEYS:
                assert key in m, (run, variant, key)
            assert 0.0 <= m["found_rate"] <= 1.0
            if m["found_rate"] > 0:
                assert m["mpjpe_mm"] > 0.0 and m["depth_mm"] >= 0.0, (run, variant)
    assert "stb" in report["tracking"] and "stb-real" in report["tracking"] and "stb-real-cluttered" in report["tracking"]
    for run in runs:
        assert len(report["tracking"][run]["ik_smooth"]["per_joint_mm"]) == 21, run
    letters = report["tracking"]["alphabet"]["ik_smooth"]["per_letter_mm"]
    assert set(letters) <= {chr(ord("A") + i) for i in range(26)} and letters  # a quick clip holds some letters
    # the medley clip is found and its three variants all have a reprojection (nn from the blended pose)
    for variant in ("nn", "ik", "ik_smooth"):
        assert report["tracking"]["medley"][variant]["reprojection"] is not None


def test_the_accuracy_goals_sit_beside_the_measured_figures(quick_report):
    _, report = quick_report
    goals = report["accuracy"]["goals"]
    assert len(goals) == 12
    for g in goals:
        assert g["target"] > 0 and g["met"] in (True, False, None), g
        if g["measured"] is not None:  # met is the comparison with the target, never invented
            assert g["met"] == (g["measured"] < g["target"]), g
    by = {g["goal"]: g for g in goals}
    medley = by["medley: MPJPE < 8 mm"]
    assert medley["measured"] == report["tracking"]["medley"]["ik_smooth"]["mpjpe_mm"]
    told = by["hand 110% of the model, size told: depth error < 15 mm"]
    assert told["measured"] == report["tracking"]["medley-hand110-told"]["ik_smooth"]["depth_mm"]
    # the same goals judged on the refined variant, from its own figures
    refined = {g["goal"]: g for g in report["accuracy"]["goals_refined"]}
    assert list(refined) == list(by)
    assert refined["medley: MPJPE < 8 mm"]["measured"] == report["tracking"]["medley"]["refined"]["mpjpe_mm"]


def test_the_refined_variant_runs_the_refinement_and_reports_its_cost(quick_report):
    _, report = quick_report
    medley = report["tracking"]["medley"]
    assert medley["refined"]["refine_ms"] > 0.0
    assert "refine_ms" not in medley["ik_smooth"]  # off by default: the shipped variant never refines
    assert medley["refined"]["mpjpe_mm"] != medley["ik_smooth"]["mpjpe_mm"]
    s = report["accuracy"]["refinement"]
    assert "medley" in s["clips"] and s["refine_ms_median"] > 0.0
    assert s["mpjpe_mm"]["ik_smooth"] > 0.0 and s["mpjpe_mm"]["refined"] > 0.0
    ref = report["timing"]["refined"]
    assert ref["refine_ms_median"] > 0.0 and ref["frame_ms_median"] > ref["refine_ms_median"]
    conf = report["confidence"]
    assert conf["refined"]["frames"] == conf["frames"]  # the same clips, the same frames with a glove seen
    assert conf["refined"]["ece"] is not None and conf["refined"]["bins"] != conf["bins"]


def test_coverage_and_retrieval_are_consistent(quick_report):
    _, report = quick_report
    cov = report["coverage"]
    assert [c["database_size"] for c in cov] == sorted(c["database_size"] for c in cov)
    assert cov[-1]["database_size"] == report["database_size"]
    pose = [c["pose_nn_mm"] for c in cov]
    image = [c["image_nn"] for c in cov]
    # nested subsets: the nearest neighbour can only get closer as the database grows
    assert all(a >= b - 1e-9 for a, b in zip(pose, pose[1:], strict=False))
    assert all(a >= b - 1e-9 for a, b in zip(image, image[1:], strict=False))
    ret = report["retrieval"]
    assert ret["bits"] == [32, 64, 128, 192, 256]
    assert len(ret["mean_rank"]) == len(ret["std_rank"]) == len(ret["bits"])
    assert all(r >= 1.0 for r in ret["mean_rank"])
    assert 0.0 <= ret["recall_at_300"] <= 1.0
    # 300 of 480 entries re-ranked exactly: nearly always the brute-force answer
    assert ret["fast_path_exact_rate"] > 0.5
    assert ret["prefix_matches_database"] is True
    assert np.isclose(ret["speedup"], ret["bruteforce_ms"] / ret["lookup_ms"])


def test_report_files(quick_report):
    out, report = quick_report
    md = (out / "report.md").read_text()
    for heading in ("## Headline", "## Build", "## Coverage", "## Code quality", "## Tracking", "## Accuracy goals",
                    "## Timing", "## Rendering"):
        assert heading in md, heading
    assert report["machine"]["cpu"] in md
    for png in PLOTS:
        assert png in report["plots"], png
        assert (out / png).stat().st_size > 1000, png
        assert f"({png})" in md, png


def test_helpers():
    assert coverage.coverage_sizes(100_000, 6) == [98, 391, 1562, 6250, 25000, 100000]
    assert coverage.coverage_sizes(480, 4) == [10, 30, 120, 480]
    d = np.array([[5.0, 3.0, 4.0, 1.0]])
    assert coverage.prefix_minima(d, [1, 2, 4]).tolist() == [[5.0, 3.0, 1.0]]
    assert context.clean({"a": float("nan"), "b": np.float32(2.0), "c": [np.int64(3)]}) == {"a": None, "b": 2.0, "c": [3]}


def test_crop_agreement_is_measured_per_clip(quick_report):
    _, report = quick_report
    crop = report["crop"]["medley"]
    assert crop["frames"] > 0 and 0.0 <= crop["off_rate"] <= 1.0
    # a plain background: the camera-frame crop is the true labels' crop up to a few pixels
    assert crop["centre_error_median"] < 0.1 and crop["size_error_median"] < 0.1
    assert "medley-cluttered" in report["crop"]


def test_only_reruns_one_section_and_keeps_the_rest(quick_report, tmp_path, tiny_config, tiny_artifacts):
    import shutil

    from colorglove.runtime.errors import InputError

    out, report = quick_report
    again = tmp_path / "bench"
    shutil.copytree(out, again)
    updated = full_bench.run(tiny_config, again, artifacts=tiny_artifacts, quick=True, only=["timing"])
    assert updated["retrieval"] == report["retrieval"] and updated["tracking"] == report["tracking"]
    assert updated["sections"]["timing"]["git_commit"] == context.git_commit()[0]
    assert updated["timing"]["frame_ms_median"] > 0.0
    assert updated["sections"]["timing"]["seconds"] != report["sections"]["timing"]["seconds"]
    assert json.loads((again / "report.json").read_text()) == updated
    with pytest.raises(InputError, match="unknown bench section"):
        full_bench.run(tiny_config, again, artifacts=tiny_artifacts, quick=True, only=["speed"])
    with pytest.raises(InputError, match="report.json does not exist"):
        full_bench.run(tiny_config, tmp_path / "empty", artifacts=tiny_artifacts, quick=True, only=["timing"])
    with pytest.raises(InputError, match="measured for preset"):
        full_bench.run(tiny_config, again, artifacts=tiny_artifacts, quick=False, only=["timing"])


def test_only_accepts_a_report_that_predates_a_new_option_at_its_default():
    from colorglove.pipeline.bench.report import _same_configuration
    from colorglove.runtime.config import defaults

    now = {s: dict(v) for s, v in defaults().items()}
    section, key = next((s, k) for s, v in now.items() for k in v)
    old = {s: {k: x for k, x in v.items() if (s, k) != (section, key)} for s, v in now.items()}
    assert _same_configuration(now, old)  # the key is newer than the report, and at its default
    changed = {s: dict(v) for s, v in now.items()}
    changed[section][key] = "not the default"
    assert not _same_configuration(changed, old)  # a new key set otherwise: another configuration
    assert not _same_configuration(old, now)  # a key the code no longer has
    other = {s: dict(v) for s, v in old.items()}
    k2 = next(k for k in other[section]) if other[section] else None
    if k2 is not None:
        other[section][k2] = "something else"
        assert not _same_configuration(now, other)  # a recorded key that differs
    without_section = {s: v for s, v in now.items() if s != section}
    assert _same_configuration(now, without_section)  # a whole section newer than the report, at its defaults
    assert not _same_configuration(changed, without_section)  # ... but not set otherwise
    assert not _same_configuration(without_section, now)  # a section the code no longer has


def test_a_section_that_passes_again_loses_its_old_traceback(tmp_path, tiny_config):
    from colorglove.pipeline.bench.report import run_bench

    def fails(ctx):
        raise RuntimeError("first try")

    def passes(ctx):
        ctx.report["notes"] = ctx.report.get("notes") or {}

    run_bench(tiny_config, tmp_path, artifacts=tmp_path / "none", quick=True, sections=(("x", fails),))
    first = json.loads((tmp_path / "report.json").read_text())
    assert not first["sections"]["x"]["ok"] and "first try" in first["sections"]["x"]["traceback"]
    run_bench(tiny_config, tmp_path, artifacts=tmp_path / "none", quick=True, only=["x"], sections=(("x", passes),))
    again = json.loads((tmp_path / "report.json").read_text())
    assert again["sections"]["x"]["ok"] and "traceback" not in again["sections"]["x"]
    assert "x" not in again["errors"]
