"""Stage outputs under faults (issue 21): synth never deletes what it did not write; render redoes broken chunks."""

from __future__ import annotations

import numpy as np
import pytest

from colorglove.runtime.errors import InputError


def test_synth_refuses_a_folder_holding_user_files(tmp_path):
    from colorglove.pipeline.stages.synth import _refuse_foreign

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(InputError, match="thesis.tex"):
        _refuse_foreign(mine)
    clip = tmp_path / "clip"
    (clip / "labels").mkdir(parents=True)
    for name in ("video.avi", "truth.jsonl", "meta.json", "labels/000000.png"):
        (clip / name).write_text("")
    _refuse_foreign(clip)  # a clip synth wrote: may be replaced
    (clip / "labels" / "notes.txt").write_text("")
    with pytest.raises(InputError, match="labels/notes.txt"):
        _refuse_foreign(clip)
    partial = tmp_path / "clip.partial"  # a killed run's leftovers (no meta.json yet) are ours
    (partial / "labels").mkdir(parents=True)
    (partial / "video.avi").write_text("")
    _refuse_foreign(partial, need_meta=False)
    killed = tmp_path / "killed.partial"  # killed while encoding: the encoder's own temporary video
    (killed / "labels").mkdir(parents=True)
    (killed / "video.partial.avi").write_text("")
    _refuse_foreign(killed, need_meta=False)


def test_a_truncated_render_chunk_is_not_reused(tmp_path):
    from colorglove.pipeline.stages.render import FIELDS, _chunk_ok

    good = tmp_path / "chunk_00000.npz"
    np.savez(good, **{k: np.zeros((5, 2)) for k in FIELDS})
    assert _chunk_ok(good, 5)
    assert not _chunk_ok(good, 6)
    cut = tmp_path / "chunk_00001.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
    assert not _chunk_ok(cut, 5)
