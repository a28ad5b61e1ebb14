#!/usr/bin/env python
"""The bundled model's held-out evaluation and accuracy gate: ``dptracker-eval-bundled`` (dptracker_core.eval.bundled).

    .venv/bin/python tools/eval_bundled_model.py [--checkpoint PATH ...] [--image-root DIR] [--work DIR]
"""
import sys

from dptracker_core.eval.bundled import main

if __name__ == "__main__":
    sys.exit(main())
