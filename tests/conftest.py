"""Hypothesis profiles: ``HYPOTHESIS_PROFILE=ci`` (what ``.ci/run`` sets) draws the same examples on every
run, so a landing never depends on the luck of the draw; local runs keep drawing new ones.

Neither profile has a per-example deadline or the too-slow health check: they time an example
against the wall clock, so a loaded machine fails a property that holds. Hangs are bounded by
pytest-timeout (pyproject.toml); speed is measured by ``make bench``."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

SLOW = [HealthCheck.too_slow]
settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None, suppress_health_check=SLOW)
settings.register_profile("default", deadline=None, suppress_health_check=SLOW)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
