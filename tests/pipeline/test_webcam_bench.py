"""The webcam bench's pieces that need no database (colorglove.pipeline.bench.webcam)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from colorglove.pipeline.bench.webcam import derive_clip, linked_artifacts, markdown
from colorglove.pipeline.rendering.camera_effects import encode_video
from colorglove.runtime.video import read_video


def _clip(folder, n=5):
    folder.mkdir()
    rng = np.random.default_rng(0)
    encode_video([rng.integers(60, 200, (48, 64, 3), dtype=np.uint8) for _ in range(n)], folder / "video.avi", fps=30.0)
    (folder / "truth.jsonl").write_text("".join(json.dumps({"type": "frame", "index": i}) + "\n" for i in range(-1, n)))
    (folder / "labels").mkdir()
    for i in range(n):
        (folder / "labels" / f"{i:06d}.png").write_bytes(b"png")
    (folder / "meta.json").write_text(json.dumps({"fps": 30.0, "frames": n}))
    return folder


def test_a_derived_clip_is_the_source_through_the_webcam_with_its_truth(tmp_path):
    src = _clip(tmp_path / "src")
    out = derive_clip(src, tmp_path / "warm", "warm", seed=3)
    a, b = read_video(src / "video.avi"), read_video(out / "video.avi")
    assert len(b) == 5 and b[0].shape == a[0].shape
    assert b[0][..., 2].mean() > a[0][..., 2].mean() + 10  # the warm cast
    assert (out / "truth.jsonl").read_text() == (src / "truth.jsonl").read_text()
    assert json.loads((out / "meta.json").read_text())["webcam"] == "warm"
    stamp = (out / "video.avi").stat().st_mtime_ns
    derive_clip(src, tmp_path / "warm", "warm", seed=3)  # current: kept
    assert (out / "video.avi").stat().st_mtime_ns == stamp
    short = derive_clip(src, tmp_path / "short", None, seed=3, max_frames=2)
    assert len(read_video(short / "video.avi")) == 2 and len((short / "truth.jsonl").read_text().splitlines()) == 3
    assert sorted(p.name for p in (short / "labels").iterdir()) == ["000000.png", "000001.png"]


def test_linked_artifacts_leave_out_a_user_table(tmp_path):
    art = tmp_path / "art"
    art.mkdir()
    for name in ("glove.h5", "colors.h5", "colors_user.h5"):
        (art / name).write_bytes(b"x")
    folder = linked_artifacts(art, tmp_path / "linked")
    assert sorted(p.name for p in folder.iterdir()) == ["colors.h5", "glove.h5"]
    assert all(p.is_symlink() for p in folder.iterdir())


def test_the_markdown_table_says_when_a_calibration_refused():
    row = {"synthetic": {"mpjpe_mm": 30.0, "found_rate": 0.5, "glove_pixel_accuracy": 0.7},
           "masks": {"mpjpe_mm": 12.0, "found_rate": 1.0, "glove_pixel_accuracy": 0.9},
           "video": {"error": "no pixels of blue", "mpjpe_mm": None, "found_rate": 0.0, "glove_pixel_accuracy": None}}
    ok = {**row, "video": {"mpjpe_mm": 12.5, "found_rate": 1.0, "glove_pixel_accuracy": 0.9}}
    text = markdown({"conditions": {"warm": row, "cool": ok}})
    assert "| warm | 30.0 (0.50, 0.700) | 12.0 (1.00, 0.900) | refused | n/a |" in text
    assert "| cool |" in text and "+0.5 |" in text


def _metrics(mpjpe):
    return {"mpjpe_mm": mpjpe, "found_rate": 1.0, "glove_pixel_accuracy": 0.8}


def test_several_draws_are_averaged_and_the_gap_gets_its_standard_error():
    from colorglove.pipeline.bench.webcam import _mean_over_draws, draw_seed_name, gap_over_draws

    assert draw_seed_name("webcam-bench:test", 0) == "webcam-bench:test"  # draw 0: the one-draw bench's clips
    assert draw_seed_name("webcam-bench:test", 2) == "webcam-bench:test:draw2"
    draws = [{"synthetic": _metrics(30.0), "masks": _metrics(m), "video": v}
             for m, v in ((14.0, _metrics(17.0)), (20.0, _metrics(21.0)), (16.0, {"error": "refused"}))]
    video = _mean_over_draws([d["video"] for d in draws])
    assert video["mpjpe_mm"] == 19.0 and video["refused_draws"] == 1 and video["per_draw_mpjpe_mm"] == [17.0, 21.0, None]
    assert "error" not in video  # calibrated in two of three draws: a result, with its refusal counted
    gap = gap_over_draws(draws)
    assert gap["per_draw_mm"] == [3.0, 1.0] and gap["mean_mm"] == 2.0  # only draws where both calibrated
    assert gap["standard_error_mm"] == pytest.approx(1.0)  # sd sqrt(2) / sqrt(2)
    refused_everywhere = _mean_over_draws([{"error": "no blue"}, {"error": "no blue"}])
    assert refused_everywhere["error"] == "no blue" and refused_everywhere["mpjpe_mm"] is None
    result = {"draws": 3, "conditions": {"cool": {t: _mean_over_draws([d[t] for d in draws]) for t in draws[0]}},
              "gap_video_minus_masks": {"cool": gap}}
    text = markdown(result)
    assert "| cool | 30.0 (1.00, 0.800) | 16.7 (1.00, 0.800) | 19.0 (1.00, 0.800, 1 refused) | +2.0 +- 1.0 | +3.0, +1.0 |" in text


def test_the_bench_averages_four_draws_unless_told(monkeypatch):
    from colorglove.pipeline.bench import webcam
    from colorglove.runtime.errors import ConfigError

    monkeypatch.delenv(webcam.DRAWS_ENV, raising=False)
    assert (webcam.bench_draws(quick=True), webcam.bench_draws(quick=False)) == (1, webcam.DRAWS)
    monkeypatch.setenv(webcam.DRAWS_ENV, "2")
    assert webcam.bench_draws(quick=False) == 2
    monkeypatch.setenv(webcam.DRAWS_ENV, "0")
    with pytest.raises(ConfigError, match="COLORGLOVE_BENCH_WEBCAM_DRAWS must be a positive whole number"):
        webcam.bench_draws(quick=False)


def test_the_synthetic_table_never_trains_on_a_webcam_clip(tmp_path):
    import pytest

    from colorglove.pipeline.stages import calibrate_colors
    from colorglove.runtime.config import resolve
    from colorglove.runtime.errors import InputError

    clip = derive_clip(_clip(tmp_path / "src"), tmp_path / "dim", "dim", seed=1)
    with pytest.raises(InputError, match="is a `synth --webcam` test clip; the synthetic colour table never trains"):
        calibrate_colors.run(resolve("small", []), tmp_path / "art", [clip], user=False)
    assert not (tmp_path / "art" / "colors.h5").exists()


def test_the_webcam_sections_run_only_when_switched_on(monkeypatch, tmp_path):
    """About 40 minutes on the small preset: `make bench` (and its quick mode, and the tests' tiny
    preset) gets `available: False` and the switch to set, unless COLORGLOVE_BENCH_WEBCAM=1."""
    from types import SimpleNamespace

    from colorglove.apps.fingerspell import webcam_bench
    from colorglove.pipeline.bench import webcam
    from colorglove.pipeline.bench.report import SECTIONS

    assert ("webcam", webcam.section) in SECTIONS
    monkeypatch.delenv(webcam.ENABLE_ENV, raising=False)
    ctx = SimpleNamespace(report={}, quick=True, cfg=None, artifacts=tmp_path, out=tmp_path)
    webcam.section(ctx)
    webcam_bench.section(ctx)
    for key in ("webcam", "webcam_letters"):
        assert ctx.report[key]["available"] is False and webcam.ENABLE_ENV in ctx.report[key]["reason"]
    assert not (tmp_path / "webcam").exists()
    monkeypatch.setenv(webcam.ENABLE_ENV, "1")
    assert webcam.enabled()

