"""``python -m demo2robot``: the command line."""

from demo2robot.cli import main

main()
