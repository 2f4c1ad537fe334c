"""Colour calibration: hand-labelled images -> Gaussian mixtures -> lookup table.

docs/method.md section 3 step 2.  One Gaussian mixture per glove colour (3 components)
and one for the background (more components: backgrounds are diverse), all
in the Chong colour space (``colorglove.runtime.colorspace``), trained on
bilateral-filtered pixels (the same filter the tracker applies).  Scoring
every camera pixel with 11 mixtures costs ~1 s per frame, so the models are
baked into a ``colorglove.runtime.normalize.ColorTable`` (a 64^3 BGR lookup table, ~2 ms
per frame) with ``bake_table``.

Label masks
-----------
``(H, W) uint8``: 0 = background, 1..10 = glove colours (``N_COLORS``), the
same labels as everywhere else.  Users label their own frames in an image
editor; ``read_label_png`` / ``write_label_png`` define the file format:

- **Palette ("indexed") PNG, preferred.**  The stored pixel *indices* are the
  labels (0 background, 1..10 glove colours); the palette is only for
  display.  ``write_label_png`` writes index 0 as black and indices 1..10 in
  the glove colours (``DEFAULT_LABEL_PALETTE_RGB`` unless a palette is given),
  so a mask opened in an editor looks like the glove.  Paint with the pencil
  (no antialiasing) in "indexed" mode.
- **Grayscale PNG** (8- or 16-bit): pixel values are the labels, 0..10.
- **RGB or RGBA PNG**: each pixel must be black (background) or one of the
  10 palette colours passed as ``palette_rgb`` (RGB order, row ``i`` =
  label ``i + 1``), within ``tolerance`` code values per channel; any other
  colour is an error (antialiased strokes create such colours).  Fully
  transparent pixels (alpha 0) are background.

Training pixels near label boundaries are unreliable (the bilateral filter,
the camera's demosaicing and blur mix neighbouring colours there, and hand
labels are imprecise by a pixel or two), so each class's mask is eroded by
``erode_px`` pixels (3x3 square structuring element) before sampling; the
evaluation uses every pixel unless ``ignore_border_px`` is set.

This module is on the pipeline floor (scikit-learn, Pillow allowed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from sklearn.mixture import GaussianMixture

from colorglove.runtime.colorspace import bgr_to_chong
from colorglove.runtime.errors import InputError
from colorglove.runtime.normalize import (
    BACKGROUND,
    N_COLORS,
    N_LABELS,
    TABLE_BINS,
    ColorTable,
    bilateral,
)

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

#: Mixture components per glove colour (docs/method.md: three).
COLOR_COMPONENTS = 3
#: Mixture components for the background (diverse: walls, skin, clothes).
BACKGROUND_COMPONENTS = 8
#: Training pixels sampled per class (bounds EM cost; ~1 s per 20k pixels).
MAX_PIXELS_PER_CLASS = 20_000
#: Boundary pixels dropped from each class mask before training (pixels).  0: keep
#: them.  Measured on synthetic MJPG footage (4:2:0 chroma blurs every colour edge
#: by ~2 px): eroding by 2 px trained the glove mixtures on patch interiors only,
#: so edge pixels fell to background and the hand came out thinner than in the
#: database renders (held-out glove-pixel accuracy 0.74, crops ~10% small, i.e.
#: depth ~10% too far); without erosion glove-pixel accuracy rose to 0.82 at a
#: background false-positive rate of 0.08% (scattered pixels the crop ignores).
ERODE_PX = 0
#: Fewest training pixels a class may have after erosion.
MIN_PIXELS_PER_CLASS = 50
#: Added to each mixture covariance diagonal (Chong units squared): keeps
#: near-constant synthetic or saturated classes from collapsing to a spike.
REG_COVAR = 1e-2
#: Points per scoring call (bounds memory of score_samples).
SCORE_CHUNK = 1 << 16


def _hue_palette(n: int) -> np.ndarray:
    """n fully saturated, full-value colours at evenly spaced hues, (n, 3) uint8 RGB."""
    hsv = np.zeros((1, n, 3), dtype=np.uint8)
    hsv[0, :, 0] = np.round(np.arange(n) * 180.0 / n).astype(np.uint8)  # OpenCV hue: 0..179
    hsv[0, :, 1:] = 255
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


#: Display colours of labels 1..10 in label PNGs, (10, 3) uint8 RGB: hues
#: every 36 degrees, fully saturated.  Pass the real glove's palette when
#: reading RGB masks painted in its colours.
DEFAULT_LABEL_PALETTE_RGB = _hue_palette(N_COLORS)


class CalibrationError(InputError):
    """Bad calibration input (the message names the value)."""


# ---------------------------------------------------------------------------
# Models
# ---------------------------------------------------------------------------


@dataclass
class ColorModels:
    """One Gaussian mixture per label, in Chong space, with class priors.

    mixtures: ``N_LABELS`` fitted ``GaussianMixture``; index = label (0 background).
    log_priors: (N_LABELS,) float64, log of each class's share of the
        (eroded) training pixels.
    """

    mixtures: list[GaussianMixture]
    log_priors: np.ndarray
    n_training_pixels: np.ndarray = field(default_factory=lambda: np.zeros(N_LABELS, dtype=np.int64))

    def score(self, chong: np.ndarray) -> np.ndarray:
        """Class log-likelihoods plus log priors.

        chong: (M, 3) float, Chong coordinates.
        Returns: (M, N_LABELS) float64, column 0 background.
        """
        chong = np.asarray(chong, dtype=np.float64)
        if chong.ndim != 2 or chong.shape[1] != 3:
            raise CalibrationError(f"expected (M, 3) Chong coordinates, got shape {chong.shape}")
        scores = np.empty((len(chong), N_LABELS), dtype=np.float64)
        for start in range(0, len(chong), SCORE_CHUNK):
            block = chong[start : start + SCORE_CHUNK]
            for label, mixture in enumerate(self.mixtures):
                scores[start : start + SCORE_CHUNK, label] = mixture.score_samples(block)
        return scores + self.log_priors[None, :]

    def classify_bgr(self, image_bgr: np.ndarray) -> np.ndarray:
        """Direct (slow) per-pixel classification, the reference for the table.

        image_bgr: (H, W, 3) uint8 BGR, already filtered if the table's input is.
        Returns: (H, W) uint8 labels.
        """
        chong = bgr_to_chong(image_bgr).reshape(-1, 3)
        return np.argmax(self.score(chong), axis=1).astype(np.uint8).reshape(image_bgr.shape[:2])


#: A mask value that trains nothing (pixels whose label is unknown: see calibrate_video).
IGNORE_LABEL = 255


def _check_pairs(images_bgr: Sequence[np.ndarray], label_masks: Sequence[np.ndarray], *,
                 allow_ignore: bool = False) -> None:
    if len(images_bgr) != len(label_masks):
        raise CalibrationError(f"got {len(images_bgr)} images but {len(label_masks)} label masks")
    if len(images_bgr) == 0:
        raise CalibrationError("need at least one labelled image")
    for index, (image, mask) in enumerate(zip(images_bgr, label_masks, strict=True)):
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise CalibrationError(
                f"image {index}: expected an HxWx3 uint8 BGR image, got shape {image.shape} dtype {image.dtype}"
            )
        if mask.dtype != np.uint8 or mask.shape != image.shape[:2]:
            raise CalibrationError(
                f"mask {index}: expected {image.shape[:2]} uint8 labels, got shape {mask.shape} dtype {mask.dtype}"
            )
        top = int(mask[mask != IGNORE_LABEL].max(initial=0)) if allow_ignore else int(mask.max())
        if top > N_COLORS:
            raise CalibrationError(f"mask {index}: labels must be 0..{N_COLORS}, found {top}")


def fit_color_models(
    images_bgr: Sequence[np.ndarray],
    label_masks: Sequence[np.ndarray],
    *,
    n_components: int = COLOR_COMPONENTS,
    n_background_components: int = BACKGROUND_COMPONENTS,
    random_state: int = 0,
    max_pixels_per_class: int = MAX_PIXELS_PER_CLASS,
    erode_px: int = ERODE_PX,
    filter: bool = True,  # noqa: A002 - mirrors colorglove.runtime.normalize.frame_to_tiny
) -> ColorModels:
    """Fit one Gaussian mixture per glove colour and one for the background.

    images_bgr: list of (H, W, 3) uint8 BGR camera frames (unfiltered).
    label_masks: list of (H, W) uint8 labels, 0 background, 1..10 glove colours
        (``IGNORE_LABEL``: not trained on).
    n_components: components per glove colour.
    n_background_components: components of the background mixture.
    random_state: seeds pixel subsampling and EM initialisation.
    max_pixels_per_class: training pixels sampled per class (uniformly).
    erode_px: pixels removed from every class mask's boundary before sampling.
    filter: bilateral-filter the images first (as the tracker does).
    Returns: fitted ``ColorModels``.
    Raises: ``CalibrationError`` if a class has fewer than
        ``MIN_PIXELS_PER_CLASS`` pixels left after erosion.
    """
    _check_pairs(images_bgr, label_masks, allow_ignore=True)
    rng = np.random.default_rng(random_state)
    kernel = np.ones((3, 3), dtype=np.uint8)
    per_class: list[list[np.ndarray]] = [[] for _ in range(N_LABELS)]
    counts = np.zeros(N_LABELS, dtype=np.int64)
    for image, mask in zip(images_bgr, label_masks, strict=True):
        work = bilateral(image) if filter else image
        chong = bgr_to_chong(work)
        for label in range(N_LABELS):
            class_mask = (mask == label).astype(np.uint8)
            if erode_px > 0:
                class_mask = cv2.erode(class_mask, kernel, iterations=erode_px, borderType=cv2.BORDER_REPLICATE)
            pixels = chong[class_mask.astype(bool)]
            counts[label] += len(pixels)
            if len(pixels) > max_pixels_per_class:  # bound memory before pooling
                pixels = pixels[rng.choice(len(pixels), max_pixels_per_class, replace=False)]
            per_class[label].append(pixels)
    for label in range(N_LABELS):
        if counts[label] < MIN_PIXELS_PER_CLASS:
            raise CalibrationError(
                f"label {label}: only {counts[label]} training pixels after eroding by {erode_px} px "
                f"(need {MIN_PIXELS_PER_CLASS}); label more of it or lower erode_px"
            )
    mixtures = []
    for label in range(N_LABELS):
        pixels = np.concatenate(per_class[label])
        if len(pixels) > max_pixels_per_class:
            pixels = pixels[rng.choice(len(pixels), max_pixels_per_class, replace=False)]
        components = n_background_components if label == BACKGROUND else n_components
        mixture = GaussianMixture(
            n_components=min(components, len(pixels)),
            covariance_type="full",
            reg_covar=REG_COVAR,
            max_iter=200,
            random_state=random_state,
        )
        mixtures.append(mixture.fit(pixels.astype(np.float64)))
    log_priors = np.log(counts / counts.sum())
    return ColorModels(mixtures=mixtures, log_priors=log_priors, n_training_pixels=counts)


def bake_table(models: ColorModels, bins: int = TABLE_BINS) -> ColorTable:
    """Evaluate the models at every cell of a (bins, bins, bins) BGR table."""
    return ColorTable.from_scorer(models.score, bins=bins)


# ---------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------


def evaluate(
    table: ColorTable,
    images_bgr: Sequence[np.ndarray],
    label_masks: Sequence[np.ndarray],
    *,
    filter: bool = True,  # noqa: A002
    ignore_border_px: int = 0,
) -> dict:
    """Score a table against held-out labelled images.

    ignore_border_px: exclude pixels within this many pixels of a label
        boundary (0 = score every pixel).
    Returns: dict with
        ``per_pixel_accuracy``: float, fraction of scored pixels labelled right;
        ``glove_pixel_accuracy``: float, same over pixels whose truth is a glove colour;
        ``per_class_recall``: {label: float or nan if absent}, for labels 0..10;
        ``background_false_positive_rate``: float, background pixels given a glove label;
        ``confusion``: (11, 11) int64, rows truth, columns prediction;
        ``n_pixels``: int, pixels scored.
    """
    _check_pairs(images_bgr, label_masks)
    confusion = np.zeros((N_LABELS, N_LABELS), dtype=np.int64)
    for image, mask in zip(images_bgr, label_masks, strict=True):
        work = bilateral(image) if filter else image
        predicted = table.classify(work)
        keep = np.ones(mask.shape, dtype=bool)
        if ignore_border_px > 0:
            # A pixel is interior when its neighbourhood holds a single label.
            size = 2 * ignore_border_px + 1
            box = np.ones((size, size), dtype=np.uint8)
            keep = cv2.dilate(mask, box) == cv2.erode(mask, box)
        flat = mask[keep].astype(np.int64) * N_LABELS + predicted[keep]
        confusion += np.bincount(flat, minlength=N_LABELS * N_LABELS).reshape(N_LABELS, N_LABELS)
    truth_totals = confusion.sum(axis=1)
    correct = np.diag(confusion)
    glove_total = truth_totals[1:].sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = np.where(truth_totals > 0, correct / np.maximum(truth_totals, 1), np.nan)
    return {
        "per_pixel_accuracy": float(correct.sum() / max(confusion.sum(), 1)),
        "glove_pixel_accuracy": float(correct[1:].sum() / glove_total) if glove_total else float("nan"),
        "per_class_recall": {label: float(recall[label]) for label in range(N_LABELS)},
        "background_false_positive_rate": (
            float(confusion[0, 1:].sum() / truth_totals[0]) if truth_totals[0] else float("nan")
        ),
        "confusion": confusion,
        "n_pixels": int(confusion.sum()),
    }


# ---------------------------------------------------------------------------
# Label PNG files
# ---------------------------------------------------------------------------


def _palette_array(palette_rgb: np.ndarray | None) -> np.ndarray:
    palette = DEFAULT_LABEL_PALETTE_RGB if palette_rgb is None else np.asarray(palette_rgb)
    if palette.shape != (N_COLORS, 3):
        raise CalibrationError(f"palette must be ({N_COLORS}, 3) RGB, got shape {palette.shape}")
    if palette.min() < 0 or palette.max() > 255:
        raise CalibrationError("palette values must be 0..255")
    return palette.astype(np.uint8)


def write_label_png(path: str | Path, labels: np.ndarray, palette_rgb: np.ndarray | None = None) -> Path:
    """Write labels as a palette PNG (indices = labels, see module doc).

    labels: (H, W) uint8, 0..10.
    palette_rgb: (10, 3) uint8 RGB display colours of labels 1..10.
    Returns: the path written.
    """
    labels = np.asarray(labels)
    if labels.dtype != np.uint8 or labels.ndim != 2:
        raise CalibrationError(f"expected (H, W) uint8 labels, got shape {labels.shape} dtype {labels.dtype}")
    if labels.size and int(labels.max()) > N_COLORS:
        raise CalibrationError(f"labels must be 0..{N_COLORS}, found {int(labels.max())}")
    palette = np.zeros((256, 3), dtype=np.uint8)
    palette[1 : N_COLORS + 1] = _palette_array(palette_rgb)
    height, width = labels.shape
    image = Image.frombytes("P", (width, height), np.ascontiguousarray(labels).tobytes())
    image.putpalette(palette.ravel().tolist())
    path = Path(path)
    image.save(path, format="PNG")
    return path


def read_label_png(path: str | Path, palette_rgb: np.ndarray | None = None, *, tolerance: int = 0) -> np.ndarray:
    """Read a label mask PNG (palette, grayscale or RGB(A); see module doc).

    palette_rgb: (10, 3) RGB colours of labels 1..10, used for RGB(A) files only.
    tolerance: largest per-channel difference, code values, for an RGB pixel
        to count as a palette colour.
    Returns: (H, W) uint8 labels 0..10.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"label file not found: {path}")
    with Image.open(path) as image:
        mode = image.mode
        if mode in ("P", "L", "I", "I;16", "I;16B", "I;16L"):
            values = np.asarray(image)
        elif mode in ("RGB", "RGBA"):
            values = None
            pixels = np.asarray(image.convert("RGBA"))
        else:
            raise CalibrationError(f"{path}: unsupported PNG mode {mode!r}; use palette, grayscale or RGB")
    if values is not None:
        if values.size and int(values.max()) > N_COLORS:
            raise CalibrationError(f"{path}: {mode} PNG holds value {int(values.max())}; labels must be 0..{N_COLORS}")
        return values.astype(np.uint8)
    palette = np.concatenate([np.zeros((1, 3), dtype=np.uint8), _palette_array(palette_rgb)]).astype(np.int16)
    rgb = pixels[..., :3].astype(np.int16)
    diff = np.abs(rgb[:, :, None, :] - palette[None, None, :, :]).max(axis=3)  # (H, W, 11)
    labels = np.argmin(diff, axis=2).astype(np.uint8)
    bad = diff.min(axis=2) > tolerance
    transparent = pixels[..., 3] == 0
    labels[transparent] = BACKGROUND
    bad &= ~transparent
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise CalibrationError(
            f"{path}: {int(bad.sum())} pixels match no palette colour within {tolerance}, "
            f"e.g. RGB {tuple(int(v) for v in rgb[row, col])} at (x={col}, y={row}); "
            "paint without antialiasing or raise tolerance"
        )
    return labels


# ---------------------------------------------------------------------------
# Stage `calibrate-colors`
# ---------------------------------------------------------------------------


def labelled_frames(sources: Sequence[str | Path], n_frames: int, rng: np.random.Generator) -> tuple[list, list]:
    """Images and label masks from synth clip folders (video.avi + labels/) or image folders with masks.

    A folder holding ``video.avi`` and ``labels/NNNNNN.png`` is a synth clip;
    any other folder must hold ``images/`` and ``masks/`` with files of the
    same names (masks as described in the module docstring).  ``n_frames``
    frames are drawn evenly over all sources.
    """
    pairs: list[tuple[Path, object]] = []
    for src in map(Path, sources):
        if (src / "video.avi").exists() and (src / "labels").is_dir():
            masks = sorted((src / "labels").glob("*.png"))
            pairs += [(src / "video.avi", (i, m)) for i, m in enumerate(masks)]
        elif (src / "images").is_dir() and (src / "masks").is_dir():
            for img in sorted((src / "images").iterdir()):
                m = src / "masks" / (img.stem + ".png")
                if not m.exists():
                    raise CalibrationError(f"{img} has no mask {m}")
                pairs.append((img, m))
        else:
            raise CalibrationError(
                f"{src}: expected a synth clip (video.avi + labels/) or a folder with images/ and masks/"
            )
    if len(pairs) < 2:
        raise CalibrationError(f"need at least 2 labelled frames, found {len(pairs)} in {', '.join(map(str, sources))}")
    pick = np.unique(np.linspace(0, len(pairs) - 1, min(n_frames, len(pairs))).round().astype(int))
    images, masks = [], []
    videos: dict[Path, list] = {}
    for i in pick:
        src, item = pairs[i]
        if isinstance(item, tuple):
            frame_index, mask_path = item
            if src not in videos:
                from colorglove.runtime.video import read_video

                videos[src] = read_video(src)
            images.append(videos[src][frame_index])
            masks.append(read_label_png(mask_path))
        else:
            img = cv2.imread(str(src), cv2.IMREAD_COLOR)
            if img is None:
                raise CalibrationError(f"cannot read image {src}")
            images.append(img)
            masks.append(read_label_png(item))
    return images, masks


def _source_key(source: str | Path) -> list[str]:
    """What makes a calibration source the same source: its path and its content, so that a clip
    re-rendered in place (a new glove, say) makes colors.h5 stale.  A clip folder is its stamp
    (``stamp.json``, which names its inputs); another folder the names, sizes and modification
    times of its files; a file its SHA-256."""
    import hashlib

    path = Path(source).resolve()
    if path.is_dir():
        stamp = path / "stamp.json"
        if stamp.is_file():
            content = stamp.read_bytes()
        else:
            content = repr(sorted((str(f.relative_to(path)), f.stat().st_size, f.stat().st_mtime_ns)
                                  for f in path.rglob("*") if f.is_file())).encode()
        return [str(path), hashlib.sha256(content).hexdigest()]
    if path.is_file():
        h = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return [str(path), h.hexdigest()]
    return [str(path), "missing"]


def run(cfg, artifacts: str | Path, sources: Sequence[str | Path], *, n_train: int = 8, n_test: int = 4,
        overwrite: bool = False, user: bool = False) -> Path:
    """Fit the mixtures on ``n_train`` labelled frames, bake the table, measure on ``n_test`` others.

    user=False (the build, on its synthetic training clips): writes colors.h5, which priors.h5 and
    letters.h5 are trained with.  user=True (``colorglove calibrate-colors``): writes
    colors_user.h5 beside it, which the tracker prefers and no build overwrites
    (``colorglove.runtime.live_setup``).  Either records the glove it was made for and
    ``calibration`` = "user" or "synthetic".
    """
    import json
    import logging

    from colorglove.pipeline import stages
    from colorglove.runtime import artifacts as art
    from colorglove.runtime.config import seed_for
    from colorglove.runtime.glove_design import design_id, glove_of_path
    from colorglove.runtime.live_setup import USER_COLORS_FILENAME

    log = logging.getLogger("colorglove")
    if not user:  # webcam-condition clips (synth --webcam) are test material, never the default table's
        for s in sources:
            meta = Path(s) / "meta.json"
            if meta.is_file() and json.loads(meta.read_text()).get("webcam"):
                raise InputError(f"{s} is a `synth --webcam` test clip; the synthetic colour table never "
                                 "trains on one (calibrate a user table from it: colorglove calibrate-colors)")
    src_key = sorted(_source_key(s) for s in sources)
    p = stages.plan(cfg, artifacts, "colorglove.colors", sections=(), overwrite=overwrite,
                    extra={"sources": src_key, "n_train": n_train, "n_test": n_test},
                    out=Path(artifacts) / USER_COLORS_FILENAME if user else None)
    if p.current:
        return p.out
    rng = np.random.default_rng(seed_for(cfg, "calibrate-colors"))
    images, masks = labelled_frames(sources, n_train + n_test, rng)
    # interleave: every third frame held out, so train and test span the clips alike
    test_idx = set(range(2, len(images), 3)) if len(images) >= 3 else set()
    train = [i for i in range(len(images)) if i not in test_idx]
    test = sorted(test_idx) or train
    models = fit_color_models([images[i] for i in train], [masks[i] for i in train],
                              random_state=seed_for(cfg, "calibrate-colors"))
    table = bake_table(models)
    metrics = evaluate(table, [images[i] for i in test], [masks[i] for i in test])
    log.info("colour table: held-out per-pixel accuracy %.4f, glove-pixel accuracy %.4f (%d train, %d test frames)",
             metrics["per_pixel_accuracy"], metrics["glove_pixel_accuracy"], len(train), len(test))
    scalars = {k: float(v) for k, v in metrics.items() if np.isscalar(v)}
    art.write_artifact(
        p.out, "colorglove.colors", config=cfg, depends=p.depends,
        datasets={"table": table.table, "confusion": np.asarray(metrics.get("confusion", np.zeros((11, 11))))},
        attrs={"metrics": json.dumps(scalars), "n_train_frames": len(train), "n_test_frames": len(test),
               "calibration": "user" if user else "synthetic",
               "glove": (glove_of_path(art.default_path(artifacts, "colorglove.glove")) or design_id()).to_json()},
    )
    return p.out
