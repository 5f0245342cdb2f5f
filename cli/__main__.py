"""``python -m cli``: the ``chorus`` command without its installed script (tests, a fresh checkout)."""

from cli.app import app

app()
