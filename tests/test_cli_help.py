"""``demo2robot --help`` and every command's, rendered as a user sees them at 60 and 120
columns: paragraphs wrapped by the terminal, not where the source was; positional arguments in
capitals; no placeholders for flags and counters; the README's commands the app's, in the same
panels and order; every example a runnable command line of its command."""

import itertools
import re
import shlex
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from demo2robot.cli import app
from demo2robot.clihelp import EXAMPLES, ORDER, PANELS

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
GROUP = app
COMMANDS = sorted(GROUP.commands)
#: options of the app itself, allowed before a command's name
GLOBAL = {"--verbose", "-v", "--reproducible", "--version"}


def render(args, width):
    r = runner.invoke(app, [*args, "--help"], env={"COLUMNS": str(width)})
    assert r.exit_code == 0, r.output
    return r.stdout


def prose(text):
    """The help's lines outside the panels and other sections (a heading at the margin such as
    ``Options:``, its rows up to the next blank line), stripped."""
    out, in_section = [], False
    for line in text.splitlines():
        if re.match(r"\S.*:$", line):
            in_section = True
        elif not line.strip():
            in_section = False
        if not in_section:
            out.append(line.strip())
    return out


def paragraphs(lines):
    out, current = [], []
    for line in lines:
        if line:
            current.append(line)
        elif current:
            out.append(current)
            current = []
    if current:
        out.append(current)
    return out


@pytest.mark.parametrize("width", [60, 120])
@pytest.mark.parametrize("command", [[], *[[c] for c in COMMANDS]])
def test_help_paragraphs_wrap_at_the_terminal_width(command, width):
    text = render(command, width)
    assert "<bool>" not in text and "BOOLEAN" not in text
    body = prose(text)
    usable = width - 2  # the help's own margin
    for block in paragraphs(body):
        if block[0].startswith(("Usage:", "Examples:", "demo2robot ")):
            continue
        for line, after in itertools.pairwise(block):
            if after.startswith("demo2robot "):
                continue
            # a line ends early only when the next word would not have fitted
            assert len(line) + 1 + len(after.split()[0]) > usable - 2, (command, line, after)


def test_the_command_summaries_are_one_line_of_source():
    """Each command's first paragraph, its summary, is one paragraph after the source's own
    line breaks are joined: rendered at 200 columns it stands on one line of the list."""
    text = render([], 200)
    for name in COMMANDS:
        (row,) = [line for line in text.splitlines() if re.match(rf"  {re.escape(name)}\s", line)]
        summary = GROUP.commands[name].help.split("\n\n")[0]
        assert " ".join(summary.split()) in " ".join(row.split()), name


@pytest.mark.parametrize("command", COMMANDS)
def test_positional_arguments_are_in_capitals(command):
    usage = next(line for line in render([command], 120).splitlines() if "Usage:" in line)
    pieces = usage.split("[OPTIONS]", 1)[1].split()
    assert pieces or command in ("demo", "demonstrate", "experiment", "sample-grasps")
    for piece in pieces:
        name = piece.strip("{}[].")
        assert name == name.upper() and name, (command, piece)


def readme_commands():
    """The README's command list: (panel comment, command) in order."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Command line", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    out, panel = [], None
    for line in block.splitlines():
        if line.startswith("# "):
            panel = line[2:].strip()
        elif line.startswith("demo2robot "):
            words = line.split()
            name = next(w for w in words[1:] if not w.startswith("-"))
            if name in GROUP.commands:
                out.append((panel, name))
            else:
                out.append((panel, f"unknown:{name}"))
    return out


def test_the_readme_lists_every_command_in_the_helps_panels_and_order():
    listed = readme_commands()
    assert sorted({name for _, name in listed}) == COMMANDS
    first = []
    for panel, name in listed:
        if name not in [n for _, n in first]:
            first.append((panel, name))
    assert [name for _, name in first] == [n for n in ORDER if n in COMMANDS]
    for panel, name in first:
        assert name in PANELS[panel], (panel, name)


def test_the_help_lists_the_commands_in_panels_in_order():
    text = render([], 120)
    for panel, names in PANELS.items():
        assert f"\n{panel}:\n" in text
        section = text.split(f"\n{panel}:\n", 1)[1].split("\n\n", 1)[0]
        rows = [re.match(r"  ([a-z-]+)\s", line) for line in section.splitlines()]
        shown = [m.group(1) for m in rows if m]
        assert shown == [n for n in names if n in COMMANDS]
    assert set(ORDER) >= set(COMMANDS)


@pytest.mark.parametrize("name", [None, *COMMANDS])
def test_flags_and_counters_show_no_value_placeholder(name):
    command = GROUP if name is None else GROUP.commands[name]
    ctx = click.Context(command, info_name=name or "demo2robot")
    checked = 0
    for param in command.get_params(ctx):
        if isinstance(param, click.Option) and (param.is_flag or param.count):
            record = param.get_help_record(ctx)
            assert record is not None
            shown = record[0].replace(",", " ").replace(" / ", " ").split()
            assert sorted(shown) == sorted(param.opts + param.secondary_opts), record
            checked += 1
    assert checked  # --help at least


def options_of(name):
    command = GROUP.commands[name]
    opts = set()
    for param in command.params:
        opts.update(getattr(param, "opts", []))
        opts.update(getattr(param, "secondary_opts", []))
    return opts | {"--help"}


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_has_examples_of_itself(name):
    examples = EXAMPLES[name]
    assert examples
    text = render([name], 200)
    for example in examples:
        assert example in text
        words = shlex.split(example)
        assert words[0] == "demo2robot"
        rest = words[1:]
        while rest and rest[0] in GLOBAL:
            rest = rest[1:]
        assert rest[0] == name, example
        for word in rest[1:]:
            if word.startswith("-") and not re.match(r"-\d", word):
                assert word.split("=")[0] in options_of(name), (example, word)


def test_version():
    from importlib.metadata import version

    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip() == f"demo2robot {version('demo2robot')}"
