"""Older spellings of flags and preset names, accepted with a one-line note (docs/datasets.md: one dialect).

A renamed flag keeps working for scripts written against it: it writes the new flag's value and says the new
name on stderr, once per use. Giving both the old and the new spelling is refused: they could disagree.
"""

from __future__ import annotations

import argparse
import sys

class _Renamed(argparse.Action):
    def __init__(self, option_strings, dest, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, f"_given_{self.dest}", False):
            parser.error(f"{option_string} is the older name of {self.new}: give {self.new} only")
        print(f"note: {option_string} is now {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)
        setattr(namespace, f"_given_{self.dest}", True)


class _New(argparse.Action):
    """The new spelling: records that it was given, so the old one beside it is refused."""

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, f"_given_{self.dest}", False):
            parser.error(f"{option_string} and its older name were both given: give {option_string} only")
        setattr(namespace, self.dest, values)
        setattr(namespace, f"_given_{self.dest}", True)


class _AppendRenamed(argparse._AppendAction):
    """A repeatable flag's older spelling: appends to the same list, with a note the first time."""

    def __init__(self, option_strings, dest, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if not getattr(namespace, f"_noted_{self.dest}", False):
            print(f"note: {option_string} is now {self.new}", file=sys.stderr)
            setattr(namespace, f"_noted_{self.dest}", True)
        super().__call__(parser, namespace, values, option_string)


def add_renamed_append(parser: argparse.ArgumentParser, new: str, old: str, **kwargs) -> None:
    """A repeatable `new` (action append), and `old` appending to the same list with a note."""
    dest = new.lstrip("-").replace("-", "_")
    parser.add_argument(new, dest=dest, action="append", **kwargs)
    kwargs.pop("help", None)
    kwargs.pop("default", None)
    parser.add_argument(old, dest=dest, action=_AppendRenamed, new=new, help=argparse.SUPPRESS, **kwargs)


def add_renamed(parser: argparse.ArgumentParser, new: str, old: str, **kwargs) -> None:
    """`new` as a flag (kwargs as add_argument's), and `old` writing the same value with a note."""
    dest = new.lstrip("-").replace("-", "_")
    parser.add_argument(new, dest=dest, action=_New, **kwargs)
    kwargs.pop("help", None)
    kwargs.pop("default", None)
    parser.add_argument(old, dest=dest, action=_Renamed, new=new, help=argparse.SUPPRESS, **kwargs)


def preset_name(aliases: dict[str, str]):
    """argparse `type=` for --preset: a name, or an older alias of one (said in a note); `choices=` checks it."""

    def parse(text: str) -> str:
        if text in aliases:
            print(f"note: --preset {text} is now --preset {aliases[text]}", file=sys.stderr)
            return aliases[text]
        return text

    return parse


__all__ = ["add_renamed", "add_renamed_append", "preset_name"]
