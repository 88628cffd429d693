"""Main job (``make report``): the headless report, :mod:`workbench.report.runner`.

Same as ``python -m workbench.report``; ``--help`` lists the options and the sections. Run it
from an installed checkout (``make install``) or with ``PYTHONPATH=.``.
"""

from __future__ import annotations

from workbench.report.runner import main

if __name__ == "__main__":
    raise SystemExit(main())
