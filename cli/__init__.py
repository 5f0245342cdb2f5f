"""The ``chorus`` command: the runtime's verbs and every domain's, composed above all of them (``cli.app``),
so that the runtime (``services/``) knows no domain."""
