"""Settings reach the tracker: stored with the artifacts, overridable, copied not assigned;
the build's camera.h5 and tracker.h5; which stages a [track] edit rebuilds (none but tracker.h5)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime.config import SCHEMA, resolve
from colorglove.runtime.errors import ConfigError
from colorglove.runtime.tracker import TrackerSettings

#: What Tracker.from_artifacts loads (copied so that a test can write its own tracker.h5).
TRACKER_FILES = ("colorglove.glove", "colorglove.database", "colorglove.rerank", "colorglove.codes",
                 "colorglove.colors", "colorglove.tracking_priors", "colorglove.camera")


def test_settings_defaults_are_the_schema_defaults():
    s = TrackerSettings()
    assert (s.k, s.shortlist) == (SCHEMA["search"]["k"].default, SCHEMA["search"]["shortlist"].default)
    assert (s.ik, s.smooth, s.ik_iterations) == tuple(SCHEMA["track"][k].default for k in ("ik", "smooth", "ik_iterations"))


def test_settings_from_config_reads_only_the_sections_asked():
    cfg = resolve("small", ["search.k=4", "search.shortlist=50", "track.ik=false", "track.ik_iterations=3"])
    s = TrackerSettings.from_config(cfg)
    assert (s.k, s.shortlist, s.ik, s.smooth, s.ik_iterations) == (4, 50, False, True, 3)
    build = TrackerSettings.from_config(cfg, sections=("search",))
    assert (build.k, build.shortlist) == (4, 50) and build.ik is True and build.ik_iterations == 10
    assert TrackerSettings.from_config({"search": {"k": 2, "shortlist": 9}}).ik_iterations == 10  # an old artifact


@pytest.mark.parametrize("change, message", [
    ({"kk": 3}, "unknown tracker option 'kk'"),
    ({"k": 0}, "k must be >= 1"),
    ({"ik": 1}, "ik must be bool"),
    ({"k": True}, "k must be int"),
])
def test_bad_options_are_config_errors(change, message):
    with pytest.raises(ConfigError, match=message):
        TrackerSettings().replace(**change)


def test_track_cli_options_override_only_when_given(monkeypatch, tmp_path):
    from colorglove.runtime import track_loop

    seen = []

    class Stop(Exception):
        pass

    def fake(artifacts, **options):
        seen.append(options)
        raise Stop

    monkeypatch.setattr(track_loop.Tracker, "from_artifacts", staticmethod(fake))
    for kwargs in ({}, {"ik": False}, {"ik": True, "smooth": False}):
        with pytest.raises(Stop):
            track_loop.track_source("video.avi", tmp_path, tmp_path / "out.jsonl", pipelined=False, **kwargs)
    assert seen == [{}, {"ik": False}, {"ik": True, "smooth": False}]


@pytest.fixture(scope="module")
def own_folder(tiny_artifacts, tmp_path_factory):
    """The tracker's artifacts copied into a folder of the test's own (tracker.h5 left out)."""
    folder = tmp_path_factory.mktemp("settings")
    for schema in TRACKER_FILES:
        shutil.copy2(art.default_path(tiny_artifacts, schema), art.default_path(folder, schema))
    return folder


def test_with_options_returns_a_configured_copy_and_leaves_the_original(tiny_artifacts):
    from colorglove.runtime.ik import Priors
    from colorglove.runtime.tracker import Tracker

    tracker = Tracker.from_artifacts(tiny_artifacts)
    before = tracker.settings
    tracker._previous = np.zeros(26)
    other = tracker.with_options(ik=False, k=3, priors=Priors.default())
    assert other is not tracker
    assert (other.ik, other.k, other.smooth) == (False, 3, before.smooth)
    assert other.priors is not tracker.priors and other._previous is None
    assert other.database is tracker.database and other.searcher is tracker.searcher  # shared, read-only
    assert tracker.settings == before and tracker._previous is not None  # the original is unchanged
    with pytest.raises(AttributeError):
        tracker.ik = False  # settings change through with_options only


def test_from_artifacts_takes_stored_settings_and_keywords_win(own_folder, tiny_config, tiny_overrides):
    from colorglove.pipeline.stages import tracker_setup
    from colorglove.runtime.tracker import Tracker, stored_settings

    # No tracker.h5 (a folder built before it existed): database.h5's stored configuration.
    assert stored_settings(own_folder) == TrackerSettings.from_config(tiny_config)
    cfg = resolve("small", [*tiny_overrides, "search.k=3", "search.shortlist=40", "track.smooth=false",
                            "track.ik_iterations=4"])
    tracker_setup.write_settings(cfg, own_folder)
    tracker = Tracker.from_artifacts(own_folder)
    assert (tracker.k, tracker.shortlist, tracker.ik, tracker.smooth, tracker.ik_iterations) == (3, 40, True, False, 4)
    tracker = Tracker.from_artifacts(own_folder, k=5, smooth=True)
    assert (tracker.k, tracker.shortlist, tracker.smooth, tracker.ik_iterations) == (5, 40, True, 4)


def test_the_built_camera_is_synths_camera_and_a_calibrated_one_is_kept(tiny_artifacts, tiny_config, tmp_path):
    from colorglove.pipeline.stages import tracker_setup
    from colorglove.pipeline.stages.synth import camera_for
    from colorglove.runtime.camera import Camera

    built, synth = Camera.load(art.default_path(tiny_artifacts, "colorglove.camera")), camera_for(tiny_config)
    assert (built.width, built.height) == (synth.width, synth.height)
    np.testing.assert_array_equal(built.K, synth.K)
    np.testing.assert_array_equal(built.distortion, synth.distortion)
    assert tracker_setup.written_by_build(art.default_path(tiny_artifacts, "colorglove.camera"))

    calibrated = Camera(640, 480, 600.0, 601.0, 320.5, 240.5, np.array([0.1, 0, 0, 0, 0]))
    path = art.write_artifact(art.default_path(tmp_path, "colorglove.camera"), "colorglove.camera",
                              config=tiny_config, datasets=calibrated.to_datasets())
    before = path.read_bytes()
    assert tracker_setup.write_camera(tiny_config, tmp_path, overwrite=True) == path
    assert path.read_bytes() == before  # not the build's file: never replaced


def test_editing_track_rebuilds_only_tracker_h5(tiny_artifacts, tiny_overrides):
    from colorglove.apps.fingerspell.build import plan_letter_library
    from colorglove.pipeline import stages
    from colorglove.pipeline.build import TRAINING_CLIPS
    from colorglove.pipeline.stages import learn_priors

    clips = [tiny_artifacts / "training" / f"{m}-{b}" for m, b in TRAINING_CLIPS]
    edited = resolve("small", [*tiny_overrides, "track.ik=false", "track.smooth=false", "track.ik_iterations=3"])
    assert learn_priors.plan(edited, tiny_artifacts, clips).current
    assert plan_letter_library(edited, tiny_artifacts).current
    assert not stages.plan(edited, tiny_artifacts, "colorglove.tracker_settings",
                           sections=TrackerSettings.SECTIONS).current
    # [search] is read by the build's tracking (priors, letter exemplars), so it does rebuild them.
    searched = resolve("small", [*tiny_overrides, "search.k=5"])
    assert not learn_priors.plan(searched, tiny_artifacts, clips).current
    assert not plan_letter_library(searched, tiny_artifacts).current
