"""Cross-check the equations of motion and print the derived feedforward (3.11).

Same as ``avis check``; run ``python scripts/check_dynamics.py --help`` for options.
"""

import sys

from avis_mb.app.cli import main

if __name__ == "__main__":
    sys.exit(main(["check", *sys.argv[1:]]))
