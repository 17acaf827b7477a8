"""``python -m etid``: the command line, as the ``etid`` script (:func:`etid.cli.main`)."""

import sys

from etid.cli import main

if __name__ == "__main__":
    sys.exit(main())
