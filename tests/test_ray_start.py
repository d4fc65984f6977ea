"""How a run starts and stops its own Ray (dipp.distributed.ray_pool.started_beside, _shutdown): the
run's checks beside ray.init, errors in the order a user should see them, nothing left running. The
first tests use a stand-in for Ray; the last two start a real local Ray (skipped without the ray extra)."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest

from dipp.cli import main
from dipp.config import RayConfig
from dipp.data import build_dataset
from dipp.distributed import ray_pool
from dipp.eval.runner import evaluate, load_records
from tests.data.conftest import TINY, scenes_dir  # noqa: F401 - a fixture used below
from tests.data.test_build import SEED, shard_hashes
from tests.eval.test_runner import MAX_STEPS, _stable, episodes_file, flat  # noqa: F401 - fixtures


class FakeRay:
    """Stands in for the ray module: records what is called, from which thread."""

    def __init__(self, *, running: bool = False, init_error: Exception | None = None, wait_for=None):
        self.running, self.init_error, self.wait_for = running, init_error, wait_for
        self.calls: list[str] = []
        self.init_thread = None

    def is_initialized(self) -> bool:
        return self.running

    def init(self, **kwargs) -> None:
        self.calls.append("init")
        self.init_thread = threading.current_thread()
        if self.wait_for is not None:  # ray.init waits while the work goes on beside it
            assert self.wait_for.wait(timeout=10), "the work did not run while Ray started"
        if self.init_error is not None:
            raise self.init_error
        self.running = True

    def shutdown(self) -> None:
        self.calls.append("shutdown")
        self.running = False

    def cluster_resources(self) -> dict:
        return {"CPU": 2.0}

    def remote(self, **options):
        ray = self

        class Remote:
            def __init__(self, cls):
                self.cls = cls

            def remote(self, **kwargs):
                ray.calls.append(f"actor {sorted(kwargs.items())}")
                return f"actor{len(ray.calls)}"
        return Remote

    def kill(self, actor) -> None:
        self.calls.append(f"kill {actor}")


@pytest.fixture
def fake(monkeypatch):
    def use(**kwargs) -> FakeRay:
        ray = FakeRay(**kwargs)
        monkeypatch.setattr(ray_pool, "import_ray", lambda: ray)
        return ray
    return use


def test_work_runs_beside_ray_init_and_ray_stops_after(fake):
    began = threading.Event()
    ray = fake(wait_for=began)
    seen = {}

    def work():
        seen["thread"] = threading.current_thread()
        began.set()
        return 42

    with ray_pool.started_beside(RayConfig(), work, ("json",)) as result:
        # one actor per CPU made once Ray is up, importing what its first task needs
        assert result == 42 and ray.calls == ["init"] + ["actor [('imports', ('json',))]"] * 2
        assert ray_pool._AHEAD == ["actor2", "actor3"]
    assert ray.calls[3:] == ["kill actor2", "kill actor3", "shutdown"] and not ray_pool._AHEAD  # none taken
    assert ray.init_thread is threading.main_thread() and seen["thread"] is not threading.main_thread()


def test_the_works_error_comes_first_and_a_started_ray_is_stopped(fake):
    ray = fake(init_error=None)

    def work():
        raise ValueError("episodes.json.gz: bad episode")

    with pytest.raises(ValueError, match="bad episode"):
        with ray_pool.started_beside(RayConfig(), work):
            pytest.fail("the body must not run")
    assert ray.calls[0] == "init" and ray.calls[-1] == "shutdown" and not ray_pool._AHEAD


def test_rays_own_error_after_the_work_has_ended(fake, monkeypatch):
    done = threading.Event()
    ray = fake(init_error=ConnectionError("no cluster at ray://nowhere:10001"))
    monkeypatch.setattr(ray_pool, "check_reachable", lambda address: None)  # as if the port answered

    def work():
        done.set()
        return 1

    with pytest.raises(ray_pool.RayUnreachable, match=r"--ray ray://nowhere:10001: cannot connect to a Ray cluster "
                                                       r"\(no cluster"):
        with ray_pool.started_beside(RayConfig(address="ray://nowhere:10001"), work):
            pytest.fail("the body must not run")
    assert done.is_set() and ray.calls == ["init"]  # nothing started, nothing to stop


@contextlib.contextmanager
def answering(reply: bytes | None):
    """A local port that takes connections and answers ``reply`` to what it is sent (None: never answers)."""
    server = socket.create_server(("127.0.0.1", 0))
    conns = []

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:  # closed
                return
            conns.append(conn)
            conn.recv(100)
            if reply is not None:
                conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield server.getsockname()[1]
    finally:
        server.close()
        for conn in conns:
            conn.close()


def test_an_address_that_does_not_answer_as_ray_is_refused_before_ray_init(fake, monkeypatch, capsys, tmp_path,
                                                                             episodes_file, scenes_dir):  # noqa: F811
    ray = fake()
    with socket.socket() as gone:  # a port nothing listens at
        gone.bind(("127.0.0.1", 0))
        port = gone.getsockname()[1]
    t0 = time.monotonic()
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ray_pool.RayUnreachable, match=rf"^--ray {address}: nothing answers at 127.0.0.1:{port} "):
            with ray_pool.started_beside(RayConfig(address=address), lambda: 1):
                pytest.fail("the body must not run")
    with answering(None) as silent:
        with pytest.raises(ray_pool.RayUnreachable, match=rf"no answer from 127.0.0.1:{silent} within 0.5 s"):
            ray_pool.check_reachable(f"127.0.0.1:{silent}", timeout=0.5)
    with answering(b"HTTP/1.1 400 Bad Request\r\n\r\n") as web:
        with pytest.raises(ray_pool.RayUnreachable, match="answers, but not as a Ray cluster does"):
            ray_pool.check_reachable(f"ray://127.0.0.1:{web}")
    with answering(bytes([0, 0, 24, 4, 0, 0, 0, 0, 0])) as grpc:  # a gRPC server's SETTINGS frame: Ray's answer
        ray_pool.check_reachable(f"127.0.0.1:{grpc}")
    assert ray.calls == [] and time.monotonic() - t0 < 30
    # through the commands: one line naming the address, once the run's own checks have passed
    for argv in (["eval", "--agent", "fbe", "--episodes", str(episodes_file), "--out", str(tmp_path / "out")],
                 ["dataset", "build", "--scenes", str(scenes_dir), "--out", str(tmp_path / "ds"), "--samples", "4"]):
        monkeypatch.setattr(sys, "argv", ["dipp", *argv, "--ray", f"127.0.0.1:{port}"])
        with pytest.raises(SystemExit) as e:
            main()
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1, err
        assert err[0].startswith(f"error: --ray 127.0.0.1:{port}: nothing answers at 127.0.0.1:{port} (")
    assert ray.calls == [] and not (tmp_path / "out").exists() and not (tmp_path / "ds").exists()


def test_a_running_ray_is_used_and_left_running(fake):
    ray = fake(running=True)
    with ray_pool.started_beside(RayConfig(actors=1), lambda: "ready") as result:
        assert result == "ready"
    assert ray.calls == ["actor [('imports', ())]", "kill actor1"] and ray.running


def test_shutdown_kills_the_autoscaler_monitor_first():
    monitor = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    order = []
    node = SimpleNamespace(all_processes={"monitor": [SimpleNamespace(process=monitor)]})
    ray = SimpleNamespace(_private=SimpleNamespace(worker=SimpleNamespace(_global_node=node)),
                          shutdown=lambda: order.append(("shutdown", monitor.poll())))
    try:
        ray_pool._shutdown(ray)
    finally:
        monitor.kill()
    assert order == [("shutdown", -9)]  # killed (SIGKILL) and reaped before Ray's own shutdown


def test_shutdown_of_a_ray_without_node_processes_is_rays_own():
    order = []
    ray_pool._shutdown(SimpleNamespace(shutdown=lambda: order.append("shutdown")))  # a cluster's driver
    assert order == ["shutdown"]


def test_eval_starts_and_stops_its_own_local_ray(episodes_file, tmp_path):  # noqa: F811
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray is running in this process already")
    opts = {"num_nodes": 4}
    evaluate("random-nodes", episodes_file, tmp_path / "two", options=opts, workers=2, progress=False,
             max_steps=MAX_STEPS)
    s = evaluate("random-nodes", episodes_file, tmp_path / "ray", options=opts, ray=RayConfig(num_cpus=2),
                 progress=False, max_steps=MAX_STEPS)
    two = {r["id"]: _stable(r) for r in load_records(tmp_path / "two" / "episodes.jsonl")}
    assert {r["id"]: _stable(r) for r in load_records(tmp_path / "ray" / "episodes.jsonl")} == two
    assert s["complete"] and not ray.is_initialized()
    with pytest.raises(ValueError, match="no such file"):  # the run's own error, and Ray stopped after it
        evaluate("random-nodes", tmp_path / "missing.json.gz", tmp_path / "bad", options=opts,
                 ray=RayConfig(num_cpus=2), progress=False, max_steps=MAX_STEPS)
    assert not ray.is_initialized()


def test_dataset_build_starts_and_stops_its_own_local_ray(scenes_dir, tmp_path):  # noqa: F811
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("a Ray is running in this process already")
    one = build_dataset(scenes_dir, tmp_path / "one", 40, seed=SEED, cfg=TINY, progress=False)
    res = build_dataset(scenes_dir, tmp_path / "ray", 40, seed=SEED, cfg=TINY, progress=False,
                        ray=RayConfig(num_cpus=2))
    assert shard_hashes(res.manifest) == shard_hashes(one.manifest) and res.manifest["complete"]
    assert not ray.is_initialized()
