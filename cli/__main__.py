"""`python -m cli`: the `instructionet` command without the installed script."""

from cli import run

run()
