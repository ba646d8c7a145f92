"""A loopback Hugging Face Hub for tests: the subset of the Hub HTTP API that `huggingface_hub` 1.33 uses.

No installable server handles pushes offline (NOTES.md), so this one keeps repositories in memory and
answers the real client, pointed at it with `HF_ENDPOINT=http://127.0.0.1:PORT`:

    POST   /api/repos/create                                   create a repo (409 + `url` if it exists)
    GET    /api/{type}s/{ns}/{name}[/revision/{rev}]           repo info (sha, siblings, private)
    POST   /api/{type}s/{ns}/{name}/preupload/{rev}            upload modes: always `regular`, so the
                                                               client sends files inline (base64) in
                                                               the commit and never needs Xet or LFS
    POST   /api/{type}s/{ns}/{name}/commit/{rev}               ndjson commit: header, file, deletedFile,
                                                               deletedFolder (lfsFile is refused: never offered)
    GET    /api/{type}s/{ns}/{name}/refs                       branches, tags and the `converts` key
    POST   /api/{type}s/{ns}/{name}/tag/{rev}                  create a tag;  DELETE .../tag/{tag}
    POST   /api/{type}s/{ns}/{name}/branch/{branch}            create a branch
    GET    /api/{type}s/{ns}/{name}/tree/{rev}[/{path}]        tree listing (recursive)
    POST   /api/{type}s/{ns}/{name}/paths-info/{rev}           info on given paths
    GET    /api/{type}s/{ns}/{name}/commits/{rev}              commit history (newest first)
    HEAD|GET /[datasets/]{ns}/{name}/resolve/{rev}/{path}      file bytes, with X-Repo-Commit, ETag,
                                                               X-Linked-Size and Content-Length
    POST   /api/validate-yaml                                  card check: always fine
    GET    /api/whoami-v2                                      the token's user

Auth follows the real Hub closely enough for the client's error classes: an unknown token is a 401 with
"Invalid credentials in Authorization header"; a write without a token is a 401; a read-only token
writing is a 403; a private repo read anonymously is a 401 and by another user a 404, both with
`X-Error-Code: RepoNotFound` (as the Hub answers, so the client raises RepositoryNotFoundError).
Tokens live in `HubState.tokens` (token -> (user, can_write)); tests may add or remove some.
`fail_next(n, status, path_contains)` makes the next n matching requests fail, to test retries.
`cut_next(n, after_bytes, path_contains, method, skip)` drops the connection of the next n matching requests
(after `skip` of them went through): an upload is read for `after_bytes` of its body and never answered (so
nothing is committed), a download sends its headers and `after_bytes` of the file, then the socket closes
(`stall_s` first holds it open that long, with `state.stalled` set: a transfer in progress, to kill a client in).
`corrupt_next(n, path_contains)` serves the next n matching downloads with their bytes flipped (same size).
"""

from __future__ import annotations

import base64
import hashlib
import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

WRITE_TOKEN = "hf_loopback_write"
READ_TOKEN = "hf_loopback_read"
GITATTRIBUTES = b"*.safetensors filter=lfs diff=lfs merge=lfs -text\n*.mp4 filter=lfs diff=lfs merge=lfs -text\n"


def git_blob_oid(data: bytes) -> str:
    """The git blob sha1 the client compares with (`_local_oid`) to skip unchanged files."""
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@dataclass
class Commit:
    oid: str
    parent: str | None
    files: dict[str, bytes]  # the whole tree at this commit: path -> content
    title: str
    date: float


@dataclass
class Repo:
    repo_type: str  # "model" | "dataset" | "space"
    repo_id: str
    owner: str
    private: bool
    commits: dict[str, Commit] = field(default_factory=dict)
    branches: dict[str, str] = field(default_factory=dict)  # name -> commit oid
    tags: dict[str, str] = field(default_factory=dict)

    def commit(self, branch: str, files: dict[str, bytes], title: str) -> Commit:
        parent = self.branches.get(branch)
        digest = hashlib.sha1(json.dumps(
            [parent, title, time.time_ns(), sorted((p, git_blob_oid(b)) for p, b in files.items())]
        ).encode()).hexdigest()
        commit = Commit(digest, parent, files, title, time.time())
        self.commits[digest] = commit
        self.branches[branch] = digest
        return commit

    def resolve(self, rev: str) -> Commit | None:
        oid = self.branches.get(rev) or self.tags.get(rev) or (rev if rev in self.commits else None)
        return self.commits.get(oid) if oid else None


class HubState:
    """Repositories, tokens and injected failures; shared by the handler threads under one lock."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.repos: dict[tuple[str, str], Repo] = {}
        self.tokens: dict[str, tuple[str, bool]] = {WRITE_TOKEN: ("ldt-user", True), READ_TOKEN: ("ldt-user", False)}
        self.failures: list[list] = []  # [remaining, status, path_contains]
        self.cuts: list[dict] = []  # {n, after_bytes, path_contains, method, skip} (see cut_next)
        self.corruptions: list[list] = []  # [remaining, path_contains]
        self.stalled = threading.Event()  # set while a cut download holds its connection open (stall_s)
        self.log: list[tuple[str, str, int]] = []  # (method, path, status) of every request

    def fail_next(self, n: int = 1, status: int = 503, path_contains: str = "") -> None:
        with self.lock:
            self.failures.append([n, status, path_contains])

    def cut_next(self, n: int = 1, after_bytes: int = 0, path_contains: str = "", method: str | None = None,
                 skip: int = 0, stall_s: float = 0.0) -> None:
        with self.lock:
            self.cuts.append({"n": n, "after_bytes": after_bytes, "path_contains": path_contains, "method": method,
                              "skip": skip, "stall_s": stall_s})

    def corrupt_next(self, n: int = 1, path_contains: str = "") -> None:
        with self.lock:
            self.corruptions.append([n, path_contains])

    def clear_faults(self) -> None:
        with self.lock:
            self.failures.clear()
            self.cuts.clear()
            self.corruptions.clear()

    def take_cut(self, method: str, path: str) -> dict | None:
        """The first pending cut matching this request (consuming it), else None."""
        with self.lock:
            for cut in self.cuts:
                if cut["n"] > 0 and cut["path_contains"] in path and cut["method"] in (None, method):
                    if cut["skip"] > 0:
                        cut["skip"] -= 1
                        return None
                    cut["n"] -= 1
                    return cut
        return None

    def take_corruption(self, path: str) -> bool:
        with self.lock:
            for item in self.corruptions:
                if item[0] > 0 and item[1] in path:
                    item[0] -= 1
                    return True
        return False


class ConnectionCut(Exception):
    """Raised inside the handler once it has dropped the connection: nothing more is sent."""


class HubError(Exception):
    def __init__(self, status: int, message: str, code: str | None = None, body: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.code, self.body = status, message, code, body


REPO_TYPES = {"models": "model", "datasets": "dataset", "spaces": "space"}


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as the client's httpx session expects
    state: HubState  # set on the subclass made by LoopbackHub

    def log_message(self, *args) -> None:  # quiet: tests read `state.log` instead
        pass

    # --- plumbing -----------------------------------------------------------------------------------
    def _body(self) -> bytes:
        n = int(self.headers.get("Content-Length") or 0)
        return self.rfile.read(n) if n else b""

    def _send(self, status: int, body: bytes = b"", headers: dict | None = None, ctype="application/json"):
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        for k, v in (headers or {}).items():
            self.send_header(k, str(v))
        if "Content-Length" not in (headers or {}):
            self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj, status: int = 200, headers: dict | None = None) -> None:
        self._send(status, json.dumps(obj).encode(), headers)

    def _user(self) -> tuple[str, bool] | None:
        """(user, can_write) of the bearer token; None when anonymous; 401 for an unknown token."""
        auth = self.headers.get("Authorization", "")
        if not auth.startswith("Bearer "):
            return None
        token = auth[len("Bearer "):].strip()
        if token not in self.state.tokens:
            raise HubError(401, "Invalid credentials in Authorization header")
        return self.state.tokens[token]

    def _need_write(self, repo: Repo | None = None, namespace: str | None = None) -> str:
        user = self._user()
        if user is None:
            raise HubError(401, "Invalid username or password.")
        name, can_write = user
        if not can_write:
            raise HubError(403, "You don't have the rights to write with this token (read-only)")
        owner = repo.owner if repo else namespace
        if owner not in (None, name):
            raise HubError(403, f"You don't have the rights to write to namespace {owner}")
        return name

    def _repo(self, repo_type: str, repo_id: str) -> Repo:
        repo = self.state.repos.get((repo_type, repo_id))
        user = self._user()
        if repo is None or (repo.private and (user is None or user[0] != repo.owner)):
            raise HubError(401 if user is None else 404, "Repository not found", "RepoNotFound")
        return repo

    def _commit(self, repo: Repo, rev: str) -> Commit:
        commit = repo.resolve(unquote(rev))
        if commit is None:
            raise HubError(404, f"Invalid rev id: {rev}", "RevisionNotFound")
        return commit

    def _cut(self, data: bytes = b"") -> None:
        """Drop the connection after sending `data` (the start of a response), as a broken network does."""
        import socket

        if data:
            self.wfile.write(data)
            self.wfile.flush()
        self.close_connection = True
        try:
            self.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        raise ConnectionCut()

    def _dispatch(self) -> None:
        url = urlsplit(self.path)
        path, query = unquote(url.path), parse_qs(url.query)
        if "/resolve/" not in path:  # downloads are cut mid-body in _resolve
            cut = self.state.take_cut(self.command, path)
            if cut is not None:
                n = int(self.headers.get("Content-Length") or 0)
                self.rfile.read(min(cut["after_bytes"], n))
                self._cut()
        with self.state.lock:
            for failure in self.state.failures:
                if failure[0] > 0 and failure[2] in path:
                    failure[0] -= 1
                    self._body()
                    raise HubError(failure[1], "injected failure")
        parts = [p for p in path.split("/") if p]
        if parts[:1] == ["api"]:
            self._api(parts[1:], query)
        elif "resolve" in parts:
            self._resolve(parts)
        else:
            raise HubError(404, f"no route for {self.command} {path}")

    def _handle(self) -> None:
        status = 200
        try:
            self._dispatch()
        except ConnectionCut:
            self.state.log.append((self.command, self.path, 0))  # 0: no answer, the connection was dropped
            return
        except HubError as err:
            status = err.status
            headers = {"X-Error-Message": err.message}
            if err.code:
                headers["X-Error-Code"] = err.code
            self._json(err.body or {"error": err.message}, err.status, headers)
        except Exception as err:  # a bug here must surface as a 500, not a hung client
            status = 500
            self._json({"error": f"{type(err).__name__}: {err}"}, 500)
        self.state.log.append((self.command, self.path, status))

    do_GET = do_POST = do_HEAD = do_DELETE = do_PUT = _handle

    # --- routes -------------------------------------------------------------------------------------
    def _api(self, parts: list[str], query: dict) -> None:
        method, state = self.command, self.state
        if parts == ["repos", "create"] and method == "POST":
            return self._create_repo(json.loads(self._body() or b"{}"))
        if parts == ["validate-yaml"]:
            self._body()
            return self._json({"errors": [], "warnings": []})
        if parts == ["whoami-v2"]:
            user = self._user()
            if user is None:
                raise HubError(401, "Invalid username or password.")
            return self._json({"type": "user", "name": user[0], "orgs": [],
                               "auth": {"accessToken": {"role": "write" if user[1] else "read"}}})
        if len(parts) < 3 or parts[0] not in REPO_TYPES:
            raise HubError(404, f"no route for {method} /api/{'/'.join(parts)}")
        repo_type, repo_id, rest = REPO_TYPES[parts[0]], f"{parts[1]}/{parts[2]}", parts[3:]
        body = self._body() if method in ("POST", "PUT", "DELETE") else b""
        with state.lock:
            repo = self._repo(repo_type, repo_id)
            if not rest or rest[0] == "revision":
                commit = self._commit(repo, "/".join(rest[1:]) if rest else "main")
                return self._json(self._info(repo, commit))
            op, args = rest[0], rest[1:]
            if op == "refs":
                ref = lambda kind, n, oid: {"name": n, "ref": f"refs/{kind}/{n}", "targetCommit": oid}
                return self._json({"branches": [ref("heads", n, o) for n, o in repo.branches.items()],
                                   "tags": [ref("tags", n, o) for n, o in repo.tags.items()],
                                   "converts": [], "pullRequests": []})
            if op == "tree":
                commit = self._commit(repo, args[0] if args else "main")
                prefix = "/".join(args[1:])
                return self._json([self._entry(p, b) for p, b in sorted(commit.files.items())
                                   if not prefix or p.startswith(prefix.rstrip("/") + "/")])
            if op == "paths-info":
                commit = self._commit(repo, args[0])
                wanted = json.loads(body or b"{}").get("paths", []) if body[:1] == b"{" else \
                    parse_qs(body.decode()).get("paths", [])
                return self._json([self._entry(p, commit.files[p]) for p in wanted if p in commit.files])
            if op == "commits":
                commit, history = self._commit(repo, args[0] if args else "main"), []
                while commit is not None:
                    history.append({"id": commit.oid, "title": commit.title, "message": "", "authors": [],
                                    "date": time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime(commit.date))})
                    commit = repo.commits.get(commit.parent) if commit.parent else None
                return self._json(history)
            if op == "preupload" and method == "POST":
                self._need_write(repo)
                head = self._commit(repo, args[0])
                files = json.loads(body)["files"]
                return self._json({"files": [
                    {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False,
                     "oid": git_blob_oid(head.files[f["path"]]) if f["path"] in head.files else None}
                    for f in files]})
            if op == "commit" and method == "POST":
                self._need_write(repo)
                return self._do_commit(repo, "/".join(args), body)
            if op == "tag" and method == "POST":
                self._need_write(repo)
                tag = json.loads(body)["tag"]
                if tag in repo.tags:
                    raise HubError(409, f"Tag {tag} already exists")
                repo.tags[tag] = self._commit(repo, "/".join(args)).oid
                return self._json({})
            if op == "tag" and method == "DELETE":
                self._need_write(repo)
                if repo.tags.pop("/".join(args), None) is None:
                    raise HubError(404, "Invalid rev id", "RevisionNotFound")
                return self._json({})
            if op == "branch" and method == "POST":
                self._need_write(repo)
                start = json.loads(body or b"{}").get("startingPoint") or "main"
                repo.branches.setdefault("/".join(args), self._commit(repo, start).oid)
                return self._json({})
        raise HubError(404, f"no route for {method} /api/{'/'.join(parts)}")

    def _create_repo(self, payload: dict) -> None:
        namespace = payload.get("organization")
        with self.state.lock:
            user = self._need_write(namespace=namespace)
            repo_id = f"{namespace or user}/{payload['name']}"
            repo_type = payload.get("type") or "model"
            prefix = "" if repo_type == "model" else f"{repo_type}s/"
            url = f"http://{self.headers['Host']}/{prefix}{repo_id}"
            if (repo_type, repo_id) in self.state.repos:
                raise HubError(409, "You already created this repo", body={"error": "You already created this repo",
                                                                             "url": url})
            repo = Repo(repo_type, repo_id, owner=user, private=payload.get("visibility") == "private")
            # the real Hub starts every repo with one commit on main, which the client relies on
            repo.commit("main", {".gitattributes": GITATTRIBUTES}, "initial commit")
            self.state.repos[(repo_type, repo_id)] = repo
        self._json({"url": url, "name": repo_id, "id": repo_id})

    def _do_commit(self, repo: Repo, branch: str, body: bytes) -> None:
        head = self._commit(repo, branch)
        files, title = dict(head.files), "commit"
        for line in body.splitlines():
            if not line.strip():
                continue
            item = json.loads(line)
            key, value = item["key"], item["value"]
            if key == "header":
                title = value.get("summary") or title
                if value.get("parentCommit") not in (None, head.oid):
                    raise HubError(412, "parent commit is not the head of the branch")
            elif key == "file":
                files[value["path"]] = base64.b64decode(value["content"])
            elif key == "deletedFile":
                files.pop(value["path"], None)
            elif key == "deletedFolder":
                folder = value["path"].rstrip("/") + "/"
                files = {p: b for p, b in files.items() if not p.startswith(folder)}
            else:  # lfsFile / copies: preupload never offers LFS, so a client sending one is a bug
                raise HubError(400, f"unsupported commit operation {key!r}")
        commit = repo.commit(branch, files, title)
        prefix = "" if repo.repo_type == "model" else f"{repo.repo_type}s/"
        self._json({"commitUrl": f"http://{self.headers['Host']}/{prefix}{repo.repo_id}/commit/{commit.oid}",
                    "commitOid": commit.oid, "success": True})

    def _resolve(self, parts: list[str]) -> None:
        if self.command not in ("GET", "HEAD"):
            raise HubError(405, "method not allowed")
        repo_type = "model"
        if parts[0] in ("datasets", "spaces"):
            repo_type, parts = REPO_TYPES[parts[0]], parts[1:]
        i = parts.index("resolve")
        repo_id, rev, file_path = "/".join(parts[:i]), parts[i + 1], "/".join(parts[i + 2:])
        with self.state.lock:
            repo = self._repo(repo_type, repo_id)
            commit = self._commit(repo, rev)
            if file_path not in commit.files:
                raise HubError(404, "Entry not found", "EntryNotFound")
            data = commit.files[file_path]
        oid = git_blob_oid(data)
        cut = self.state.take_cut(self.command, self.path) if self.command == "GET" else None
        if self.command == "GET" and self.state.take_corruption(self.path):
            data = bytes(b ^ 0xFF for b in data)  # same size, wrong bytes: only a hash check can tell
        if cut is not None:  # headers promise the whole file; the body stops after `after_bytes`
            head = (f"HTTP/1.1 200 OK\r\nContent-Type: application/octet-stream\r\nContent-Length: {len(data)}\r\n"
                    f"X-Repo-Commit: {commit.oid}\r\nETag: \"{oid}\"\r\nX-Linked-Size: {len(data)}\r\n\r\n").encode()
            if cut["stall_s"]:
                self.wfile.write(head + data[:cut["after_bytes"]])
                self.wfile.flush()
                self.state.stalled.set()
                time.sleep(cut["stall_s"])
                head, data = b"", b""
            self._cut(head + data[:cut["after_bytes"]])
        self._send(200, data, {"X-Repo-Commit": commit.oid, "ETag": f'"{oid}"', "X-Linked-Size": len(data),
                               "Content-Length": len(data), "Accept-Ranges": "bytes"},
                   ctype="application/octet-stream")

    @staticmethod
    def _entry(path: str, data: bytes) -> dict:
        return {"type": "file", "path": path, "size": len(data), "oid": git_blob_oid(data)}

    @staticmethod
    def _info(repo: Repo, commit: Commit) -> dict:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime(commit.date))
        return {"id": repo.repo_id, "sha": commit.oid, "private": repo.private, "lastModified": stamp,
                "createdAt": stamp, "tags": [], "downloads": 0, "likes": 0, "gated": False, "disabled": False,
                "siblings": [{"rfilename": p, "size": len(b), "blobId": git_blob_oid(b)}
                             for p, b in sorted(commit.files.items())]}


class _Server(ThreadingHTTPServer):
    def handle_error(self, request, client_address) -> None:
        import sys

        if isinstance(sys.exc_info()[1], OSError):  # a client the test killed, or a connection it cut
            return
        super().handle_error(request, client_address)


class LoopbackHub:
    """A HubState served on 127.0.0.1 at a random port from a daemon thread; use as a context manager."""

    def __init__(self) -> None:
        self.state = HubState()
        handler = type("BoundHandler", (Handler,), {"state": self.state})
        self.server = _Server(("127.0.0.1", 0), handler)
        self.server.daemon_threads = True
        self.endpoint = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, name="loopback-hub", daemon=True)

    def __enter__(self) -> LoopbackHub:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.server.shutdown()
        self.server.server_close()

    def repo(self, repo_id: str, repo_type: str = "model") -> Repo:
        return self.state.repos[(repo_type, repo_id)]

    def fail_next(self, n: int = 1, status: int = 503, path_contains: str = "") -> None:
        self.state.fail_next(n, status, path_contains)

    def cut_next(self, n: int = 1, after_bytes: int = 0, path_contains: str = "", method: str | None = None,
                 skip: int = 0, stall_s: float = 0.0) -> None:
        self.state.cut_next(n, after_bytes, path_contains, method, skip, stall_s)

    def corrupt_next(self, n: int = 1, path_contains: str = "") -> None:
        self.state.corrupt_next(n, path_contains)
