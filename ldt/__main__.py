"""`python -m ldt` runs the CLI."""

import sys

from ldt.cli import main

sys.exit(main())
