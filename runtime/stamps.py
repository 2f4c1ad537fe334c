"""One answer to "is this output current?": a stamp of what made it.

A ``Stamp`` has three parts, the same three an artifact's dependencies have:

- ``depends``: the configuration it was made with (the sections or keys its producer reads,
  plus anything else that changes it, e.g. a clip's motion name), a JSON-able mapping;
- ``inputs``: ``{name: content hash}`` of what it was made from (artifacts' ``content_hash``,
  another stamp's ``key()``, a file's sha256);
- ``code``: the version of the code that produces it.

An output is current when the stamp recorded with it equals the stamp its producer would
write now.  The stamp is kept where the output is: an HDF5 artifact holds it as its root
attributes ``depends`` / ``inputs`` / ``package_version`` (``colorglove.runtime.artifacts``,
whose layout predates this module and is read as a stamp unchanged); a folder output (a
synthetic clip, the render's chunk folder) as ``stamp.json`` beside it; a cache file
(tracked clips) inside itself.

``code`` of an artifact is the package version: artifacts take minutes to an hour to
build, so a refactor must not rebuild them; a bump of the version (or of the schema
version) does.  ``code`` of a cache or a folder output is ``code_hash(modules)``: the
modules that produce it and everything of ``colorglove`` they import, each parsed and
dumped by ``ast`` with docstrings dropped, so an edit of a comment, a docstring or the
layout of a line leaves it current and any edit of what runs makes it stale (but in the few
``OUTPUT_NEUTRAL`` modules, which cannot change what a stage computes).  That is
automatic (a per-module version constant is only as good as the discipline of bumping it,
and a forgotten bump silently reuses wrong results); its cost is that a pure rename also
re-renders or re-tracks.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

#: The package whose modules ``code_hash`` follows (imports of anything else are left out:
#: third-party code changes with the environment, not with an edit here).
PACKAGE = "colorglove"
#: File name of a folder output's stamp.
STAMP_FILE = "stamp.json"


@dataclass(frozen=True)
class Stamp:
    """What an output was made from: configuration, inputs' content hashes, code version."""

    depends: Mapping[str, Any] = field(default_factory=dict)
    inputs: Mapping[str, str] = field(default_factory=dict)
    code: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"depends": _plain(self.depends), "inputs": dict(sorted(self.inputs.items())), "code": self.code}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Stamp:
        d = json.loads(text)
        return cls(d.get("depends", {}), d.get("inputs", {}), d.get("code", ""))

    @classmethod
    def parse(cls, text: str) -> Stamp | None:
        """``from_json``, or None for text that is no stamp (e.g. a cache's stamp of an older
        format): an output whose stamp cannot be read is simply not current."""
        try:
            return cls.from_json(text)
        except (ValueError, AttributeError, TypeError):
            return None

    def key(self) -> str:
        """sha256 of the stamp: what an output made from this one records as its input hash."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Stamp) and self.to_json() == other.to_json()

    def __hash__(self) -> int:
        return hash(self.to_json())


def _plain(value: Any) -> Any:
    """A JSON round trip: tuples become lists, so a stamp compares equal to its stored form."""
    return json.loads(json.dumps(value, sort_keys=True))


def read_stamp(path: Path | str) -> Stamp | None:
    """The stamp in a ``stamp.json`` file (a folder is looked into), or None when there is none
    or it is unreadable (an output with an unreadable stamp is simply not current)."""
    path = Path(path)
    if path.is_dir():
        path = path / STAMP_FILE
    try:
        return Stamp.parse(path.read_text())
    except OSError:
        return None


def write_stamp(path: Path | str, stamp: Stamp) -> Path:
    """Write ``stamp`` to ``path`` (a folder gets ``stamp.json``), through a temporary name."""
    path = Path(path)
    if path.is_dir():
        path = path / STAMP_FILE
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(stamp.to_dict(), indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return path


def is_current(path: Path | str, stamp: Stamp) -> bool:
    """True when the stamp recorded at ``path`` (a ``stamp.json`` or a folder holding one) equals ``stamp``."""
    return read_stamp(path) == stamp


# -- code versions -------------------------------------------------------------


def _package_root() -> Path:
    import colorglove

    return Path(colorglove.__file__).parent


def module_file(name: str) -> Path | None:
    """The source file of module ``colorglove.x.y`` (``x/y.py`` or ``x/y/__init__.py``), or None."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = _package_root().joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


def _imports(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """Names of ``colorglove`` modules a parsed module imports (anywhere, also inside functions)."""
    found: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            found.add(origin)
            found |= {f"{origin}.{a.name}" for a in node.names}  # kept below only when it is a module
    out = set()
    for name in found:
        if name.split(".")[0] != PACKAGE:
            continue
        parts = name.split(".")
        # importing a.b.c runs a/__init__, a/b/__init__ too
        out |= {".".join(parts[:i]) for i in range(1, len(parts) + 1) if module_file(".".join(parts[:i]))}
    return out


def _module_digest(path: Path) -> tuple[str, tuple[str, ...]]:
    """(sha256 of the docstring-free AST dump, imported colorglove modules) of one source file."""
    source = path.read_text()
    return _parsed_digest(source, _module_name(path), path.name == "__init__.py")


@lru_cache(maxsize=512)
def _parsed_digest(source: str, name: str, is_package: bool) -> tuple[str, tuple[str, ...]]:
    # Keyed by the text itself, not the file's mtime: two edits within one clock tick differ.
    tree = ast.parse(source, filename=name)
    imported = _imports(tree, name, is_package)
    dump = ast.dump(_strip_docstrings(tree), annotate_fields=False, include_attributes=False)
    return hashlib.sha256(dump.encode()).hexdigest(), tuple(sorted(imported))


def _module_name(path: Path) -> str:
    rel = path.relative_to(_package_root()).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([PACKAGE, *parts])


def module_closure(modules: Iterable[str]) -> list[str]:
    """``modules`` and every ``colorglove`` module they import, transitively (sorted names)."""
    todo = list(modules)
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = module_file(name)
        if path is None:
            raise ValueError(f"{name} is not a module of {PACKAGE}")
        seen.add(name)
        todo += [m for m in _module_digest(path)[1] if m not in seen]
    return sorted(seen)


#: Modules whose code cannot change what a stage computes, left out of ``code_hash``: how
#: errors are worded and progress is shown, how files are written, locked, stamped and
#: verified.  What a stage reads through them is covered by its inputs' content hashes.  Without
#: this, an edit of the fault handling re-rendered every synthetic clip and re-tracked the
#: letter library (an hour at the full preset).
OUTPUT_NEUTRAL = frozenset({
    f"{PACKAGE}.runtime.errors",
    f"{PACKAGE}.runtime.progress",
    f"{PACKAGE}.runtime.safe_io",
    f"{PACKAGE}.runtime.stamps",
    f"{PACKAGE}.runtime.verify",
    f"{PACKAGE}.runtime.artifacts",
})


def code_hash(*modules: str) -> str:
    """A version of the code of ``modules``: sha256 over the docstring-free ASTs of them and of
    every ``colorglove`` module they import, but the ``OUTPUT_NEUTRAL`` ones (see the module
    docstring for why)."""
    h = hashlib.sha256()
    for name in module_closure(modules):
        if name in OUTPUT_NEUTRAL:
            continue
        path = module_file(name)
        h.update(name.encode() + b"\0" + _module_digest(path)[0].encode() + b"\n")
    return h.hexdigest()


def file_sha256(path: Path | str) -> str:
    """sha256 of a file's bytes (an input that is not an artifact, e.g. a pose file)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
