"""Shared fixtures: a tiny database built once per test session in a temporary folder.

``tiny_artifacts`` runs the whole offline pipeline (glove, poses, render,
features, codes, training clips, colour table, priors) on a preset far
smaller than ``small`` so that tests of the stages downstream of it (the
tracker, the benchmark, finger spelling) have real artifacts to load.
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("OMP_NUM_THREADS", "1")

TINY_OVERRIDES = [
    "hand.mesh_faces=1500",
    "poses.n_collection=400",
    "poses.n_configs=40",
    "poses.n_orientations=12",
    "poses.n_database=480",
    "render.size=64",
    "render.chunk=120",
    "codes.n_bits=64",
    "codes.n_pairs=300",
    "codes.pair_subset=480",
    "synth.seconds=1.0",
    "synth.training_seconds=1.0",
    # Tracked letter exemplars cost minutes of rendering; one test builds a few itself.
    "fingerspell.training_repeats=0",
    # The letter model from the authored letters alone (fitting real signers costs minutes).
    "fingerspell_real.fit_per_letter=0",
]


@pytest.fixture(scope="session")
def tiny_overrides() -> list[str]:
    """The ``--set`` overrides of the tiny preset over ``small``."""
    return list(TINY_OVERRIDES)


@pytest.fixture(scope="session")
def tiny_config():
    from colorglove.runtime.config import resolve

    return resolve("small", TINY_OVERRIDES)


@pytest.fixture(scope="session")
def tiny_artifacts(tmp_path_factory, tiny_config):
    """A built artifacts folder (a few hundred entries); do not modify it in tests."""
    from colorglove.apps.build import build_all

    folder = tmp_path_factory.mktemp("tiny_artifacts")
    build_all(tiny_config, folder)
    return folder


#: Fixtures that build or render: a test using one is `slow` (left out of `make test-fast`).
SLOW_FIXTURES = {"tiny_artifacts"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if SLOW_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
