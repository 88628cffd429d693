"""Main job (``make report``): the headless report, :mod:`workbench.report.runner`.

Same as ``python -m workbench.report``; ``--help`` lists the options and the sections.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.report.runner import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
