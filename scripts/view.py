"""The meshcat browser viewer: ``avis view`` as a script.

    python scripts/view.py                       # the model at rest
    python scripts/view.py --log out/demo/run.h5 # replay a run (magnified)
    python scripts/view.py --live fb+ff-linear --duration 20
"""

import sys

from avis_mb.app.cli import main

if __name__ == "__main__":
    sys.exit(main(["view", *sys.argv[1:]]))
