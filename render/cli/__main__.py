"""`python -m render.cli ...`: the same as the `hsi-render` command."""
import sys

from .main import main

sys.exit(main())
