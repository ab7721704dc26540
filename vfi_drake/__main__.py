"""``python -m vfi_drake`` is the ``vfi-drake`` command."""

import sys

from vfi_drake.runs.cli import main

sys.exit(main())
