"""`ldt merge`: raw ldt datasets into one, with one policy table (the work is in ldt.data.edit)."""

from ldt.data.edit import add_merge_arguments as add_arguments
from ldt.data.edit import run_merge as run

__all__ = ["add_arguments", "run"]
