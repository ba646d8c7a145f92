"""`ldt push DIR --repo-id ID`: publish a dataset or checkpoint folder so that it works from its id alone.

Before anything is uploaded, each input the folder records (ldt.hub.provenance) is re-pointed at its Hub copy;
a local input never pushed is refused with the push to run first, or pushed first with `--with-inputs`.
The upload is a staged copy (hard links for the bulk), so the local folder is never rewritten, except for
the `.ldt_push.json` marker a successful push leaves, which lets later pushes of its consumers find it.
"""

from __future__ import annotations


from ldt.hub.pushing import push
from ldt.hub.targets import InputRepos


def add_arguments(parser) -> None:
    parser.add_argument("folder", metavar="DIR", help="a LeRobotDataset folder, or a checkpoint folder "
                        "(its checkpoints/ and training_state/ resume state stays local)")
    parser.add_argument("--repo-id", required=True, help="Hub id to push to, namespace/name")
    parser.add_argument("--private", action="store_true", help="create the repo private")
    parser.add_argument("--with-inputs", action="store_true",
                        help="first push every local input the folder records (its dataset, encoder, ...) that "
                             "was never pushed, to NAMESPACE/<its folder name>; a repo that already holds the same "
                             "content is reused, one that holds another artefact is refused")
    parser.add_argument("--input-repo", action="append", default=[], metavar="NAME=REPO_ID",
                        help="push the input NAME (its folder name, or its label: encoder, dataset) to REPO_ID "
                             "(repeatable)")
    parser.add_argument("--inputs-prefix", default="", metavar="PREFIX",
                        help="push inputs to NAMESPACE/<PREFIX><folder name> (e.g. byo- for a second project)")


def run(args) -> int:
    repos = InputRepos.parse(args.repo_id.split("/")[0], args.input_repo, args.inputs_prefix)
    report: list = []
    push(args.folder, args.repo_id, private=args.private, with_inputs=args.with_inputs, input_repos=repos,
         report=report)
    for result in report:  # every repo this push wrote or reused, its inputs first
        how = "reused: the same content was there" if result.reused else result.url
        print(f"pushed {result.repo_type} {result.repo_id} @ {result.commit[:12]}  ({how})")
    return 0


