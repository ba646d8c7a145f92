"""Issue 26: faults at scale: empty inputs, mistyped configs, two writers on one folder, a full disk, cut transfers.

Every case asserts the exit code, the one line, and that what existed before is byte-identical (or complete and
loadable) afterwards.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import typing
from pathlib import Path

import pandas as pd
import pytest
from bad_inputs import copy_tree, edit_json, tree_hash
from clirun import cli, start_hung
from latent_data import write_latent_dataset
from raw_data import write_raw_dataset

from ldt.cli.main import main

REPO = Path(__file__).resolve().parent.parent
DT_TINY = ["--preset", "tiny", "--threads", "1"]


@pytest.fixture(scope="module")
def latent(tmp_path_factory) -> Path:
    return write_latent_dataset(tmp_path_factory.mktemp("lat") / "lat", [40, 30], dim=8)


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    return write_raw_dataset(tmp_path_factory.mktemp("raw") / "raw", episodes=2, steps=12)


@pytest.fixture(scope="module")
def vae(raw, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("vae") / "vae"
    assert main(["train-vae", "--dataset", str(raw), "--out", str(out), "--preset", "tiny", "--steps", "2",
                 "--threads", "1"]) == 0
    return out


def emptied(src: Path, dst: Path) -> Path:
    """A copy of a dataset with every parquet file cut to 0 rows and 0 episodes / frames in meta/info.json."""
    copy_tree(src, dst)
    for p in [*dst.glob("data/*/*.parquet"), *dst.glob("meta/episodes/*/*.parquet")]:
        pd.read_parquet(p).iloc[:0].to_parquet(p, index=False)
    edit_json(dst / "meta" / "info.json", lambda i: {**i, "total_episodes": 0, "total_frames": 0})
    return dst


# ---------------------------------------------------------------- 1. the three tracebacks, and every config type


def test_an_encoder_config_with_a_mistyped_value_is_one_line(raw, vae, tmp_path, capsys):
    bad = copy_tree(vae, tmp_path / "vae")
    edit_json(bad / "config.json", lambda c: {**c, "latent_channels": "four"})
    before = tree_hash(bad)
    rc, err = cli(capsys, "encode", "--dataset", raw, "--vae", bad, "--out", tmp_path / "lat")
    assert rc == 2 and err.endswith(f"{bad / 'config.json'}: latent_channels must be int, got 'four'"), err
    assert tree_hash(bad) == before and not (tmp_path / "lat").exists()
    edit_json(bad / "config.json", lambda c: {**c, "latent_channels": 4, "channels": [32, "64"]})
    rc, err = cli(capsys, "encode", "--dataset", raw, "--vae", bad, "--out", tmp_path / "lat")
    assert rc == 2 and f"{bad / 'config.json'}: channels must be tuple[int, ...], got [32, '64']" in err, err
    assert not (tmp_path / "lat").exists()


def test_an_empty_latent_dataset_is_one_line_in_train(latent, tmp_path, capsys):
    empty = emptied(latent, tmp_path / "empty")
    before = tree_hash(empty)
    rc, err = cli(capsys, "train", "dt", "--dataset", empty, "--out", tmp_path / "dt", *DT_TINY, "--steps", "3")
    assert rc == 2 and err.endswith(f"{empty}: no frames (0 rows in data/); nothing to read"), err
    assert tree_hash(empty) == before and not (tmp_path / "dt").exists()


def test_an_empty_raw_dataset_is_one_line_in_encode(raw, vae, tmp_path, capsys):
    empty = emptied(raw, tmp_path / "empty")
    before = tree_hash(empty)
    rc, err = cli(capsys, "encode", "--dataset", empty, "--vae", vae, "--out", tmp_path / "lat")
    assert rc == 2 and err.endswith(f"dataset {empty}: no frames (0 rows in data/); nothing to read"), err
    assert tree_hash(empty) == before and not (tmp_path / "lat").exists()


def _config_classes() -> dict:
    from ldt.models.registry import model_entry, model_types
    from ldt.models.ppo.config import TrainPolicyConfig, _ConfigFile
    from ldt.models.vae import VAEGANConfig

    classes = {name: model_entry(name)[1] for name in model_types()}
    return {**classes, "vaegan": VAEGANConfig, "train-policy": TrainPolicyConfig, "train-policy file": _ConfigFile}


def _wrong_value(hint):
    """A JSON value of the wrong type for a field annotated `hint` (a string where a number is, and so on)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = typing.get_origin(args[0] if args else hint) or (args[0] if args else hint)
    return 12 if base is str else "x"


@pytest.mark.parametrize("name", list(_config_classes()))
def test_every_field_of_every_checkpoint_config_is_type_checked(name):
    """A default config round-tripped through JSON passes; each field set to a wrong-typed value is refused."""
    from ldt.core.config_types import check_config_types
    from ldt.core.errors import DataError

    cls = _config_classes()[name]
    good = json.loads(json.dumps(dataclasses.asdict(cls()), default=list))
    check_config_types(good, cls, "config.json")
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        with pytest.raises(DataError, match=rf"^config.json: {f.name} must be "):
            check_config_types({**good, f.name: _wrong_value(hints[f.name])}, cls, "config.json")


def test_a_mistyped_train_policy_config_is_refused_where_the_checkpoint_is_read(tmp_path):
    from ldt.core.errors import DataError
    from ldt.models.ppo.config import PRESETS, read_config, write_config

    write_config(tmp_path, "ppo", "cpu", PRESETS["cpu"], "exact")
    read_config(tmp_path)
    edit_json(tmp_path / "config.json", lambda c: {**c, "frame_stack": "two"})
    with pytest.raises(DataError, match=r"config.json: frame_stack must be int, got 'two'$"):
        read_config(tmp_path)
    edit_json(tmp_path / "config.json", lambda c: {**c, "frame_stack": 2,
                                                   "hyperparameters": {**c["hyperparameters"], "gamma": "0.99"}})
    with pytest.raises(DataError, match=r"config.json hyperparameters: gamma must be float, got '0.99'$"):
        read_config(tmp_path)


# ---------------------------------------------------------------- 2. one writer per folder


@pytest.mark.slow
def test_a_second_writer_on_the_same_out_is_refused_and_a_killed_ones_lock_blocks_nothing(latent, tmp_path,
                                                                                          capsys):
    from ldt.core.locks import holder, lock_path

    out = tmp_path / "dt"
    argv = ["train", "dt", "--dataset", latent, *DT_TINY, "--steps", "30", "--out", out]
    first = start_hung(argv, tmp_path / "saving")  # alive, mid-save, holding --out
    try:
        before = tree_hash(out)
        for again in (argv, [*argv, "--resume"]):  # a second terminal, or the same run resumed twice
            rc, err = cli(capsys, *again)
            assert rc == 2 and f"--out {out}: in use by another ldt process (pid {first.pid}, `ldt train dt" in err
            assert "wait for it to finish, or choose another folder" in err, err
        rc, err = cli(capsys, "encode", "--dataset", latent, "--vae", latent, "--out", out)  # any verb, any kind
        assert rc == 2 and f"(pid {first.pid}, " in err, err
        assert tree_hash(out) == before  # the refused runs touched nothing of the running one's
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    assert holder(out)["pid"] == first.pid  # kill -9 left its lock file behind ...
    rc, _ = cli(capsys, *argv, "--resume")  # ... which blocks nothing: the kernel dropped the lock
    assert rc == 0 and (out / "model.safetensors").is_file()
    assert not lock_path(out).exists()  # released (and removed) when the verb returned


_FORKING_HOLDER = """
import os, subprocess, sys, time
from pathlib import Path
from ldt.core import locks
with locks.scope("ldt train dt --out run"):
    locks.hold(Path(sys.argv[1]))
    if sys.argv[3] == "fork":
        if os.fork() == 0:  # a worker forked mid-run, as datatrove's local executor forks
            time.sleep(float(sys.argv[2]))
            os._exit(0)
    else:  # a process handed the lock's fd outside Python's fork (no at-fork hook runs): it shares the flock
        fd = next(iter(locks._held.values()))
        subprocess.Popen(["sleep", sys.argv[2]], pass_fds=[fd])
    print("held", flush=True)
    time.sleep(120)
"""


def _killed_forking_holder(out: Path, worker_s: float, how: str = "fork") -> subprocess.Popen:
    """A process holding `out` that started a worker living `worker_s` more seconds, killed with -9 (not its worker)."""
    proc = subprocess.Popen([sys.executable, "-c", _FORKING_HOLDER, str(out), str(worker_s), how],
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stdout.readline().strip() == "held"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return proc


def test_a_killed_holders_workers_never_keep_its_folder_and_a_stuck_sharer_is_named(tmp_path, monkeypatch):
    """kill -9 of a run: a worker it forked used to hold the lock on after it (issue 39: minutes, for a sharded
    collect). A forked worker now lets go of the lock at fork and exits once its leader is gone, so the next run
    takes the folder at once. A process that shares the lock some other way (an fd handed to a program) and never
    lets go is refused, saying the holder exited and how to find what still holds the folder."""
    import os
    import time

    from ldt.core import locks
    from ldt.core.errors import OutputFolderError

    out = tmp_path / "run"
    proc = _killed_forking_holder(out, worker_s=60.0)
    assert locks.holder(out)["pid"] == proc.pid
    t0 = time.monotonic()
    with locks.scope("ldt train dt --resume"):
        locks.hold(out)  # the forked worker holds nothing: no wait
        waited = time.monotonic() - t0
        assert locks.holder(out)["pid"] == os.getpid()
    assert waited < locks.DEAD_HOLDER_GRACE_S / 2, waited
    deadline = time.monotonic() + 20  # the orphaned worker exits on its own (it would have slept 60 s)
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError("the killed holder's forked worker outlived it")

    monkeypatch.setattr(locks, "DEAD_HOLDER_GRACE_S", 0.5)
    proc = _killed_forking_holder(out, worker_s=60.0, how="pass_fd")
    try:
        with pytest.raises(OutputFolderError) as err, locks.scope("ldt train dt --resume"):
            locks.hold(out)
        assert f"pid {proc.pid}, which held it, has exited, but a process it started still holds it" in str(err.value)
        assert "fuser" in str(err.value)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the worker: it kept the holder's session


# ---------------------------------------------------------------- 3. a full disk


class SmallDisk:
    """A 16 MiB tmpfs mounted for the test, filled on demand with a filler file.

    Mounting needs root (CI runs as root). Where it is impossible, the disk is emulated, loudly: every fsync
    (ldt fsyncs each save before renaming it into place) raises OSError(ENOSPC) while "full".
    """

    def __init__(self, root: Path, monkeypatch):
        import errno
        import os
        import warnings

        self.root, self.full = root, False
        root.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(root)], capture_output=True,
                              text=True) if os.geteuid() == 0 else None
        self.real = done is not None and done.returncode == 0
        if not self.real:
            warnings.warn(f"cannot mount a tmpfs ({done.stderr.strip() if done else 'not root'}): a full disk is "
                          "emulated by OSError(ENOSPC) from os.fsync")
            real_fsync = os.fsync

            def fsync(fd):
                if self.full:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                return real_fsync(fd)

            monkeypatch.setattr(os, "fsync", fsync)

    def fill(self, leave: int = 0) -> None:
        """Take all but `leave` bytes of the free space."""
        import os

        self.full = True
        if self.real:
            st = os.statvfs(self.root)
            with open(self.root / "filler", "wb") as fh:
                fh.truncate(0)
                fh.write(b"\0" * max(0, st.f_bavail * st.f_frsize - leave))

    def free(self) -> None:
        self.full = False
        (self.root / "filler").unlink(missing_ok=True)

    def close(self) -> None:
        if self.real:  # lazy: the test process may still map a file there (pyarrow)
            subprocess.run(["umount", "-l", str(self.root)], check=True)


@pytest.fixture
def small_disk(tmp_path, monkeypatch):
    disk = SmallDisk(tmp_path / "disk", monkeypatch)
    yield disk
    disk.close()


def _hidden_leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*") if ".tmp-" in p.name or ".old-" in p.name)


def test_a_full_disk_during_a_checkpoint_save_keeps_the_previous_one(latent, small_disk, capsys):
    from ldt.policies.latent_policy import load_latent_model

    out = small_disk.root / "dt"
    argv = ["train", "dt", "--dataset", latent, *DT_TINY, "--out", out]
    assert cli(capsys, *argv, "--steps", "20")[0] == 0
    saved = {k: v for k, v in tree_hash(out).items() if not k.startswith("logs/")}  # TensorBoard may append
    small_disk.fill(leave=150_000)  # room for the run's logs, not for its ~0.6 MB save
    rc, err = cli(capsys, *argv, "--steps", "40", "--resume")
    assert rc == 2 and err.startswith(f"ldt train: error: {out}") and "no space left on the device" in err, err
    assert "free some space and run the same command again" in err, err
    assert {k: v for k, v in tree_hash(out).items() if not k.startswith("logs/")} == saved
    assert not _hidden_leftovers(small_disk.root)  # the partial save is gone: it neither fills nor blocks
    model, _ = load_latent_model(str(out))  # the previous checkpoint, complete
    assert json.loads((out / "training_state" / "config.json").read_text())["steps"] == 20
    small_disk.free()
    assert cli(capsys, *argv, "--steps", "40", "--resume")[0] == 0
    assert json.loads((out / "training_state" / "config.json").read_text())["steps"] == 40


@pytest.mark.slow
@pytest.mark.parametrize("verb", ["merge", "encode"])
def test_a_full_disk_while_writing_a_dataset_leaves_the_inputs_and_nothing_else(raw, vae, small_disk, capsys,
                                                                               verb):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    a, b = copy_tree(raw, small_disk.root / "a"), copy_tree(raw, small_disk.root / "b")
    for d in (a, b):  # the merged card names the codec, as `ldt collect` records it (lerobot's default here)
        edit_json(d / "meta" / "ldt.json", lambda m: {**m, "video": {"vcodec": "libsvtav1", "pix_fmt": "yuv420p"}})
    out = small_disk.root / "new"
    argv = (["merge", a, b, "--out", out, "--allow-reused-seeds"] if verb == "merge" else
            ["encode", "--dataset", a, "--vae", vae, "--out", out])
    before = {**tree_hash(a), **{f"b/{k}": v for k, v in tree_hash(b).items()}}
    small_disk.fill()
    rc, err = cli(capsys, *argv)
    assert rc == 2 and err.startswith(f"ldt {verb}: error: {out}: no space left on the device"), err
    assert f"nothing was written to {out}" in err, err
    assert {**tree_hash(a), **{f"b/{k}": v for k, v in tree_hash(b).items()}} == before
    assert sorted(p.name for p in small_disk.root.iterdir()) == ["a", "b", "filler"] if small_disk.real else True
    assert not out.exists() and not _hidden_leftovers(small_disk.root)
    small_disk.free()
    assert cli(capsys, *argv)[0] == 0  # the same command, rerun, completes
    assert LeRobotDataset("local/new", root=out).meta.total_episodes == (4 if verb == "merge" else 2)


def test_a_full_disk_while_collect_republishes_keeps_the_published_dataset_and_the_pending_episode(small_disk,
                                                                                                   capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    raw = small_disk.root / "raw"
    collect = ["collect", "--behaviour", "random", "--max-steps", "12", "--out", raw]
    assert cli(capsys, *collect, "--episodes", "1")[0] == 0
    published = tree_hash(raw)
    small_disk.fill(leave=150_000)  # room for the next episode's part, not for the merged copy
    rc, err = cli(capsys, *collect, "--episodes", "2", "--resume")
    assert rc == 2 and err.startswith(f"ldt collect: error: {raw}: no space left on the device"), err
    assert "the published raw and the pending episodes are kept" in err, err
    assert tree_hash(raw) == published and LeRobotDataset("local/raw", root=raw).meta.total_episodes == 1
    if small_disk.real:  # the episode's part is kept for --resume; the half-merged copy is gone
        assert sorted(p.name for p in (small_disk.root / "raw.parts").iterdir()) == ["ep-000001", "plan.json"]
    assert not list(small_disk.root.glob("raw.publish-*"))
    small_disk.free()
    assert cli(capsys, *collect, "--episodes", "2", "--resume")[0] == 0
    assert LeRobotDataset("local/raw", root=raw).meta.total_episodes == 2


# ---------------------------------------------------------------- 5. a reader while collect --resume republishes


@pytest.mark.slow
def test_a_reader_loads_the_old_dataset_whole_while_collect_resume_republishes_it(tmp_path, capsys, monkeypatch):
    """train-vae is paused mid-read (after its hash and the first episode's frames); a real `collect --resume`
    then reaches its publish and waits; the reader finishes on the old copy, and only then is the new one
    swapped in."""
    import ldt.data.frames
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    raw = tmp_path / "raw"
    collect = ["collect", "--behaviour", "random", "--max-steps", "12", "--out", raw]
    assert cli(capsys, *collect, "--episodes", "1")[0] == 0
    from ldt.data.contracts import dataset_hash

    old, old_hash = tree_hash(raw), dataset_hash(raw)
    writer: list[subprocess.Popen] = []
    real_episode = ldt.data.frames.EpisodeFrames.episode

    def episode(self, ep):  # the reader, mid-read: start the republish and let it reach its swap
        frames = real_episode(self, ep)
        if not writer:
            writer.append(subprocess.Popen([sys.executable, "-m", "ldt", *map(str, collect), "--episodes", "2",
                                            "--resume"], cwd=REPO, stderr=subprocess.PIPE, text=True))
            for line in writer[0].stderr:  # blocks until collect says it waits for us (or ends)
                if "waiting for the ldt processes reading it" in line:
                    break
            assert writer[0].poll() is None, "collect published without waiting for the reader"
            assert tree_hash(raw) == old  # not swapped while this read is under way
        return frames

    monkeypatch.setattr(ldt.data.frames.EpisodeFrames, "episode", episode)
    vae = tmp_path / "vae"
    assert cli(capsys, "train-vae", "--dataset", raw, "--out", vae, "--preset", "tiny", "--steps", "2",
               "--threads", "1")[0] == 0
    assert writer, "train-vae never read a frame"
    assert writer[0].wait(timeout=300) == 0, writer[0].stderr.read()[-2000:]
    recorded = json.loads((vae / ".ldt_run.json").read_text())["inputs"]["dataset"]["hash"]
    assert json.loads((vae / "metrics.json").read_text())["holdout_episodes"] == []  # the old copy: one episode
    assert recorded == old_hash != dataset_hash(raw)  # trained on the old copy, and recorded that one ...
    assert LeRobotDataset("local/raw", root=raw).meta.total_episodes == 2  # ... and the new one is whole
