"""The `ldt` command line: one verb per pipeline stage, each implemented in its own module."""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys

from ldt.core.blas import single_threaded_blas
from ldt.version import __version__
from ldt.core.errors import LdtError
from ldt.core.locks import scope
from ldt.core.diskfull import is_disk_full
from ldt.core.thirdparty import VERBOSE_ENV, quiet_video_logs

# verb -> (module implementing `add_arguments(parser)` and `run(args)`, one-line help): one module per verb,
# all with the same two functions. Modules are imported only for the verb being run, so `ldt --help` stays fast.
VERBS: dict[str, tuple[str, str]] = {
    "collect": ("ldt.cli.collect", "roll out behaviour policies into a raw LeRobotDataset v3.0"),
    "train-policy": ("ldt.cli.train_policy", "train an online behaviour policy (PPO, PPO-LSTM) with SB3"),
    "import": ("ldt.cli.import_dataset", "make any LeRobotDataset v3.0 an ldt raw dataset (return-to-go computed)"),
    "train-vae": ("ldt.cli.train_vae", "train the VAE-GAN on a raw dataset's frames"),
    "encode": ("ldt.cli.encode", "encode a raw dataset into a latent derivative dataset"),
    "probe": ("ldt.cli.probe", "linear probes from a latent dataset to speed, steering and pose: R² on holdout"),
    "relabel": ("ldt.cli.relabel", "QDT-style: a latent dataset with a value-relabelled return-to-go column"),
    "train-world-model": ("ldt.cli.train_world_model", "learn latent dynamics (next latent, reward, termination) "
                                                       "from a latent dataset: the dream's world model"),
    "imagine": ("ldt.cli.imagine", "drive latent policies in a world model's dream from real prefixes: a dataset of "
                                   "the imagined continuations that beat the real ones"),
    "train": ("ldt.cli.train", "train a Decision Transformer or BC policy on a latent dataset"),
    "train-lerobot": ("ldt.cli.train_lerobot", "train a LeRobot policy (ACT) with lerobot-train on a raw dataset"),
    "select-target": ("ldt.cli.select_target", "choose a dt checkpoint's target return on validation seeds"),
    "select-checkpoint": ("ldt.cli.select_checkpoint", "score a run's snapshots on validation seeds, keep the best"),
    "eval": ("ldt.cli.eval", "evaluate any policy in CarRacing: mean ± std return"),
    "merge": ("ldt.cli.merge", "merge raw ldt datasets: one policy table, reused seeds refused"),
    "split": ("ldt.cli.split", "split an ldt dataset by episodes, keeping meta/ldt.json and the card"),
    "push": ("ldt.cli.push", "push a dataset or checkpoint folder to the Hub"),
    "pull": ("ldt.cli.pull", "pull a dataset or checkpoint from the Hub into a folder"),
    "reproduce": ("ldt.cli.reproduce", "run the whole pipeline at a preset scale and write results.md"),
    "benchmark": ("ldt.cli.benchmark", "every offline method x training seeds on one dataset: the multi-seed results.md"),
}


class _ShowDefaults(argparse.HelpFormatter):
    """Every flag's default beside its help (where it has one and the help does not say it already), so that
    `ldt VERB --help` is the reference of the flags."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS, []) or "default" in text or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ldt",
        description="Offline driving policies: a Decision Transformer in the latent space of a VAE-GAN.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="pipeline: collect -> train-vae -> encode -> train dt|bc -> eval  (push/pull at every step)",
    )
    parser.add_argument("--version", action="version", version=f"ldt {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for verb, (_, help_) in VERBS.items():
        sub.add_parser(verb, help=help_, add_help=False)
    return parser


def build_verb_parser(verb: str) -> tuple[argparse.ArgumentParser, object]:
    module_name, help_ = VERBS[verb]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"ldt {verb}", description=help_, formatter_class=_ShowDefaults)
    module.add_arguments(parser)  # type: ignore[attr-defined]
    if not any("--verbose" in action.option_strings for action in parser._actions):
        parser.add_argument("-v", "--verbose", action="count", default=0,
                            help="keep third-party output: lerobot's bars, FFmpeg's and SVT-AV1's log lines")
    return parser, module


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in VERBS:
        parser = _top_parser()
        if argv and argv[0] == "--version":
            parser.parse_args(argv[:1])  # prints "ldt X.Y.Z" and exits 0
        if argv and argv[0] not in ("-h", "--help"):
            close = difflib.get_close_matches(argv[0], VERBS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; choose from {', '.join(VERBS)}"
            parser.error(f"unknown verb {argv[0]!r}{hint}")
        parser.print_help()
        return 0
    verb = argv[0]
    parser, module = build_verb_parser(verb)
    try:
        args = parser.parse_args(argv[1:])
    except SystemExit as exit_:  # argparse printed its one-line error (or --help): in-process callers get the code
        return int(exit_.code or 0) if not isinstance(exit_.code, str) else 2
    args.verb = verb
    if args.verbose:
        os.environ[VERBOSE_ENV] = "1"  # the verb's worker processes inherit it
    quiet_video_logs()
    single_threaded_blas()  # before any stage: see ldt/core/blas.py (a threaded SVD beside torch stalled reproduce)
    try:
        with scope(f"ldt {' '.join(argv)}"):  # the --out locks this verb takes are released when it returns
            result = module.run(args)  # type: ignore[attr-defined]
    except LdtError as err:
        print(f"ldt {verb}: error: {err}", file=sys.stderr)
        return 2
    except Exception as err:  # a full disk outside ldt's guarded saves (a log, a worker's part): still one line
        if not is_disk_full(err):
            raise  # anything else is a bug and keeps its traceback
        detail = (str(err).splitlines() or [""])[0]
        print(f"ldt {verb}: error: no space left on the device ({type(err).__name__}: {detail}); what was saved "
              "before is kept: free some space and run the same command again", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
