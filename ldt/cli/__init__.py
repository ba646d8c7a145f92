"""The `ldt` command line: `main.py` holds the VERBS table and the entry point; every other module is one verb
(`add_arguments(parser)` + `run(args)`), imported only when its verb runs. Nothing imports a verb module."""
