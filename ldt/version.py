"""ldt's version, in a module of its own: the records that carry it (meta/ldt.json, run markers) import it
from here, not from the package root, whose lazy `ldt.load_policy` would otherwise close an import circle."""

__version__ = "0.1.0"
