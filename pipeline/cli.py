"""The ``colorglove`` command: one thin command per stage.

Each command parses its options, resolves the configuration and calls the
stage's ``run``; stage modules are imported inside the commands so that
``colorglove track`` starts without loading OpenGL or scikit-learn.  Only
``main`` turns a ``ColorgloveError`` (a user mistake: bad config, missing
artifact, unreadable input) into a one-line message and exit code 2;
``--verbose`` shows the traceback and debug logging instead.
"""

from __future__ import annotations

import functools
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from runtime import __version__
from runtime.errors import ColorgloveError

app = typer.Typer(
    name="colorglove",
    help="Real-time 26-DOF hand tracking from one camera with a colour glove.\n\n"
    "Offline stages build the database under an artifacts folder; `track` uses it live.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

_state = {"verbose": False}

ConfigOpt = Annotated[
    str, typer.Option("--config", "-c", help="preset name in configs/ (default, small) or a TOML file")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="override one key, section.key=value (repeatable), e.g. poses.n_database=5000"),
]
ArtifactsOpt = Annotated[Path, typer.Option("--artifacts", "-a", help="folder of the built artifacts")]
OverwriteOpt = Annotated[bool, typer.Option("--overwrite", help="rebuild even when the output is current")]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"colorglove {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="debug logging and full tracebacks")] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    _state["verbose"] = verbose
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO, format="%(message)s", stream=sys.stderr, force=True
    )


def _cfg(config: str, overrides: list[str] | None):
    from runtime.config import resolve

    return resolve(config, overrides or [])


def command(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register a command whose user errors end in one line and exit code 2 (no traceback)."""

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except ColorgloveError as exc:
                if _state["verbose"]:
                    raise
                typer.echo(f"colorglove: error: {exc}", err=True)
                raise typer.Exit(2) from None
            except KeyboardInterrupt:
                typer.echo("colorglove: interrupted", err=True)
                raise typer.Exit(130) from None

        return app.command(name)(wrapper)

    return decorate


@command("config")
def config_cmd(config: ConfigOpt = "default", set_: SetOpt = None) -> None:
    """Print the resolved configuration (defaults < preset < --set) as JSON."""
    cfg = _cfg(config, set_)
    typer.echo(json.dumps(cfg.to_dict(), indent=2, sort_keys=True))


def main() -> None:
    """Console entry point."""
    app()


if __name__ == "__main__":
    main()
