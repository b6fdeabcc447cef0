"""Tab completion of ``demo2robot``: ``--show-completion`` prints the script for the shell it
runs in, ``--install-completion`` installs it where that shell looks for it (the places typer,
which the command line was first written with, used).

The scripts are click's (bash, zsh and fish): at each tab they ask the command itself,
``_DEMO2ROBOT_COMPLETE=bash_complete demo2robot ...``, which click's ``main`` answers.
"""

from __future__ import annotations

import os
from pathlib import Path

import click

#: the shells click writes a completion script for
SHELLS = ("bash", "zsh", "fish")


def current_shell() -> str:
    """The name of the shell this process runs in: its parent process's, when that is a shell
    (a login shell's name starts with ``-``), else the user's login shell (``$SHELL``)."""
    try:
        parent = Path(f"/proc/{os.getppid()}/comm").read_text().strip().lstrip("-")
    except OSError:
        parent = ""
    return parent if parent in SHELLS else Path(os.environ.get("SHELL", "")).name


def script(ctx: click.Context, shell: str) -> str:
    """The completion script of the program that ``ctx`` runs, for ``shell``; exit 1 for a
    shell with none."""
    from click.shell_completion import get_completion_class

    completion = get_completion_class(shell) if shell in SHELLS else None
    if completion is None:
        click.echo(f"Shell {shell or '(unknown)'} is not supported.", err=True)
        ctx.exit(1)
    root = ctx.find_root()
    prog = root.info_name or "demo2robot"
    variable = f"_{prog.replace('-', '_').upper()}_COMPLETE"
    return completion(root.command, {}, prog, variable).source()


def show(ctx: click.Context) -> None:
    """``--show-completion``: print the current shell's script."""
    click.echo(script(ctx, current_shell()))


def _add_line(rc: Path, line: str) -> None:
    """Append ``line`` to the start-up file ``rc`` unless it holds it already."""
    text = rc.read_text() if rc.is_file() else ""
    if line not in text:
        if text and not text.endswith("\n"):
            text += "\n"
        rc.parent.mkdir(parents=True, exist_ok=True)
        rc.write_text(f"{text}{line}\n")


def install(ctx: click.Context) -> None:
    """``--install-completion``: write the current shell's script into a file of its own, then
    make the shell's start-up file load it (fish loads its completions folder by itself)."""
    shell = current_shell()
    source = script(ctx, shell)
    prog = ctx.find_root().info_name or "demo2robot"
    home = Path.home()
    rc: tuple[Path, str] | None = None
    if shell == "bash":
        path = home / ".bash_completions" / f"{prog}.sh"
        rc = (home / ".bashrc", f"source '{path}'")
    elif shell == "zsh":
        path = home / ".zfunc" / f"_{prog}"
        rc = (home / ".zshrc", "fpath+=~/.zfunc; autoload -Uz compinit; compinit")
    else:
        path = home / ".config" / "fish" / "completions" / f"{prog}.fish"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(source + "\n")
    if rc is not None:
        _add_line(*rc)
    click.secho(f"{shell} completion installed in {path}", fg="green")
    click.echo("Completion will take effect once you restart the terminal")
