"""``python -m vfi_drake`` is the ``vfi-drake`` command."""

import sys

from vfi_drake.cli import main

sys.exit(main())
