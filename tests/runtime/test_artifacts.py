import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from colorglove.runtime import artifacts as art
from colorglove.runtime.config import resolve

SCHEMA = "colorglove.test_artifact"


def _write(path, data=None, inputs=None, depends=None):
    cfg = resolve("small")
    data = data if data is not None else {"x": np.arange(10, dtype=np.float32), "g": {"y": np.eye(3)}}
    return art.write_artifact(path, SCHEMA, config=cfg, datasets=data, inputs=inputs, depends=depends)


def test_round_trip(tmp_path):
    p = _write(tmp_path / "a.h5", {"x": np.arange(5), "name": "hello", "labels": np.array(["a", "bc"]), "g": {"y": np.ones((2, 2))}})
    with art.open_artifact(p, SCHEMA) as a:
        assert a.attrs["schema"] == SCHEMA
        assert a.attrs["schema_version"] == art.SCHEMAS[SCHEMA].version
        assert a.config["poses"]["n_database"] == resolve("small")["poses"]["n_database"]
        np.testing.assert_array_equal(a["x"], np.arange(5))
        assert a["name"] == "hello"
        assert list(a["labels"]) == ["a", "bc"]
        np.testing.assert_array_equal(a["g"]["y"], np.ones((2, 2)))
        assert a.attrs["complete"]
        assert len(a.attrs["content_hash"]) == 64
    assert not art.temp_path_for(p).exists()


def test_content_hash_depends_on_data(tmp_path):
    h1 = art.read_content_hash(_write(tmp_path / "a.h5", {"x": np.arange(5)}))
    h2 = art.read_content_hash(_write(tmp_path / "b.h5", {"x": np.arange(5)}))
    h3 = art.read_content_hash(_write(tmp_path / "c.h5", {"x": np.arange(6)}))
    assert h1 == h2 != h3


def test_missing_names_file_and_command(tmp_path):
    with pytest.raises(art.MissingArtifactError, match=r"glove\.h5: does not exist; rebuild it with `colorglove design-glove`"):
        art.open_artifact(tmp_path / "glove.h5", "colorglove.glove")


def test_wrong_schema(tmp_path):
    p = _write(tmp_path / "a.h5")
    with pytest.raises(art.SchemaMismatchError, match=r"is a colorglove\.test_artifact artifact; expected colorglove\.glove.*design-glove"):
        art.open_artifact(p, "colorglove.glove")
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["x"] = 1
    with pytest.raises(art.SchemaMismatchError, match="has no schema attribute"):
        art.open_artifact(plain, SCHEMA)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(art.SchemaMismatchError, match="not a readable HDF5 file"):
        art.open_artifact(junk, SCHEMA)


@pytest.mark.parametrize("found, word", [(0, "older"), (99, "newer")])
def test_version_mismatch(tmp_path, found, word):
    p = _write(tmp_path / "a.h5")
    with h5py.File(p, "a") as f:
        f.attrs["schema_version"] = found
    expected = art.SCHEMAS[SCHEMA].version
    with pytest.raises(art.VersionMismatchError, match=rf"{word} colorglove\.test_artifact schema version {found}.*reads version {expected}"):
        art.open_artifact(p, SCHEMA)


def test_stale_input_hash(tmp_path):
    src = _write(tmp_path / "src.h5", {"x": np.arange(3)})
    out = _write(tmp_path / "out.h5", {"y": np.arange(2)}, inputs={"source": src})
    depends = {"k": 1}
    art.open_artifact(out, SCHEMA).close()
    _write(src, {"x": np.arange(4)})  # the input changes after out was built
    with pytest.raises(art.StaleArtifactError, match=r"out\.h5: was built from source .*src\.h5 with content hash"):
        art.open_artifact(out, SCHEMA)
    assert not art.is_current(out, SCHEMA, depends=depends, inputs={"source": src})


def test_damaged_input_names_itself_not_the_file_built_from_it(tmp_path):
    # A rewritten input with a new content hash makes out.h5 stale, but when the input itself is
    # invalid (here: its configuration is not JSON), rebuilding out.h5 would not help: the error
    # must name src.h5.
    src = _write(tmp_path / "src.h5", {"x": np.arange(3)})
    out = _write(tmp_path / "out.h5", {"y": np.arange(2)}, inputs={"source": src})
    _write(src, {"x": np.arange(4)})
    with h5py.File(src, "r+") as f:
        f.attrs["config"] = "{not json"
    with pytest.raises(art.ArtifactError, match=r"src\.h5: its config attribute is not valid JSON") as info:
        art.open_artifact(out, SCHEMA)
    assert "out.h5" not in str(info.value)


def test_is_current_tracks_depends_and_inputs(tmp_path):
    src = _write(tmp_path / "src.h5", {"x": np.arange(3)})
    out = _write(tmp_path / "out.h5", inputs={"source": src}, depends={"poses": {"n": 1}})
    assert art.is_current(out, SCHEMA, depends={"poses": {"n": 1}}, inputs={"source": src})
    assert not art.is_current(out, SCHEMA, depends={"poses": {"n": 2}}, inputs={"source": src})
    assert not art.is_current(out, SCHEMA, depends={"poses": {"n": 1}}, inputs={})
    assert not art.is_current(tmp_path / "none.h5", SCHEMA, depends={}, inputs={})


def test_exception_during_write_leaves_nothing(tmp_path):
    p = tmp_path / "a.h5"
    with pytest.raises(RuntimeError):
        with art.writing(p, SCHEMA, config={}) as f:
            f["x"] = np.arange(3)
            raise RuntimeError("boom")
    assert not p.exists()
    assert not art.temp_path_for(p).exists()


def test_killed_write_leaves_no_complete_artifact(tmp_path):
    """A process killed in the middle of writing leaves only a .partial file that never opens as whole."""
    p = tmp_path / "a.h5"
    script = textwrap.dedent(
        f"""
        import os, numpy as np
        from colorglove.runtime import artifacts as art
        with art.writing({str(p)!r}, {SCHEMA!r}, config={{}}) as f:
            f["x"] = np.arange(1000)
            f.flush()
            os._exit(9)  # killed: no cleanup, no rename
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], cwd=str(tmp_path))
    assert proc.returncode == 9
    assert not p.exists()
    partial = art.temp_path_for(p)
    assert partial.exists()
    with pytest.raises(art.MissingArtifactError, match=r"unfinished a\.h5\.partial"):
        art.open_artifact(p, SCHEMA)
    # even renamed by hand, the unfinished file says so
    partial.rename(p)
    with pytest.raises((art.IncompleteArtifactError, art.SchemaMismatchError)):
        art.open_artifact(p, SCHEMA)
