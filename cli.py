"""The ``colorglove`` command: one thin command per stage.

Each command parses its options, resolves the configuration and calls the
stage's ``run``; stage modules are imported inside the commands so that
``colorglove track`` starts without loading OpenGL or scikit-learn.  Only
``main`` turns a ``ColorgloveError`` (a user mistake: bad config, missing
artifact, unreadable input) into a one-line message and exit code 2;
``--verbose`` shows the traceback and debug logging instead.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from colorglove import __version__
from colorglove.runtime.errors import ColorgloveError

app = typer.Typer(
    name="colorglove",
    help="Real-time 26-DOF hand tracking from one camera with a colour glove.\n\n"
    "Offline stages build the database under an artifacts folder; `track` uses it live.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

_state = {"verbose": False}

ConfigOpt = Annotated[
    str, typer.Option("--config", "-c", help="preset name in configs/ (default, small, large) or a TOML file")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="override one key, section.key=value (repeatable), e.g. poses.n_database=5000"),
]
ArtifactsOpt = Annotated[Path, typer.Option("--artifacts", "-a", help="folder of the built artifacts")]
LiveArtifactsOpt = Annotated[
    Path | None,
    typer.Option("--artifacts", "-a", help="folder of the built artifacts (default: artifacts/ if built, "
                 "else artifacts/small/ from `make demo`)"),
]
OverwriteOpt = Annotated[bool, typer.Option("--overwrite", help="rebuild even when the output is current")]
ClusterOpt = Annotated[str, typer.Option("--cluster", help="where render and features run: local, local:N (N "
                       "spawned workers; local: render.workers), tcp://HOST:PORT (a Dask scheduler whose workers "
                       "see ARTIFACTS at the same path; docs/cluster.md) or serial (this process)")]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"colorglove {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="debug logging and full tracebacks")] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    _state["verbose"] = verbose
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO, format="%(message)s", stream=sys.stderr, force=True
    )
    if not verbose:  # libraries that log chatter at INFO (faiss: "Successfully loaded faiss")
        for name in ("faiss", "faiss.loader", "numba", "matplotlib", "PIL", "trimesh"):
            logging.getLogger(name).setLevel(logging.WARNING)


def _cfg(config: str, overrides: list[str] | None):
    from colorglove.runtime.config import resolve

    return resolve(config, overrides or [])


def command(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register a command whose user errors end in one line and exit code 2 (no traceback)."""

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except ColorgloveError as exc:
                if _state["verbose"]:
                    raise
                typer.echo(f"colorglove: error: {exc}", err=True)
                raise typer.Exit(2) from None
            except KeyboardInterrupt:
                typer.echo("colorglove: interrupted", err=True)
                raise typer.Exit(130) from None
            except OSError as exc:  # permission, full disk, read-only: the user's to fix, not a bug
                from colorglove.runtime.safe_io import USER_ERRNOS, output_error

                if _state["verbose"] or exc.errno not in USER_ERRNOS:
                    raise
                typer.echo(f"colorglove: error: {output_error(exc, exc.filename or '?', 'access')}", err=True)
                raise typer.Exit(2) from None

        return app.command(name)(wrapper)

    return decorate


@command("config")
def config_cmd(config: ConfigOpt = "default", set_: SetOpt = None) -> None:
    """Print the resolved configuration (defaults < preset < --set) as JSON."""
    cfg = _cfg(config, set_)
    typer.echo(json.dumps(cfg.to_dict(), indent=2, sort_keys=True))


@command("design-glove")
def design_glove_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
    write_design: Annotated[Path | None, typer.Option("--write-design", help="instead: generate the design "
                            "from scratch (seeds, colours; glove.* config keys) and write it as JSON to this file")] = None,
) -> None:
    """Build the hand mesh and realise the fixed glove (configs/glove_v1.json) on it: writes glove.h5
    and glove_sheet.png.  With --write-design, regenerates the design itself (on the default preset
    it reproduces glove_v1.json exactly) and writes only that file."""
    from colorglove.pipeline.stages import design_glove

    if write_design is not None:
        typer.echo(design_glove.write_design(write_design, _cfg(config, set_)))
        return
    typer.echo(design_glove.run(_cfg(config, set_), artifacts, overwrite=overwrite))


@command("fit-keypoints")
def fit_keypoints_cmd(
    source: Annotated[Path, typer.Argument(help="STB .mat file, or .npy/.json of (T, 21, 3) MediaPipe-order keypoints in mm")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="output artifact (default: ARTIFACTS/stb_poses.h5)")] = None,
    calibrate: Annotated[bool, typer.Option("--calibrate/--no-calibrate", help="calibrate bone lengths first")] = True,
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Fit the 26-DOF hand model to a 3-D keypoint sequence (real motion into the project)."""
    from colorglove.pipeline.stages import fit_keypoints

    typer.echo(fit_keypoints.run(_cfg(config, set_), artifacts, source, out=out, calibrate=calibrate,
                                 overwrite=overwrite))


@command("collect-poses")
def collect_poses_cmd(
    fitted: Annotated[list[Path] | None, typer.Option("--fitted", help="fitted-poses artifact to add as real motion (repeatable; default: ARTIFACTS/stb_poses.h5 if present)")] = None,
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Collect natural finger configurations (ASL letters, gestures, jiggling, real motion).

    Reads glove.h5; writes pose_collection.h5."""
    from colorglove.pipeline.stages import collect_poses

    typer.echo(collect_poses.run(_cfg(config, set_), artifacts, fitted=fitted, overwrite=overwrite))


@command("sample-poses")
def sample_poses_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Farthest-point selection of finger configurations x low-dispersion orientations.

    Reads glove.h5 and pose_collection.h5; writes database_poses.h5."""
    from colorglove.pipeline.stages import sample_poses

    typer.echo(sample_poses.run(_cfg(config, set_), artifacts, overwrite=overwrite))


@command("render")
def render_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False, cluster: ClusterOpt = "local",
) -> None:
    """Render every database pose to a 40x40 label image (resumes a killed run).

    Reads glove.h5 and database_poses.h5; writes database.h5 (chunks in database.h5.chunks/ meanwhile)."""
    from colorglove.pipeline.stages import render

    typer.echo(render.run(_cfg(config, set_), artifacts, overwrite=overwrite, cluster=cluster))


@command("features")
def features_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False, cluster: ClusterOpt = "local",
) -> None:
    """Distance-transform features of every database entry (resumes a killed run).

    Reads database.h5; writes features.h5 (chunks in features.h5.chunks/ meanwhile)."""
    from colorglove.pipeline.stages import features

    typer.echo(features.run(_cfg(config, set_), artifacts, overwrite=overwrite, cluster=cluster))


@command("train-codes")
def train_codes_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Learn the boosted binary codes (GentleBoost SSC) and encode the database.

    Reads database.h5 and features.h5; writes codes.h5."""
    from colorglove.pipeline.stages import train_codes

    typer.echo(train_codes.run(_cfg(config, set_), artifacts, overwrite=overwrite))


@command("calibrate-colors")
def calibrate_colors_cmd(
    sources: Annotated[list[Path] | None, typer.Argument(help="synth clip folders (video.avi + labels/) or folders with images/ and masks/")] = None,
    n_train: Annotated[int, typer.Option(help="labelled frames to train on (the paper used 8)")] = 8,
    n_test: Annotated[int, typer.Option(help="labelled frames held out to measure accuracy")] = 4,
    video: Annotated[str | None, typer.Option("--video", help="instead of masks: a video file or camera index "
                     "showing the gloved hand ~10 s, then (see --empty-seconds) the empty scene")] = None,
    empty_seconds: Annotated[float, typer.Option(help="--video: length of the empty scene at its end, s (0: none)")] = 0.0,
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Fit the glove's colour mixtures in the Chong space and bake them into a lookup table.

    Writes ARTIFACTS/colors_user.h5, your calibration: `track` prefers it to the build's synthetic
    colors.h5, and `build-database` never overwrites it (delete it to go back to the synthetic one).

    With --video, no masks: glove pixels are found against the background, clustered in the Chong
    colour space, matched to the ten colours, and refined by tracking (needs the database in
    ARTIFACTS); also writes ARTIFACTS/colors_user_review.png."""
    from colorglove.pipeline.stages import calibrate_colors

    if video is not None:
        from colorglove.pipeline.stages import calibrate_video

        typer.echo(calibrate_video.run(_cfg(config, set_), artifacts, video, empty_seconds=empty_seconds))
        return
    if not sources:
        raise ColorgloveError("give label folders (SOURCES) or --video CLIP")
    typer.echo(calibrate_colors.run(_cfg(config, set_), artifacts, sources, n_train=n_train, n_test=n_test,
                                    overwrite=overwrite, user=True))


@command("calibrate-camera")
def calibrate_camera_cmd(
    source: Annotated[str | None, typer.Argument(help="folder of checkerboard images, a video file, or a camera index; omit to write the default 640x480 webcam")] = None,
    pattern: Annotated[str, typer.Option(help="inner corners COLSxROWS")] = "9x6",
    square_mm: Annotated[float, typer.Option(help="side of one square, mm")] = 25.0,
    desk_view: Annotated[int | None, typer.Option(help="index of the frame showing the board flat on the desk (gives the desk plane)")] = None,
    step: Annotated[int, typer.Option(help="video/camera: keep every k-th frame")] = 10,
    max_frames: Annotated[int, typer.Option(help="video/camera: at most this many frames")] = 60,
    size: Annotated[str | None, typer.Option("--size", help="camera index: ask it for WxH frames, e.g. 1280x720 (default: its own default mode; a video keeps its size)")] = None,
    print_board: Annotated[Path | None, typer.Option("--print-board", help="write the checkerboard of --pattern / --square-mm as a to-scale PDF there, and stop")] = None,
    paper: Annotated[str, typer.Option("--paper", help="--print-board: a4, letter or a3")] = "a4",
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Calibrate intrinsics and distortion (and optionally the desk plane) from checkerboard views.

    Reads SOURCE; writes ARTIFACTS/camera.h5 and prints its RMS reprojection error with a verdict
    (good under 0.5 px, usable under 1 px, else redo, and what to do).  With --print-board, writes
    only that PDF (to scale, with a 100 mm scale bar)."""
    from colorglove.pipeline.stages import calibrate_camera as cc

    if print_board is not None:
        typer.echo(cc.print_board(print_board, paper=paper, pattern=cc.parse_pattern(pattern), square_mm=square_mm))
        return
    path = cc.run(_cfg(config, set_), artifacts, source, pattern=cc.parse_pattern(pattern), square_mm=square_mm,
                  desk_view=desk_view, step=step, max_frames=max_frames, overwrite=overwrite,
                  size=cc.parse_size(size))
    typer.echo(cc.summary(path))


@command("learn-priors")
def learn_priors_cmd(
    clips: Annotated[list[Path], typer.Argument(help="synth clip folders to measure on")],
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """Measure the IK covariances R, Q, P against the clips' ground truth; writes priors.h5."""
    from colorglove.pipeline.stages import learn_priors

    typer.echo(learn_priors.run(_cfg(config, set_), artifacts, clips, overwrite=overwrite))


@command("letter-library")
def letter_library_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """The finger-spelling letter library (one hand shape per ASL letter). Reads glove.h5; writes letters.h5."""
    from colorglove.apps.fingerspell.build import write_letter_library

    typer.echo(write_letter_library(_cfg(config, set_), artifacts, overwrite=overwrite))


@command("fingerspell")
def fingerspell_cmd(
    source: Annotated[str, typer.Argument(help="camera index (0), video file or folder of images")],
    artifacts: LiveArtifactsOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="JSONL (docs/output.md): each letter as it registers (times, confidence, word) and word breaks at pauses")] = None,
    max_frames: Annotated[int | None, typer.Option(help="stop after this many frames")] = None,
    show: Annotated[bool, typer.Option("--show", help="live window: skeleton, letter, text (q or Esc quits; needs the gui extra)")] = False,
    lexicon: Annotated[bool, typer.Option("--lexicon/--raw", help="correct each word to the nearest lexicon word (the raw letters still print as they register)")] = False,
    model: Annotated[bool, typer.Option("--model/--no-model", help="also vote with the learnt letter model (letter_model.h5, real signers) when present; --no-model: the letter library alone")] = True,
) -> None:
    """Transcribe American Sign Language finger spelling; prints letters as they register.

    Reads the tracker's artifacts, letters.h5 and letter_model.h5 (if present; not with --no-model)."""
    from colorglove.apps.fingerspell.letter_model import load_lexicon
    from colorglove.apps.fingerspell.recognizer import fingerspell_source
    from colorglove.runtime.live_setup import find_artifacts

    on_frame = window = None
    if show:
        from colorglove.apps.sdk.show import LiveWindow

        window = LiveWindow(title="colorglove fingerspell")
        on_frame = lambda i, t, frame, result, spelled: window.show(frame, result, spelled=spelled)  # noqa: E731
    try:
        text = fingerspell_source(source, find_artifacts(artifacts), out=out, max_frames=max_frames,
                                  on_frame=on_frame, use_model=model, lexicon=load_lexicon() if lexicon else None)
    finally:
        if window is not None:
            window.close()  # the window thread ends (and the window closes) before the text prints
    typer.echo("")
    typer.echo(text)


@command("build-database")
def build_database_cmd(
    stb: Annotated[Path | None, typer.Option(help="an STB .mat to fit and add as real motion")] = None,
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False, cluster: ClusterOpt = "local",
) -> None:
    """Run every offline stage in order (each skips work that is current) and print their cost.

    Writes into ARTIFACTS every artifact, the training clips (training/), camera.h5 (the [synth]
    camera; one from calibrate-camera is kept) and tracker.h5 (the [search] / [track] settings
    `track` uses unless overridden).  Render and features run on --cluster (docs/cluster.md)."""
    from colorglove.apps.build import build_all

    stats = build_all(_cfg(config, set_), artifacts, stb=stb, overwrite=overwrite, cluster=cluster)
    for name, st in stats.items():
        typer.echo(f"{name:18s} {st.seconds:8.1f} s  peak {st.peak_mb:7.0f} MB")


@command("bench")
def bench_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for report.md, report.json and the PNGs")] = Path("bench-out"),
    quick: Annotated[bool, typer.Option("--quick", help="fewer poses, shorter clips: minutes")] = False,
    artifacts: Annotated[Path | None, typer.Option("--artifacts", "-a", help="built artifacts (default OUT/artifacts; current stages are skipped)")] = None,
    config: ConfigOpt = "default", set_: SetOpt = None,
    only: Annotated[list[str] | None, typer.Option("--only", help="re-run only this section (repeatable: build, "
                    "coverage, retrieval, tracking, rendering, timing, memory, peer, confidence, faults, fingerspelling, fingerspelling.real_signers, walk, blocks, sdk, scale, build_scaling) and update OUT's report")] = None,
    large_artifacts: Annotated[Path | None, typer.Option("--large-artifacts", help="a built larger database (e.g. "
                               "the large preset's): the scale section measures it as built, with its build cost, "
                               "Figure 8 and the tracking clips at its size")] = None,
) -> None:
    """Build the preset's database, measure everything and write OUT/report.md and OUT/report.json."""
    from colorglove.apps import bench

    r = bench.run(_cfg(config, set_), out, artifacts=artifacts, quick=quick, only=only, large_artifacts=large_artifacts)
    failed = r.get("errors") or {}
    typer.echo(f"{out / 'report.md'}" + (f" ({len(failed)} sections failed: {', '.join(failed)})" if failed else ""))


@command("demo")
def demo_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for the clip, tracking results and overlay")] = Path("out/demo"),
    config: ConfigOpt = "small", set_: SetOpt = None,
    artifacts: ArtifactsOpt = Path("artifacts/small"),
) -> None:
    """Build the small preset, render a synthetic clip, track it, and print its accuracy."""
    from colorglove.apps.demo import run_demo

    typer.echo(run_demo(_cfg(config, set_), artifacts, out))


@command("synth")
def synth_cmd(
    out: Annotated[Path, typer.Argument(help="folder to write video.avi, truth.jsonl, labels/ and meta.json into")],
    motion: Annotated[str, typer.Option(help="rigid, open-close, free, jiggle, alphabet, poses or medley")] = "medley",
    background: Annotated[str | None, typer.Option(help="plain, cluttered or image (default: synth.background)")] = None,
    poses: Annotated[Path | None, typer.Option("--poses", help="replay a pose sequence (.npy or fit-keypoints .h5)")] = None,
    background_image: Annotated[Path | None, typer.Option(help="image for --background image")] = None,
    seconds: Annotated[float | None, typer.Option(help="clip length (default: synth.seconds)")] = None,
    webcam: Annotated[str | None, typer.Option("--webcam", help="test footage through a webcam's colour: warm, cool, dim, matrix, exposure or compressed (docs/webcam.md)")] = None,
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
    bare_hand: Annotated[bool, typer.Option("--bare-hand", help="skin-toned hand instead of the glove's colours "
                         "(same motion, light, noise, background and seed; no labels/): input for bare-hand trackers")] = False,
) -> None:
    """Render synthetic 640x480 webcam footage of the glove with ground truth. Reads glove.h5."""
    from colorglove.pipeline.stages import synth

    typer.echo(synth.run(_cfg(config, set_), artifacts, out, motion=motion, background=background,
                         poses_file=poses, background_image=background_image, seconds=seconds,
                         overwrite=overwrite, bare_hand=bare_hand, webcam=webcam))


@command("track")
def track_cmd(
    source: Annotated[str, typer.Argument(help="camera index (0), video file or folder of images")],
    out: Annotated[Path, typer.Option("--out", "-o", help="JSONL file of per-frame results")] = Path("track.jsonl"),
    overlay: Annotated[Path | None, typer.Option(help="also write an overlay video (.avi or .mp4)")] = None,
    artifacts: LiveArtifactsOpt = None,
    ik: Annotated[bool | None, typer.Option("--ik/--no-ik", help="refine by inverse kinematics (default: track.ik as built)")] = None,
    smooth: Annotated[bool | None, typer.Option("--smooth/--no-smooth", help="temporal term in the IK (default: track.smooth as built)")] = None,
    max_frames: Annotated[int | None, typer.Option(help="stop after this many frames")] = None,
    pipelined: Annotated[bool | None, typer.Option("--pipelined/--single", help="capture and image processing in a second process, dropping frames that arrive while busy (default: on for cameras)")] = None,
    hand_length: Annotated[float | None, typer.Option("--hand-length", help="your hand, wrist crease to middle fingertip, mm (default: the database's 190 mm)")] = None,
    hand: Annotated[str, typer.Option("--hand", help="right, or left: a left glove (the mirror image) is tracked by mirroring the frame; results are in the frame as captured and the JSONL header says Left")] = "right",
    show: Annotated[bool, typer.Option("--show", help="live window: skeleton, crop, fps, latency, side view (q or Esc quits; needs the gui extra)")] = False,
    rerun: Annotated[Path | None, typer.Option("--rerun", help="also write a Rerun recording (.rrd): frame, labelled keypoints, 3-D skeleton, timings (needs the rerun extra)")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="a tracker setting for this run, search.KEY=VALUE or track.KEY=VALUE (repeatable), e.g. track.label_refine_rounds=2")] = None,
) -> None:
    """Track a hand in a camera, video or image folder; writes one JSON line per frame.

    Reads glove.h5, database.h5, rerank.h5, codes.h5, colors_user.h5 (your calibration) or else
    colors.h5 (the build's), and camera.h5, priors.h5 and tracker.h5 (the [search] / [track] settings
    the build was given) if present.  Frames of any size are tracked as they are; a size camera.h5 was
    not calibrated for uses the default webcam at that size."""
    from colorglove.apps.sdk.show import frame_hooks
    from colorglove.runtime.handedness import check_hand
    from colorglove.runtime.live_setup import find_artifacts
    from colorglove.runtime.track_loop import track_source
    from colorglove.runtime.tracker import TrackerSettings

    hand = check_hand(hand)  # before opening anything
    options = TrackerSettings.overrides(set_ or [])
    on_frame, close = frame_hooks(show=show, rerun=rerun, title="colorglove track")  # a missing GUI first
    try:
        folder = find_artifacts(artifacts)
        summary = track_source(source, folder, out, overlay=overlay, ik=ik, smooth=smooth, max_frames=max_frames,
                               pipelined=pipelined, on_frame=on_frame, hand_length_mm=hand_length, hand=hand,
                               options=options)
    finally:
        close()
    typer.echo(summary + (f"; database {folder}" if artifacts is None else ""))


@command("glove-guide")
def glove_guide_cmd(
    size: Annotated[float, typer.Option("--size", help="hand length, wrist crease to middle fingertip, mm")] = 190.0,
    hand: Annotated[str, typer.Option("--hand", help="right or left (the left glove is the mirror image)")] = "right",
    paper: Annotated[str, typer.Option("--paper", help="a4, letter or a3")] = "a4",
    out: Annotated[Path, typer.Option("--out", "-o", help="PDF to write")] = Path("glove_guide.pdf"),
) -> None:
    """Write the to-scale painting guide of the glove (configs/glove_v1.json) as a PDF: palm and back
    at 1:1 with patch seams, colour names and sRGB values, a scale bar, and where every seam lies
    along each finger.  Reads nothing else; writes OUT."""
    from colorglove.pipeline.stages.glove_guide import write_guide

    typer.echo(write_guide(out, size_mm=size, hand=hand, paper=paper))


# -- the software kit (colorglove.apps.sdk) ------------------------------------
@command("export")
def export_cmd(
    track: Annotated[Path, typer.Argument(help="track JSONL written by `colorglove track`")],
    bvh: Annotated[Path | None, typer.Option("--bvh", help="write a BVH (HumanIK/Mixamo right-hand names, cm)")] = None,
    gltf: Annotated[Path | None, typer.Option("--gltf", help="write a binary glTF .glb (skinned glove, animation, 21 keypoint nodes, m)")] = None,
    artifacts: ArtifactsOpt = Path("artifacts"),
) -> None:
    """Export tracked poses for animation tools. Reads TRACK and ARTIFACTS/glove.h5; writes --bvh and/or --gltf.

    Both are y up (the camera frame turned 180 degrees about x); frames without a hand repeat the last pose."""
    from colorglove.apps.sdk.export import run_export

    typer.echo(run_export(track, artifacts, bvh=bvh, gltf=gltf))


@command("stream")
def stream_cmd(
    source: Annotated[str, typer.Argument(help="camera index (0), video file or folder of images")],
    vmc: Annotated[str | None, typer.Option("--vmc", help="send the VMC protocol (OSC/UDP) to HOST:PORT, e.g. 127.0.0.1:39539")] = None,
    websocket: Annotated[int | None, typer.Option("--websocket", help="serve one JSON message per frame on ws://HOST:PORT/stream")] = None,
    host: Annotated[str, typer.Option(help="interface the WebSocket binds (0.0.0.0: the network too)")] = "127.0.0.1",
    serve: Annotated[bool, typer.Option("--serve", help="also serve the 3-D browser viewer at http://HOST:PORT/")] = False,
    fingerspell: Annotated[bool, typer.Option("--fingerspell", help="recognize finger spelling too (reads letters.h5); adds the letter and text")] = False,
    show: Annotated[bool, typer.Option("--show", help="the live window too (needs the gui extra)")] = False,
    loop: Annotated[bool, typer.Option("--loop", help="replay a file source from the start when it ends")] = False,
    max_frames: Annotated[int | None, typer.Option(help="stop after this many frames")] = None,
    pipelined: Annotated[bool | None, typer.Option("--pipelined/--single", help="capture in a second process (default: on for cameras)")] = None,
    artifacts: ArtifactsOpt = Path("artifacts"),
) -> None:
    """Track a source and send each frame as it is tracked to animation tools and the browser viewer.

    Reads the tracker's artifacts (and letters.h5 with --fingerspell); writes nothing to disk.
    A file source is paced at its own frame rate. Ctrl-C stops."""
    from colorglove.apps.sdk.stream import stream_source

    typer.echo(stream_source(source, artifacts, vmc=vmc, websocket=websocket, host=host, serve=serve,
                             fingerspell=fingerspell, show=show, loop=loop, max_frames=max_frames,
                             pipelined=pipelined, on_ready=lambda m: typer.echo(m, err=True)))


# --- applications of section 6.1 (issue 17): `colorglove app walk|blocks`; bodies in colorglove.apps ---
app_group = typer.Typer(help="Interactive applications driven by the tracked hand (MuJoCo: pip install '.[apps]').",
                        no_args_is_help=True, rich_markup_mode=None)
app.add_typer(app_group, name="app")
AppSource = Annotated[str, typer.Argument(help="camera index (0), video file, folder of images, a track .jsonl "
                                          "(colorglove track) or a synth clip folder (its truth.jsonl)")]
AppOut = Annotated[Path | None, typer.Option("--out", "-o", help="video to write (.avi or .mp4)")]
AppArtifacts = Annotated[Path, typer.Option("--artifacts", "-a", help="tracker artifacts (to track a camera or video)")]
AppShow = Annotated[bool, typer.Option("--show", help="also show the scene live (needs an OpenCV with a GUI)")]
AppTracked = Annotated[bool, typer.Option("--tracked", help="a synth clip folder: track its video instead of replaying its truth")]
AppMaxFrames = Annotated[int | None, typer.Option(help="stop after this many frames")]
AppLastFrame = Annotated[Path | None, typer.Option(help="also write the last rendered frame as a PNG")]


def _app_command(name: str, run: str):
    def cmd(source: AppSource, out: AppOut = None, artifacts: AppArtifacts = Path("artifacts"),
            show: AppShow = False, tracked: AppTracked = False, max_frames: AppMaxFrames = None,
            last_frame: AppLastFrame = None) -> None:
        import importlib

        mod, fn = run.split(":")
        summary = getattr(importlib.import_module(mod), fn)(source, artifacts=artifacts, out=out, show=show,
                                                            truth=not tracked, max_frames=max_frames,
                                                            last_frame=last_frame)
        typer.echo(json.dumps(summary))

    cmd.__doc__ = {
        "walk": "Walk a character with the index and middle fingertips (palm down); prints a JSON summary.\n\n"
                "Reads SOURCE (and the artifacts to track); writes --out video and --last-frame PNG.",
        "blocks": "Pick up, carry and stack blocks (MuJoCo physics, grasp springs); prints a JSON summary.\n\n"
                  "Reads SOURCE (and the artifacts to track); writes --out video and --last-frame PNG.",
    }[name]
    command(name)(cmd)  # registers on `app`; moved into the group below
    app_group.registered_commands.append(app.registered_commands.pop())


_app_command("walk", "colorglove.apps.walk.app:walk_source")
_app_command("blocks", "colorglove.apps.blocks.app:blocks_source")


@command("letter-model")
def letter_model_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """The finger-spelling letter classifier learnt from real signers and the authored letters.

    Reads glove.h5, letters.h5, the tracker's artifacts and the real-signer landmarks (if present);
    writes letter_model.h5 (and clips under training/real)."""
    from colorglove.apps.fingerspell.real_signers import write_letter_model

    typer.echo(write_letter_model(_cfg(config, set_), artifacts, overwrite=overwrite))


@command("rerank-store")
def rerank_store_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """The tracker's re-rank store: every database entry's glove pixels as row runs (seconds at 100k).

    Reads database.h5; writes rerank.h5 (what `track` re-ranks against instead of features.h5)."""
    from colorglove.pipeline.stages import rerank

    typer.echo(rerank.run(_cfg(config, set_), artifacts, overwrite=overwrite))


@command("index-codes")
def index_codes_cmd(
    config: ConfigOpt = "default", set_: SetOpt = None, artifacts: ArtifactsOpt = Path("artifacts"),
    overwrite: OverwriteOpt = False,
) -> None:
    """How `track` searches the codes, chosen by database size: the exact flat scan (up to
    index.flat_max_entries) or an inverted file whose nprobe is measured for index.target_recall.

    Reads codes.h5 and database.h5; writes search_index.h5 (docs/scale.md)."""
    from colorglove.pipeline.stages import index_codes

    typer.echo(index_codes.run(_cfg(config, set_), artifacts, overwrite=overwrite))


def main() -> None:
    """Console entry point."""
    app()


if __name__ == "__main__":
    main()
