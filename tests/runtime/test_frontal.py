"""The IK's rotation prior at a palm facing the camera (colorglove.runtime.frontal, issue 19 lever 1)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from colorglove.runtime import frontal
from colorglove.runtime.camera import Camera
from colorglove.runtime.config import SCHEMA, resolve
from colorglove.runtime.errors import ConfigError
from colorglove.runtime.hand import (
    N_DOF,
    default_skeleton,
    matrix_to_rotvec,
    rotvec_to_matrix,
)
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import project_vertices_fast, solve_fast
from colorglove.runtime.tracker import Tracker, TrackerSettings
from tests.runtime.bone_points import bone_points

PALM = np.array([0.0, 50.0, 0.0])  # hand frame, mm: about where the database's palm centre is


def _pose(tilt_deg: float, z: float = 500.0) -> np.ndarray:
    """A hand 500 mm in front of the camera, its palm normal tilted ``tilt_deg`` about the hand's x axis
    away from the optical axis, fingers slightly flexed."""
    q = np.zeros(N_DOF)
    q[2] = z
    q[3:6] = [np.deg2rad(tilt_deg), 0.0, 0.0]
    q[6:] = 0.2
    return q


def test_palm_cosine_and_cone():
    assert frontal.palm_cosine(_pose(0), PALM) == pytest.approx(1.0, abs=0.01)
    assert frontal.palm_cosine(_pose(90), PALM) < 0.15  # edge-on
    back = _pose(0)
    back[3:6] = [0.0, np.pi, 0.0]  # the palm, not the back, towards the camera: frontal too
    back[2] = 500.0
    assert frontal.palm_cosine(back, PALM) == pytest.approx(1.0, abs=0.01)
    # the line of sight to the palm centre is itself 5.6 degrees off the optical axis here
    assert frontal.is_frontal(_pose(5), PALM, 15.0) and not frontal.is_frontal(_pose(25), PALM, 15.0)
    assert not frontal.is_frontal(_pose(0), PALM, 0.0)  # the lever off
    assert not frontal.is_frontal(np.full(N_DOF, np.nan), PALM, 15.0)


def test_frontal_priors_scale_only_the_rotation():
    p = Priors.default()
    f = frontal.frontal_priors(p, 0.05)
    np.testing.assert_allclose(f.q_var[3:6], p.q_var[3:6] * 0.05)
    np.testing.assert_array_equal(f.q_var[:3], p.q_var[:3])
    np.testing.assert_array_equal(f.q_var[6:], p.q_var[6:])
    assert f.r_px2 == p.r_px2 and f.p_var is p.p_var


def _tilt_drift(tilt_deg: float, priors: Priors, seeds: range) -> float:
    """Mean |palm tilt error|, degrees, of IK from the true pose on centroids with 2 px of seeded noise."""
    sk, cam = default_skeleton(), Camera.default()
    rv, w = bone_points(24, seed=3)
    q = _pose(tilt_deg)
    clean = project_vertices_fast(q, rv, w, sk, cam)[0]
    out = []
    for s in seeds:
        targets = clean + np.random.default_rng(s).normal(0.0, 2.0, clean.shape)
        res = solve_fast(q, np.arange(len(rv)), targets, rest_vertices=rv, weights=w, skeleton=sk, camera=cam,
                         priors=priors, q_prior=q, iterations=10)
        d = matrix_to_rotvec(rotvec_to_matrix(q[3:6]).T @ rotvec_to_matrix(res.pose[3:6]))
        out.append(abs(np.rad2deg(d[0])))
    return float(np.mean(out))


def test_frontal_rotation_prior_holds_the_tilt_near_the_blend():
    """In the IK itself: on the same noisy centroids of a frontal palm the tightened prior leaves the
    palm's tilt nearer the blend's (here the truth) than the loose one does."""
    loose = Priors.default()
    seeds = range(12)
    free = _tilt_drift(0.0, loose, seeds)
    held = _tilt_drift(0.0, frontal.frontal_priors(loose, 0.05), seeds)
    assert free > 0.3  # the noise does move the tilt: the comparison means something
    assert held < 0.5 * free


def test_tracker_tightens_the_rotation_prior_only_at_a_frontal_blend():
    def stub(**options):
        return types.SimpleNamespace(database=types.SimpleNamespace(palm_centre=PALM), priors=Priors.default(),
                                     settings=TrackerSettings().replace(**options), _frontal_cache=None)

    assert Tracker._ik_priors(stub(), _pose(0)) is not None  # the default (off) runs
    t = stub(frontal_cone_deg=15.0)
    assert Tracker._ik_priors(t, _pose(40)) is t.priors
    tight = Tracker._ik_priors(t, _pose(5))
    np.testing.assert_allclose(tight.q_var[3:6], t.priors.q_var[3:6] * SCHEMA["track"]["frontal_rotation_factor"].default)
    assert Tracker._ik_priors(t, _pose(5)) is tight  # cached, not rebuilt per frame
    off = stub(frontal_cone_deg=0.0)
    assert Tracker._ik_priors(off, _pose(0)) is off.priors


def test_frontal_settings_from_config_and_checked():
    s = TrackerSettings.from_config(resolve("small", ["track.frontal_cone_deg=0", "track.frontal_rotation_factor=0.5"]))
    assert (s.frontal_cone_deg, s.frontal_rotation_factor) == (0.0, 0.5)
    old = TrackerSettings.from_config({"track": {"ik": True, "smooth": True, "ik_iterations": 10}})  # an old tracker.h5
    assert old.frontal_cone_deg == SCHEMA["track"]["frontal_cone_deg"].default
    with pytest.raises(ConfigError, match="frontal_rotation_factor must be"):
        TrackerSettings().replace(frontal_rotation_factor=0.0)
    with pytest.raises(ConfigError, match="frontal_cone_deg must be"):
        TrackerSettings().replace(frontal_cone_deg=120)
