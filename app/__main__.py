"""``python -m app`` runs the subcal CLI."""

import sys

from app.cli import main

sys.exit(main())
