"""`ldt split`: an ldt dataset into parts that keep its metadata and card (the work is in ldt.data.edit)."""

from ldt.data.edit import add_split_arguments as add_arguments
from ldt.data.edit import run_split as run

__all__ = ["add_arguments", "run"]
