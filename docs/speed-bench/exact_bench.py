"""Dump every per-frame output the exactness of a speed-up is judged on, for one code tree, on the
bench's clips at 100k; or compare two dumps bit for bit.

Usage:
  PYTHONPATH=<tree> python exact_bench.py OUT.npz [--artifacts DIR] [--clip-dir DIR] [--clips a,b]
  (PYTHONPATH unset and a working folder that is not a source tree: main's editable install)
  python exact_bench.py --compare A.npz B.npz

Per frame: a CRC-32 of the whole frame's labels, the tiny image, the crop's floats, every blob (colour, centroid), the neighbours and their
distances, the blend, the pose, the keypoints (mm and px), the confidence, its features and found.
"""

import argparse
import sys
import zlib
from pathlib import Path

import numpy as np

KEYS = ("labels_crc32", "tiny", "crop", "blobs", "neighbours", "distances", "pose_nn", "pose", "keypoints", "keypoints_px",
        "confidence", "features", "found")


def compare(path_a: str, path_b: str) -> int:
    r, o = np.load(path_a), np.load(path_b)
    bad = 0
    for k in KEYS:
        x, y = r[k], o[k]
        floats = x.dtype.kind == "f"
        same = x.shape == y.shape and np.array_equal(x, y, equal_nan=floats)
        n_diff = -1
        if x.shape == y.shape:
            equal = (x == y) | (np.isnan(x) & np.isnan(y)) if floats else x == y
            n_diff = int((~equal).reshape(len(x), -1).any(axis=1).sum())
        print(f"{k:13s} {'identical' if same else 'DIFFERENT'} ({n_diff} of {len(x)} frames differ)")
        bad += not same
    print("EXACT (bit for bit)" if not bad else "DIFFERENT")
    return 1 if bad else 0


def dump(out: str, artifacts: str, clip_dir: str, clips: list[str]) -> None:
    import colorglove
    from colorglove.runtime.tracker import Tracker
    from colorglove.runtime.video import read_video

    print("colorglove from", colorglove.__file__, file=sys.stderr)
    t = Tracker.from_artifacts(artifacts)
    rows = {k: [] for k in KEYS}
    shapes = {"pose_nn": (26,), "pose": (26,), "keypoints": (21, 3), "keypoints_px": (21, 2), "features": (7,)}
    for clip in clips:
        t.reset()
        for f in read_video(Path(clip_dir) / clip / "video.avi"):
            p = t.prepare(f)
            r = t.estimate(p)
            rows["labels_crc32"].append(zlib.crc32(np.ascontiguousarray(p.labels).tobytes()))
            rows["tiny"].append(p.tiny if p.tiny is not None else np.full((40, 40), 255, np.uint8))
            rows["crop"].append(p.crop.as_array() if p.crop is not None else np.full(4, np.nan))
            blobs = np.full((20, 3), np.nan)
            for i, (c, xy) in enumerate(p.blobs or []):
                blobs[i] = (c, xy[0], xy[1])
            rows["blobs"].append(blobs)
            nb, ds = np.full(10, -1), np.full(10, np.nan)
            if r.neighbours is not None:
                nb[: len(r.neighbours)] = r.neighbours
                ds[: len(r.neighbours)] = r.neighbour_distances
            rows["neighbours"].append(nb)
            rows["distances"].append(ds)
            values = {"pose_nn": r.pose_nn, "pose": r.pose, "keypoints": r.keypoints_mm,
                      "keypoints_px": r.keypoints_px, "features": r.confidence_features}
            for k, v in values.items():
                rows[k].append(np.asarray(v, float) if v is not None else np.full(shapes[k], np.nan))
            rows["confidence"].append(r.confidence)
            rows["found"].append(r.found)
    np.savez(out, **{k: np.array(v) for k, v in rows.items()})
    print(len(rows["found"]), "frames;", int(np.sum(rows["found"])), "found", file=sys.stderr)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?")
    ap.add_argument("--compare", nargs=2)
    ap.add_argument("--clips", default="medley,medley-cluttered,free-cluttered,alphabet")
    ap.add_argument("--artifacts", default="/work/main/artifacts")
    ap.add_argument("--clip-dir", default="/work/main/bench-out/default/clips", help="the bench's clips folder")
    a = ap.parse_args()
    if a.compare:
        sys.exit(compare(*a.compare))
    dump(a.out, a.artifacts, a.clip_dir, a.clips.split(","))
