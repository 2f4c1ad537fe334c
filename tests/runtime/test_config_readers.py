"""Every configuration key has a reader: a key nothing reads is a setting that silently does nothing.

The package's sources (not the tests, not the schema itself) are parsed with ``ast`` and
every read of a configuration value is collected:

- ``X["section"]["key"]`` (``cfg["render"]["size"]``, ``a.config["render"]["distance_mm"]``);
- ``name["key"]`` or ``name.get("key")`` where ``name = X["section"]`` in the same file
  (``rc = cfg["render"]`` ... ``rc["chunk"]``);
- ``X.get("section.key")``.

A key of ``colorglove.runtime.config.SCHEMA`` with none of these fails the test.  The
analysis is checked on a snippet too, so that it can be seen to fail.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import colorglove
from colorglove.runtime.config import SCHEMA

ROOT = Path(colorglove.__file__).parent
#: Not readers: the cross-key checks of a resolved configuration (``Config.validate``).
NOT_READERS = ("validate",)


def _const(node: ast.AST) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def config_reads(source: str, schema: dict = SCHEMA) -> set[tuple[str, str]]:
    """(section, key) pairs of ``schema`` that ``source`` reads (see the module docstring);
    functions named in ``NOT_READERS`` are left out."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef):
            node.body = [n for n in node.body if not (isinstance(n, ast.FunctionDef) and n.name in NOT_READERS)]
    aliases: dict[str, set[str]] = defaultdict(set)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Subscript):
            section = _const(node.value.slice)
            if section in schema:
                for target in node.targets:
                    if isinstance(target, ast.Name):
                        aliases[target.id].add(section)
    reads: set[tuple[str, str]] = set()

    def add(sections, key):
        reads.update((s, key) for s in sections if key in schema[s])

    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and (key := _const(node.slice)) is not None:
            inner = node.value
            if isinstance(inner, ast.Subscript) and _const(inner.slice) in schema:
                add([_const(inner.slice)], key)
            elif isinstance(inner, ast.Name) and inner.id in aliases:
                add(aliases[inner.id], key)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" \
                and node.args and (key := _const(node.args[0])) is not None:
            if "." in key and key.split(".", 1)[0] in schema:
                add([key.split(".", 1)[0]], key.split(".", 1)[1])
            elif isinstance(node.func.value, ast.Name) and node.func.value.id in aliases:
                add(aliases[node.func.value.id], key)
    return reads


def package_sources() -> list[Path]:
    # The packages pyproject.toml ships, and only those: the checkout also holds virtual
    # environments (.venv-peer with mediapipe took 45 s to parse), build outputs and the tests.
    import tomllib

    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    folders = [ROOT.joinpath(*name.split(".")[1:]) for name in packages]
    return sorted(p for folder in folders for p in folder.glob("*.py"))


def test_the_analysis_finds_reads_and_misses_unread_keys():
    schema = {"render": {"size": None, "chunk": None, "workers": None}, "search": {"k": None, "shortlist": None}}
    snippet = """
def stage(cfg, a):
    rc = cfg["render"]
    n = rc["chunk"]
    size = a.config["render"]["size"]
    return cfg.get("search.k"), rc.get("nope")


class Config:
    def validate(self, cfg):
        return cfg["render"]["workers"]
"""
    assert config_reads(snippet, schema) == {("render", "chunk"), ("render", "size"), ("search", "k")}
    # render.workers (only validated) and search.shortlist are read by nothing here: the real
    # test would fail on them.


def test_every_configuration_key_has_a_reader():
    reads: set[tuple[str, str]] = set()
    for path in package_sources():
        reads |= config_reads(path.read_text())
    unread = sorted(f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys if (s, k) not in reads)
    assert not unread, f"configuration keys nothing reads: {', '.join(unread)}"


def declared_sections(source: str) -> set[str] | None:
    """Sections a stage module says it depends on: tuples of names passed as ``sections=`` and
    a module-level ``SECTIONS = (...)``; None when it declares none."""
    tree = ast.parse(source)
    found: set[str] | None = None
    for node in ast.walk(tree):
        value = None
        if isinstance(node, ast.keyword) and node.arg == "sections":
            value = node.value
        elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "SECTIONS" for t in node.targets):
            value = node.value
        if isinstance(value, ast.Tuple):
            found = (found or set()) | {c for e in value.elts if (c := _const(e)) is not None}
    return found


def test_a_stage_reads_only_the_sections_it_depends_on():
    """A stage reading a section it does not depend on would stay "current" after that section
    changed (the converse, depending on more than it reads, is what rebuilt the letter library
    on a [track] edit; that one is tested through ``plan`` in test_tracker_settings.py)."""
    stage_modules = sorted((ROOT / "pipeline" / "stages").glob("*.py")) + [ROOT / "apps" / "fingerspell" / "build.py"]
    checked = 0
    for path in stage_modules:
        source = path.read_text()
        declared = declared_sections(source)
        if declared is None:
            continue
        read = {section for section, _ in config_reads(source)}
        declared |= {"project"}  # stages.plan always adds [project] (the seed) to what a stage depends on
        assert read <= declared, f"{path.name} reads {sorted(read - declared)} but does not depend on it"
        checked += 1
    assert checked >= 8
