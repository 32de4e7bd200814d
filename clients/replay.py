#!/usr/bin/env python3
"""`sph-service replay` as a script: see `python clients/replay.py --help` and README.md ("Using the clients")."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from sph_service.clients.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main("replay", prog=os.path.basename(__file__)))
