"""``python -m lpvctrl`` is the ``lpvctrl`` command."""

import sys

from lpvctrl.app.cli import main

sys.exit(main())
