"""The error the node and the console share."""


class StartupError(RuntimeError):
    """A configuration a program (the node, the console) cannot start with, with the reason."""
