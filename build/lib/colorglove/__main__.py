"""``python -m colorglove``: the same command as ``colorglove``."""

from colorglove.cli import main

main()
