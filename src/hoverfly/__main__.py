"""``python -m hoverfly``: the same as the ``hoverfly`` command."""

from hoverfly.cli import main

main()
