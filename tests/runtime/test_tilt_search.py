"""IK from nine tilts of the blend (colorglove.runtime.tilt_search, issue 19)."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime import tilt_search
from colorglove.runtime.camera import Camera
from colorglove.runtime.hand import (
    LOWER_LIMITS,
    N_DOF,
    UPPER_LIMITS,
    default_skeleton,
    rotvec_to_matrix,
)
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import project_vertices_fast, solve_fast
from colorglove.runtime.tracker import TrackerSettings
from tests.runtime.bone_points import bone_points

PALM = np.array([0.0, 50.0, 0.0])


def _pose(rotvec=(0.5, 0.2, -0.1)) -> np.ndarray:
    q = np.zeros(N_DOF)
    q[:3] = [10.0, -20.0, 550.0]
    q[3:6] = rotvec
    q[6:] = 0.3
    return q


def test_tilted_turns_about_the_palm_centre_in_the_hand_frame():
    q = _pose()
    t = tilt_search.tilted(q, PALM, 10.0, -5.0)
    centre = lambda p: p[:3] + rotvec_to_matrix(p[3:6]) @ PALM  # noqa: E731
    np.testing.assert_allclose(centre(t), centre(q), atol=1e-9)
    np.testing.assert_array_equal(t[6:], q[6:])
    assert tilt_search.rotation_angle_deg(q[3:6], t[3:6]) == pytest.approx(np.hypot(10.0, 5.0), abs=1e-6)
    R = rotvec_to_matrix(q[3:6]).T @ rotvec_to_matrix(t[3:6])  # hand frame: no turn about the palm normal
    assert R[0, 1] - R[1, 0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(tilt_search.tilted(q, PALM, 0.0, 0.0), q, atol=1e-12)


def _problem(rotvec=(0.5, 0.2, -0.1)):
    """A mesh stand-in (points on the bones), the true pose and its clean projected centroids."""
    n = 30
    rv, w = bone_points(n, seed=11)
    truth = _pose(rotvec)
    targets = project_vertices_fast(truth, rv, w, default_skeleton(), Camera.default())[0]
    kw = dict(vertex_ids=np.arange(n), targets_px=targets, rest_vertices=rv, weights=w, skeleton=default_skeleton(),
              camera=Camera.default(), priors=Priors.default(), iterations=10)
    return truth, kw


def _nine(blend, kw, previous=None):
    """Every start's result, computed one by one: what solve_tilts must choose from."""
    out = []
    for tx in (0.0, -10.0, 10.0):
        for ty in (0.0, -10.0, 10.0):
            q0 = tilt_search.tilted(blend, PALM, tx, ty)
            out.append(solve_fast(q0, q_prior=q0, q_previous=previous, **kw))
    return out


def test_the_fit_kept_is_the_smallest_residual_of_the_nine_starts():
    truth, kw = _problem(rotvec=(0.0, 0.0, 0.3))  # a palm facing the camera
    kw["targets_px"] = kw["targets_px"] + np.random.default_rng(2).normal(0.0, 2.0, kw["targets_px"].shape)
    blend = tilt_search.tilted(truth, PALM, 10.0, 0.0)  # the blend's steady tilt, as on stb-real
    best = tilt_search.solve_tilts(solve_fast, blend, PALM, tilt_deg=10.0, temporal_weight=0.0, q_previous=None,
                                   **dict(kw))
    results = _nine(blend, kw)
    want = min(results, key=lambda r: r.residual_px)
    np.testing.assert_allclose(best.pose, want.pose, atol=1e-6)
    assert best.residual_px <= results[0].residual_px  # never a worse fit than the single start


def test_the_previous_rotation_breaks_ties_and_no_correspondence_keeps_the_blend():
    truth, kw = _problem(rotvec=(0.0, 0.0, 0.3))
    blend = tilt_search.tilted(truth, PALM, 10.0, 0.0)
    previous = tilt_search.tilted(truth, PALM, 20.0, 10.0)
    held = tilt_search.solve_tilts(solve_fast, blend, PALM, tilt_deg=10.0, temporal_weight=1e4, q_previous=previous,
                                   **dict(kw))
    results = _nine(blend, kw, previous)
    nearest = min(results, key=lambda r: tilt_search.rotation_angle_deg(r.pose[3:6], previous[3:6]))
    np.testing.assert_allclose(held.pose, nearest.pose, atol=1e-6)
    empty = dict(kw, vertex_ids=np.zeros(0, np.int64), targets_px=np.zeros((0, 2)))
    r = tilt_search.solve_tilts(solve_fast, blend, PALM, tilt_deg=10.0, temporal_weight=1.0, q_previous=None, **empty)
    np.testing.assert_allclose(r.pose, np.clip(blend, LOWER_LIMITS, UPPER_LIMITS))  # solve_fast clips its start
    assert np.isnan(r.residual_px)


def test_start_iterations_then_the_rest_equal_one_full_run():
    truth, kw = _problem()
    blend = tilt_search.tilted(truth, PALM, 4.0, 3.0)
    full = tilt_search.solve_tilts(solve_fast, blend, PALM, tilt_deg=0.001, temporal_weight=0.0, q_previous=None,
                                   start_iterations=10, **dict(kw))
    split = tilt_search.solve_tilts(solve_fast, blend, PALM, tilt_deg=0.001, temporal_weight=0.0, q_previous=None,
                                    start_iterations=3, **dict(kw))
    np.testing.assert_allclose(split.pose, full.pose, atol=1e-6)


def _noisy_frontal_problem(seed: int, rotvec=(0.0, 0.0, 0.3)):
    truth, kw = _problem(rotvec=rotvec)
    kw["targets_px"] = kw["targets_px"] + np.random.default_rng(seed).normal(0.0, 2.0, kw["targets_px"].shape)
    return truth, kw


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("start_iterations", [10, 2])
def test_the_compiled_search_equals_the_reference_search(seed, start_iterations):
    """solve_tilts_fast (one compiled call) against solve_tilts (nine solve_fast calls): the same
    chosen start and the same pose, with and without the previous frame's rotation in the score."""
    truth, kw = _noisy_frontal_problem(seed)
    rng = np.random.default_rng(100 + seed)
    blend = tilt_search.tilted(truth, PALM, *rng.uniform(-15.0, 15.0, 2))
    for previous, weight in ((None, 0.0), (tilt_search.tilted(truth, PALM, *rng.uniform(-10.0, 10.0, 2)), 2.0)):
        args = dict(tilt_deg=10.0, temporal_weight=weight, q_previous=previous, start_iterations=start_iterations)
        ref = tilt_search.solve_tilts(solve_fast, blend, PALM, **args, **dict(kw))
        fast = tilt_search.solve_tilts_fast(blend, PALM, **args, **dict(kw))
        np.testing.assert_allclose(fast.pose, ref.pose, rtol=0, atol=1e-9)
        assert fast.residual_px == pytest.approx(ref.residual_px, abs=1e-9)
        assert fast.iterations == ref.iterations
        # the same start: the chosen pose is nearer its own start's run than any other start's
        runs = _nine(blend, kw, previous)
        dist = [np.abs(r.pose - ref.pose).max() for r in runs]
        assert int(np.argmin(dist)) == int(np.argmin([np.abs(r.pose - fast.pose).max() for r in runs]))


def test_the_starts_are_the_tilted_blends_in_the_reference_order():
    q = _pose()
    starts = tilt_search.tilted_starts(q, PALM, np.asarray(tilt_search.GRID) * 10.0)
    want = [tilt_search.tilted(q, PALM, tx, ty) for tx in (0.0, -10.0, 10.0) for ty in (0.0, -10.0, 10.0)]
    np.testing.assert_allclose(starts, np.array(want), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(starts[0], q)  # the blend itself, first: it wins every tie


def test_keeping_every_start_to_the_end_is_the_best_of_nine_full_runs():
    """keep=9 with a 2-iteration screen: each start runs the full count and the smallest final
    residual wins, whatever the screen said."""
    truth, kw = _noisy_frontal_problem(5)
    blend = tilt_search.tilted(truth, PALM, 10.0, 0.0)
    got = tilt_search.solve_tilts_fast(blend, PALM, tilt_deg=10.0, temporal_weight=0.0, q_previous=None,
                                       start_iterations=2, keep=9, **dict(kw))
    want = min(_nine(blend, kw), key=lambda r: r.residual_px)
    np.testing.assert_allclose(got.pose, want.pose, rtol=0, atol=1e-9)
    one = tilt_search.solve_tilts_fast(blend, PALM, tilt_deg=10.0, temporal_weight=0.0, q_previous=None,
                                       start_iterations=10, keep=1, **dict(kw))
    np.testing.assert_allclose(one.pose, want.pose, rtol=0, atol=1e-9)  # a full screen needs no keep


def test_from_fit_tilts_the_blends_fit_and_keeps_the_best_short_refit():
    """from_fit: the single solve from the blend, then its nine tilts (the fit first), each with the
    Q prior on that tilt of the blend, for start_iterations more; the best residual is kept."""
    truth, kw = _noisy_frontal_problem(7)
    blend = tilt_search.tilted(truth, PALM, 10.0, -10.0)
    got = tilt_search.solve_tilts_fast(blend, PALM, tilt_deg=10.0, temporal_weight=0.0, q_previous=None,
                                       start_iterations=3, from_fit=True, **dict(kw))
    fit = solve_fast(blend, q_prior=blend, q_previous=None, **kw)
    grid = np.asarray(tilt_search.GRID) * 10.0
    blends = tilt_search.tilted_starts(blend, PALM, grid)
    refits = [solve_fast(q0, q_prior=qp, q_previous=None, **dict(kw, iterations=3))
              for q0, qp in zip(tilt_search.tilted_starts(fit.pose, PALM, grid), blends, strict=True)]
    want = min(refits, key=lambda r: r.residual_px)
    np.testing.assert_allclose(got.pose, want.pose, rtol=0, atol=1e-9)
    assert got.iterations == fit.iterations + want.iterations
    assert got.residual_px <= refits[0].residual_px  # never a worse fit than the blend's fit, refitted
    assert want is not refits[0]  # the blend's tilt is wrong here: a tilted start must win
    empty = dict(kw, vertex_ids=np.zeros(0, np.int64), targets_px=np.zeros((0, 2)))
    r = tilt_search.solve_tilts_fast(blend, PALM, tilt_deg=10.0, temporal_weight=0.0, q_previous=None,
                                     start_iterations=3, from_fit=True, **empty)
    assert np.isnan(r.residual_px)  # no correspondence: the single solve's answer


def test_the_tracker_makes_one_solve_per_frame_off_the_cone_and_one_search_on_it(tiny_artifacts, monkeypatch):
    """Off the cone a frame's IK is the single solve (the poses of the search-off tracker, exactly);
    on it (cone 90: every frame), one compiled search call and no single solve."""
    from colorglove.runtime import tracker as tracker_module
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import read_video

    calls = {"single": 0, "search": 0}
    single, search = tracker_module.solve_fast, tilt_search.solve_tilts_fast

    def counted(name, fn):
        def wrapped(*a, **k):
            calls[name] += 1
            return fn(*a, **k)
        return wrapped

    monkeypatch.setattr(tracker_module, "solve_fast", counted("single", single))
    monkeypatch.setattr(tilt_search, "solve_tilts_fast", counted("search", search))
    base = Tracker.from_artifacts(tiny_artifacts).with_options(ik=True, smooth=True)
    frames = list(read_video(sorted((tiny_artifacts / "training").glob("*/video.avi"))[0]))[:12]
    preps = [base.prepare(f) for f in frames]

    def track(**options):
        t = base.with_options(**options)
        for k in calls:
            calls[k] = 0
        out = [t.estimate(p) for p in preps]
        return out, dict(calls), sum(1 for r in out if r.n_correspondences)

    off, off_calls, fitted = track(tilt_search_deg=0.0)
    assert fitted > 0 and off_calls == {"single": fitted, "search": 0}
    outside, outside_calls, _ = track(tilt_search_deg=10.0, tilt_cone_deg=0.0)  # no palm is within 0 degrees
    assert outside_calls == off_calls
    for a, b in zip(off, outside, strict=True):
        assert (a.pose is None) == (b.pose is None)
        if a.pose is not None:
            np.testing.assert_array_equal(a.pose, b.pose)
    _, every_calls, fitted_on = track(tilt_search_deg=10.0, tilt_cone_deg=90.0)
    assert every_calls == {"single": 0, "search": fitted_on}


def test_solve_starts_fast_rejects_bad_input():
    from colorglove.runtime.errors import InputError
    from colorglove.runtime.ik_fast import solve_starts_fast

    _, kw = _problem()
    kw.pop("iterations")
    with pytest.raises(InputError, match=r"starts must be \(S, 26\)"):
        solve_starts_fast(np.zeros((0, N_DOF)), **kw)
    with pytest.raises(InputError, match="keep must be at least 1"):
        solve_starts_fast(np.stack([_pose()]), keep=0, **kw)
    with pytest.raises(InputError, match=r"priors_q must be \(1, 26\)"):
        solve_starts_fast(np.stack([_pose()]), priors_q=np.zeros((2, N_DOF)), **kw)


def test_tilt_settings_default_to_the_cheap_search_and_are_checked():
    """Off by default until a full bench measures it on (the bench's tracking table was measured
    without it); turned on, tilt_search_deg alone gives the cheap search from the blend's fit, one
    iteration per tilt (docs/accuracy-levers.md, 2026-12-15 evening)."""
    s = TrackerSettings()
    assert (s.tilt_search_deg, s.tilt_from_fit, s.tilt_fit_iterations, s.tilt_keep) == (0.0, True, 1, 1)
    assert s.tilt_start_iterations == 10  # the search from the blend's tilts, as before
    assert TrackerSettings().replace(tilt_search_deg=10, tilt_start_iterations=3).tilt_start_iterations == 3
    from colorglove.runtime.errors import ConfigError

    with pytest.raises(ConfigError, match="tilt_search_deg must be"):
        TrackerSettings().replace(tilt_search_deg=90.0)


def test_the_tracker_searches_only_when_on_with_correspondences_and_a_frontal_palm():
    import types

    from colorglove.runtime.tracker import Tracker

    def stub(**options):
        return types.SimpleNamespace(database=types.SimpleNamespace(palm_centre=PALM),
                                     settings=TrackerSettings().replace(**options))

    frontal_blend = _pose(rotvec=(0.0, 0.0, 0.3))  # hand z along the optical axis
    oblique_blend = _pose(rotvec=(0.9, 0.0, 0.0))  # tilted 52 degrees
    assert not Tracker._tilt_search(stub(tilt_search_deg=0.0), frontal_blend, 12)  # 0: off
    assert not Tracker._tilt_search(stub(), frontal_blend, 12)  # off by default (docs/accuracy-levers.md)
    on = stub(tilt_search_deg=10.0)
    assert Tracker._tilt_search(on, frontal_blend, 12)
    assert not Tracker._tilt_search(on, oblique_blend, 12)  # outside the 30-degree cone
    assert not Tracker._tilt_search(on, frontal_blend, 0)  # nothing to fit
    assert Tracker._tilt_search(stub(tilt_search_deg=10.0, tilt_cone_deg=90.0), oblique_blend, 12)
