"""colorglove.pipeline.stages.calibrate_camera: checkerboard detection, calibration, desk plane, camera.h5."""

import cv2
import numpy as np
import pytest

from colorglove.pipeline.stages.calibrate_camera import (
    MIN_VIEWS,
    board_points,
    calibrate,
    desk_plane_from_pose,
    find_checkerboard,
    frames_from,
    load_desk_plane,
    parse_pattern,
    random_board_poses,
    render_checkerboard,
    run,
)
from colorglove.runtime import artifacts as art
from colorglove.runtime.camera import Camera
from colorglove.runtime.config import resolve
from colorglove.runtime.errors import InputError

PATTERN = (9, 6)
SQUARE_MM = 25.0
N_VIEWS = 12
DESK_VIEW = 3
TRUE = Camera(640, 480, 600.0, 590.0, 330.0, 235.0, np.array([-0.1, 0.0, 0.0, 0.0, 0.0]))


@pytest.fixture(scope="module")
def poses():
    return random_board_poses(TRUE, PATTERN, SQUARE_MM, N_VIEWS, np.random.default_rng(7))


@pytest.fixture(scope="module")
def views(poses):
    rng = np.random.default_rng(8)
    return [render_checkerboard(TRUE, PATTERN, SQUARE_MM, r, t, rng) for r, t in poses]


@pytest.fixture(scope="module")
def result(views):
    return calibrate(views, PATTERN, SQUARE_MM, desk_view=DESK_VIEW)


@pytest.fixture(scope="module")
def cfg():
    return resolve("small")


def _write_folder(folder, images):
    folder.mkdir(parents=True, exist_ok=True)
    for i, im in enumerate(images):
        cv2.imwrite(str(folder / f"view_{i:02d}.png"), im)
    return folder


def test_detected_corners_match_projection(views, poses):
    obj = board_points(PATTERN, SQUARE_MM)
    r, t = poses[0]
    truth, _ = cv2.projectPoints(obj.astype(np.float64), r, t, TRUE.K, TRUE.distortion)
    truth = truth.reshape(-1, 2)
    corners = find_checkerboard(views[0], PATTERN)
    assert corners is not None and corners.shape == (54, 2) and corners.dtype == np.float32
    # the detector may start from either end of the board
    err = min(np.linalg.norm(corners - truth, axis=1).max(), np.linalg.norm(corners[::-1] - truth, axis=1).max())
    assert err < 0.5


def test_calibration_recovers_known_camera(result):
    c = result.camera
    assert result.n_used == N_VIEWS and result.used == tuple(range(N_VIEWS))
    assert (c.width, c.height) == (640, 480)
    assert abs(c.fx / TRUE.fx - 1) < 0.01
    assert abs(c.fy / TRUE.fy - 1) < 0.01
    assert abs(c.cx - TRUE.cx) < 3.0 and abs(c.cy - TRUE.cy) < 3.0
    assert abs(c.distortion[0] - TRUE.distortion[0]) < 0.03
    assert c.distortion.shape == (5,)
    assert result.rms_px < 0.5
    assert result.per_view_errors.shape == (N_VIEWS,) and np.all(result.per_view_errors < 0.5)


def test_desk_plane_matches_the_desk_view_pose(result, poses):
    truth = desk_plane_from_pose(*poses[DESK_VIEW])
    plane = result.desk_plane
    assert plane is not None
    assert abs(np.linalg.norm(plane.normal) - 1) < 1e-9
    angle = np.degrees(np.arccos(np.clip(plane.normal @ truth.normal, -1, 1)))
    assert angle < 1.0
    assert plane.offset_mm > 0 and abs(plane.offset_mm / truth.offset_mm - 1) < 0.01
    # the board's own corners lie on the plane (within a millimetre)
    r, t = poses[DESK_VIEW]
    R, _ = cv2.Rodrigues(r)
    corners_cam = board_points(PATTERN, SQUARE_MM) @ R.T + t
    assert np.abs(plane.distance_mm(corners_cam)).max() < 2.0


def test_run_writes_camera_h5_that_camera_load_reads(tmp_path, views, result, cfg):
    src = _write_folder(tmp_path / "views", views)
    out = run(cfg, tmp_path / "art", src, pattern=PATTERN, square_mm=SQUARE_MM, desk_view=DESK_VIEW)
    assert out == art.default_path(tmp_path / "art", "colorglove.camera")
    cam = Camera.load(out)
    # PNG is lossless, so the stage sees exactly the views calibrate() saw
    assert cam.fx == pytest.approx(result.camera.fx, rel=1e-6)
    np.testing.assert_allclose(cam.distortion, result.camera.distortion, rtol=1e-6, atol=1e-9)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-150, 150, 50), rng.uniform(-100, 100, 50), rng.uniform(400, 900, 50)])
    np.testing.assert_allclose(cam.project(pts), result.camera.project(pts), atol=1e-6)
    # Camera.project applies the stored distortion exactly as OpenCV does
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.distortion)
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=1e-6)
    with art.open_artifact(out, "colorglove.camera") as a:
        assert a["rms_px"] == pytest.approx(result.rms_px)
        assert a.attrs["n_frames_read"] == N_VIEWS and a.attrs["n_views_used"] == N_VIEWS
        assert a.attrs["pattern"] == "9x6"
    plane = load_desk_plane(out)
    assert plane is not None and plane.offset_mm == pytest.approx(result.desk_plane.offset_mm)

    # a rerun on the same frames and settings is skipped; a changed setting or --overwrite rebuilds
    stamp = out.stat().st_mtime_ns
    run(cfg, tmp_path / "art", src, pattern=PATTERN, square_mm=SQUARE_MM, desk_view=DESK_VIEW)
    assert out.stat().st_mtime_ns == stamp
    run(cfg, tmp_path / "art", src, pattern=PATTERN, square_mm=SQUARE_MM)
    assert out.stat().st_mtime_ns != stamp
    assert load_desk_plane(out) is None


def test_no_source_writes_the_default_webcam(tmp_path, cfg, caplog):
    with caplog.at_level("INFO", logger="colorglove"):
        out = run(cfg, tmp_path)
    assert "default webcam" in caplog.text
    cam = Camera.load(out)
    assert (cam.width, cam.height) == (640, 480)
    assert cam.fx == pytest.approx(533.333, abs=1e-2) and cam.fy == pytest.approx(533.333, abs=1e-2)
    assert cam.cx == pytest.approx(319.5) and cam.cy == pytest.approx(239.5)
    assert not np.any(cam.distortion)
    with art.open_artifact(out, "colorglove.camera") as a:
        assert np.isnan(a["rms_px"]) and a.attrs["source"] == "default"
    assert load_desk_plane(out) is None


def test_folder_without_boards_names_the_counts(tmp_path, cfg):
    rng = np.random.default_rng(3)
    blanks = [cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 3) for _ in range(6)]
    src = _write_folder(tmp_path / "blank", blanks)
    with pytest.raises(InputError, match=r"blank: read 6 frames, 0 had a 9x6 checkerboard"):
        run(cfg, tmp_path / "art", src)
    assert not art.default_path(tmp_path / "art", "colorglove.camera").exists()


def test_too_few_boards_is_an_input_error(views):
    with pytest.raises(InputError, match=rf"read {MIN_VIEWS - 1} frames, {MIN_VIEWS - 1} had .* at least {MIN_VIEWS}"):
        calibrate(views[: MIN_VIEWS - 1], PATTERN, SQUARE_MM, source_name="four views")


def test_desk_view_without_board_or_out_of_range(views):
    blank = np.full_like(views[0], 128)
    with pytest.raises(InputError, match="desk view 0 has no detectable"):
        calibrate([blank, *views[:6]], PATTERN, SQUARE_MM, desk_view=0)
    with pytest.raises(InputError, match="desk_view 9 is out of range"):
        calibrate(views[:6], PATTERN, SQUARE_MM, desk_view=9)


@pytest.mark.slow  # a second or more: keeps make test-fast under a minute
def test_video_source(tmp_path, poses, cfg):
    path = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    assert writer.isOpened()
    rng = np.random.default_rng(11)
    for r, t in poses:
        frame = render_checkerboard(TRUE, PATTERN, SQUARE_MM, r, t, rng)
        for _ in range(3):  # each pose held for 3 frames; step=3 keeps one of each
            writer.write(frame)
    writer.release()
    frames = frames_from(path, step=3, max_frames=100)
    assert len(frames) == N_VIEWS and frames[0].shape == (480, 640, 3)
    assert len(frames_from(path, step=3, max_frames=5)) == 5
    out = run(cfg, tmp_path / "art", path, step=3)
    cam = Camera.load(out)
    assert abs(cam.fx / TRUE.fx - 1) < 0.02 and abs(cam.fy / TRUE.fy - 1) < 0.02
    assert abs(cam.cx - TRUE.cx) < 5.0 and abs(cam.cy - TRUE.cy) < 5.0


def test_missing_source_and_bad_inputs(tmp_path, cfg):
    with pytest.raises(InputError, match="nowhere"):
        run(cfg, tmp_path, tmp_path / "nowhere")
    with pytest.raises(InputError, match="COLSxROWS"):
        parse_pattern("9by6")
    assert parse_pattern("9x6") == (9, 6)
    with pytest.raises(InputError, match="at least 2 x 2"):
        board_points((1, 6), SQUARE_MM)
    with pytest.raises(InputError, match="square_mm must be positive"):
        board_points(PATTERN, 0.0)
    with pytest.raises(InputError, match=r"uint8 BGR .* got shape \(480, 640, 3\) float"):
        find_checkerboard(np.zeros((480, 640, 3), dtype=np.float32), PATTERN)
    assert find_checkerboard(np.full((480, 640), 128, dtype=np.uint8), PATTERN) is None


# -- the printed board, the camera's size and the verdict (issue 15, item 6) -------------------


@pytest.fixture(scope="module")
def board_pdf(tmp_path_factory):
    from colorglove.pipeline.stages.calibrate_camera import print_board

    return print_board(tmp_path_factory.mktemp("board") / "board.pdf", paper="a4", pattern=PATTERN,
                       square_mm=SQUARE_MM)


def _rasterize(pdf, tmp_path, dpi):
    import shutil
    import subprocess

    if shutil.which("pdftoppm") is None:
        pytest.skip("needs pdftoppm (Debian poppler-utils)")
    subprocess.run(["pdftoppm", "-r", str(dpi), "-gray", "-png", str(pdf), str(tmp_path / "p")], check=True)
    return cv2.imread(str(next(tmp_path.glob("p*.png"))), cv2.IMREAD_GRAYSCALE)


def test_the_board_pdf_is_one_a4_page(board_pdf):
    import re

    data = board_pdf.read_bytes()
    assert data.startswith(b"%PDF") and len(re.findall(rb"/Type\s*/Page\b", data)) == 1
    box = re.search(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)", data).groups()
    assert tuple(round(float(x)) for x in box) == (595, 842)  # A4 in points


def test_the_printed_board_is_to_scale(board_pdf, tmp_path):
    from colorglove.pipeline.stages.calibrate_camera import BOARD_SCALE_BAR_MM

    dpi = 300
    img = _rasterize(board_pdf, tmp_path, dpi)
    mm = 25.4 / dpi
    # the scale bar: the longest dark horizontal run in the page's lowest 30 mm (below the board)
    low = img[-int(30 / mm):]
    assert max(np.count_nonzero(row < 100) for row in low) * mm == pytest.approx(BOARD_SCALE_BAR_MM, abs=0.5)
    # the squares: inner corners found by the detector, 25 mm apart on the page
    (tmp_path / "s").mkdir()
    small = _rasterize(board_pdf, tmp_path / "s", 100)
    corners = find_checkerboard(cv2.cvtColor(small, cv2.COLOR_GRAY2BGR), PATTERN)
    assert corners is not None
    grid = corners.reshape(PATTERN[1], PATTERN[0], 2)  # the detector's row-major order
    steps = np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel() * 25.4 / 100
    assert np.median(steps) == pytest.approx(SQUARE_MM, abs=0.3)


def test_a_board_too_big_for_the_paper_is_refused(tmp_path):
    from colorglove.pipeline.stages.calibrate_camera import print_board

    with pytest.raises(InputError, match="does not fit on a4; use smaller squares"):
        print_board(tmp_path / "b.pdf", paper="a4", pattern=PATTERN, square_mm=40.0)
    with pytest.raises(InputError, match="--paper must be one of"):
        print_board(tmp_path / "b.pdf", paper="a5")
    assert not (tmp_path / "b.pdf").exists()


def test_verdict_thresholds():
    from colorglove.pipeline.stages.calibrate_camera import verdict

    assert verdict(0.3)[0] == "good"
    assert verdict(0.7)[0] == "usable"
    word, advice = verdict(1.4)
    assert word == "redo" and "printed at 100 %" in advice
    assert verdict(float("nan"))[0] == "none"


@pytest.mark.slow  # seconds of computation: left out of make test-fast
def test_a_1280x720_video_is_calibrated_at_its_own_size_with_a_verdict(tmp_path, cfg, caplog):
    from colorglove.pipeline.stages.calibrate_camera import summary

    true = Camera(1280, 720, 1000.0, 1000.0, 640.0, 360.0, np.zeros(5))
    rng = np.random.default_rng(21)
    path = tmp_path / "board720.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (1280, 720))
    for r, t in random_board_poses(true, PATTERN, SQUARE_MM, 8, rng):
        writer.write(render_checkerboard(true, PATTERN, SQUARE_MM, r, t, rng))
    writer.release()
    with caplog.at_level("INFO", logger="colorglove"):
        out = run(cfg, tmp_path / "art", path, step=1)
    cam = Camera.load(out)
    assert (cam.width, cam.height) == (1280, 720)
    assert abs(cam.fx / true.fx - 1) < 0.02
    line = summary(out)
    assert "1280x720" in line and ": good (" in line
    assert "RMS reprojection error" in caplog.text and "good" in caplog.text
    with art.open_artifact(out, "colorglove.camera") as a:
        assert a.attrs["verdict"] == "good"


def test_size_is_for_cameras_only(tmp_path):
    from colorglove.pipeline.stages.calibrate_camera import parse_size

    assert parse_size("1280x720") == (1280, 720) and parse_size(None) is None
    with pytest.raises(InputError, match="WIDTHxHEIGHT"):
        parse_size("1280*720")
    with pytest.raises(InputError, match="--size is for a camera index"):
        frames_from(tmp_path, size=(1280, 720))


def test_cli_prints_the_board_and_the_verdict(tmp_path):
    from typer.testing import CliRunner

    from colorglove.cli import app

    r = CliRunner().invoke(app, ["calibrate-camera", "--print-board", str(tmp_path / "b.pdf"), "--paper", "letter",
                                  "--square-mm", "23"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "b.pdf").read_bytes().startswith(b"%PDF")
    r = CliRunner().invoke(app, ["calibrate-camera", "--print-board", str(tmp_path / "c.pdf"), "--paper", "letter"])
    assert r.exit_code == 2 and "--square-mm 23 fits" in r.output
    r = CliRunner().invoke(app, ["calibrate-camera", "-a", str(tmp_path / "art")])
    assert r.exit_code == 0 and "no reprojection error: none" in r.output
    r = CliRunner().invoke(app, ["calibrate-camera", str(tmp_path), "--size", "12x"])
    assert r.exit_code == 2 and "WIDTHxHEIGHT" in r.output
