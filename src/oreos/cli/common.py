"""What every CLI command shares: the console, error handling, progress bars."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.markup import escape

from oreos.cli.options import refusal
from oreos.errors import ConfigError, OreosError

if TYPE_CHECKING:
    from rich.progress import Progress

console = Console()
err_console = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])


INTERRUPTED_EXIT = 130
"""Exit status after Ctrl-C (128 + SIGINT), as a shell reports it."""
_DEFAULT_NOTE = "stopped by Ctrl-C"
_interrupt_note = [_DEFAULT_NOTE]


def count(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and its noun, singular for one: ``count(1, "place")`` is "1 place", ``count(1200, "place")``
    "1,200 places"."""
    return f"{n:,} {noun if n == 1 else (plural or noun + 's')}"


def on_interrupt(note: str) -> None:
    """What the running command prints after ``interrupted:`` on Ctrl-C: what was kept, how to resume."""
    _interrupt_note[0] = note


def kept_as_it_was(out: Any) -> None:
    """The Ctrl-C note of a command whose --out appears whole or not at all."""
    on_interrupt(f"{out} was left as it was (nothing half-written is kept); run the same command again to write it")


def handle_errors(fn: F) -> F:
    """Turn an :class:`OreosError` into one red line on stderr and exit code 1, Ctrl-C into one line and 130.

    A bad number (or ``--frames``) refused by its option's parser (:mod:`oreos.cli.options`) is such an
    error, raised here before the command runs: nothing is read or written.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        _setup_logging()
        _interrupt_note[0] = _DEFAULT_NOTE
        try:
            refused = refusal([*args, *kwargs.values()])
            if refused is not None:
                raise ConfigError(refused.message)
            return fn(*args, **kwargs)
        except OreosError as exc:
            # the message is text, not markup: "pip install 'oreos[pcap]'" keeps its brackets
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(code=1) from None
        except KeyboardInterrupt:
            err_console.print(f"[bold yellow]interrupted:[/] {_interrupt_note[0]}", highlight=False, soft_wrap=True)
            raise typer.Exit(code=INTERRUPTED_EXIT) from None

    return wrapper  # type: ignore[return-value]


def _setup_logging() -> None:
    root = logging.getLogger("oreos")
    if not any(isinstance(h, RichHandler) for h in root.handlers):
        handler = RichHandler(console=err_console, show_time=False, show_path=False)
        root.addHandler(handler)
        root.setLevel(logging.INFO)


def progress() -> Progress:
    """A rich progress bar used by every long-running command."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
        console=err_console,
        transient=False,
    )


def tidy_help() -> None:
    """Help as users type commands: no ``<bool>`` after a flag, arguments as ``SCAN`` / ``[SCAN]`` in usage,
    help texts as written.

    typer (0.2x) prints a type after every option, a flag's ``<bool>`` included, and a required
    argument as ``{scan}``; both are patched once here, where typer has those methods. It also reads
    every help text as rich markup, which ate ``[pcap]`` of ``pip install 'oreos[pcap]'``: oreos' help
    texts are plain text, escaped here once for all (no help text needs a backslash before a bracket).
    """
    from typer import core, rich_utils

    make_text = getattr(rich_utils, "_make_rich_text", None)
    if make_text is not None and not getattr(make_text, "_oreos", False):
        def _make_rich_text(*, text: str, style: str = "", markup_mode: Any) -> Any:
            return make_text(text=escape(text) if markup_mode == "rich" else text, style=style, markup_mode=markup_mode)

        _make_rich_text._oreos = True  # type: ignore[attr-defined]
        rich_utils._make_rich_text = _make_rich_text  # type: ignore[assignment]

    option_type = getattr(core.TyperOption, "display_type_rich", None)
    if option_type is not None and not getattr(option_type, "_oreos", False):
        def display_type_rich(self: Any, ctx: Any) -> str | None:
            return None if getattr(self, "is_flag", False) and self.metavar is None else option_type(self, ctx)

        display_type_rich._oreos = True  # type: ignore[attr-defined]
        core.TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]
    usage = getattr(core.TyperArgument, "_usage_display_name", None)
    if usage is not None and not getattr(usage, "_oreos", False):
        def _usage_display_name(self: Any) -> str:
            name = self.metavar or str(self.name).upper()
            name = name if self.required else f"[{name}]"
            return name + ("..." if self.nargs != 1 else "")

        _usage_display_name._oreos = True  # type: ignore[attr-defined]
        core.TyperArgument._usage_display_name = _usage_display_name  # type: ignore[method-assign]
