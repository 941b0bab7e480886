"""``python -m liptorch.cli``: the same as the ``liptorch`` command."""
from . import run

run()
