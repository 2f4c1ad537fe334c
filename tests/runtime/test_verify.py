"""Artifact verification on load (issue 21): hashes, structure, values, moved folders."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime import verify


def _write(path, **datasets):
    return art.write_artifact(path, "colorglove.test_artifact", config={"hand": {"scale": 1.0}}, datasets=datasets)


def _open(path):
    verify.forget()
    return art.open_artifact(path, "colorglove.test_artifact")


def test_a_flipped_byte_is_caught_and_named(tmp_path):
    p = _write(tmp_path / "test.h5", big=np.arange(10_000, dtype=np.int64), small=np.zeros(3))
    _open(p).close()
    with h5py.File(p, "r") as f:
        offset = f["big"].id.get_offset()
    with open(p, "r+b") as fh:
        fh.seek(offset + 800)
        b = fh.read(1)
        fh.seek(offset + 800)
        fh.write(bytes([b[0] ^ 1]))
    with pytest.raises(verify.CorruptArtifactError, match="dataset big does not match"):
        _open(p)


def test_string_datasets_hash_deterministically(tmp_path):
    a = _write(tmp_path / "a.h5", names=np.array(["asl", "gesture"]))
    b = _write(tmp_path / "b.h5", names=np.array(["asl", "gesture"]))
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert verify.dataset_hashes(fa) == verify.dataset_hashes(fb)
    _open(a).close()


def test_files_written_before_per_dataset_hashes_are_verified_by_their_content_hash(tmp_path):
    p = _write(tmp_path / "test.h5", x=np.arange(100.0))
    with h5py.File(p, "r+") as f:  # what today's main writes: no dataset_hashes
        del f.attrs["dataset_hashes"]
    _open(p).close()
    with h5py.File(p, "r+") as f:
        f["x"][5] = 7.0
    with pytest.raises(verify.CorruptArtifactError, match="content hash"):
        _open(p)


def test_external_links_and_storage_are_refused(tmp_path):
    secret = tmp_path / "secret.h5"
    with h5py.File(secret, "w") as f:
        f["data"] = np.zeros(3)
    p = _write(tmp_path / "test.h5", x=np.zeros(3))
    with h5py.File(p, "r+") as f:
        f["leak"] = h5py.ExternalLink(str(secret), "/data")
    with pytest.raises(verify.CorruptArtifactError, match="external link"):
        _open(p)
    raw = tmp_path / "raw.bin"
    raw.write_bytes(bytes(24))
    p2 = _write(tmp_path / "test2.h5", x=np.zeros(3))
    with h5py.File(p2, "r+") as f:
        f.create_dataset("leak", shape=(3,), dtype="f8", external=[(str(raw), 0, 24)])
    with pytest.raises(verify.CorruptArtifactError, match="external file"):
        _open(p2)


def test_recorded_configuration_is_validated(tmp_path):
    p = _write(tmp_path / "test.h5", x=np.zeros(3))
    with h5py.File(p, "r+") as f:
        f.attrs["config"] = json.dumps({"hand": {"scale": float("nan")}})
    with pytest.raises(verify.CorruptArtifactError, match="finite"):
        _open(p)


def test_inputs_are_found_beside_a_moved_folder(tmp_path):
    src = tmp_path / "a"
    inp = _write(src / "test.h5", x=np.zeros(3))
    out = art.write_artifact(src / "out.h5", "colorglove.test_artifact", config={}, datasets={"y": np.ones(2)},
                             inputs={"x": inp})
    rec = json.loads(h5py.File(out, "r").attrs["inputs"])["x"]
    assert rec["relpath"] == "test.h5"
    moved = tmp_path / "b"
    shutil.move(src, moved)
    assert verify.resolve_input(moved / "out.h5", rec) == moved / "test.h5"
    _write(moved / "test.h5", x=np.ones(3))  # the input changed in the moved folder: out is stale
    verify.forget()
    with pytest.raises(art.StaleArtifactError):
        art.open_artifact(moved / "out.h5", "colorglove.test_artifact")


def test_large_files_verify_in_the_background_and_consumers_wait(tmp_path, monkeypatch):
    monkeypatch.setattr(verify, "BACKGROUND_BYTES", 1)
    p = _write(tmp_path / "test.h5", x=np.arange(1000.0))
    with h5py.File(p, "r+") as f:
        f["x"][0] = -1.0
    verify.forget()
    art.open_artifact(p, "colorglove.test_artifact").close()  # returns at once; the hash runs behind
    with pytest.raises(verify.CorruptArtifactError):
        verify.wait_pending([p])
