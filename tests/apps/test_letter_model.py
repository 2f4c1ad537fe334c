"""The learnt letter model (issue 22): features, the exported classifier, the lexicon, real-data mapping.

Most tests use the authored letters (no data needed); those that read the real signers'
landmarks (``../shared/data/asl``) skip with the reason when it is absent.
"""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.apps.fingerspell import build as fb
from colorglove.apps.fingerspell import real_data as rd
from colorglove.apps.fingerspell import real_signers as rs
from colorglove.apps.fingerspell.bench import noisy_poses, score
from colorglove.apps.fingerspell.letter_model import (
    N_FEATURES,
    LetterModel,
    correct_word,
    hand_features,
    load_lexicon,
)
from colorglove.apps.fingerspell.recognizer import FingerSpeller, corrected_text, split_words, transcribe
from colorglove.pipeline.authoring import pose_library as lib
from colorglove.runtime import artifacts as art
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import default_skeleton, forward_kinematics, rotvec_to_matrix

FPS = 30.0
needs_data = pytest.mark.skipif(not rd.available(), reason=f"real-signer data absent ({rd.DATA_DIR})")


@pytest.fixture(scope="module")
def skeleton():
    return default_skeleton()


def _authored_training(skeleton, n_words=6, seed=0):
    """Frames of the letter library's training strings (oracle poses, 4 degrees of noise)."""
    rng = np.random.default_rng(seed)
    kps, labels = [], []
    for i, word in enumerate(fb.training_words(1, rng)[:n_words] + ["AEMNST", "GQKPHU"]):
        poses, spans = fb.word_motion(word, FPS, np.random.default_rng(100 + i), skeleton.rest_keypoints,
                                      skeleton=skeleton)
        q = noisy_poses(poses, np.random.default_rng(200 + i), 4.0)
        for letter, a, b in spans:
            if letter not in lib.MOTION_LETTERS:
                kps.append(forward_kinematics(q[a:b + 1], skeleton))
                labels += [letter] * (b + 1 - a)
        kps.append(forward_kinematics(q[:8], skeleton))
        labels += ["rest"] * 8
    return np.concatenate(kps), np.array(labels)


@pytest.fixture(scope="module")
def model(skeleton):
    kp, labels = _authored_training(skeleton)
    blocks = np.char.add(labels.astype(str), (np.arange(len(labels)) // 4).astype(str))
    X, lab, groups, blocks = rs.assemble([("authored", kp, labels, blocks)])
    m, stats = rs.train_model(X, lab, groups, blocks, seed=3, hidden=32, per_group=60)
    return m.with_(vote_probability=0.5), stats


# -- features ------------------------------------------------------------------

def test_features_ignore_hand_size_and_position_but_see_orientation(skeleton):
    rng = np.random.default_rng(1)
    q = np.zeros(26)
    q[6:] = lib.ASL_LETTERS["K"]
    q[0:3] = (0.0, 0.0, 550.0)
    q[3:6] = lib.asl_global_rotation("K")
    kp = forward_kinematics(q, skeleton)
    f = hand_features(kp)
    assert f.shape == (1, N_FEATURES)
    moved = (kp - kp.mean(0)) * 1.23 + np.array([40.0, -25.0, 610.0])  # a bigger hand elsewhere
    np.testing.assert_allclose(hand_features(moved), f, atol=1e-6)  # arccos near 0: ~1e-8
    R = rotvec_to_matrix(rng.normal(size=3) * 0.6)
    turned = hand_features((kp - kp[0]) @ R.T + kp[0])
    n_shape = N_FEATURES - 9
    np.testing.assert_allclose(turned[:, :n_shape], f[:, :n_shape], atol=1e-6)  # the shape part
    assert np.abs(turned[:, n_shape:] - f[:, n_shape:]).max() > 0.1  # the orientation part


def test_features_reject_bad_input():
    with pytest.raises(InputError):
        hand_features(np.zeros((20, 3)))
    bad = np.ones((21, 3))
    bad[3, 1] = np.nan
    with pytest.raises(InputError):
        hand_features(bad)


# -- the classifier --------------------------------------------------------------

def test_model_reads_held_out_authored_letters_with_calibrated_probabilities(model, skeleton):
    m, stats = model
    assert stats["temperature"] > 0 and stats["ece_after"] <= stats["ece_before"] + 1e-9
    kp, labels = _authored_training(skeleton, n_words=3, seed=7)  # other strings, other noise
    p = m.probabilities(kp)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
    pred = np.array(m.classes)[p.argmax(axis=1)]
    assert (pred == labels).mean() > 0.9


def test_model_round_trips_through_its_artifact(model, tmp_path):
    m, _ = model
    m = m.with_(motion={"J": {"template": np.linspace(0, 1, 64).reshape(32, 2), "max_mismatch": 0.1,
                              "min_path_mm": 20.0}})
    path = tmp_path / "letter_model.h5"
    from colorglove.runtime.config import resolve

    art.write_artifact(path, "colorglove.letter_model", config=resolve("small"), depends={}, datasets=m.datasets())
    back = LetterModel.load(path)
    kp = forward_kinematics(np.r_[0, 0, 550, 0, 0, 0, lib.ASL_LETTERS["B"]], default_skeleton())
    np.testing.assert_allclose(back.probabilities(kp), m.probabilities(kp))
    assert back.classes == m.classes and set(back.motion) == {"J"}
    np.testing.assert_allclose(back.motion["J"]["template"], m.motion["J"]["template"])


def test_model_rejects_mismatched_arrays(model):
    m, _ = model
    with pytest.raises(InputError):
        m.with_(b2=np.zeros(3))
    with pytest.raises(InputError):
        m.with_(temperature=0.0)


def _random_ensemble(members: int, hidden_each: int = 5, seed: int = 0) -> LetterModel:
    rng = np.random.default_rng(seed)
    c = len(rs.CLASSES)
    h = members * hidden_each
    return LetterModel(rs.CLASSES, rng.normal(size=N_FEATURES), rng.uniform(0.5, 2.0, N_FEATURES),
                       rng.normal(size=(N_FEATURES, h)), rng.normal(size=h), rng.normal(size=(h, c)),
                       rng.normal(size=(c,) if members == 1 else (members, c)), temperature=1.7, members=members)


def test_an_ensemble_averages_its_members_probabilities(skeleton, tmp_path):
    """Three networks in one wide layer: the probabilities are the mean of each network's own
    softmax, and they survive the artifact round trip (an old file without ``members`` reads as 1)."""
    from colorglove.apps.fingerspell.letter_model import softmax
    from colorglove.runtime.config import resolve

    ens = _random_ensemble(3)
    kp = np.stack([forward_kinematics(np.r_[0, 0, 550, 0, 0, 0, lib.ASL_LETTERS[x]], skeleton) for x in "ABLY"])
    f = hand_features(kp)
    x = (f - ens.mean) / ens.scale
    by_hand = []
    for k in range(3):
        cols = slice(5 * k, 5 * (k + 1))
        hk = np.maximum(x @ ens.w1[:, cols] + ens.b1[cols], 0.0)
        by_hand.append(softmax((hk @ ens.w2[cols] + ens.b2[k]) / 1.7))
    np.testing.assert_allclose(ens.probabilities(kp), np.mean(by_hand, axis=0), rtol=1e-9, atol=1e-12)
    path = tmp_path / "letter_model.h5"
    art.write_artifact(path, "colorglove.letter_model", config=resolve("small"), depends={}, datasets=ens.datasets())
    back = LetterModel.load(path)
    assert back.members == 3
    np.testing.assert_allclose(back.probabilities(kp), ens.probabilities(kp))
    single = _random_ensemble(1)
    data = single.datasets()
    del data["members"]  # a letter_model.h5 written before ensembles
    art.write_artifact(path, "colorglove.letter_model", config=resolve("small"), depends={}, datasets=data)
    np.testing.assert_allclose(LetterModel.load(path).probabilities(kp), single.probabilities(kp))


def test_an_ensemble_rejects_inconsistent_shapes():
    ens = _random_ensemble(3)
    with pytest.raises(InputError):
        ens.with_(members=4)  # 15 hidden units are not four equal networks
    with pytest.raises(InputError):
        ens.with_(b2=np.zeros(len(rs.CLASSES)))  # one bias row for three networks


@pytest.mark.slow  # trains three small networks: seconds
def test_train_model_ensemble_reads_held_out_authored_letters(skeleton):
    kp, labels = _authored_training(skeleton)
    blocks = np.char.add(labels.astype(str), (np.arange(len(labels)) // 4).astype(str))
    X, lab, groups, blocks = rs.assemble([("authored", kp, labels, blocks)])
    m, stats = rs.train_model(X, lab, groups, blocks, seed=3, hidden=16, per_group=60, members=3)
    assert m.members == 3 and m.w1.shape[1] == 48 and stats["temperature"] > 0
    kp2, labels2 = _authored_training(skeleton, n_words=3, seed=7)
    p = m.probabilities(kp2)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
    assert (np.array(m.classes)[p.argmax(axis=1)] == labels2).mean() > 0.9


def test_speller_with_the_model_spells_authored_words(model, skeleton):
    """The streaming recognizer voting with the model (majority of ten) on words it never saw."""
    m, _ = model
    library = fb.letter_library(skeleton)
    pairs = []
    for word in ("HELLO", "QUEST", "MINT", "SEEM"):
        rng = np.random.default_rng(hash(word) % 1000)
        poses, _ = fb.word_motion(word, FPS, rng, skeleton.rest_keypoints, skeleton=skeleton)
        obs = noisy_poses(poses, np.random.default_rng(5), 4.0)
        pairs.append((word, transcribe(list(obs), library, fps=FPS, model=m)[0]))
    assert score(pairs)["letter_accuracy"] >= 0.8, pairs


def test_speller_rejects_a_model_of_the_wrong_type(skeleton):
    with pytest.raises(InputError):
        FingerSpeller(fb.letter_library(skeleton), model="not a model")


# -- lexicon ---------------------------------------------------------------------

def test_lexicon_corrects_near_words_and_keeps_far_ones():
    lex = load_lexicon()
    assert len(lex) > 500 and set(fb.WORDS) <= set(lex)
    assert correct_word("HELLP", lex) == "HELLO"
    assert correct_word("JAZ", lex) == "JAZZ"
    assert correct_word("XQVKW", lex) == "XQVKW"  # nothing near: the raw letters stand
    with pytest.raises(InputError):
        correct_word("HE1LO", lex)


def test_confusions_make_substitutions_cheaper(model):
    m, _ = model
    conf = np.eye(len(m.classes))
    a, n = m.classes.index("A"), m.classes.index("N")
    conf[n, n], conf[n, a] = 0.6, 0.4  # N read as A 40 % of the time
    confusing = m.with_(confusion=conf)
    # MIAT is one substitution from MINT and from MIST; only N -> A is a known confusion.
    assert correct_word("MIAT", ("MIST", "MINT"), confusing) == "MINT"


def test_words_split_at_pauses():
    from colorglove.apps.fingerspell.recognizer import LetterEvent

    ev = [LetterEvent(c, t, t + 0.2, 0, 0) for c, t in (("H", 0.0), ("I", 0.4), ("Y", 2.0), ("O", 2.4), ("U", 2.8))]
    assert split_words(ev) == ["HI", "YOU"]
    assert corrected_text(ev, ("HI", "YOU")) == "HI YOU"


# -- the real signers' data ---------------------------------------------------------

def test_aspect_ratio_is_recovered_from_rigid_bone_lengths(skeleton):
    """Synthetic MediaPipe-like landmarks of a 16:9 camera: the estimate finds the aspect."""
    rng = np.random.default_rng(4)
    kps = []
    for letter in ("A", "B", "C", "L", "Y", "W", "G", "K"):
        for _ in range(6):
            q = np.zeros(26)
            q[6:] = lib.ASL_LETTERS[letter]
            q[0:3] = (rng.uniform(-40, 40), rng.uniform(-40, 40), 500.0)
            q[3:6] = rng.normal(size=3) * 0.8
            kps.append(forward_kinematics(q, skeleton))
    kp = np.stack(kps)
    w, h = 16.0, 9.0  # image width and height, in units of 60 mm at 500 mm
    lm = np.stack([kp[..., 0] / 60.0 / w + 0.5, kp[..., 1] / 60.0 / h + 0.5, (kp[..., 2] - 500.0) / 60.0 / w], -1)
    aspect, zscale = rd.estimate_scales(lm)
    assert abs(aspect - w / h) <= 0.06 and abs(zscale - 1.0) <= 0.11
    back = rd.to_camera_mm(lm, aspect, zscale, False, skeleton)
    np.testing.assert_allclose(rd.palm_size(back), rd.palm_size(skeleton.rest_keypoints), rtol=1e-6)


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
def test_a_mirrored_hand_is_detected_by_its_fit(skeleton):
    rng = np.random.default_rng(2)
    qs = []
    for letter in ("A", "C", "L", "Y", "E", "O"):
        q = np.zeros(26)
        q[6:] = lib.ASL_LETTERS[letter]
        q[0:3] = (0, 0, 500.0)
        q[3:6] = lib.asl_global_rotation(letter)
        qs.append(q)
    kp = forward_kinematics(np.stack(qs), skeleton)
    lm = np.stack([kp[..., 0] / 600.0 + 0.5, kp[..., 1] / 600.0 + 0.5, (kp[..., 2] - 500) / 600.0], -1)
    mirrored = lm.copy()
    mirrored[..., 0] = 1.0 - mirrored[..., 0]  # the image flipped left-right: a left hand
    assert not rd.detect_mirror(lm, 1.0, 1.0, skeleton, rng, n=6)[0]
    assert rd.detect_mirror(mirrored, 1.0, 1.0, skeleton, rng, n=6)[0]


def _letter_landmarks(skeleton, letters=("A", "C", "L", "Y", "E", "O", "S", "X")):
    """Authored letters (right hands) as normalised landmarks (aspect 1, depth scale 1)."""
    qs = []
    for letter in letters:
        q = np.zeros(26)
        q[6:] = lib.ASL_LETTERS[letter]
        q[0:3] = (0, 0, 500.0)
        q[3:6] = lib.asl_global_rotation(letter)
        qs.append(q)
    kp = forward_kinematics(np.stack(qs), skeleton)
    return np.stack([kp[..., 0] / 600.0 + 0.5, kp[..., 1] / 600.0 + 0.5, (kp[..., 2] - 500) / 600.0], -1)


def test_chirality_tells_a_right_hand_from_a_left_one(skeleton):
    lm = _letter_landmarks(skeleton)
    kp = rd.to_camera_mm(lm, 1.0, 1.0, False, skeleton)
    c = rd.chirality(kp)
    assert (c > 0.1).all()  # bent right hands: the fingers leave the palm on its +z side
    np.testing.assert_allclose(rd.chirality(rd.to_camera_mm(lm, 1.0, 1.0, True, skeleton)), -c, atol=1e-9)
    # Invariant to where the hand is, how it is turned and how big it is.
    R = rotvec_to_matrix(np.array([0.3, -1.1, 0.7]))
    np.testing.assert_allclose(rd.chirality(2.5 * kp @ R.T + 40.0), c, atol=1e-9)
    with pytest.raises(InputError):
        rd.chirality(kp[0])


@pytest.mark.slow  # a few seconds: keeps make test-fast under a minute
def test_fit_real_mirrors_each_left_hand_frame(skeleton):
    """A source mixing right and left hands (the realtime signer's, csci218's H, M and N):
    per frame, every left hand is mirrored and fits as well as the right ones; one choice
    for the source leaves the left hands badly fitted."""
    lm = _letter_landmarks(skeleton)
    left = lm.copy()
    left[..., 0] = 1.0 - left[..., 0]  # the image flipped left-right: left hands
    n = len(lm)
    samples = rd.RealSamples("mixed", np.concatenate([lm, left]), np.array(list("ACLYEOSX") * 2),
                             np.tile(np.arange(n), 2), np.zeros(2 * n, bool), np.full(2 * n, -1))
    samples.landmarks[:, :, 0] = (samples.landmarks[:, :, 0] - 0.5) / 1.5 + 0.5  # a 1.5 aspect ratio
    rng = np.random.default_rng(0)
    per_frame = rd.fit_real(samples, np.arange(2 * n), skeleton, rng)
    assert per_frame.info["handedness"] == "frame" and per_frame.info["mirrored_fraction"] == 0.5
    assert per_frame.info["mirrored_fraction_by_letter"]["A"] == 0.5
    once = rd.fit_real(samples, np.arange(2 * n), skeleton, rng, handedness="source")
    assert np.median(per_frame.residual_mm[n:]) < 0.5 * np.median(once.residual_mm[n:] if not once.info["mirrored"]
                                                                  else once.residual_mm[:n])
    with pytest.raises(InputError):
        rd.fit_real(samples, np.arange(2 * n), skeleton, rng, handedness="left")


def test_hold_clip_labels_only_settled_frames():
    poses = np.arange(3 * 26, dtype=float).reshape(3, 26)
    clip, of = rs.hold_clip(poses)
    assert len(clip) == 3 * rs.HOLD_FRAMES + 2 * rs.BLEND_FRAMES
    for i in range(3):
        np.testing.assert_array_equal(clip[of == i], np.repeat(poses[i][None], rs.HOLD_FRAMES - rs.SETTLE_FRAMES, 0))


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
@needs_data
def test_real_sources_load_as_documented():
    a = rd.load_source("csci218")
    b = rd.load_source("realtime")
    assert len(a.labels) == 15486 and "P" not in set(a.labels) and len(set(a.labels)) == 23
    assert len(b.labels) == 5080 and len(set(b.labels)) == 26
    assert 0.15 < a.final.mean() < 0.25 and 0.05 < b.final.mean() < 0.5
    m = rd.load_motion()
    assert set(m.labels) == {"J", "Z"} and len(np.unique(m.sequence)) == 82 + 46


@pytest.mark.slow  # seconds of computation: left out of make test-fast
@needs_data
def test_real_handedness_and_aspect(skeleton):
    """The realtime signer and csci218's J / Z motions are right hands as recorded (their fits
    as given are 2 and 14 mm better than mirrored).  csci218's static letters come out
    mirrored in the build, as its README says, but by 1-2 mm only and depending on the
    sample (several contributors): not asserted here."""
    rng = np.random.default_rng(0)
    for s in (rd.load_source("realtime"), rd.load_motion()):
        aspect, zscale = rd.estimate_scales(s.landmarks[::5])
        assert 1.2 <= aspect <= 2.0
        mirror, evidence = rd.detect_mirror(s.landmarks, aspect, zscale, skeleton, rng, n=30)
        assert not mirror and evidence["as_given_mm"] < evidence["mirrored_mm"]


# -- the stage (tiny database; authored letters only: the tiny preset sets fit_per_letter=0) ------------

def test_letter_model_stage_and_oracle_bench_with_the_model(tmp_path, tiny_artifacts, tiny_config):
    import shutil

    folder = tmp_path / "artifacts"
    folder.mkdir()
    for schema in ("colorglove.glove", "colorglove.letters"):
        shutil.copy(art.default_path(tiny_artifacts, schema), folder)
    path = rs.write_letter_model(tiny_config, folder)
    assert rs.write_letter_model(tiny_config, folder) == path  # current: skipped
    m = LetterModel.from_artifacts(folder)
    assert m is not None and set(m.classes) == set(rs.CLASSES)
    import json

    assert json.loads(m.info)["real_data"] is False
    report = fbench_run(folder, tmp_path / "oracle", tiny_config)
    assert report["letter_model"] and report["letter_accuracy"] == report["letter_accuracy_model"] >= 0.9
    assert report["letter_accuracy_library"] is not None


def fbench_run(folder, out, cfg):
    from colorglove.apps.fingerspell.bench import run_bench

    return run_bench(folder, out, cfg, words=("HELLO", "QUEST", "MINT"), use_tracker=False, noise_deg=3.0,
                     use_model=True)


def test_real_bench_without_the_data_says_so(tmp_path):
    from colorglove.apps.fingerspell.real_bench import run_real_bench

    res = run_real_bench(tmp_path, tmp_path / "out", None, root=tmp_path / "nothing")
    assert res["available"] is False and "not found" in res["reason"]


@needs_data
def test_real_bench_with_no_fitted_frames_says_so(tmp_path, tiny_overrides):
    """The tiny preset fits no real frames (``fit_per_letter=0``): the section says so instead of failing."""
    from colorglove.apps.fingerspell.real_bench import run_real_bench
    from colorglove.runtime.config import resolve

    res = run_real_bench(tmp_path, tmp_path / "out", resolve("small", tiny_overrides))
    assert res["available"] is False and "fit_per_letter" in res["reason"]
    assert not (tmp_path / "out").exists()


@needs_data
def test_real_bench_on_the_tiny_database(tmp_path, tiny_artifacts, tiny_overrides, monkeypatch):
    """Both directions, true keypoints, tracked holds and words, on a handful of real frames;
    the tiny database is too coarse for accuracy: only the report's shape is checked."""
    import shutil

    # One network per model instead of the ensemble: the bench trains a dozen models, and three
    # networks each made this the suite's slowest test (200 s); the ensemble has its own tests.
    monkeypatch.setattr(rs, "MODEL_MEMBERS", 1)

    from colorglove.apps.fingerspell.real_bench import run_real_bench
    from colorglove.runtime.config import resolve

    folder = tmp_path / "artifacts"
    shutil.copytree(tiny_artifacts, folder)
    cfg = resolve("small", [*tiny_overrides, "fingerspell_real.fit_per_letter=2", "fingerspell_real.tracked_per_letter=0",
                               "fingerspell_real.hidden=16"])  # small networks: only the shape is checked
    res = run_real_bench(folder, tmp_path / "bench", cfg, quick=True)
    assert res["available"] and set(res["directions"]) == {"csci218->realtime", "realtime->csci218"}
    assert set(res["per_letter"]) == set(rs.LETTERS) and 0.0 <= res["letter_accuracy"] <= 1.0
    d = res["directions"]["csci218->realtime"]
    assert "P" in d["true_keypoints"]["per_letter"] and d["tracked"]["plain"]["holds"] > 0
    assert set(d["words"]) >= {"raw", "lexicon"}
    # The handedness is chosen per frame: both sources mix right and left hands.
    for name in ("csci218", "realtime"):
        assert res["fit"][name]["handedness"] == "frame" and 0.0 < res["fit"][name]["mirrored_fraction"] < 1.0
    pooled = res["pooled"]
    assert set(pooled["true_keypoints"]) == {"csci218", "realtime"} and pooled["tracked"]["holds"] > 0
    assert 0.0 <= pooled["tracked"]["letter_accuracy"] <= 1.0
    g = res["signer_groups"]
    assert set(g["frames"]) == {"csci218-session1", "csci218-session2", "realtime"}
    assert all(0.0 <= a <= 1.0 for t in g["frames"] for a in g[t].values())
    assert (tmp_path / "bench" / "real_signers.json").exists()


def _fitted(labels, sequence):
    n = len(labels)
    return rd.FittedSource("test", np.zeros((n, 26)), np.array(labels), np.zeros(n, bool), np.array(sequence),
                           np.arange(n), np.zeros(n), {})


def test_still_frames_of_motion_letters_are_not_trained_on():
    """A still J or Z frame is the I / D-like hand a motion starts from: training the static
    model on it made it read real I as J.  Frames of recorded J / Z motions stay."""
    fs = _fitted(["I", "J", "Z", "A", "J", "Z"], [-1, -1, -1, -1, 3, 4])
    kp = np.arange(6.0)[:, None, None] * np.ones((6, 21, 3))
    name, k, lab, _ = rs.real_part("x", fs, kp)
    assert lab.tolist() == ["I", "A", "J", "Z"] and k[:, 0, 0].tolist() == [0.0, 3.0, 4.0, 5.0]
    # Tracked keypoints come one per frame of idx, and are filtered alike.
    name, k, lab, _ = rs.real_part("x", fs, kp[[1, 3]] + 10.0, np.array([1, 3]))
    assert lab.tolist() == ["A"] and k[:, 0, 0].tolist() == [13.0]


def test_recording_sessions_split_at_the_jump():
    """A letter recorded in two sessions: the wrist moves across the image at the jump; a larger
    one-frame glitch near the start (inside the first fifth) is not taken for it."""
    rng = np.random.default_rng(4)
    n = 50
    lm = np.tile(rng.uniform(0.3, 0.5, (1, 21, 3)), (2 * n, 1, 1))
    lm[:, :, :2] += 0.001 * rng.standard_normal((2 * n, 21, 2))  # webcam jitter
    lm[30:n, :, :2] += 0.15  # letter A's second session, from its 31st frame
    lm[2, 0, :2] += 0.5  # and a one-frame glitch near its start: larger, but not a session
    labels = np.array(["A"] * n + ["B"] * n)
    order = np.r_[np.arange(n)[::-1], np.arange(n)]  # rows out of order: the h5 key orders them
    lm[:n] = lm[:n][::-1]
    sess = rd.recording_sessions(lm, labels, order)
    assert sess[:n][::-1].tolist() == [0] * 30 + [1] * 20
    s = rd.RealSamples("t", lm, labels, order, np.zeros(2 * n, bool), np.full(2 * n, -1), sess)
    assert rd.session_of(s, np.array(["A", "A"]), np.array([29, 30])).tolist() == [0, 1]
    with pytest.raises(InputError, match="not in"):
        rd.session_of(s, np.array(["C"]), np.array([0]))


def test_pose_files_are_replaced_not_written_into(tmp_path):
    """A clip's pose file in a hard-linked copy of an artifacts folder: unchanged poses leave it
    alone, changed ones replace the copy's file and never the original's."""
    original = tmp_path / "original.npy"
    np.save(original, np.zeros((3, 26)))
    linked = tmp_path / "copy.npy"
    linked.hardlink_to(original)
    fb.save_poses(linked, np.zeros((3, 26)))
    assert linked.stat().st_ino == original.stat().st_ino  # the same poses: nothing written
    fb.save_poses(linked, np.ones((3, 26)))
    np.testing.assert_array_equal(np.load(original), np.zeros((3, 26)))
    np.testing.assert_array_equal(np.load(linked), np.ones((3, 26)))
    fresh = tmp_path / "new.npy"
    fb.save_poses(fresh, np.ones((2, 26)))
    assert np.load(fresh).shape == (2, 26) and not list(tmp_path.glob("*.partial.npy"))
