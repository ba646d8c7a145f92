"""`python -m ldt` runs the CLI."""

import sys

from ldt.cli.main import main

sys.exit(main())
