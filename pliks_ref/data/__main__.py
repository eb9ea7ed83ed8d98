"""``python -m pliks_ref.data --n 20000 --size 128 --seed 0 [--out DIR]``, run by :mod:`pliks_ref.learn.data`."""
import sys

from ..learn.data.__main__ import main

if __name__ == "__main__":
    sys.exit(main())
