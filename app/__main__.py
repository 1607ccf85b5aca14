"""``python -m app`` runs the subcal CLI."""

import sys

from app.cli.main import main

sys.exit(main())
