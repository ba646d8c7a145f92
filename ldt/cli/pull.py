"""`ldt pull ID[@REV]`: fetch a dataset or checkpoint into the Hub cache, and copy it to a folder if asked."""

from __future__ import annotations


from ldt.hub.pulling import pull


def add_arguments(parser) -> None:
    parser.add_argument("id", metavar="ID[@REV]", help="Hub id of a dataset or checkpoint")
    parser.add_argument("--out", default=None,
                        help="folder to copy it into (default: only fetch it into the Hub cache)")
    parser.add_argument("--revision", default=None,
                        help="branch, tag or commit (default: lerobot's v3.0 tag for datasets, main for models)")
    parser.add_argument("--repo-type", choices=("dataset", "model"), default=None,
                        help="default: whichever exists on the Hub")


def run(args) -> int:
    resolved = pull(args.id, out=args.out, revision=args.revision, repo_type=args.repo_type)
    print(f"pulled {resolved.repo_id} @ {resolved.revision[:12]} -> {resolved.root}")
    return 0
