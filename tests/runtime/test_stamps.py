"""One currency check (colorglove.runtime.stamps): stamps, and the code version of a module tree."""

from __future__ import annotations

import textwrap

import pytest

from colorglove.runtime import stamps
from colorglove.runtime.stamps import Stamp


@pytest.fixture
def fake_package(tmp_path, monkeypatch):
    """A small ``colorglove`` tree: tracker imports normalize (inside a function) and errors;
    draw is imported by nothing the tracker imports."""
    root = tmp_path / "colorglove"
    (root / "runtime").mkdir(parents=True)
    files = {
        "__init__.py": '"""The package."""\n',
        "runtime/__init__.py": "",
        "runtime/errors.py": "class ColorgloveError(Exception):\n    pass\n",
        "runtime/tracker.py": textwrap.dedent('''\
            """The tracker."""
            from colorglove.runtime.errors import ColorgloveError


            def track(frame):
                """Track one frame."""
                from colorglove.runtime import normalize

                # why: the crop comes first
                return normalize.crop(frame)
            '''),
        "runtime/normalize.py": "def crop(frame):\n    return frame[1:]\n",
        "runtime/draw.py": "def draw(frame):\n    return frame\n",
    }
    for name, text in files.items():
        (root / name).write_text(text)
    monkeypatch.setattr(stamps, "_package_root", lambda: root)
    return root


def test_closure_follows_imports_including_function_local_ones(fake_package):
    assert stamps.module_closure(["colorglove.runtime.tracker"]) == [
        "colorglove", "colorglove.runtime", "colorglove.runtime.errors", "colorglove.runtime.normalize",
        "colorglove.runtime.tracker",
    ]
    with pytest.raises(ValueError, match="not a module"):
        stamps.module_closure(["colorglove.runtime.absent"])


def test_docstring_and_comment_edits_keep_the_code_hash_code_edits_change_it(fake_package):
    tracker = fake_package / "runtime" / "tracker.py"
    before = stamps.code_hash("colorglove.runtime.tracker")
    assert stamps.code_hash("colorglove.runtime.tracker") == before
    text = tracker.read_text()
    tracker.write_text(text.replace('"""Track one frame."""', '"""Track one frame: a longer docstring."""')
                       .replace("# why: the crop comes first", "# a new comment\n    # and another")
                       .replace('"""The tracker."""', '"""The tracker, documented anew."""'))
    assert stamps.code_hash("colorglove.runtime.tracker") == before
    (fake_package / "runtime" / "draw.py").write_text("def draw(frame):\n    return None\n")  # not imported
    assert stamps.code_hash("colorglove.runtime.tracker") == before
    (fake_package / "runtime" / "normalize.py").write_text("def crop(frame):\n    return frame[2:]\n")
    after = stamps.code_hash("colorglove.runtime.tracker")
    assert after != before  # an imported module's code changed
    tracker.write_text(tracker.read_text().replace("return normalize.crop(frame)", "return normalize.crop(frame[::-1])"))
    assert stamps.code_hash("colorglove.runtime.tracker") not in (before, after)


def test_an_edit_of_an_output_neutral_module_keeps_the_code_hash(fake_package):
    # errors.py is imported by the tracker but words messages only: editing it must not make every
    # clip stale; an edit of normalize.py, which computes, must.
    assert "colorglove.runtime.errors" in stamps.OUTPUT_NEUTRAL
    assert "colorglove.runtime.errors" in stamps.module_closure(["colorglove.runtime.tracker"])
    before = stamps.code_hash("colorglove.runtime.tracker")
    (fake_package / "runtime" / "errors.py").write_text("class ColorgloveError(Exception):\n    code = 2\n")
    assert stamps.code_hash("colorglove.runtime.tracker") == before
    (fake_package / "runtime" / "normalize.py").write_text("def crop(frame):\n    return frame[3:]\n")
    assert stamps.code_hash("colorglove.runtime.tracker") != before


def test_output_neutral_modules_exist():
    for name in stamps.OUTPUT_NEUTRAL:
        assert stamps.module_file(name) is not None, name


def test_a_function_with_only_a_docstring_still_hashes(fake_package):
    (fake_package / "runtime" / "draw.py").write_text('def draw(frame):\n    """Nothing yet."""\n')
    first = stamps.code_hash("colorglove.runtime.draw")
    (fake_package / "runtime" / "draw.py").write_text('def draw(frame):\n    """Still nothing."""\n')
    assert stamps.code_hash("colorglove.runtime.draw") == first


def test_stamp_round_trip_and_currency(tmp_path):
    stamp = Stamp(depends={"synth": {"fps": 30.0}, "extra": {"pair": (1, 2)}}, inputs={"glove": "ab"}, code="c1")
    assert Stamp.from_json(stamp.to_json()) == stamp  # a tuple stored as a list compares equal
    assert stamp.key() == Stamp.from_json(stamp.to_json()).key()
    assert not stamps.is_current(tmp_path, stamp)  # nothing recorded yet
    stamps.write_stamp(tmp_path, stamp)
    assert (tmp_path / "stamp.json").is_file() and not list(tmp_path.glob("*.partial"))
    assert stamps.is_current(tmp_path, stamp)
    for changed in (Stamp(stamp.depends, {"glove": "ac"}, "c1"), Stamp(stamp.depends, stamp.inputs, "c2"),
                    Stamp({"synth": {"fps": 25.0}}, stamp.inputs, "c1")):
        assert not stamps.is_current(tmp_path, changed)
    (tmp_path / "stamp.json").write_text("{not json")
    assert stamps.read_stamp(tmp_path) is None and not stamps.is_current(tmp_path, stamp)
    # The tracked-clip caches' stamp before this module: hashes joined by colons, not JSON.
    for old in ("ab12:cd34:{'ik': True}:{}", "[1, 2]", "3"):
        assert Stamp.parse(old) is None


def test_render_chunks_and_clips_use_the_stamp(tmp_path):
    """Render's chunk folder and a synthetic clip are keyed by ``Stamp`` with the code of their
    own module tree (so an edit of the tracker does not re-render, one of the renderer does)."""
    from colorglove.pipeline import stages
    from colorglove.pipeline.stages import render, synth
    from colorglove.runtime.config import resolve

    cfg = resolve("small")
    plan = stages.Plan(tmp_path / "database.h5", "colorglove.database", {}, {"render": {"size": 96}}, False)
    chunk = render.chunk_stamp(plan)
    assert chunk.code == stamps.code_hash("colorglove.pipeline.stages.render")
    assert "colorglove.pipeline.rendering.gl" in stamps.module_closure(["colorglove.pipeline.stages.render"])
    assert "colorglove.runtime.tracker" not in stamps.module_closure(["colorglove.pipeline.stages.render"])
    clip = synth.clip_stamp(cfg, {"motion": "medley"}, {"glove": "ab"})
    assert clip.code == stamps.code_hash("colorglove.pipeline.stages.synth")
    assert clip.depends["synth"] == {k: cfg["synth"][k] for k in synth.CLIP_KEYS}
