"""The ``morpinet-data`` command line: the typer app (``app``), its verbs by stage, the
error boundary and ``inspect``'s summaries."""
