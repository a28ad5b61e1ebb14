"""The errors the node, the console and the conversions share (kept free of the tracker's imports,
so that the console starts without loading torch)."""


class StartupError(RuntimeError):
    """A configuration a program (the node, the console) cannot start with, with the reason."""


class InputError(ValueError):
    """An input message that cannot be used, with the reason (the decoders raise subclasses)."""
