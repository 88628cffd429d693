"""``python -m workbench.report``: see :mod:`workbench.report.runner`."""

from workbench.report.runner import main

raise SystemExit(main())
