"""Hypothesis profiles: ``HYPOTHESIS_PROFILE=ci`` (what ``.ci/run`` sets) draws the same examples on every
run, so a landing never depends on the luck of the draw; local runs keep drawing new ones."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
