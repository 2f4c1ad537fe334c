"""The one output schema: what every JSON and JSONL file, stream and API result holds.

This module is the only place that turns tracking results into JSON.  The
track JSONL (``colorglove track``), the synthetic clips' ``truth.jsonl``
(``colorglove synth``), the streams and ``colorglove.solutions.hands`` all
use the field names below; ``output.schema.json`` next to this file is the
machine-readable version (shipped as package data, see ``schema()``), and
``docs/output.md`` the documentation.

A JSONL file is one ``header_record`` followed by one ``frame_record`` per
frame (or, for finger spelling, letter and word-break records).  Every value
is valid JSON: a number that is not finite is written as ``null``
(``dumps`` refuses NaN rather than writing it).

Units and frames: ``keypoints_mm`` (21, 3) millimetres, camera frame
(OpenCV: x right, y down, z forward, origin at the optical centre);
``keypoints_px`` (21, 2) pixels, OpenCV convention (the centre of pixel
(0, 0) is (0, 0)); ``pose`` (26,) in the ``colorglove.runtime.hand``
layout (translation mm, camera frame; axis-angle radians; finger angles
radians); ``timestamp_s`` seconds from the first frame of the source.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from colorglove import __version__

#: Bumped whenever a field changes meaning or is removed (adding an optional field keeps it).
FORMAT_VERSION = 1
#: The ``format`` of each kind of JSONL file.
FORMATS = ("colorglove.track", "colorglove.truth", "colorglove.fingerspell")

#: The 21 keypoints in MediaPipe Hands order and with MediaPipe's names (``HandLandmark``).
KEYPOINT_NAMES = (
    "WRIST",
    "THUMB_CMC", "THUMB_MCP", "THUMB_IP", "THUMB_TIP",
    "INDEX_FINGER_MCP", "INDEX_FINGER_PIP", "INDEX_FINGER_DIP", "INDEX_FINGER_TIP",
    "MIDDLE_FINGER_MCP", "MIDDLE_FINGER_PIP", "MIDDLE_FINGER_DIP", "MIDDLE_FINGER_TIP",
    "RING_FINGER_MCP", "RING_FINGER_PIP", "RING_FINGER_DIP", "RING_FINGER_TIP",
    "PINKY_MCP", "PINKY_PIP", "PINKY_DIP", "PINKY_TIP",
)
#: The 26 pose parameters (``colorglove.runtime.hand`` layout).
POSE_NAMES = (
    "translation_x", "translation_y", "translation_z",
    "rotation_x", "rotation_y", "rotation_z",
    *(f"{finger}_{dof}" for finger in ("thumb", "index", "middle", "ring", "little")
      for dof in (("cmc_flexion", "cmc_abduction", "mcp_flexion", "ip_flexion") if finger == "thumb"
                  else ("mcp_flexion", "mcp_abduction", "pip_flexion", "dip_flexion"))),
)
UNITS = {
    "timestamp_s": "s",
    "pose": "translation mm (camera frame), rotation axis-angle rad, finger angles rad",
    "keypoints_mm": "mm",
    "keypoints_px": "px",
    "reprojection_px": "px",
    "timings_ms": "ms",
    "confidence": "probability in [0, 1]",
}
COORDINATE_FRAME = {
    "keypoints_mm": "camera frame (OpenCV): x right, y down, z forward from the camera, origin at the optical centre",
    "keypoints_px": "image pixels (OpenCV): u right, v down, the centre of pixel (0, 0) at (0, 0)",
    "pose": "colorglove.runtime.hand layout: rotates and moves the hand frame (origin at the wrist, +y to the "
            "middle finger's MCP, +x to the thumb side, +z out of the palm) into the camera frame",
}
#: The glove is a right-hand glove.
HANDEDNESS = "Right"

def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays turned into Python values and non-finite floats into None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def dumps(record: dict, **kwargs: Any) -> str:
    """One record as JSON text; NaN and infinities become null (never the non-JSON ``NaN``)."""
    return json.dumps(jsonable(record), allow_nan=False, **kwargs)


def _rounded(a: np.ndarray | None, decimals: int) -> list | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        return None
    return np.round(a, decimals).tolist()


def _number(v: float | None, decimals: int) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else round(float(v), decimals)


def header_record(camera, *, fmt: str = "colorglove.track", source: str | None = None, fps: float | None = None,
                  **extra: Any) -> dict:
    """The first record of a JSONL file: format, version, camera, names, units and frames.

    camera: a ``colorglove.runtime.camera.Camera`` (the intrinsics the pixels and millimetres refer to).
    fmt: one of ``FORMATS``.  extra: further header fields (JSON-able).
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}")
    cam = {"width": int(camera.width), "height": int(camera.height), "fx": float(camera.fx), "fy": float(camera.fy),
           "cx": float(camera.cx), "cy": float(camera.cy),
           "distortion": [float(v) for v in np.asarray(camera.distortion, dtype=np.float64).ravel()]}
    rec = {
        "type": "header", "format": fmt, "format_version": FORMAT_VERSION, "producer": f"colorglove {__version__}",
        "source": None if source is None else str(source), "fps": _number(fps, 6),
        "camera": cam, "image_size": [cam["width"], cam["height"]],
        "handedness": HANDEDNESS, "keypoint_names": list(KEYPOINT_NAMES), "pose_names": list(POSE_NAMES),
        "units": dict(UNITS), "coordinate_frame": dict(COORDINATE_FRAME),
    }
    rec.update(jsonable(extra))
    return rec


def pose_fields(pose: np.ndarray | None, keypoints_mm: np.ndarray | None, keypoints_px: np.ndarray | None) -> dict:
    """The pose part of a frame record (null for a frame without a hand)."""
    return {"pose": _rounded(pose, 6), "keypoints_mm": _rounded(keypoints_mm, 3),
            "keypoints_px": _rounded(keypoints_px, 3)}


def frame_record(index: int, timestamp_s: float, result, **extra: Any) -> dict:
    """One frame of a ``TrackResult`` (``colorglove.runtime.tracker``) as the schema's frame record.

    Every key is present in every record; a frame without a hand has ``found`` false and null
    pose, keypoints and reprojection.  extra: further fields (e.g. ``letter`` in a stream).
    """
    found = bool(result.found)
    rec = {"type": "frame", "index": int(index), "timestamp_s": round(float(timestamp_s), 6), "found": found,
           "confidence": _number(getattr(result, "confidence", None), 4)}
    rec.update(pose_fields(result.pose if found else None, result.keypoints_mm if found else None,
                           result.keypoints_px if found else None))
    rec["reprojection_px"] = _number(result.reprojection_px, 4) if found else None
    rec["n_correspondences"] = int(result.n_correspondences) if found else 0
    rec["timings_ms"] = {k: _number(v, 3) for k, v in result.timings_ms.items()}
    rec.update(jsonable(extra))
    return rec


def is_header(record: dict) -> bool:
    """True for a header record (readers skip it when they want frames only)."""
    return record.get("type") == "header"


def read_jsonl(path) -> tuple[dict | None, list[dict]]:
    """(header or None, the other records) of a JSONL file in this schema (or an older headerless one)."""
    header, records = None, []
    with open(path) as f:
        for line in f:
            if not line.strip():
                continue
            rec = json.loads(line)
            if is_header(rec) and header is None:
                header = rec
            else:
                records.append(rec)
    return header, records


@lru_cache(maxsize=1)
def schema() -> dict:
    """The JSON Schema (draft 2020-12) of every record and file (``output.schema.json``, package data)."""
    text = resources.files("colorglove.runtime").joinpath("output.schema.json").read_text()
    return json.loads(text)


def validator(definition: str):
    """A ``jsonschema`` validator of one definition of the schema (``header``, ``frame``, ``letter``,
    ``word_break``, ``record``, ``accuracy``, ``clip_meta``).  Needs the ``jsonschema`` package (dev extra)."""
    import jsonschema

    s = schema()
    if definition not in s["$defs"]:
        raise ValueError(f"no definition {definition!r} in the schema; known: {', '.join(s['$defs'])}")
    sub = {"$schema": s["$schema"], "$defs": s["$defs"], "$ref": f"#/$defs/{definition}"}
    return jsonschema.Draft202012Validator(sub)
