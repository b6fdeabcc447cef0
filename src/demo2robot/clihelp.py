"""How ``demo2robot --help`` reads: the commands in panels in the pipeline's order, each with
runnable examples; positional arguments in capitals, flags without a value placeholder, and
help paragraphs that wrap at the terminal's width rather than where the source was wrapped.

:class:`Group` and :class:`Command` are the click classes of the app and of every command
(:func:`command_settings` gives a command's ``cls``, examples and context settings);
:func:`argument` declares a positional argument, which, unlike click's own, has a ``help``.
"""

from __future__ import annotations

import inspect
import shutil
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import click

#: the panels of ``demo2robot --help``, each with its commands in the order data flows
PANELS: dict[str, tuple[str, ...]] = {
    "From demonstrations to a robot": (
        "import",
        "import-dataset",
        "info",
        "correct",
        "adapt-grasp",
        "sample-grasps",
        "learn",
        "generate",
        "export",
        "view",
        "batch",
    ),
    "Simulation and experiments": ("demonstrate", "simulate", "experiment", "demo"),
}

#: every command's order in the help
ORDER = [name for names in PANELS.values() for name in names]

#: one or two runnable examples per command, shown at the end of its help
EXAMPLES: dict[str, tuple[str, ...]] = {
    "import": (
        "demo2robot import door_demo --list",
        "demo2robot import door_demo --hand tf:camera_link:hand_marker "
        "--object /object_tracker/pose -o demos/door1",
    ),
    "import-dataset": (
        "demo2robot import-dataset dexycb ~/data/dex-ycb -o root/",
        "demo2robot import-dataset arctic ~/data/arctic_data/data -o root/ --mano-model ~/mano/",
    ),
    "info": (
        "demo2robot info demo/hand.tum demo/object.tum",
        "demo2robot info door_demo --json",
    ),
    "correct": (
        "demo2robot correct demo/hand.tum demo/object.tum -o out/",
        "demo2robot correct hand.csv object.csv -o out/ --kernel cauchy --figure",
    ),
    "adapt-grasp": (
        "demo2robot adapt-grasp out1/ out2/ --mesh box.stl -o grasp.json --plot grasp.png",
    ),
    "sample-grasps": ("demo2robot sample-grasps --mesh box.stl -o grasps.json --count 200",),
    "learn": ("demo2robot learn demos/door00 demos/door01 --mesh demos/door.stl -o door.json",),
    "generate": (
        "demo2robot generate door.json --object-pose 0.9 0.1 0.2 0 0 0.38 0.92 -o out/",
        "demo2robot generate door.json --object-pose 0.9 0.1 0.2 0 0 0.38 0.92 -o out/ "
        "--robot panda",
    ),
    "export": ("demo2robot export out/ --to door_motion --storage mcap",),
    "view": (
        "demo2robot view out/ -o view.html",
        "demo2robot view grasp.json --mesh box.stl --demos out1/ --demos out2/ -o grasp.html",
    ),
    "batch": (
        "demo2robot batch root/ -o out/ --lerobot robot_data/",
        "demo2robot batch root/ -o out/ --scheduler tcp://head:8786",
    ),
    "demonstrate": ("demo2robot demonstrate --task drawer -n 5 -o demos/",),
    "simulate": ("demo2robot simulate door -o demo/ --seed 3 --hand-gap 1.2",),
    "experiment": (
        "demo2robot experiment -o report",
        "demo2robot experiment --quick -o quick-report",
    ),
    "demo": ("demo2robot demo -o demo-out/", "demo2robot demo --folder demo/ -o out/"),
}


#: the context settings of the app and of every command: the defaults shown, as typer showed them
CONTEXT_SETTINGS: dict[str, Any] = {"show_default": True}

F = TypeVar("F", bound=Callable[..., Any])


def reflow(text: str | None) -> str | None:
    """Help text with each paragraph on one line, so that it wraps at the terminal's width:
    a docstring's line breaks inside a paragraph become spaces; a paragraph whose lines are
    indented (a literal block) is kept as it is (marked with click's ``\\b``)."""
    if text is None:
        return None
    paragraphs = inspect.cleandoc(text).split("\n\n")
    out = []
    for paragraph in paragraphs:
        lines = paragraph.splitlines()
        if lines[:1] == ["\b"]:
            out.append(paragraph)
        elif any(line.startswith((" ", "\t")) for line in lines[1:]):
            out.append("\b\n" + paragraph)
        else:
            out.append(" ".join(line.strip() for line in lines))
    return "\n\n".join(out)


def summary(command: click.Command) -> str:
    """A command's line in the app's help: its whole first paragraph (click's own short help
    stops at the first full stop, or cuts the paragraph to fit one line)."""
    text = command.short_help or (command.help or "").partition("\f")[0]
    return " ".join(text.split("\n\n")[0].replace("\b", " ").split())


#: stands for "-" while click wraps a text: a non-breaking hyphen, which textwrap keeps in its word
_HYPHEN = "\u2011"


class HelpFormatter(click.HelpFormatter):
    """click's help formatter, with lines broken at spaces only, never after the hyphen inside
    a word (``--no-restart``, ``hand-object``, ``demo2robot-out``) as click's own breaks them."""

    def write(self, string: str) -> None:
        super().write(string.replace(_HYPHEN, "-"))

    def write_text(self, text: str) -> None:
        super().write_text(text.replace("-", _HYPHEN))

    def write_dl(
        self, rows: Sequence[tuple[str, str]], col_max: int = 30, col_spacing: int = 2
    ) -> None:
        rows = [(term, text.replace("-", _HYPHEN)) for term, text in rows]
        super().write_dl(rows, col_max, col_spacing)


class Context(click.Context):
    """Help laid out at the terminal's whole width (:class:`HelpFormatter`): click's own stops
    at 80 columns (and its test runner forces 80), which would break the help's lines where no
    terminal does."""

    def make_formatter(self) -> click.HelpFormatter:
        width = self.terminal_width or max(shutil.get_terminal_size().columns - 2, 50)
        return HelpFormatter(width=width)


class Argument(click.Argument):
    """A positional argument with a ``help``, shown in the usage line in capitals (its
    ``metavar``, else its name), followed by ``...`` when it takes several values."""

    def __init__(self, param_decls: Sequence[str], help: str | None = None, **attrs: Any) -> None:
        super().__init__(param_decls, **attrs)
        self.help = reflow(help)
        # a metavar "DIR..." names the argument DIR: the usage line adds the "..." itself
        self.metavar = (self.metavar or (self.name or "").upper()).removesuffix("...")

    def make_metavar(self, ctx: click.Context | None = None) -> str:
        metavar = self.metavar or ""
        if not self.required:
            metavar = f"[{metavar}]"
        return metavar if self.nargs == 1 else f"{metavar}..."

    def get_error_hint(self, ctx: click.Context | None) -> str:
        return f"'{self.metavar}'"

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        extra = "[required]" if self.required else ""
        return self.make_metavar(ctx), "  ".join(text for text in (self.help, extra) if text)


def argument(*param_decls: str, **attrs: Any) -> Callable[[F], F]:
    """``click.argument`` with a ``help`` (:class:`Argument`)."""
    return click.argument(*param_decls, cls=Argument, **attrs)


def format_parameters(
    command: click.Command, ctx: click.Context, formatter: click.HelpFormatter
) -> None:
    """A command's positional arguments, then its options, each in its own section."""
    arguments: list[tuple[str, str]] = []
    options: list[tuple[str, str]] = []
    for param in command.get_params(ctx):
        record = param.get_help_record(ctx)
        if record is not None:
            (arguments if isinstance(param, click.Argument) else options).append(record)
    for title, records in (("Arguments", arguments), ("Options", options)):
        if records:
            with formatter.section(title):
                formatter.write_dl(records)


class Command(click.Command):
    """A command whose help reads as :mod:`this module <demo2robot.clihelp>` says: its help
    reflowed, its arguments listed before its options, and its examples at the end, each on
    one line (a command line to copy, never wrapped)."""

    context_class = Context

    def __init__(self, *args: Any, examples: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.help = reflow(self.help)
        self.examples = tuple(examples)

    def format_options(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        format_parameters(self, ctx, formatter)

    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        if self.examples:
            with formatter.section("Examples"):
                for line in self.examples:
                    formatter.write(f"{'':{formatter.current_indent}}{line}\n")


class Group(click.Group):
    """The app: its commands in the sections of :data:`PANELS`, in :data:`ORDER`, each with
    its whole summary; its own options as a command's."""

    context_class = Context
    command_class = Command

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.help = reflow(self.help)

    def list_commands(self, ctx: click.Context) -> list[str]:
        names = super().list_commands(ctx)
        rank = {name: i for i, name in enumerate(ORDER)}
        return sorted(names, key=lambda name: (rank.get(name, len(rank)), name))

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        """No arguments print the help on stdout and exit 2 (click would print it on stderr)."""
        if not args and self.no_args_is_help and not ctx.resilient_parsing:
            click.echo(ctx.get_help(), color=ctx.color)
            ctx.exit(2)
        return super().parse_args(ctx, args)

    def format_options(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        format_parameters(self, ctx, formatter)
        self.format_commands(ctx, formatter)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        shown: dict[str, click.Command] = {}
        for name in self.list_commands(ctx):
            command = self.get_command(ctx, name)
            if command is not None and not command.hidden:
                shown[name] = command
        paneled = {name for names in PANELS.values() for name in names}
        others = tuple(name for name in shown if name not in paneled)
        width = max(map(len, shown), default=0)  # the panels' summaries in one column
        for title, names in {**PANELS, "Commands": others}.items():
            rows = [(name.ljust(width), summary(shown[name])) for name in names if name in shown]
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)


def command_settings(name: str) -> dict[str, Any]:
    """``app.command``'s keyword arguments for the command ``name``: the class, the examples
    (:data:`EXAMPLES`) and :data:`CONTEXT_SETTINGS`; the command must be in a panel
    (:data:`PANELS`)."""
    if name not in ORDER:
        raise ValueError(f"the command {name!r} is in no panel of clihelp.PANELS")
    return {
        "cls": Command,
        "examples": EXAMPLES.get(name, ()),
        "context_settings": CONTEXT_SETTINGS,
    }
