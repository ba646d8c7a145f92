"""`ldt push DIR --repo-id ID`: publish a dataset or checkpoint folder so that it works from its id alone.

Before anything is uploaded, each input the folder records (ldt.hub.provenance) is re-pointed at its Hub copy;
a local input never pushed is refused with the push to run first, or pushed first with `--with-inputs`.
The upload is a staged copy (hard links for the bulk), so the local folder is never rewritten, except for
the `.ldt_push.json` marker a successful push leaves, which lets later pushes of its consumers find it.
"""

from __future__ import annotations



# Top-level folders of a checkpoint that stay local: resume state (`ldt train-policy` keeps every
# intermediate SB3 zip in checkpoints/, `ldt train` its optimiser in training_state/) and
# huggingface_hub's download metadata (.cache/).
from ldt.hub.pushing import push


def add_arguments(parser) -> None:
    parser.add_argument("folder", metavar="DIR", help="a LeRobotDataset folder, or a checkpoint folder "
                        "(its checkpoints/ and training_state/ resume state stays local)")
    parser.add_argument("--repo-id", required=True, help="Hub id to push to, namespace/name")
    parser.add_argument("--private", action="store_true", help="create the repo private")
    parser.add_argument("--with-inputs", action="store_true",
                        help="first push every local input the folder records (its dataset, encoder, ...) that "
                             "was never pushed, to NAMESPACE/<its folder name>")


def run(args) -> int:
    result = push(args.folder, args.repo_id, private=args.private, with_inputs=args.with_inputs)
    print(f"pushed {args.folder} -> {result.repo_type} {result.repo_id} @ {result.commit[:12]}  ({result.url})")
    return 0


