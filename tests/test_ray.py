"""Evaluation and dataset builds on Ray (a local Ray of 2 CPUs, started once for this file): the same
records and shard bytes as local workers, a task lost with its actor retried then recorded, resume
after the driver stops. Skipped when Ray is not installed (pip install -e '.[ray]')."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dipp.config import RayConfig
from dipp.data import build_dataset
from dipp.data.shards import DatasetError, read_manifest
from dipp.eval import runner
from dipp.eval.runner import evaluate, load_records
from dipp.validation import Interrupted
from tests.data.conftest import TINY, scenes_dir  # noqa: F401 - a fixture used below
from tests.data.test_build import SEED, shard_hashes
from tests.eval.test_runner import MAX_STEPS, _stable, _summary, episodes_file, flat  # noqa: F401 - fixtures

ray = pytest.importorskip("ray")

LOCAL = RayConfig()  # the Ray this file started (2 CPUs: two actors)


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray for the file (each run below finds it started and leaves it running)."""
    from dipp.distributed.ray_pool import session

    with session(RayConfig(num_cpus=2)):
        yield


class ActorKiller(threading.Thread):
    """Kills (SIGKILL) the first worker process of this file's Ray (its raylet is a child of this
    process) seen running a task, `times` times."""

    def __init__(self, times: int = 1):
        super().__init__(daemon=True)
        self.times, self.killed, self.stop = times, [], threading.Event()

    @staticmethod
    def parent(pid: int | str) -> int:
        return int((Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[1])

    @classmethod
    def busy(cls) -> list[int]:
        pids = []
        for d in Path("/proc").iterdir():
            try:
                title = (d / "cmdline").read_bytes().replace(b"\0", b" ")
                if d.name.isdigit() and title.startswith(b"ray::DippWorker.run") and (
                        cls.parent(cls.parent(d.name)) == os.getpid()):
                    pids.append(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
        return pids

    def run(self) -> None:
        while not self.stop.is_set() and len(self.killed) < self.times:
            for pid in self.busy()[:1]:
                os.kill(pid, signal.SIGKILL)
                self.killed.append(pid)
                time.sleep(0.5)
            time.sleep(0.01)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.join()


# ---------------------------------------------------------------------------------------- the pool
def test_pool_retries_a_lost_task_and_reports_one_lost_every_time(tmp_path):
    from dipp.distributed.ray_pool import TaskLost, session

    marker = str(tmp_path / "died-once")

    def setup(offset):
        def task(item, files):
            if item == "die-once" and not os.path.exists(marker):
                open(marker, "w").close()
                os._exit(1)  # the worker process dies mid-task
            if item == "die-always":
                os._exit(1)
            if item == "raise":
                raise KeyError("a task's own error")
            return (item, offset, os.getpid())
        return task

    with session(RayConfig(max_retries=1)) as s:
        got = dict(s.run(setup, (7,), ["a", "die-once", "b", "die-always"], files_of=lambda _: None, label=str))
        assert got["a"][:2] == ("a", 7) and got["b"][:2] == ("b", 7) and got["die-once"][:2] == ("die-once", 7)
        assert isinstance(got["die-always"], TaskLost) and "die-always: lost" in str(got["die-always"])
        assert "tries: 2" in str(got["die-always"])
        with pytest.raises(KeyError, match="own error"):  # a task's own exception is raised, not retried
            list(s.run(setup, (0,), ["raise"], files_of=lambda _: None, label=str))


def test_actors_made_ahead_run_the_first_tasks_and_report_a_failed_setup():
    from dipp.distributed import ray_pool
    from dipp.distributed.ray_pool import WorkerStartError, session, started_beside

    def setup(fail):
        if fail:
            raise ValueError("no such checkpoint")
        return lambda item, files: (item, os.getpid(), "colorsys" in __import__("sys").modules)

    with started_beside(LOCAL, lambda: "checked", ("colorsys",)) as checked:
        ahead = list(ray_pool._AHEAD)
        pids = set(ray.get([a.pid.remote() for a in ahead]))
        with session(LOCAL) as s:
            got = dict(s.run(setup, (False,), list("abcd"), files_of=lambda _: None, label=str))
        assert checked == "checked" and len(ahead) == 2 and not ray_pool._AHEAD
        assert {pid for _, pid, _ in got.values()} == pids and all(imported for _, _, imported in got.values())
    with started_beside(LOCAL, lambda: None):
        with session(LOCAL) as s, pytest.raises(WorkerStartError, match="failed to start: ValueError: no such"):
            list(s.run(setup, (True,), ["a"], files_of=lambda _: None, label=str))
    assert not ray_pool._AHEAD  # the one not taken (one item, two made) was ended


def test_files_reach_the_actors_through_the_object_store(tmp_path):
    from dipp.distributed.ray_pool import beside, session

    (tmp_path / "house.ply").write_bytes(b"mesh")
    (tmp_path / "house.objects.json").write_text("{}")
    (tmp_path / "other.ply").write_bytes(b"x")
    assert beside(tmp_path, "house.ply") == ("house.ply", "house.objects.json")

    def setup():
        return lambda item, folder: (str(folder), sorted(p.name for p in folder.iterdir()),
                                     (folder / item).read_bytes())

    for shared in (False, True):
        with session(RayConfig(shared_fs=shared)) as s:
            files = s.files(tmp_path, beside(tmp_path, "house.ply"))
            [(_, (folder, names, data))] = list(s.run(setup, (), ["house.ply"], files_of=lambda _, f=files: f,
                                                      label=str))
        assert data == b"mesh" and names == (["house.objects.json", "house.ply"] if not shared else
                                             ["house.objects.json", "house.ply", "other.ply"])
        assert (folder == str(tmp_path.resolve())) == shared  # a private copy unless the filesystem is shared


# -------------------------------------------------------------------------------------- evaluation
def test_an_address_nothing_answers_at_fails_within_30_s_in_one_line(episodes_file, tmp_path):  # noqa: F811
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "dipp.cli", "eval", "--agent", "fbe", "--episodes", str(episodes_file),
                           "--out", str(tmp_path / "out"), "--ray", "127.0.0.1:1"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and time.monotonic() - t0 < 30
    assert done.stderr.strip().splitlines() == ["error: --ray 127.0.0.1:1: nothing answers at 127.0.0.1:1 (Connection "
                                                "refused); start the cluster ('ray start --head') or check the address"]


def test_eval_on_ray_gives_the_records_of_two_workers(episodes_file, tmp_path):  # noqa: F811
    opts = {"num_nodes": 4}
    evaluate("random-nodes", episodes_file, tmp_path / "two", options=opts, workers=2, progress=False,
             max_steps=MAX_STEPS)
    s = evaluate("random-nodes", episodes_file, tmp_path / "ray", options=opts, ray=LOCAL, progress=False,
                 max_steps=MAX_STEPS)
    two = {r["id"]: _stable(r) for r in load_records(tmp_path / "two" / "episodes.jsonl")}
    on_ray = {r["id"]: _stable(r) for r in load_records(tmp_path / "ray" / "episodes.jsonl")}
    assert on_ray == two and len(two) == 3 and s["complete"] and s["n_errors"] == 0
    assert all(r["node_recall"] is not None for r in on_ray.values())
    assert _stable(_summary(tmp_path / "ray")) == _stable(_summary(tmp_path / "two"))
    assert json.loads((tmp_path / "ray" / "config.json").read_text()) == json.loads(
        (tmp_path / "two" / "config.json").read_text())


def test_eval_resumes_after_the_driver_stops_half_way(episodes_file, tmp_path, monkeypatch):  # noqa: F811
    out = tmp_path / "stopped"
    written = []
    real = runner._dump

    def stop_after_one(rec):
        if written:
            raise KeyboardInterrupt  # as a Ctrl-C while the second record comes in
        written.append(rec)
        return real(rec)

    monkeypatch.setattr(runner, "_dump", stop_after_one)
    with pytest.raises(Interrupted, match="1 of 3 episodes done .* run the same command again to resume"):
        evaluate("fbe", episodes_file, out, ray=LOCAL, progress=False, max_steps=MAX_STEPS)
    monkeypatch.setattr(runner, "_dump", real)
    assert len(load_records(out / "episodes.jsonl")) == 1 and not _summary(out)["complete"]
    again = evaluate("fbe", episodes_file, out, ray=LOCAL, progress=False, max_steps=MAX_STEPS)
    local = evaluate("fbe", episodes_file, tmp_path / "local", progress=False, max_steps=MAX_STEPS)
    assert sorted(r["id"] for r in load_records(out / "episodes.jsonl")) == ["e0", "e1", "e2"]
    assert _stable(again) == _stable(local)


@pytest.mark.slow
def test_eval_task_killed_with_its_actor_is_retried_or_recorded(episodes_file, tmp_path):  # noqa: F811
    with ActorKiller() as k:
        s = evaluate("fbe", episodes_file, tmp_path / "retried", ray=LOCAL, progress=False, max_steps=MAX_STEPS)
    assert len(k.killed) == 1 and s["complete"] and s["n"] == 3 and s["n_errors"] == 0
    local = evaluate("fbe", episodes_file, tmp_path / "local", progress=False, max_steps=MAX_STEPS)
    assert _stable(s) == _stable(local)
    # no retries left: the lost episode is a recorded failure, never dropped
    with ActorKiller() as k:
        s = evaluate("fbe", episodes_file, tmp_path / "lost", ray=RayConfig(max_retries=0), progress=False,
                     max_steps=MAX_STEPS)
    assert len(k.killed) == 1 and s["complete"] and s["n"] == 3 and s["n_errors"] == 1
    [bad] = [r for r in load_records(tmp_path / "lost" / "episodes.jsonl") if r["error"]]
    assert bad["error"].startswith("TaskLost: episode ") and "tries: 1" in bad["error"]
    assert not bad["success"] and bad["spl"] == 0 and bad["dts"] > 0 and bad["steps"] == 0


@pytest.mark.slow
def test_dipp_model_reaches_the_actors_through_the_object_store(episodes_file, tmp_path):  # noqa: F811
    kw = {"limit": 2, "progress": False, "max_steps": 12}
    evaluate("dipp-hier", episodes_file, tmp_path / "one", **kw)
    s = evaluate("dipp-hier", episodes_file, tmp_path / "ray", ray=LOCAL, **kw)
    assert s["n_errors"] == 0
    one = {r["id"]: _stable(r) for r in load_records(tmp_path / "one" / "episodes.jsonl")}
    assert {r["id"]: _stable(r) for r in load_records(tmp_path / "ray" / "episodes.jsonl")} == one


# ------------------------------------------------------------------------------------------ dataset
FEW = 16  # pairs: 4 shards of 3 scenes


@pytest.fixture(scope="module")
def one_process(scenes_dir, tmp_path_factory):  # noqa: F811
    """The reference: the same build in this process."""
    return build_dataset(scenes_dir, tmp_path_factory.mktemp("one"), FEW, seed=SEED, cfg=TINY, progress=False)


def test_dataset_on_ray_gives_the_shards_of_one_process(one_process, scenes_dir, tmp_path):  # noqa: F811
    res = build_dataset(scenes_dir, tmp_path / "ray", FEW, seed=SEED, cfg=TINY, progress=False, ray=LOCAL)
    assert shard_hashes(res.manifest) == shard_hashes(one_process.manifest) and res.manifest["complete"]
    assert res.built == 4 and read_manifest(tmp_path / "ray") == res.manifest


def test_dataset_on_ray_resumes_after_the_driver_stops(one_process, scenes_dir, tmp_path):  # noqa: F811
    out = tmp_path / "stopped"

    def stop(k: int) -> None:
        if k == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_dataset(scenes_dir, out, FEW, seed=SEED, cfg=TINY, progress=False, ray=LOCAL, after_shard=stop)
    assert sum(s["shards_done"] for s in read_manifest(out)["splits"].values()) == 2
    # resumed with the workers reading the scenes folder itself (a shared filesystem)
    res = build_dataset(scenes_dir, out, FEW, seed=SEED, cfg=TINY, progress=False, ray=RayConfig(shared_fs=True))
    assert res.reused == 2 and res.built == 2 and shard_hashes(res.manifest) == shard_hashes(one_process.manifest)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz")) == sorted(
        shard_hashes(one_process.manifest))


@pytest.mark.slow
def test_dataset_shard_lost_every_try_stops_the_build_and_a_rerun_resumes(one_process, scenes_dir, tmp_path):  # noqa: F811
    out = tmp_path / "lost"
    with ActorKiller() as k, pytest.raises(DatasetError, match=r"shard (train|val)/shard-\d{5}\.npz .*tries: 1"):
        build_dataset(scenes_dir, out, FEW, seed=SEED, cfg=TINY, progress=False, ray=RayConfig(max_retries=0))
    assert len(k.killed) == 1 and not read_manifest(out)["complete"]
    with ActorKiller() as k:  # one more loss, retried this time
        res = build_dataset(scenes_dir, out, FEW, seed=SEED, cfg=TINY, progress=False, ray=LOCAL)
    assert len(k.killed) == 1
    assert res.manifest["complete"] and shard_hashes(res.manifest) == shard_hashes(one_process.manifest)


def test_lifelong_eval_on_ray_gives_the_records_of_one_process(tmp_path):
    from dipp.eval.lifelong import evaluate_lifelong
    from dipp.sim.lifelong import save_sequences
    from dipp.sim.world import load_world
    from tests.conftest import EXAMPLE_SCENE
    from tests.eval.test_lifelong import MAX_STEPS as LIFELONG_STEPS
    from tests.eval.test_lifelong import WINDOW, _sequence
    from tests.eval.test_lifelong import _stable as _stable_ll

    world = load_world(EXAMPLE_SCENE)
    path = tmp_path / "seqs.json.gz"
    save_sequences(path, [_sequence(world, "s0", (4.0, 3.7), 3.14159, ("tv", "couch")),
                          _sequence(world, "s1", (8.0, 3.7), 1.5708, ("chair", "bed"))], EXAMPLE_SCENE.parent, WINDOW)
    evaluate_lifelong("fbe", path, tmp_path / "one", progress=False, max_steps=LIFELONG_STEPS)
    s = evaluate_lifelong("fbe", path, tmp_path / "ray", ray=LOCAL, progress=False, max_steps=LIFELONG_STEPS)
    one = {r["id"]: _stable_ll(r) for r in load_records(tmp_path / "one" / "episodes.jsonl")}
    on_ray = {r["id"]: _stable_ll(r) for r in load_records(tmp_path / "ray" / "episodes.jsonl")}
    assert on_ray == one and len(one) == 2 and s["complete"] and s["lifelong"] == "all"
