"""The demos: ``dptracker-demo`` (``main``) flies the night flight (``flight``) or, with ``--follow``, the
closed loop (``follow``) whose camera ``dptracker-follow-target`` (``follow_controller``) turns; ``common``
holds what both flights share."""
