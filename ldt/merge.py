"""`ldt merge`: raw ldt datasets into one, with one policy table (the work is in ldt.dataset_edit)."""

from ldt.dataset_edit import add_merge_arguments as add_arguments
from ldt.dataset_edit import run_merge as run

__all__ = ["add_arguments", "run"]
