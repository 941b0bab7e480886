"""``python -m liptorch.animation.build``: build the native animation kernel now (``make install``
runs it); says where the library is, or why it is not built and the PyTorch path will be used.

A module of its own because ``python -m liptorch.animation.native`` would execute ``native`` a
second time after the package import, registering the ``liptorch`` operator library twice."""
from .native import main

if __name__ == "__main__":
    main()
