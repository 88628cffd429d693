"""Example counts for the property tests, scaled up under the ``fuzz`` profile (conftest.py)."""

from __future__ import annotations

import os

FUZZING = os.environ.get("CANNULA_HYPOTHESIS_PROFILE", "ci") == "fuzz"
SCALE = int(os.environ.get("CANNULA_FUZZ_SCALE", "20")) if FUZZING else 1


def examples(n: int) -> int:
    """``n`` examples in the default run, ``SCALE * n`` when fuzzing."""
    return max(1, int(n) * SCALE)
