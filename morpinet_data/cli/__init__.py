"""The ``morpinet-data`` command line: the typer app, the error boundary and ``inspect``."""
