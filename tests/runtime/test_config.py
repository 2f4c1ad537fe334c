import pytest

from colorglove.runtime.config import SCHEMA, ConfigError, defaults, parse_override, resolve, seed_for


def test_presets_resolve_and_validate():
    full = resolve("default")
    small = resolve("small")
    assert full["poses"]["n_database"] == 100_000
    assert full["codes"]["n_bits"] == 192
    assert small["poses"]["n_database"] < full["poses"]["n_database"]
    # every key of the schema is present after resolution
    for section, keys in SCHEMA.items():
        assert set(small[section]) == set(keys)


def test_override_wins_over_preset_and_is_typed():
    cfg = resolve("small", ["poses.n_database=50", "render.platform=egl", "synth.fps=25"])
    assert cfg["poses"]["n_database"] == 50
    assert cfg["render"]["platform"] == "egl"
    assert cfg["synth"]["fps"] == 25.0 and isinstance(cfg["synth"]["fps"], float)


@pytest.mark.parametrize(
    "override, message",
    [
        ("poses.bogus=1", r"unknown config key poses\.bogus"),
        ("nosuch.key=1", r"unknown config section 'nosuch'"),
        ("poses.n_database=abc", r"poses\.n_database must be int, got str 'abc'"),
        ("poses.n_database=2.5", r"poses\.n_database must be int"),
        ("track.ik=1", r"track\.ik must be bool"),
        ("codes.n_bits=0", r"codes\.n_bits = 0 is out of range"),
        ("render.platform=glx", r"render\.platform must be one of osmesa, egl"),
        ("codes.n_bits=100", r"multiple of 8"),
        ("poses.n_database=1000000", r"smaller than poses\.n_database"),
        ("noequals", r"section\.key=value"),
    ],
)
def test_bad_values_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        resolve("small", [override])


def test_unknown_preset_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        resolve("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text("[poses\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        resolve(str(bad))
    typo = tmp_path / "typo.toml"
    typo.write_text("[poses]\nn_databse = 5\n")
    with pytest.raises(ConfigError, match="unknown config key poses.n_databse"):
        resolve(str(typo))


def test_a_folder_named_like_a_preset_does_not_hide_it(tmp_path, monkeypatch):
    (tmp_path / "large").mkdir()  # e.g. the artifacts folder of the large preset, in the working folder
    monkeypatch.chdir(tmp_path)
    assert resolve("large")["poses"]["n_database"] == 1_000_000


def test_parse_override_reads_toml_values():
    assert parse_override("a.b=3") == ("a", "b", 3)
    assert parse_override("a.b=true") == ("a", "b", True)
    assert parse_override("a.b=osmesa") == ("a", "b", "osmesa")


def test_stage_seeds_differ_and_are_stable():
    cfg = resolve("small")
    assert seed_for(cfg, "render") == seed_for(resolve("small"), "render")
    assert seed_for(cfg, "render") != seed_for(cfg, "synth")
    assert seed_for(cfg, "render") != seed_for(resolve("small", ["project.seed=1"]), "render")


def test_defaults_are_a_fresh_copy():
    d = defaults()
    d["poses"]["n_database"] = -1
    assert defaults()["poses"]["n_database"] == 100_000


def test_the_large_preset_resolves_to_a_million_entries():
    large = resolve("large")
    p = large["poses"]
    assert p["n_database"] == 1_000_000
    assert (p["n_configs"], p["n_orientations"]) == (1000, 1000)
    assert p["n_configs"] * p["n_orientations"] >= p["n_database"]
    assert large["codes"]["n_bits"] == resolve("default")["codes"]["n_bits"]
    # a million entries is above the flat scan's limit: the build gives it an inverted file
    assert large["index"]["kind"] == "auto" and large["index"]["flat_max_entries"] < p["n_database"]
    assert resolve("default")["index"]["flat_max_entries"] >= resolve("default")["poses"]["n_database"]
