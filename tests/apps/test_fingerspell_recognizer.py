"""The finger-spelling recognizer on ground-truth pose sequences with noise (no rendering).

The letter library and the signed words come from the pipeline (``pipeline.
fingerspell_bench``); the recognizer itself is runtime-only.
"""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.apps.fingerspell import bench as fbench
from colorglove.apps.fingerspell import build as fb
from colorglove.apps.fingerspell.recognizer import FingerSpeller, LetterLibrary, trace_mismatch, transcribe
from colorglove.pipeline.authoring import pose_library as lib
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import default_skeleton, forward_kinematics, rotvec_to_matrix
from colorglove.runtime.rotations import matrix_to_rotvec, quat_to_matrix, random_quaternions

FPS = 30.0


@pytest.fixture(scope="module")
def skeleton():
    return default_skeleton()


@pytest.fixture(scope="module")
def library(skeleton):
    return fb.letter_library(skeleton)


def _pose(config, rotation, centre=(0.0, 0.0, 550.0)):
    q = np.zeros(26)
    q[6:] = config
    q[3:6] = matrix_to_rotvec(rotation)
    q[0:3] = centre
    return q


def _perturbed_rotation(letter, rng, max_deg):
    """The letter's signing orientation turned by up to ``max_deg`` about a random axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    wobble = rotvec_to_matrix(axis * np.deg2rad(rng.uniform(0, max_deg)))
    return rotvec_to_matrix(lib.asl_global_rotation(letter)) @ wobble


def _noisy_keypoints(config, rotation, skeleton, rng, angle_deg=3.0, kp_mm=2.0):
    cfg = config + np.deg2rad(angle_deg) * rng.standard_normal(20)
    kp = forward_kinematics(_pose(cfg, rotation), skeleton)
    return kp + kp_mm * rng.standard_normal(kp.shape)


STATIC = [x for x in sorted(lib.ASL_LETTERS) if x not in lib.MOTION_LETTERS]
# Letters whose shape has a twin told apart only by orientation.
TWINNED = {"G", "Q", "K", "P", "H", "U"}


@pytest.mark.parametrize("letter", STATIC)
def test_each_static_letter_matches_itself_under_rotation_and_noise(library, skeleton, letter):
    rng = np.random.default_rng(ord(letter))
    for trial in range(4):
        if letter in TWINNED:
            rot = _perturbed_rotation(letter, rng, 25.0)  # the orientation is what tells them apart
        else:
            rot = quat_to_matrix(random_quaternions(1, rng)[0])  # any orientation at all
        m = library.match(_noisy_keypoints(lib.ASL_LETTERS[letter], rot, skeleton, rng))
        assert m.letter == letter, (trial, m)
        # Held for half a second (per-frame noise): it registers, once.
        frames = [_noisy_keypoints(lib.ASL_LETTERS[letter], rot, skeleton, rng) for _ in range(15)]
        assert transcribe(frames, library, fps=FPS)[0] == letter, trial


def test_match_accepts_a_pose_and_ignores_translation_and_hand_size(library, skeleton):
    q = _pose(lib.ASL_LETTERS["M"], rotvec_to_matrix(lib.asl_global_rotation("M")), centre=(80.0, -40.0, 700.0))
    assert library.match(q).letter == "M"
    big = default_skeleton(1.15)
    kp = forward_kinematics(q, big)
    m = library.match(kp)
    assert m.letter == "M" and m.distance < 1.0 and m.margin > 5.0


def test_i_shape_is_i_statically_and_z_shape_never_registers_without_motion(library, skeleton):
    rot = rotvec_to_matrix(lib.asl_global_rotation("I"))
    assert library.match(_pose(lib.ASL_LETTERS["J"], rot)).letter == "I"
    rng = np.random.default_rng(3)
    z = [_noisy_keypoints(lib.ASL_LETTERS["Z"], rot, skeleton, rng) for _ in range(40)]
    text, _ = transcribe(z, library, fps=FPS)
    assert text == ""


@pytest.mark.parametrize("letter", ["J", "Z"])
def test_motion_letters_from_their_traces(library, skeleton, letter):
    rng = np.random.default_rng(11)
    for word in (letter, "A" + letter + "E"):
        poses, spans = fb.word_motion(word, FPS, rng, skeleton.rest_keypoints, skeleton=skeleton)
        noisy = fbench.noisy_poses(poses, rng, 3.0)
        text, events = transcribe(list(noisy), library, fps=FPS)
        assert text == word, (word, text)
        ev = next(e for e in events if e.letter == letter)
        span = next(s for s in spans if s[0] == letter)
        assert ev.how == "motion"
        # The registered trace overlaps the signed one.
        assert ev.start_frame <= span[2] and ev.end_frame >= span[1]


def test_held_letter_registers_once(library, skeleton):
    rng = np.random.default_rng(5)
    rot = rotvec_to_matrix(lib.asl_global_rotation("S"))
    frames = [_noisy_keypoints(lib.ASL_LETTERS["S"], rot, skeleton, rng) for _ in range(90)]  # 3 s
    speller = FingerSpeller(library)
    new_counts = [len(speller.update(i, i / FPS, kp)) for i, kp in enumerate(frames)]
    speller.finish()
    assert speller.text == "S"
    assert sum(new_counts) == 1
    assert new_counts.index(1) < 10  # registered within the first window of ten frames
    ev = speller.events[0]
    assert ev.end_frame == 89 and ev.start_frame <= 5


def test_held_i_registers_once_after_j_is_ruled_out(library, skeleton):
    rng = np.random.default_rng(6)
    rot = rotvec_to_matrix(lib.asl_global_rotation("I"))
    frames = [_noisy_keypoints(lib.ASL_LETTERS["I"], rot, skeleton, rng) for _ in range(80)]
    text, events = transcribe(frames, library, fps=FPS)
    assert text == "I" and events[0].how == "hold"


@pytest.mark.parametrize("pair", [("A", "B"), ("M", "N"), ("S", "L"), ("U", "V"), ("E", "Y"), ("T", "W")])
def test_pose_between_letters_registers_nothing(library, skeleton, pair):
    a, b = pair
    rng = np.random.default_rng(7)
    half = 0.5 * (lib.ASL_LETTERS[a] + lib.ASL_LETTERS[b])
    rot = rotvec_to_matrix(lib.asl_global_rotation(a))
    frames = [_noisy_keypoints(half, rot, skeleton, rng, angle_deg=2.0) for _ in range(45)]
    text, _ = transcribe(frames, library, fps=FPS)
    assert text == ""
    # ... while each end does register.
    for x in pair:
        frames = [_noisy_keypoints(lib.ASL_LETTERS[x], rotvec_to_matrix(lib.asl_global_rotation(x)),
                                   skeleton, rng, angle_deg=2.0) for _ in range(45)]
        assert transcribe(frames, library, fps=FPS)[0] == x


def _hold(config, rot, n, skeleton, rng, centre=(0.0, 0.0, 550.0)):
    out = []
    for _ in range(n):
        q = _pose(config + np.deg2rad(2.0) * rng.standard_normal(20), rot, centre)
        out.append(forward_kinematics(q, skeleton))
    return out


def test_doubled_letter_with_relaxation_registers_twice(library, skeleton):
    rng = np.random.default_rng(8)
    rot = rotvec_to_matrix(lib.asl_global_rotation("L"))
    L, rest = lib.ASL_LETTERS["L"], lib.GESTURES["rest"]
    relax = [L + s * (rest - L) for s in np.concatenate([np.linspace(0, 0.8, 6), np.linspace(0.8, 0, 6)])]
    frames = _hold(L, rot, 15, skeleton, rng)
    frames += [forward_kinematics(_pose(c, rot), skeleton) for c in relax]
    frames += _hold(L, rot, 15, skeleton, rng)
    assert transcribe(frames, library, fps=FPS)[0] == "LL"
    # Without the relaxation the same hold is one L.
    assert transcribe(_hold(L, rot, 42, skeleton, rng), library, fps=FPS)[0] == "L"


def test_doubled_letter_with_a_slide_registers_twice(library, skeleton):
    rng = np.random.default_rng(9)
    rot = rotvec_to_matrix(lib.asl_global_rotation("E"))
    E = lib.ASL_LETTERS["E"]
    frames = _hold(E, rot, 15, skeleton, rng)
    for x in np.linspace(0, -40, 7)[1:]:
        frames += _hold(E, rot, 1, skeleton, rng, centre=(x, 0.0, 550.0))
    frames += _hold(E, rot, 15, skeleton, rng, centre=(-40.0, 0.0, 550.0))
    text, events = transcribe(frames, library, fps=FPS)
    assert text == "EE" and events[1].how == "repeat"


def test_signed_words_with_noise(library, skeleton):
    words = ("HELLO", "JAZZ", "MEET", "SIXTEEN", "MOMENT", "QUICK")
    pairs = []
    for w in words:
        rng = np.random.default_rng(len(w))
        poses, spans = fb.word_motion(w, FPS, rng, skeleton.rest_keypoints, skeleton=skeleton)
        assert [s[0] for s in spans] == list(w)
        pairs.append((w, transcribe(list(fbench.noisy_poses(poses, rng, 4.0)), library, fps=FPS)[0]))
    report = fbench.score(pairs)
    assert report["letter_accuracy"] >= 0.9, pairs


def test_trace_mismatch_tells_j_from_z():
    j = fb._j_path(24, 1.0)
    z = fb._z_path(27, 1.0)
    assert trace_mismatch(j, "J")[0] < 0.05 and trace_mismatch(j, "Z")[0] > 0.15
    assert trace_mismatch(z, "Z")[0] < 0.05 and trace_mismatch(z, "J")[0] > 0.15
    line = np.stack([np.zeros(20), np.linspace(0, 80, 20)], 1)
    assert trace_mismatch(line, "J")[0] > 0.085


def test_input_errors(library):
    with pytest.raises(InputError, match="keypoints must be"):
        library.match(np.zeros((20, 3)))
    speller = FingerSpeller(library)
    speller.update(3, 0.1, None)
    with pytest.raises(InputError, match="frame indices must increase"):
        speller.update(3, 0.2, None)
    with pytest.raises(InputError, match="release_votes"):
        FingerSpeller(library, votes=3, release_votes=4)


def test_library_round_trip(tmp_path, library):
    from colorglove.apps.fingerspell.recognizer import SCHEMA
    from colorglove.runtime import artifacts as art

    path = art.write_artifact(tmp_path / "letters.h5", SCHEMA, config={}, datasets=library.datasets())
    back = LetterLibrary.load(path)
    assert back.letters == library.letters
    np.testing.assert_allclose(back.descriptors, library.descriptors)
    assert list(back.group) == list(library.group)


def _distorted_o(skeleton, rng, n):
    """A tracker's consistent error: O seen with its fingers two-thirds of the way to E."""
    shape = lib.ASL_LETTERS["O"] + 0.65 * (lib.ASL_LETTERS["E"] - lib.ASL_LETTERS["O"])
    rot = rotvec_to_matrix(lib.asl_global_rotation("O"))
    return np.stack([_noisy_keypoints(shape, rot, skeleton, rng) for _ in range(n)])


def test_tracked_exemplars_teach_the_library_a_consistent_error(tmp_path, library, skeleton):
    from colorglove.apps.fingerspell.recognizer import SCHEMA
    from colorglove.runtime import artifacts as art

    rng = np.random.default_rng(21)
    seen_o = _distorted_o(skeleton, rng, 12)
    assert library.match(seen_o[0]).letter != "O"  # the canonical shapes alone misread it
    taught = library.with_exemplars(seen_o[:8], ["O"] * 8)
    assert len(taught.exemplars) == 8 and set(taught.exemplar_of.tolist()) == {taught.letters.index("O")}
    for kp in seen_o[8:]:  # unseen instances of the same error
        assert taught.match(kp).letter == "O"
    # the letters it was confused with keep their own shapes
    rot = rotvec_to_matrix(lib.asl_global_rotation("E"))
    assert taught.match(_noisy_keypoints(lib.ASL_LETTERS["E"], rot, skeleton, rng, angle_deg=1.0)).letter == "E"
    # the exemplars survive letters.h5
    path = art.write_artifact(tmp_path / "letters.h5", SCHEMA, config={}, datasets=taught.datasets())
    back = LetterLibrary.load(path)
    np.testing.assert_allclose(back.exemplars, taught.exemplars)
    assert back.match(seen_o[9]).letter == "O"
    with pytest.raises(InputError, match="not letters of the library"):
        library.with_exemplars(seen_o[:1], ["?"])
    with pytest.raises(InputError, match="labels"):
        library.with_exemplars(seen_o[:2], ["O"])


def test_a_motion_trace_counts_frames_whose_shape_is_near_but_not_a_clear_vote(library, skeleton):
    """J and Z look at the nearest shape, not at the confident votes: a Z drawn with a shape
    that never makes a clear vote still registers as Z (and nothing else does)."""
    rng = np.random.default_rng(4)
    for word in ("Z", "J"):
        poses, _ = fb.word_motion(word, FPS, rng, skeleton.rest_keypoints, skeleton=skeleton)
        noisy = list(fbench.noisy_poses(poses, rng, 3.0))
        strict = FingerSpeller(library, min_margin_mm=1e3)  # no frame can vote
        assert all(strict.classify(strict.library.keypoints_of(q)[0])[0] is None for q in noisy)
        assert transcribe(noisy, library, fps=FPS, min_margin_mm=1e3)[0] == word
