"""``python -m liptorch.cli``: the same as the ``liptorch`` command."""
import sys

from . import main

sys.exit(main())
