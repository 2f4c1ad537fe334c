"""Configuration: defaults, named presets, command-line overrides, validation.

A configuration is a two-level mapping ``section -> key -> value``.  The
defaults below are the full preset; a preset file in ``configs/`` (TOML)
changes some of them; ``--set section.key=value`` on the command line changes
more.  ``resolve`` merges the three in that order and validates the result:
an unknown section or key, a value of the wrong type or one out of range is a
``ConfigError`` naming the key, the bad value and what is allowed.

The resolved configuration is stored (as JSON) inside every artifact, so a
file always says how it was made.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from colorglove.runtime.errors import ConfigError

#: The shipped presets: package data of ``colorglove`` (``configs/*.toml``), the same folder
#: in a source checkout and in an installed wheel.
PRESETS_PACKAGE = "colorglove"


def presets_dir() -> Path:
    """The folder of the shipped preset files."""
    return Path(str(resources.files(PRESETS_PACKAGE).joinpath("configs")))


@dataclass(frozen=True)
class Option:
    """One configuration key: its default, allowed range or choices, and meaning."""

    default: Any
    help: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None


# Every key the project knows.  Units are in the help text.
SCHEMA: dict[str, dict[str, Option]] = {
    "project": {
        "seed": Option(0, "master seed; every stage derives its own seed from it", 0, 2**31 - 1),
    },
    "hand": {
        "scale": Option(1.0, "global hand scale (1.0: 190 mm wrist to middle fingertip)", 0.5, 2.0),
        "mesh_faces": Option(4000, "target triangle count of the generated hand mesh", 500, 20000),
    },
    "glove": {
        "n_patches": Option(20, "number of glove patches", 2, 64),
        "n_colors": Option(10, "number of distinct glove colours (each used n_patches/n_colors times)", 2, 16),
        "min_same_color_gap_mm": Option(
            40.0, "smallest surface distance allowed between two patches of one colour, mm", 0.0, 500.0
        ),
        "max_tries": Option(5000, "random colour assignments tried before giving up", 1, 10_000_000),
    },
    "poses": {
        "n_collection": Option(18000, "finger configurations in the pose collection", 100, 1_000_000),
        "n_configs": Option(2000, "finger configurations selected by farthest-point sampling (K)", 1, 100_000),
        "n_orientations": Option(50, "global orientations per configuration", 1, 100_000),
        "n_database": Option(100_000, "database entries N (= n_configs x n_orientations, truncated)", 10, 10_000_000),
        "n_vertices": Option(500, "mesh vertices used by the pose distance during sampling", 10, 100_000),
        "anchors": Option(
            "asl", "shapes and orientations put in the database before farthest-point sampling "
            "(asl: the letters' canonical shapes, the relaxed hand and the signing orientations)",
            choices=("asl", "none"),
        ),
    },
    "render": {
        "size": Option(128, "side of the square label render before normalization, pixels", 40, 1024),
        "distance_mm": Option(550.0, "distance of the hand from the virtual camera, mm", 100.0, 5000.0),
        "workers": Option(2, "spawned render worker processes", 1, 64),
        "chunk": Option(500, "entries rendered and written per chunk (resume granularity)", 1, 100_000),
        "platform": Option("osmesa", "offscreen OpenGL platform", choices=("osmesa", "egl")),
    },
    "tiny": {
        "size": Option(40, "side of the tiny label image, pixels", 8, 128),
    },
    "codes": {
        "n_bits": Option(192, "bits per database code (multiple of 8)", 8, 1024),
        "n_pairs": Option(10_000, "GentleBoost training pairs", 10, 10_000_000),
        "positive_fraction": Option(0.5, "fraction of training pairs that are nearest neighbours", 0.0, 1.0),
        "feature_subsample": Option(0, "features scored per boosting round (0: all 16,000)", 0, 1_000_000),
        "pair_subset": Option(
            10_000, "database entries searched exhaustively for each training query's true neighbour", 10, 10_000_000
        ),
    },
    # [search] and [track] are the tracker's settings (colorglove.runtime.tracker.TrackerSettings):
    # the build stores them in tracker.h5 and Tracker.from_artifacts reads them from there.
    "search": {
        "shortlist": Option(300, "Hamming neighbours re-ranked with the exact image distance", 1, 100_000),
        "k": Option(10, "nearest neighbours blended", 1, 1000),
    },
    # [index]: how the Hamming shortlist is searched (colorglove.runtime.code_index; stage `index-codes`).
    "index": {
        "kind": Option("auto", "auto: the exact flat scan up to flat_max_entries, an inverted file (ivf) above; "
                       "or force flat / ivf", choices=("auto", "flat", "ivf")),
        "flat_max_entries": Option(
            250_000, "largest database the auto choice scans flat (exact; the scan costs ~0.6 ms per 100,000 "
            "192-bit codes on one shared core, docs/scale.md)", 1, 1_000_000_000),
        "nlist": Option(0, "inverted-file cells (0: 2 * sqrt(N) rounded to a power of two)", 0, 1_000_000),
        "target_recall": Option(
            0.99, "smallest recall of the exact Hamming shortlist the build accepts when it picks nprobe", 0.0, 1.0),
        "n_queries": Option(200, "perturbed database entries the build measures the recall on", 10, 100_000),
    },
    "synth": {
        "width": Option(640, "camera image width, pixels", 64, 4096),
        "height": Option(480, "camera image height, pixels", 48, 4096),
        "fps": Option(30.0, "frames per second", 1.0, 240.0),
        "seconds": Option(10.0, "length of each synthetic clip, s", 0.1, 3600.0),
        "training_seconds": Option(6.0, "length of each training clip the build calibrates colours and priors on, s", 0.1, 3600.0),
        "focal_mm": Option(4.0, "lens focal length, mm", 1.0, 50.0),
        "sensor_width_mm": Option(4.8, "sensor width, mm (1/3-inch webcam sensor)", 1.0, 50.0),
        "background": Option("plain", "background kind", choices=("plain", "cluttered", "image")),
    },
    "track": {
        "ik": Option(True, "refine the blended pose by inverse kinematics (`track --no-ik` overrides it)"),
        "smooth": Option(True, "add the temporal term to the inverse kinematics (`track --no-smooth` overrides it)"),
        "ik_iterations": Option(10, "Gauss-Newton iterations per frame", 0, 1000),
        "frontal_cone_deg": Option(
            0.0, "when the blended palm normal is within this many degrees of the line of sight, the IK keeps "
            "the rotation near the blend's (colorglove.runtime.frontal; 0: off)", 0.0, 90.0,
        ),
        "frontal_rotation_factor": Option(
            0.05, "the IK's rotation prior variances are multiplied by this at such a frontal palm", 1e-4, 1.0,
        ),
        "tilt_search_deg": Option(
            0.0, "start the IK from the blend tilted by -d, 0, +d degrees about the hand's x and y axes (nine "
            "starts) and keep the best fit (colorglove.runtime.tilt_search; 0: one start, the blend)", 0.0, 45.0,
        ),
        "tilt_cone_deg": Option(
            30.0, "the tilt search runs only when the blended palm normal is within this many degrees of the line "
            "of sight, where centroids see the tilt least (90: always)", 0.0, 90.0,
        ),
        "tilt_temporal_weight": Option(
            2.0, "in that choice, px of reprojection error worth 10 degrees of rotation from the previous frame", 0.0, 100.0,
        ),
        "tilt_start_iterations": Option(
            10, "without tilt_from_fit: Gauss-Newton iterations each tilted start of the blend runs before the "
            "choice (the chosen one goes on to ik_iterations)", 1, 1000,
        ),
        "tilt_fit_iterations": Option(
            1, "with tilt_from_fit: Gauss-Newton iterations each tilt of the blend's fit runs before the choice",
            1, 1000,
        ),
        "tilt_keep": Option(
            1, "how many of the tilted starts, the best after tilt_start_iterations, go on to ik_iterations "
            "before the final choice", 1, 9,
        ),
        "tilt_from_fit": Option(
            True, "tilt the blend's own fit (one full IK first) instead of the blend, each tilt then runs "
            "tilt_fit_iterations more (tilt_keep unused)",
        ),
        "label_refine_rounds": Option(
            0, "after the IK, refine the pose against the observed labels themselves: rounds of an ICP per "
            "colour between the mesh's rendered labels and the frame's (colorglove.runtime.refine_labels; 0: off)",
            0, 20,
        ),
        "label_refine_iterations": Option(
            2, "Gauss-Newton iterations of the label refinement per round (the pairs are re-found between rounds)",
            1, 100,
        ),
        "label_refine_weight": Option(
            24.0, "the label refinement's dense term, were every glove sample mismatched, weighs this many times "
            "the patch-centroid term (colorglove.runtime.refine_labels)", 0.01, 1000.0,
        ),
    },
    "fingerspell": {
        "training_repeats": Option(
            4, "times each letter is signed, rendered and tracked in the build so that the letter "
            "library learns how the tracker sees it (0: canonical shapes only)", 0, 100,
        ),
    },
    "fingerspell_real": {
        "fit_per_letter": Option(
            60, "real signers' frames (and J / Z motions) per letter and source fitted to the hand model for the "
            "letter model (0: authored letters only)", 0, 5000,
        ),
        "tracked_per_letter": Option(3, "of those, frames per letter and source rendered and tracked for the letter model (0: none)", 0, 1000),
        "hidden": Option(64, "hidden units of the letter model's MLP", 4, 1024),
        "vote_probability": Option(0.6, "a frame votes for its most probable letter when the letter model gives it at least this", 0.0, 1.0),
    },
}


def defaults() -> dict[str, dict[str, Any]]:
    """The default (full) configuration as a fresh nested dict."""
    return {section: {key: opt.default for key, opt in keys.items()} for section, keys in SCHEMA.items()}


def preset_path(preset: str) -> Path:
    """Resolve a preset name (``default``, ``small``) or a path to a TOML file."""
    path = Path(preset)
    # A file, never a folder: `-c large` run beside an artifacts folder named "large" is the preset.
    if path.suffix == ".toml" or path.is_file():
        if not path.is_file():
            raise ConfigError(f"config file {path} does not exist")
        return path
    candidate = presets_dir() / f"{preset}.toml"
    if not candidate.is_file():
        known = sorted(p.stem for p in presets_dir().glob("*.toml"))
        raise ConfigError(f"unknown preset {preset!r}; known presets: {', '.join(known) or 'none'}")
    return candidate


def load_preset(preset: str) -> dict[str, dict[str, Any]]:
    """Read a preset file as a nested dict (not yet merged or validated)."""
    path = preset_path(preset)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc
    except UnicodeDecodeError:  # a binary file: tomllib decodes UTF-8 before parsing
        raise ConfigError(f"config file {path} is not a text (UTF-8) TOML file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from None


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value``; the value is read as TOML (so 3, 2.5, true, "x")."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"override {text!r} is not of the form section.key=value")
    name, raw = text.split("=", 1)
    section, key = name.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word such as egl is taken as a string
    return section, key, value


def _check(section: str, key: str, value: Any) -> Any:
    if section not in SCHEMA:
        raise ConfigError(f"unknown config section {section!r}; known: {', '.join(SCHEMA)}")
    if key not in SCHEMA[section]:
        raise ConfigError(
            f"unknown config key {section}.{key}; known keys of [{section}]: {', '.join(SCHEMA[section])}"
        )
    opt = SCHEMA[section][key]
    want = type(opt.default)
    name = f"{section}.{key}"
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if want is bool and not isinstance(value, bool) or want is not bool and isinstance(value, bool):
        raise ConfigError(f"{name} must be {want.__name__}, got {value!r}")
    if not isinstance(value, want):
        raise ConfigError(f"{name} must be {want.__name__}, got {type(value).__name__} {value!r}")
    if opt.choices is not None and value not in opt.choices:
        raise ConfigError(f"{name} must be one of {', '.join(opt.choices)}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):  # NaN passes every < and > test
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if opt.low is not None and value < opt.low or opt.high is not None and value > opt.high:
        raise ConfigError(f"{name} = {value!r} is out of range [{opt.low}, {opt.high}]")
    return value


def resolve(preset: str | None = "default", overrides: list[str] | None = None) -> Config:
    """Defaults, then the preset, then ``section.key=value`` overrides; validated."""
    merged = defaults()
    layers: list[tuple[str, str, Any]] = []
    if preset:
        for section, keys in load_preset(preset).items():
            if not isinstance(keys, dict):
                raise ConfigError(f"config entry {section!r} must be a [section] table")
            layers += [(section, key, value) for key, value in keys.items()]
    layers += [parse_override(text) for text in overrides or []]
    for section, key, value in layers:
        merged.setdefault(section, {})
        merged[section][key] = _check(section, key, value)
    cfg = Config(merged, preset=str(preset or "default"))
    cfg.validate()
    return cfg


class Config:
    """A resolved, validated configuration: ``cfg["poses"]["n_database"]`` or ``cfg.get("poses.n_database")``."""

    def __init__(self, values: dict[str, dict[str, Any]], preset: str = "default"):
        self._values = copy.deepcopy(values)
        self.preset = preset

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self._values[section]

    def __contains__(self, section: object) -> bool:
        return section in self._values

    def get(self, name: str) -> Any:
        section, key = name.split(".", 1)
        return self._values[section][key]

    def section(self, *names: str) -> dict[str, dict[str, Any]]:
        """A copy of some sections: what a stage depends on, to decide whether it is current."""
        return {n: copy.deepcopy(self._values[n]) for n in names}

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return copy.deepcopy(self._values)

    def to_json(self) -> str:
        return json.dumps(self._values, sort_keys=True)

    def validate(self) -> None:
        """Checks across keys."""
        g = self._values["glove"]
        if g["n_patches"] % g["n_colors"]:
            raise ConfigError(
                f"glove.n_patches ({g['n_patches']}) must be a multiple of glove.n_colors ({g['n_colors']})"
            )
        if self._values["codes"]["n_bits"] % 8:
            raise ConfigError(f"codes.n_bits must be a multiple of 8, got {self._values['codes']['n_bits']}")
        p = self._values["poses"]
        if p["n_configs"] * p["n_orientations"] < p["n_database"]:
            raise ConfigError(
                f"poses.n_configs x poses.n_orientations ({p['n_configs']} x {p['n_orientations']}) "
                f"is smaller than poses.n_database ({p['n_database']})"
            )
        if p["n_configs"] > p["n_collection"]:
            raise ConfigError(
                f"poses.n_configs ({p['n_configs']}) exceeds poses.n_collection ({p['n_collection']})"
            )

    def __repr__(self) -> str:
        return f"Config(preset={self.preset!r})"


def seed_for(cfg: Config, stage: str) -> int:
    """A stage's own seed, derived from the master seed and the stage name (stable across runs)."""
    import zlib

    return (cfg["project"]["seed"] * 1_000_003 + zlib.crc32(stage.encode())) % (2**31 - 1)
