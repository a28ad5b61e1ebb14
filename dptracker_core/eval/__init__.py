"""Evaluation toolkit: benchmark readers, pysot-exact OPE metrics, runner, reports.

See ``datasets`` (layouts), ``attributes`` (attribute formats), ``metrics``
(definitions and invalid-frame rules), ``runner`` and ``report``; the command
line is ``dptracker-eval`` (``cli``). This package file imports nothing, so that
``eval.metrics`` stays light for the node: import the submodule you need
(``report`` and ``plots`` bring matplotlib, ``runner`` tqdm and torch).
"""
