"""Work spread over a Ray cluster, for ``dipp eval --ray`` and ``dipp dataset build --ray``.

One task per unit of work (an episode, a shard), run by long-lived actors of one CPU each that
keep what is costly to make (a loaded model, the current scene). Results come back to the calling
process as the tasks finish, and that process alone writes the result folder: resuming, the
progress bar and the summary are those of a run with local worker processes.

Files reach the actors through Ray's object store: the driver puts each file once, and an actor
copies the ones a task needs into a private temporary folder the first time (one copy per
content). With ``RayConfig.shared_fs`` the actors read the driver's own paths instead (a
filesystem mounted at the same place on every node).

A task lost with its actor (the process died, its node left the cluster) is run again on a fresh
actor, at most ``RayConfig.max_retries`` times; after that it comes back as a :class:`TaskLost`
for the caller to record. An exception raised by the task itself is raised here, as a local pool
would raise it.

A run that starts its own local Ray (:func:`started_beside`) starts it while the run checks its
inputs in a helper thread, and makes its actors as soon as Ray is up, each importing what its first
task needs while the checks go on: on two cores a local Ray's start is then mostly hidden.

A cluster address is asked first whether it answers as Ray does (:func:`check_reachable`): one that
does not is refused in one line within seconds, where ray.init would retry it for minutes.

Ray is imported only when a run asks for it (the optional ``ray`` extra).
"""

from __future__ import annotations

import hashlib
import importlib
import os
import shutil
import socket
import tempfile
import threading
from collections import deque
from collections.abc import Callable, Generator, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from dipp.config import RayConfig

INSTALL_HINT = "pip install -e '.[ray]'"


class RayUnavailable(ValueError):
    """Ray is asked for but not installed (one line: how to install it)."""


class RayUnreachable(ValueError):
    """Nothing answers at the cluster address given (one line naming it)."""


class TaskLost(RuntimeError):
    """A task whose actor died on every try: the unit it stood for did not run."""


def import_ray():
    try:
        import ray
    except ImportError:
        raise RayUnavailable(f"--ray needs Ray, which is not installed here: {INSTALL_HINT}") from None
    return ray


# ------------------------------------------------------------------------------------------ files
@dataclass(frozen=True)
class Files:
    """Files of one folder for the actors: shipped through the object store (``refs``: name ->
    object ref of the bytes) or, with ``refs`` None, read where the driver has them."""

    root: str  # the driver's folder
    names: tuple[str, ...]
    refs: tuple | None = None  # object refs, one per name
    key: str = ""  # content hash: names the actor's private copy

    def local(self) -> Path:
        """The folder holding these files on this node (called in an actor)."""
        if self.refs is None:
            return Path(self.root)
        here = _private_dir() / self.key
        if not here.is_dir():
            ray = import_ray()
            tmp = Path(tempfile.mkdtemp(dir=_private_dir(), prefix=".part-"))
            for name, data in zip(self.names, ray.get(list(self.refs))):
                (tmp / name).parent.mkdir(parents=True, exist_ok=True)
                (tmp / name).write_bytes(data)
            tmp.rename(here)  # whole or absent
        return here


_PRIVATE: list[Path] = []


def _private_dir() -> Path:
    """This actor's folder for shipped files (removed when the actor ends)."""
    if not _PRIVATE:
        _PRIVATE.append(Path(tempfile.mkdtemp(prefix="dipp-ray-")))
    return _PRIVATE[0]


def beside(folder: str | Path, name: str) -> tuple[str, ...]:
    """A scene file and the files next to it that share its stem (a PLY's ``<stem>.objects.json``
    sidecar, a glTF's ``<stem>.bin``): what a worker needs to load that scene."""
    folder = Path(folder)
    stem = Path(name).stem + "."
    extra = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name.startswith(stem) and p.name != name)
    return (name, *extra)


# ----------------------------------------------------------------------------------------- actors
class WorkerStartError(RuntimeError):
    """A worker whose setup raised: the run cannot go on (every worker would fail the same way)."""


class DippWorker:
    """A Ray actor: ``setup(*args)`` once (a callable keeping its state, e.g. a loaded model), then
    ``run(item, files)`` per task, with the local folder of the task's files (or None). Made ahead
    of its run (no ``setup`` yet: it imports ``imports`` meanwhile), it is set up by ``start``."""

    def __init__(self, setup: Callable[..., Callable[[Any, Path | None], Any]] | None = None, args: tuple = (),
                 imports: tuple[str, ...] = ()):
        for name in imports:
            importlib.import_module(name)
        self._fn, self._start_error = None, "not started"
        if setup is not None:
            self._fn = setup(*args)

    def start(self, setup: Callable[..., Callable[[Any, Path | None], Any]], args: tuple) -> None:
        """The setup of an actor made ahead; its error is raised by the first ``run``."""
        try:
            self._fn = setup(*args)
        except Exception as e:  # noqa: BLE001 - kept for run(), whose result the caller reads
            self._start_error = f"{type(e).__name__}: {e}"

    def pid(self) -> int:
        return os.getpid()

    def run(self, item: Any, files: Files | None) -> Any:
        if self._fn is None:
            raise WorkerStartError(f"a Ray worker failed to start: {self._start_error}")
        return self._fn(item, None if files is None else files.local())

    def close(self) -> None:
        """Remove the shipped files' copies (the actor is killed next)."""
        for d in _PRIVATE:
            shutil.rmtree(d, ignore_errors=True)


#: actors made by started_beside while its run is being checked, for the run's first Session.run
_AHEAD: list = []


def _actor_class(ray):
    return ray.remote(num_cpus=1, max_restarts=0)(DippWorker)


def _actors_wanted(ray, cfg: RayConfig) -> int:
    return cfg.actors or max(1, int(ray.cluster_resources().get("CPU", 1)))


class Session:
    """A connection to Ray for one run: ships files and runs tasks on actors."""

    def __init__(self, ray, cfg: RayConfig):
        self.ray, self.cfg = ray, cfg
        self._shipped: dict[tuple[str, tuple[str, ...]], Files] = {}

    def files(self, folder: str | Path, names: Iterable[str]) -> Files:
        """``names`` of ``folder`` for the actors (each folder and set of names put once per run)."""
        folder, names = Path(folder).resolve(), tuple(names)
        key = (str(folder), names)
        if key not in self._shipped:
            if self.cfg.shared_fs:
                self._shipped[key] = Files(str(folder), names)
            else:
                h = hashlib.sha256()
                refs = []
                for name in names:
                    data = (folder / name).read_bytes()
                    h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
                    refs.append(self.ray.put(data))
                self._shipped[key] = Files(str(folder), names, tuple(refs), h.hexdigest()[:24])
        return self._shipped[key]

    def run(self, setup: Callable, args: tuple, items: list, *, files_of: Callable[[Any], Files | None],
            label: Callable[[Any], str]) -> Generator[tuple[Any, Any], None, None]:
        """(item, result) as the tasks finish; the result is a TaskLost for an item whose actor died
        on each of its 1 + max_retries tries. The actors end with the generator."""
        ray, exc = self.ray, self.ray.exceptions
        lost_errors = (exc.RayActorError, exc.WorkerCrashedError, exc.ObjectLostError, exc.NodeDiedError)
        remote = _actor_class(ray)
        todo = deque((item, 0) for item in items)
        want = min(_actors_wanted(ray, self.cfg), len(todo))
        ahead = _AHEAD[:want]
        for actor in _AHEAD[want:]:  # made for more work than there is
            ray.kill(actor)
        _AHEAD.clear()
        for actor in ahead:
            actor.start.remote(setup, args)  # queued before its first task
        idle = ahead + [remote.remote(setup, args) for _ in range(want - len(ahead))]
        running: dict[Any, tuple[Any, Any, int]] = {}
        try:
            while todo or running:
                while todo and idle:
                    actor = idle.pop()
                    item, tries = todo.popleft()
                    running[actor.run.remote(item, files_of(item))] = (actor, item, tries)
                ready, _ = ray.wait(list(running), num_returns=1)
                actor, item, tries = running.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except exc.RayTaskError as e:  # the task itself raised: its own exception, as locally
                    if isinstance(e.cause, BaseException):
                        raise e.cause from None
                    raise
                except lost_errors as e:
                    if isinstance(e, exc.RayActorError) and getattr(e, "actor_init_failed", False):
                        raise WorkerStartError(f"a Ray worker failed to start: {_first_line(e)}") from e
                    ray.kill(actor)
                    idle.append(remote.remote(setup, args))  # a fresh actor in its place
                    if tries < self.cfg.max_retries:
                        todo.appendleft((item, tries + 1))
                        continue
                    yield item, TaskLost(f"{label(item)}: lost with its Ray worker on every try (tries: {tries + 1}; "
                                         f"last: {type(e).__name__}: {_first_line(e)})")
                    continue
                idle.append(actor)
                yield item, result
        finally:
            busy = [actor for actor, _, _ in running.values()]
            for actor in busy:  # an interrupted run: nothing of theirs is wanted any more
                ray.kill(actor)
            try:
                ray.wait([a.close.remote() for a in idle], num_returns=len(idle), timeout=10)
            finally:
                for actor in idle:
                    ray.kill(actor)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return next((line.strip() for line in text.splitlines() if line.strip()), type(e).__name__)[:300]


def _start(ray, cfg: RayConfig) -> bool:
    """Connect this process to Ray (a new local Ray, or the cluster at ``cfg.address``) unless it is
    connected already; whether it was started here."""
    if ray.is_initialized():
        return False
    if cfg.address is None:
        # workers at this process's priority, as local worker processes run (Ray's default is nice 15)
        ray.init(address="local", num_cpus=cfg.num_cpus, include_dashboard=False, logging_level="WARNING",
                 _system_config={"worker_niceness": 0})
        return True
    check_reachable(cfg.address)
    try:
        ray.init(address=cfg.address, logging_level="WARNING")
    except ConnectionError as e:  # "auto" without a running cluster, or a refused handshake
        raise RayUnreachable(f"--ray {cfg.address}: cannot connect to a Ray cluster ({_first_line(e)})") from None
    return True


PROBE_SECONDS = 10.0  # a cluster's port that has not answered by then is taken for unreachable
RAY_CLIENT_PORT, RAY_GCS_PORT = 10001, 6379  # Ray's defaults, for an address given without a port
# the HTTP/2 client preface and an empty SETTINGS frame: a gRPC server (Ray's GCS and its client server
# are) answers with a SETTINGS frame of its own
_HTTP2_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_HTTP2_SETTINGS = 4  # the frame type, byte 3 of a frame header


def check_reachable(address: str, timeout: float = PROBE_SECONDS) -> None:
    """Refuse at once a cluster address that does not answer as Ray does (gRPC): ray.init would retry
    it for minutes, printing its connection warnings. ``auto`` is left to Ray, which finds the running
    cluster itself; with RAY_USE_TLS the port is only asked to take a connection."""
    if address == "auto":
        return
    client = address.startswith("ray://")
    rest = address[len("ray://"):] if client else address
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit():  # no port: Ray's default one
        host, port = rest, str(RAY_CLIENT_PORT if client else RAY_GCS_PORT)
    host = host.strip("[]")  # an IPv6 address in brackets
    try:
        with socket.create_connection((host, int(port)), timeout=timeout) as conn:
            if os.environ.get("RAY_USE_TLS", "0").lower() in ("0", "false", ""):
                conn.sendall(_HTTP2_HELLO)
                head = b""
                while len(head) < 9 and (part := conn.recv(9 - len(head))):
                    head += part
                if len(head) < 9 or head[3] != _HTTP2_SETTINGS:
                    raise RayUnreachable(f"--ray {address}: {host}:{port} answers, but not as a Ray cluster does; "
                                         "check the address and port")
    except TimeoutError:
        raise RayUnreachable(f"--ray {address}: no answer from {host}:{port} within {timeout:g} s; start the "
                             "cluster ('ray start --head') or check the address") from None
    except OSError as e:
        why = e.strerror or str(e) or type(e).__name__
        raise RayUnreachable(f"--ray {address}: nothing answers at {host}:{port} ({why}); start the cluster "
                             "('ray start --head') or check the address") from None


@contextmanager
def session(cfg: RayConfig) -> Iterator[Session]:
    """Ray for one run: the running one if this process is connected already (it is left as it
    is), else a new local Ray (no address) or the cluster at ``cfg.address``, shut down after."""
    ray = import_ray()
    started = _start(ray, cfg)
    try:
        yield Session(ray, cfg)
    finally:
        if started:
            _shutdown(ray)


T = TypeVar("T")


@contextmanager
def started_beside(cfg: RayConfig, work: Callable[[], T], imports: tuple[str, ...] = ()) -> Iterator[T]:
    """Ray connected as :func:`session` connects it, while ``work()`` runs in a helper thread; yields
    what ``work`` returned and shuts down a Ray started here on leaving. A local Ray takes seconds to
    come up, mostly waiting for its processes, and a run's own checks (imports, reading the inputs)
    take seconds too: side by side they overlap. Once Ray is up, the first Session.run's actors are
    made, importing ``imports`` while ``work`` goes on (those it does not take are ended on leaving).
    ``work``'s error is raised as it is, before Ray's.
    ray.init stays in the calling thread: Ray's processes are tied to the thread that starts them (a
    Ray started from a helper thread lost its GCS when that thread ended)."""
    ray = import_ray()
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["result"] = work()
        except BaseException as e:  # noqa: BLE001 - raised again in the calling thread
            box["error"] = e

    helper = threading.Thread(target=run, name="dipp-prepare", daemon=True)
    helper.start()
    started, start_error = False, None
    try:
        try:
            started = _start(ray, cfg)
            remote = _actor_class(ray)
            _AHEAD[:] = [remote.remote(imports=imports) for _ in range(_actors_wanted(ray, cfg))]
        except Exception as e:  # noqa: BLE001 - raised after work's own error, if it has one
            start_error = e
        helper.join()
        if "error" in box:
            raise box["error"]
        if start_error is not None:
            raise start_error
        yield box["result"]
    finally:
        helper.join()
        for actor in _AHEAD:
            ray.kill(actor)
        _AHEAD.clear()
        if started:
            _shutdown(ray)


def _shutdown(ray) -> None:
    """ray.shutdown of a Ray started here, its autoscaler monitor killed first. Ray stops the monitor
    after the GCS, and on SIGTERM the monitor tries to tell the GCS it is ending, until Ray kills it a
    second later: 1.0 of the 1.35 s a local shutdown took here. A run has no use for it at its end."""
    node = getattr(getattr(getattr(ray, "_private", None), "worker", None), "_global_node", None)
    for info in (getattr(node, "all_processes", None) or {}).get("monitor", []):
        process = getattr(info, "process", None)
        if process is not None and process.poll() is None:
            process.kill()
            process.wait(timeout=5)
    ray.shutdown()
