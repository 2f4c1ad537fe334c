"""The finger-spelling benchmark: words, signed motions, scoring, the letter-library stage,
and an end-to-end smoke test on the tiny database (no accuracy asserted there)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from colorglove.apps.fingerspell import bench as fbench
from colorglove.apps.fingerspell import build as fb
from colorglove.apps.fingerspell.recognizer import SCHEMA, LetterLibrary, fingerspell_source
from colorglove.pipeline.authoring import pose_library as lib
from colorglove.runtime import artifacts as art
from colorglove.runtime.errors import InputError
from colorglove.runtime.hand import Keypoint, default_skeleton, forward_kinematics

FPS = 30.0


def test_words_cover_the_alphabet_and_the_hard_letters():
    assert len(fb.WORDS) >= 30
    assert set("".join(fb.WORDS)) == set(lib.ASL_LETTERS)
    assert {"HELLO", "JAZZ"} <= set(fb.WORDS)
    text = "".join(fb.WORDS)
    for x in fb.HARD_LETTERS:
        assert text.count(x) >= 5, x
    assert sum(any(a == b for a, b in zip(w, w[1:], strict=False)) for w in fb.WORDS) >= 5  # doubled letters


def test_word_motion_pace_position_and_spans():
    sk = default_skeleton()
    rng = np.random.default_rng(0)
    poses, spans = fb.word_motion("JAZZ", FPS, rng, sk.rest_keypoints, skeleton=sk)
    assert poses.shape[1] == 26 and np.all(np.isfinite(poses))
    assert [s[0] for s in spans] == list("JAZZ")
    starts = [s[1] for s in spans]
    assert starts == sorted(starts) and all(a <= b for _, a, b in spans) and spans[-1][2] < len(poses)
    kp = forward_kinematics(poses, sk)
    palm = kp[:, [Keypoint.WRIST, Keypoint.INDEX_MCP, Keypoint.MIDDLE_MCP, Keypoint.RING_MCP, Keypoint.LITTLE_MCP]]
    depth = palm.mean(axis=1)[:, 2]
    assert 480 < depth.min() and depth.max() < 620
    # The J: the little fingertip strokes down at least 40 mm (image y grows downwards).
    _, a, b = spans[0]
    tip = kp[a : b + 1, Keypoint.LITTLE_TIP]
    assert tip[:, 1].max() - tip[0, 1] > 40.0
    # Each Z: the index tip sweeps sideways both ways.
    for _, a, b in spans[2:]:
        x = kp[a : b + 1, Keypoint.INDEX_TIP, 0]
        assert x.max() - x.min() > 40.0
    # A natural pace: 1.5 to 3.5 letters per second over a plain word.
    poses, spans = fb.word_motion("MOMENT", FPS, rng, sk.rest_keypoints, skeleton=sk)
    rate = len(spans) / ((spans[-1][2] - spans[0][1]) / FPS)
    assert 1.5 < rate < 3.5
    with pytest.raises(InputError, match="letters A-Z"):
        fb.word_motion("HI!", FPS, rng, sk.rest_keypoints)


def test_alignment_and_scores():
    assert fbench.align("HELLO", "HELO") in (
        [("H", "H"), ("E", "E"), ("L", "L"), ("L", None), ("O", "O")],
        [("H", "H"), ("E", "E"), ("L", None), ("L", "L"), ("O", "O")],
    )
    r = fbench.score([("HELLO", "HELO"), ("JAZZ", "JAZZ"), ("MEN", "MNX")])
    # N = 12 true letters; HELO: one deletion; MNX: E deleted and X inserted, or E->N, N->X.
    assert r["n_letters"] == 12
    errors = r["substitutions"] + r["deletions"] + r["insertions"]
    assert errors == 3 and r["letter_accuracy"] == pytest.approx(1 - 3 / 12, abs=1e-4)
    assert r["per_letter"]["J"] == 1.0 and r["per_letter"]["E"] < 1.0
    assert set(r["hard_letters"]) == set(fb.HARD_LETTERS)
    assert np.array(r["confusion"]).sum() == 12 + r["insertions"]


def test_oracle_bench_and_letter_library_stage(tmp_path, tiny_artifacts, tiny_config):
    folder = tmp_path / "artifacts"
    folder.mkdir()
    shutil.copy(art.default_path(tiny_artifacts, "colorglove.glove"), folder)
    path = fb.write_letter_library(tiny_config, folder)
    assert path == art.default_path(folder, SCHEMA)
    assert fb.write_letter_library(tiny_config, folder) == path  # current: skipped
    library = LetterLibrary.load(path)
    assert "rest" in library.letters and len([x for x in library.letters if len(x) == 1]) == 26
    report = fbench.run_bench(folder, tmp_path / "oracle", tiny_config, words=("HELLO", "JAZZ", "MINT"),
                          use_tracker=False, noise_deg=3.0)
    assert report["mode"] == "oracle" and report["n_letters"] == 13
    assert report["letter_accuracy"] >= 0.9
    saved = json.loads((tmp_path / "oracle" / "fingerspelling.json").read_text())
    assert saved["fingerspelling"]["letter_accuracy"] == report["letter_accuracy"]
    assert (tmp_path / "oracle" / "confusion.png").stat().st_size > 1000


def test_tracked_word_end_to_end_smoke(tmp_path, tiny_artifacts, tiny_config):
    """Render, track and transcribe one short word on the tiny database: it runs and gives text
    (the tiny database is far too coarse for an accuracy assertion)."""
    out = tmp_path / "bench"
    report = fbench.run_bench(tiny_artifacts, out, tiny_config, words=("HI",), backgrounds=("plain",))
    assert report["mode"] == "tracked" and report["n_letters"] == 2
    assert isinstance(report["words"][0]["text"], str)
    assert (out / "confusion.png").exists()
    video = out / "clips" / "hi-plain" / "video.avi"
    assert (out / "clips" / "hi-plain" / "tracked.npz").exists()
    library = fb.letter_library(_glove_skeleton(tiny_artifacts))
    printed = []
    text = fingerspell_source(str(video), tiny_artifacts, library=library, out=tmp_path / "letters.jsonl",
                              echo=printed.append)
    assert isinstance(text, str) and "".join(printed) == text
    records = [json.loads(line) for line in (tmp_path / "letters.jsonl").read_text().splitlines()]
    assert records[0]["type"] == "header"
    assert "".join(r["letter"] for r in records if r["type"] == "letter") == text.replace(" ", "")
    # Without a library in the folder: a typed error naming the command that builds it.
    with pytest.raises(art.MissingArtifactError, match="colorglove letter-library"):
        fingerspell_source(str(video), tmp_path / "empty", max_frames=1)


def _glove_skeleton(folder):
    from colorglove.runtime.glove import Glove

    return Glove.load(art.default_path(folder, "colorglove.glove")).skeleton


#: Letters the tiny database (40 shapes x 12 orientations, 64-bit codes) tracks half-way to a
#: neighbour.  With glove v1 (configs/glove_v1.json, transferred to the tiny 1,500-face mesh):
#: W comes out as U (9 of 10 frames); M, which came out between M and N with the random glove the
#: tiny preset used to design for itself, is now right.  The full database's figures are in the
#: benchmark report.
TINY_DATABASE_MISSES = {"W"}


def test_each_canonical_letter_rendered_and_tracked_is_recognized_as_itself(tmp_path, tiny_artifacts, tiny_config):
    """The whole chain on the tiny database: the letter library learns tracked exemplars from
    training strings (seeded apart, signed with transitions), then each static letter's
    canonical pose, held at its signing orientation (the database entry of that shape nearest
    it: the asl anchors put both in every database), is rendered, tracked and matched."""
    from collections import Counter

    import h5py

    from colorglove.pipeline.stages import synth
    from colorglove.runtime.glove import Glove
    from colorglove.runtime.rotations import rotvec_to_matrix
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import open_source

    glove = Glove.load(art.default_path(tiny_artifacts, "colorglove.glove"))
    words = fb.training_words(1, np.random.default_rng(7))
    assert sorted("".join(words)) == sorted("ABCDEFGHIJKLMNOPQRSTUVWXYZ")
    kp, labels = fb.tracked_exemplars(tiny_config, tiny_artifacts, words, tmp_path / "training", backgrounds=("plain",))
    assert kp.shape == (len(labels), 21, 3) and np.all(np.isfinite(kp))
    assert set(labels) <= set(lib.ASL_LETTERS) - lib.MOTION_LETTERS | {"rest"} and "rest" in labels
    library = fb.letter_library(glove.skeleton).with_exemplars(kp, labels)

    with h5py.File(art.default_path(tiny_artifacts, "colorglove.database_poses"), "r") as f:
        db = f["poses"][:]
    static = [x for x in sorted(lib.ASL_LETTERS) if x not in lib.MOTION_LETTERS]
    held = []
    for letter in static:
        same = np.flatnonzero(np.all(np.abs(db[:, 6:] - lib.ASL_LETTERS[letter]) < 1e-6, axis=1))
        signing = rotvec_to_matrix(lib.asl_global_rotation(letter))
        best = same[np.argmax(np.einsum("nij,ij->n", rotvec_to_matrix(db[same, 3:6]), signing))]
        held += [db[best]] * 10
    np.save(tmp_path / "letters.npy", np.stack(held))
    clip = synth.run(tiny_config, tiny_artifacts, tmp_path / "letters", background="plain",
                     poses_file=tmp_path / "letters.npy")
    tracker = Tracker.from_artifacts(tiny_artifacts)
    results = [tracker.process(frame) for _, _, frame in open_source(str(clip / "video.avi"))]
    wrong = {}
    for i, letter in enumerate(static):
        votes = Counter(library.match(r.keypoints_mm).letter for r in results[10 * i:10 * i + 10] if r.found)
        if not votes or votes.most_common(1)[0][0] != letter:
            wrong[letter] = dict(votes)
    assert set(wrong) <= TINY_DATABASE_MISSES, wrong


def test_prune_training_clips_deletes_only_stale_training_clips(tmp_path):
    for name in ("t00-abc-plain", "t00-abc-cluttered", "t01-old-plain", "t01-old-cluttered"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "video.avi").write_bytes(b"x")
    for name in ("t00-abc.npy", "t01-old.npy", "notes.txt", "t02-mine-extra"):
        (tmp_path / name).write_bytes(b"x")
    gone = fb.prune_training_clips(tmp_path, ["t00-ABC"])
    assert sorted(p.name for p in gone) == ["t01-old-cluttered", "t01-old-plain", "t01-old.npy"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "t00-abc-cluttered", "t00-abc-plain",
                                                         "t00-abc.npy", "t02-mine-extra"]
    assert fb.prune_training_clips(tmp_path / "absent", ["t00-abc"]) == []


def test_tracked_clips_depend_on_the_tracking_code_but_not_the_recognizer():
    from colorglove.runtime.stamps import module_closure

    closure = module_closure(fb.TRACKING_MODULES)
    assert "colorglove.runtime.tracker" in closure and "colorglove.runtime.ik_fast" in closure
    # Editing the recognizer, the overlay drawing or the live loop leaves tracked clips current.
    for name in ("colorglove.apps.fingerspell.recognizer", "colorglove.runtime.draw",
                 "colorglove.runtime.pipelined", "colorglove.runtime.track_loop"):
        assert name not in closure


def test_tracked_clip_stamp_ignores_docstring_edits_of_the_runtime_but_not_code_edits(tmp_path, monkeypatch):
    """On a copy of the real runtime package: a docstring/comment edit of a module the tracker
    imports leaves the tracked-clip stamp unchanged (no ten minutes of re-tracking), a code edit
    changes it."""
    from types import SimpleNamespace

    import colorglove
    from colorglove.runtime import stamps
    from colorglove.runtime.tracker import TrackerSettings

    real = Path(colorglove.__file__).parent
    root = tmp_path / "colorglove"
    shutil.copytree(real / "runtime", root / "runtime", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(real / "__init__.py", root / "__init__.py")
    monkeypatch.setattr(stamps, "_package_root", lambda: root)
    clip = tmp_path / "clip"
    clip.mkdir()
    stamps.write_stamp(clip, stamps.Stamp({"synth": {"fps": 30.0}}, {"glove": "ab"}, "synth code"))
    tracker = SimpleNamespace(settings=TrackerSettings())
    artifacts = tmp_path / "artifacts"  # empty: the artifacts' hashes are not what this test varies
    before = fb.tracked_stamp(artifacts, clip, tracker)

    normalize = root / "runtime" / "normalize.py"
    text = normalize.read_text()
    edited = text.replace('"""', '"""An edited docstring. ', 1) + "\n# a comment added at the end\n"
    normalize.write_text(edited)
    assert fb.tracked_stamp(artifacts, clip, tracker) == before
    normalize.write_text(edited + "_A_NEW_CONSTANT = 1\n")
    assert fb.tracked_stamp(artifacts, clip, tracker) != before
    normalize.write_text(text)
    assert fb.tracked_stamp(artifacts, clip, tracker) == before
    assert fb.tracked_stamp(artifacts, clip, SimpleNamespace(settings=TrackerSettings(ik=False))) != before
