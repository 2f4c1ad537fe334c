"""MediaPipe Hands on a video, for the bench's ``peer`` section: a standalone script.

It runs in its own virtual environment (``make peer-setup``: ``.venv-peer`` with
``mediapipe==0.10.21``, which needs numpy < 2 and protobuf < 5, so it cannot share the project's),
started as ``.venv-peer/bin/python mediapipe_runner.py --model 0|1 --core N``.  It therefore imports
nothing of colorglove: only the standard library, numpy, OpenCV and mediapipe.

Protocol: one JSON object per line.  The runner first writes ``{"ready": true, "mediapipe": VERSION,
...}`` (or ``{"ready": false, "reason": ...}`` and exits 3 when mediapipe cannot be imported), then
answers each request read from stdin:

- ``{"cmd": "clip", "video": PATH}``: track the clip from its first frame with a fresh
  ``mp.solutions.hands.Hands`` in tracking (video) mode; answers ``{"frames": [{"ms", "found",
  "keypoints_mm", "handedness", "score"}, ...], "rss_mb", "hwm_mb"}``.  ``ms``: wall time of the
  frame including decode and the BGR to RGB conversion MediaPipe needs.
- ``{"cmd": "loop", "videos": [PATH, ...], "frames": N}``: track N frames with one ``Hands`` (the
  clips one after the other, replayed as often as needed); answers ``{"frames": N, "rss_mb", "hwm_mb"}``.
- ``{"cmd": "quit"}``.

Poses come back in colorglove's keypoint layout (``to_colorglove``): MediaPipe's world landmarks
(metres, hand-centred, image axes x right, y down, z away from the camera) in millimetres,
in our joint order, the handedness of the hand itself.  The process pins itself to core N before
importing anything heavy, so every thread MediaPipe starts shares that core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

#: Our keypoint index of each MediaPipe landmark (colorglove.runtime.hand_layout.Keypoint follows
#: MediaPipe's order: wrist, then thumb CMC..tip, index MCP..tip, middle, ring, little).  Kept as an
#: explicit table so that a change on either side shows up in tests/pipeline/test_peer.py.
MP_TO_OURS = tuple(range(21))
#: MediaPipe assumes a mirrored (selfie) image: on an unmirrored image it names each hand the other.
OTHER_HAND = {"Left": "Right", "Right": "Left"}


def to_colorglove(world_m, label: str | None, *, mirrored: bool):
    """One MediaPipe result in colorglove's layout.

    world_m: (21, 3) MediaPipe world landmarks, metres, origin near the hand's centre, axes those
    of the (possibly mirrored) image.  label: MediaPipe's handedness ("Left" / "Right").
    mirrored: the image MediaPipe saw was flipped left-right.
    Returns ((21, 3) float64 mm in our joint order and the unmirrored camera's axes, the hand's
    handedness as a person would name it).
    """
    import numpy as np

    w = np.asarray(world_m, dtype=np.float64)
    if w.shape != (21, 3):
        raise ValueError(f"expected (21, 3) world landmarks, got {w.shape}")
    out = np.empty_like(w)
    out[list(MP_TO_OURS)] = w * 1000.0
    if mirrored:
        out[:, 0] = -out[:, 0]  # back to the camera's own x axis
    # Unmirrored, MediaPipe's label is the other hand; mirrored, its label is right.
    hand = label if mirrored else OTHER_HAND.get(label or "", label)
    return out, hand


def status_mb(key: str) -> float | None:
    """VmRSS / VmHWM of this process, MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    return None


def _frames(video: str):
    import cv2

    cap = cv2.VideoCapture(video)
    if not cap.isOpened():
        raise ValueError(f"cannot open {video}")
    try:
        while True:
            t0 = time.perf_counter()
            ok, frame = cap.read()
            if not ok:
                return
            yield t0, frame
    finally:
        cap.release()


def _hands(mp, model: int):
    return mp.solutions.hands.Hands(static_image_mode=False, max_num_hands=1, model_complexity=model,
                                    min_detection_confidence=0.5, min_tracking_confidence=0.5)


def _process(hands, frame, mirror: bool):
    import cv2

    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    if mirror:
        rgb = cv2.flip(rgb, 1)
    return hands.process(rgb)


def run_clip(mp, model: int, video: str, mirror: bool) -> dict:
    rows = []
    with _hands(mp, model) as hands:
        for t0, frame in _frames(video):
            res = _process(hands, frame, mirror)
            ms = (time.perf_counter() - t0) * 1e3
            row = {"ms": ms, "found": False, "keypoints_mm": None, "handedness": None, "score": None}
            if res.multi_hand_world_landmarks:
                lm = res.multi_hand_world_landmarks[0].landmark
                cls = res.multi_handedness[0].classification[0]
                kp, hand = to_colorglove([(p.x, p.y, p.z) for p in lm], cls.label, mirrored=mirror)
                row.update(found=True, keypoints_mm=kp.tolist(), handedness=hand, score=float(cls.score))
            rows.append(row)
    return {"frames": rows, "rss_mb": status_mb("VmRSS"), "hwm_mb": status_mb("VmHWM"),
            "rss_anon_mb": status_mb("RssAnon"), "rss_file_mb": status_mb("RssFile")}


def run_loop(mp, model: int, videos: list[str], n: int, mirror: bool) -> dict:
    done = 0
    with _hands(mp, model) as hands:
        while done < n:
            before = done
            for video in videos:
                for _, frame in _frames(video):
                    _process(hands, frame, mirror)
                    done += 1
                    if done >= n:
                        break
                if done >= n:
                    break
            if done == before:
                raise ValueError(f"{videos} have no frames")
    return {"frames": done, "rss_mb": status_mb("VmRSS"), "hwm_mb": status_mb("VmHWM"),
            "rss_anon_mb": status_mb("RssAnon"), "rss_file_mb": status_mb("RssFile")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=int, choices=(0, 1), required=True, help="model_complexity: 0 lite, 1 full")
    ap.add_argument("--core", type=int, default=None, help="pin this process (and its threads) to this core")
    ap.add_argument("--mirror", action="store_true", help="flip each frame left-right before MediaPipe sees it")
    args = ap.parse_args(argv)
    if args.core is not None:
        os.sched_setaffinity(0, {args.core})
    # The protocol owns the real stdout; anything a library prints goes to stderr instead.
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)

    def say(obj: dict) -> None:
        proto.write(json.dumps(obj, allow_nan=False) + "\n")
        proto.flush()

    try:
        import mediapipe as mp
    except Exception as exc:  # any failure to load is the answer, not a crash
        say({"ready": False, "reason": f"cannot import mediapipe: {type(exc).__name__}: {exc}"})
        return 3
    say({"ready": True, "mediapipe": getattr(mp, "__version__", None), "model": args.model,
         "mirror": args.mirror, "rss_mb": status_mb("VmRSS")})
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        try:
            if req["cmd"] == "quit":
                return 0
            if req["cmd"] == "clip":
                say(run_clip(mp, args.model, req["video"], args.mirror))
            elif req["cmd"] == "loop":
                say(run_loop(mp, args.model, list(req["videos"]), int(req["frames"]), args.mirror))
            else:
                say({"error": f"unknown command {req['cmd']!r}"})
        except Exception as exc:  # reported to the bench, which records it
            say({"error": f"{type(exc).__name__}: {exc}"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
