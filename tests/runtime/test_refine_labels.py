"""The refinement against the observed labels (colorglove.runtime.refine_labels, issue 19 lever 1).

A box glove stands in for the mesh: one subdivided box around each of the 16 parts (rigidly
skinned to it, outward-wound like the real glove), each box one colour.  Its label image is
drawn by an independent painter's-algorithm rasteriser (cv2.fillConvexPoly, far triangles
first), so the refinement's own visibility test is not what made the image.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from colorglove.runtime import refine_labels
from colorglove.runtime.camera import Camera
from colorglove.runtime.glove import N_COLORS, Glove
from colorglove.runtime.hand import (
    LOWER_LIMITS,
    N_DOF,
    N_PARTS,
    UPPER_LIMITS,
    default_skeleton,
    finger_keypoints,
)
from colorglove.runtime.ik import Priors
from colorglove.runtime.ik_fast import project_vertices_fast, skin_fast
from colorglove.runtime.normalize import Crop

SUBDIVISIONS = 3


def _box(centre, axes, half, part, verts, faces, weights):
    """A box (centre (3,), axes (3, 3) rows, half extents (3,)) of subdivided outward-wound faces."""
    n = SUBDIVISIONS
    for k in range(3):
        for sign in (-1.0, 1.0):
            normal = axes[k] * sign
            a, b = axes[(k + 1) % 3], axes[(k + 2) % 3]
            ha, hb = half[(k + 1) % 3], half[(k + 2) % 3]
            if sign < 0:
                a, ha, b, hb = b, hb, a, ha  # keep a x b along the outward normal
            base = len(verts)
            for i in range(n + 1):
                for j in range(n + 1):
                    verts.append(centre + normal * half[k] + a * ha * (2 * i / n - 1) + b * hb * (2 * j / n - 1))
                    w = np.zeros(N_PARTS)
                    w[part] = 1.0
                    weights.append(w)
            for i in range(n):
                for j in range(n):
                    v00 = base + i * (n + 1) + j
                    v10, v01, v11 = v00 + n + 1, v00 + 1, v00 + n + 2
                    faces += [(v00, v10, v11), (v00, v11, v01)]


def _frame(u):
    u = u / np.linalg.norm(u)
    other = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    v = np.cross(other, u)
    v /= np.linalg.norm(v)
    return np.array([u, v, np.cross(u, v)])


@pytest.fixture(scope="module")
def box_glove() -> Glove:
    return make_box_glove()


def make_box_glove() -> Glove:
    sk = default_skeleton()
    kp = sk.rest_keypoints
    verts, faces, weights, face_patch = [], [], [], []
    palm = kp[[0, 5, 9, 13, 17]]
    x = kp[5] - kp[17]  # across the knuckles
    y = kp[9] - kp[0]  # wrist to middle knuckle
    ey = y / np.linalg.norm(y)
    ex = x - (x @ ey) * ey
    ex /= np.linalg.norm(ex)
    palm_axes = np.array([ex, ey, np.cross(ex, ey)])
    _box(palm.mean(0), palm_axes, np.array([0.5 * np.linalg.norm(x) + 6, 0.5 * np.linalg.norm(y), 10.0]), 0,
         verts, faces, weights)
    face_patch += [0] * (len(faces) - len(face_patch))
    for part in range(1, N_PARTS):
        f, s = divmod(part - 1, 3)
        a, b = kp[finger_keypoints(f)[s]], kp[finger_keypoints(f)[s + 1]]
        _box(0.5 * (a + b), _frame(b - a), np.array([0.5 * np.linalg.norm(b - a), 8.0, 8.0]), part,
             verts, faces, weights)
        face_patch += [part] * (len(faces) - len(face_patch))
    return Glove(rest_vertices=np.array(verts, np.float32), faces=np.array(faces, np.int32),
                 weights=np.array(weights, np.float32), face_patch=np.array(face_patch, np.int16),
                 patch_color=(np.arange(N_PARTS) % N_COLORS + 1).astype(np.uint8),
                 rest_keypoints=kp, joint_axes=sk.axes)


def _truth() -> np.ndarray:
    q = np.zeros(N_DOF)
    q[:3] = [15.0, -60.0, 520.0]
    q[3:6] = [0.35, -0.25, 0.15]
    q[6:] = 0.35
    return np.clip(q, LOWER_LIMITS, UPPER_LIMITS)


def _labels(glove: Glove, q: np.ndarray, camera: Camera) -> np.ndarray:
    """(H, W) uint8 labels of ``glove`` at pose q: triangles filled far to near (the painter's algorithm)."""
    pts = skin_fast(q, glove.rest_vertices, glove.weights, glove.skeleton).astype(np.float64)
    px = project_vertices_fast(q, glove.rest_vertices, glove.weights, glove.skeleton, camera)[0]
    labels = np.zeros((camera.height, camera.width), np.uint8)
    depth = pts[glove.faces].mean(axis=1)[:, 2]
    colours = glove.face_color
    for t in np.argsort(-depth):
        poly = np.round(px[glove.faces[t]] * 16).astype(np.int32)  # 4 fractional bits
        cv2.fillConvexPoly(labels, poly, int(colours[t]), lineType=cv2.LINE_8, shift=4)
    return labels


def _crop(labels: np.ndarray) -> Crop:
    ys, xs = np.nonzero(labels)
    return Crop(cx=0.5 * (xs.min() + xs.max() + 1), cy=0.5 * (ys.min() + ys.max() + 1),
                half_size=0.55 * max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))


def _start(seed: int) -> np.ndarray:
    """The truth perturbed as a blend is: a few mm, a few degrees of rotation, 10 degrees per finger DOF."""
    rng = np.random.default_rng(seed)
    q = _truth()
    q[:3] += rng.normal(0, 4.0, 3)
    q[3:6] += rng.normal(0, np.deg2rad(4), 3)
    q[6:] += rng.normal(0, np.deg2rad(10), N_DOF - 6)
    return np.clip(q, LOWER_LIMITS, UPPER_LIMITS)


def _centroid_pairs(glove: Glove, q: np.ndarray, camera: Camera):
    """One vertex per box and its true projection: clean centroids, as many as the IK gets (16)."""
    ids = np.array([int(np.flatnonzero(glove.face_patch == p)[0]) for p in range(N_PARTS)])
    ids = glove.faces[ids, 0].astype(np.int64)
    targets = project_vertices_fast(q, glove.rest_vertices[ids], glove.weights[ids], glove.skeleton, camera)[0]
    return ids, targets


def _finger_error_deg(q: np.ndarray) -> float:
    return float(np.rad2deg(np.abs(q[6:] - _truth()[6:]).mean()))


def _label_residual(glove, model, q, labels, crop, camera) -> float:
    """Mismatched samples between the model's and the observed labels, and their pairs' mean length, px."""
    observed, xs, ys = refine_labels.label_grid(labels, crop)
    ids, targets, counts = refine_labels.dense_pairs(model, q, glove.skeleton, camera, observed, xs, ys)
    f = project_vertices_fast(q, glove.rest_vertices[ids], glove.weights[ids], glove.skeleton, camera)[0]
    return float(np.sum(counts * np.linalg.norm(f - targets, axis=1)))


def _refine(glove, model, start, labels, crop, camera, rounds=3, weight=3.0):
    ids, targets = _centroid_pairs(glove, _truth(), camera)
    # the centroids alone leave the finger DOFs to the prior (one point per segment, 10 degrees off)
    return refine_labels.refine_against_labels(
        start, labels, crop, ids[:6], targets[:6], model=model, skeleton=glove.skeleton, camera=camera,
        priors=Priors.default(), q_prior=start, q_previous=None, rounds=rounds, iterations=2, weight=weight)


def test_refinement_lowers_the_label_residual_and_the_pose_error(box_glove):
    camera = Camera.default()
    model = refine_labels.LabelModel.of(box_glove, vertex_stride=1)
    labels = _labels(box_glove, _truth(), camera)
    crop = _crop(labels)
    truth = _truth()
    for seed in range(3):
        start = _start(seed)
        refined = _refine(box_glove, model, start, labels, crop, camera)
        before = _label_residual(box_glove, model, start, labels, crop, camera)
        after = _label_residual(box_glove, model, refined, labels, crop, camera)
        assert after < 0.6 * before, (seed, before, after)
        assert _finger_error_deg(refined) < 0.85 * _finger_error_deg(start), seed
        rotation_before = np.linalg.norm(start[3:6] - truth[3:6])
        assert np.linalg.norm(refined[3:6] - truth[3:6]) < max(rotation_before, np.deg2rad(3.0)), seed
        # no drift: the dense term has (almost) no pairs at the truth (the bias of nearest-vertex
        # ICP, every pixel paired, pushed this box hand 13-50 mm off)
        assert np.linalg.norm(refined[:3] - truth[:3]) < np.linalg.norm(start[:3] - truth[:3]) + 5.0, seed


def test_refinement_is_deterministic_and_off_when_it_has_nothing_to_fit(box_glove):
    camera = Camera.default()
    model = refine_labels.LabelModel.of(box_glove)
    labels = _labels(box_glove, _truth(), camera)
    crop = _crop(labels)
    start = _start(7)
    a = _refine(box_glove, model, start, labels, crop, camera)
    b = _refine(box_glove, model, start.copy(), labels, crop, camera)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, start)
    np.testing.assert_array_equal(start, _start(7))  # the start is not written to
    # no glove pixels, no rounds, or no centroid pairs: the pose comes back unchanged
    assert _refine(box_glove, model, start, np.zeros_like(labels), crop, camera) is start
    assert _refine(box_glove, model, start, labels, crop, camera, rounds=0) is start
    empty = refine_labels.refine_against_labels(
        start, labels, crop, np.zeros(0, np.int64), np.zeros((0, 2)), model=model, skeleton=box_glove.skeleton,
        camera=camera, priors=Priors.default(), q_prior=start, q_previous=None, rounds=2, iterations=2, weight=3.0)
    assert empty is start


def test_the_model_render_matches_the_painters_render_and_hides_back_faces(box_glove):
    """The refinement's own label render (front faces, z-buffer) against the independent rasteriser."""
    camera = Camera.default()
    q = _truth()
    model = refine_labels.LabelModel.of(box_glove, vertex_stride=1)
    labels = _labels(box_glove, q, camera)
    observed, xs, ys = refine_labels.label_grid(labels, _crop(labels))
    pts = skin_fast(q, box_glove.rest_vertices, box_glove.weights, box_glove.skeleton).astype(np.float64)
    px = project_vertices_fast(q, box_glove.rest_vertices, box_glove.weights, box_glove.skeleton, camera)[0]
    rendered, visible = refine_labels._render(pts, px, model.faces, model.vertex_color, xs, ys,
                                              refine_labels.Z_TOLERANCE_MM)
    glove = (observed > 0) | (rendered > 0)
    assert glove.sum() > 500
    assert (observed == rendered)[glove].mean() > 0.9  # a sample's colour differs only along edges
    palm = np.flatnonzero(box_glove.weights[:, 0] == 1.0)
    z = pts[palm, 2]
    assert not visible[palm[z > z.max() - 1.0]].any()  # the palm box's far face, 20 mm behind
    assert visible.sum() < 0.6 * len(visible)


def test_a_pair_at_weight_zero_is_a_pair_left_out():
    """``ik_fast._gauss_newton_weighted``, the kernel the refinement fits with: weights scale a pair's
    information, so weight 0 removes it, and weight 1 everywhere is the IK's ``_gauss_newton``."""
    from colorglove.runtime import ik_fast
    from colorglove.runtime.ik import _STEP, HUBER_K
    from tests.runtime.bone_points import bone_points

    sk, camera, priors = default_skeleton(), Camera.default(), Priors.default()
    rv, w = bone_points(24, seed=3)
    truth, start = _truth(), _start(1)
    targets = project_vertices_fast(truth, rv, w, sk, camera)[0]
    targets[5] += 40.0  # one wrong correspondence
    rest, axes = ik_fast._skeleton_arrays(sk)
    cam, distort = ik_fast._camera_params(camera)
    q_inv, p_inv = 1.0 / priors.q_var, np.zeros(N_DOF)

    def fit(keep, weights):
        rv64, w64 = ik_fast._mesh_arrays(rv[keep], w[keep])
        return ik_fast._gauss_newton_weighted(
            start.copy(), np.ascontiguousarray(targets[keep]), rest, axes, rv64, w64, cam, distort, _STEP,
            LOWER_LIMITS, UPPER_LIMITS, priors.r_px2, q_inv, p_inv, start, start, 10, HUBER_K, weights)[0]

    every = np.arange(24)
    others = np.delete(every, 5)
    weights = np.ones(24)
    weights[5] = 0.0
    np.testing.assert_allclose(fit(every, weights), fit(others, np.ones(23)), rtol=0, atol=1e-9)
    rv64, w64 = ik_fast._mesh_arrays(rv, w)
    plain = ik_fast._gauss_newton(start.copy(), np.ascontiguousarray(targets), rest, axes, rv64, w64, cam, distort,
                                  _STEP, LOWER_LIMITS, UPPER_LIMITS, priors.r_px2, q_inv, p_inv, start, start, 10,
                                  HUBER_K)[0]
    np.testing.assert_array_equal(fit(every, np.ones(24)), plain)
    assert not np.allclose(fit(every, np.ones(24)), fit(others, np.ones(23)))  # the wrong pair does matter
