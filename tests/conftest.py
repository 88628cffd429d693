"""Test-session configuration: the hypothesis profiles.

* ``ci`` (default; ``make test`` and CI): derandomised, so every run draws the same examples, and
  no example database, so nothing is written into the checkout and a failure seen once cannot
  haunt later runs. A run is reproducible from the commit alone.
* ``fuzz`` (``make fuzz``): random examples, ``CANNULA_FUZZ_SCALE`` times as many per property
  (default 20), seed printed by hypothesis and given by ``make fuzz SEED=...``. A failure found
  there becomes a regular test with the falsifying example written out.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis.configuration import set_hypothesis_home_dir

# hypothesis keeps caches (the literals it mines from the code) under its home directory; keep
# them out of the checkout, which stays exactly as cloned.
set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "cannula_env-hypothesis")

_SUPPRESS = [HealthCheck.too_slow, HealthCheck.data_too_large]
settings.register_profile("ci", derandomize=True, database=None, deadline=None,
                          suppress_health_check=_SUPPRESS, print_blob=True)
settings.register_profile("fuzz", derandomize=False, database=None, deadline=None,
                          suppress_health_check=_SUPPRESS, print_blob=True)
settings.load_profile(os.environ.get("CANNULA_HYPOTHESIS_PROFILE", "ci"))
