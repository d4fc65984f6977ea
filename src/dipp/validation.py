"""Input validation shared by every file format: bounded JSON reading, typed field checks, the
one-line error and the advisory folder lock.

Every user-supplied file (a scene, an episode file, a checkpoint config, a dataset manifest) is read
through :func:`read_json` and checked field by field with :class:`Fields` before any work starts.
A problem raises :class:`InputError`, whose text is ``FILE: FIELD: what is wrong`` on one line; the
command line prints it as ``error: FILE: FIELD: what is wrong`` (``DIPP_DEBUG=1`` shows the
traceback). The limits below bound what a reader will take on, so a hostile or broken file ends in
that one line instead of a RecursionError, an OverflowError, a huge allocation or a hang.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import gc
import gzip
import io
import json
import math
import os
import re
import time
import types
import typing
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

MAX_DEPTH = 64  # JSON nesting: the formats need at most 6 levels
MAX_NUMBER_CHARS = 64  # digits of an integer literal read as an int; a longer one is read as a float
MAX_ABS_NUMBER = 1e15  # no field of any format means a number beyond this
_GZIP_MAGIC = b"\x1f\x8b"
_SHOW = 60  # characters of a bad value quoted in a message
WHOLE_FILE = "<file>"  # an InputError's field when the problem is the file as a whole


class InputError(ValueError):
    """A bad input file: ``source`` (the file), ``field`` (its path inside, e.g. ``rooms[2].polygon``
    or ``<file>`` for the file as a whole, which the message leaves out) and what is wrong, rendered
    on one line."""

    def __init__(self, source: str, field: str | None = None, problem: str | None = None):
        if field is None or problem is None:  # a message already written out (no one field to name)
            self.source, self.field, self.problem = "", "", one_line(source)
            super().__init__(self.problem)
            return
        self.source, self.field, self.problem = str(source), str(field), one_line(problem)
        # the file as a whole has no field to name: "episodes.json.gz: no such file"
        where = self.source if self.field == WHOLE_FILE else f"{self.source}: {self.field}"
        super().__init__(f"{where}: {self.problem}")


class LockError(InputError):
    """The folder is held by another writer."""


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def show(value: Any) -> str:
    """A short repr of a value for a message (a 50 MB string is not quoted whole)."""
    if isinstance(value, (dict, list)):
        return f"a JSON {'object' if isinstance(value, dict) else 'array'} of {len(value)} item(s)"
    text = repr(value)
    return text if len(text) <= _SHOW else text[:_SHOW - 3] + "..."


def join(where: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{key}" if where else key


# ------------------------------------------------------------------------------------ reading
def read_json(path: str | os.PathLike, *, max_bytes: int, max_containers: int, gzip_allowed: bool = False,
              max_depth: int = MAX_DEPTH, what: str = "JSON file") -> Any:
    """Read and parse a JSON file within bounds; every failure is an InputError naming the file.

    ``gzip_allowed``: gzip data (told by its magic bytes, whatever the suffix) is decompressed, up
    to ``max_bytes`` of JSON; otherwise it is refused. ``max_containers`` bounds the objects and
    arrays in the document; ``max_depth`` their nesting. NaN and Infinity literals parse (the field checks refuse
    them, naming the field).
    """
    path = Path(path)
    src = str(path)
    try:
        if path.is_dir():
            raise InputError(src, "<file>", f"is a folder, not a {what}")
        size = path.stat().st_size
        if size > max_bytes:
            raise InputError(src, "<file>", f"{size} bytes, more than the {max_bytes} a {what} may have")
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputError(src, "<file>", "no such file") from None
    except OSError as e:
        raise InputError(src, "<file>", f"cannot be read ({e.strerror or e})") from None
    if data[:2] == _GZIP_MAGIC:
        if not gzip_allowed:
            raise InputError(src, "<file>", f"gzip-compressed data; a {what} is plain JSON")
        data = _gunzip(data, src, max_bytes)
    return parse_json_bytes(data, src, max_containers=max_containers, max_depth=max_depth)


def _gunzip(data: bytes, src: str, max_bytes: int) -> bytes:
    try:
        with gzip.GzipFile(fileobj=io.BytesIO(data)) as g:
            out = g.read(max_bytes + 1)
    except (EOFError, gzip.BadGzipFile, zlib.error, OSError) as e:
        raise InputError(src, "<file>", f"truncated or corrupt gzip data ({type(e).__name__}: {e})") from None
    if len(out) > max_bytes:
        raise InputError(src, "<file>", f"decompresses to more than {max_bytes} bytes")
    return out


def parse_json_bytes(data: bytes, src: str, *, max_containers: int, max_depth: int = MAX_DEPTH) -> Any:
    """Decode UTF-8 and parse, within the bounds (see read_json)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _not_utf8(data, src, e) from None
    depth, containers = json_shape(data)
    if depth > max_depth:
        raise InputError(src, "<file>", f"nested {depth} levels deep, more than the {max_depth} allowed")
    if containers > max_containers:
        raise InputError(src, "<file>", f"{containers} JSON objects and arrays, more than the {max_containers} allowed")
    try:
        with no_gc():
            return json.loads(text, parse_int=_bounded_int)
    except json.JSONDecodeError as e:
        raise InputError(src, "<file>", f"not JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except (ValueError, RecursionError) as e:  # _bounded_int, or a C-level limit
        raise InputError(src, "<file>", f"not usable JSON ({e})") from None


@contextlib.contextmanager
def no_gc() -> Iterator[None]:
    """The cyclic garbage collector off while millions of acyclic containers are made (it would
    otherwise rescan them over and over: twice the time for a 50 MB document)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _bounded_int(s: str) -> int | float:
    """An integer literal; an overlong one becomes a float (inf), which the field checks refuse,
    naming the field (int() of thousands of digits is slow, and refused past 4300)."""
    return int(s) if len(s) <= MAX_NUMBER_CHARS else float(s)


def _not_utf8(data: bytes, src: str, e: UnicodeDecodeError) -> InputError:
    """Name the field whose text is not UTF-8 when the rest of the file parses, else the byte."""
    line = data.count(b"\n", 0, e.start) + 1
    where = f"byte 0x{data[e.start]:02x} at line {line}"
    try:
        doc = json.loads(data.decode("utf-8", errors="surrogateescape"), parse_int=_bounded_int)
        bad = _first_surrogate(doc)
    except (ValueError, RecursionError):
        bad = None
    return InputError(src, bad or "<file>", f"not UTF-8 text ({where})")


def _first_surrogate(doc: Any) -> str | None:
    stack: list[tuple[str, Any]] = [("", doc)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, str):
            if any("\udc80" <= ch <= "\udcff" for ch in v):
                return where or "<root>"
        elif isinstance(v, dict):
            for k, x in v.items():
                if any("\udc80" <= ch <= "\udcff" for ch in k):
                    return join(where, "<key>")
                stack.append((join(where, k), x))
        elif isinstance(v, list):
            stack.extend((join(where, i), x) for i, x in enumerate(v))
    return None


_SPECIAL = np.zeros(256, dtype=bool)
_SPECIAL[[34, 91, 93, 123, 125]] = True  # " [ ] { }


def json_shape(data: bytes) -> tuple[int, int]:
    """(maximum nesting depth, number of objects and arrays) of JSON text, counted without parsing
    (brackets inside strings are skipped), so that nesting is bounded before a recursive parser sees it."""
    # An escaped backslash or quote is not a string delimiter: blank them out first (left to right,
    # as a JSON reader pairs them).
    if b"\\" in data:
        data = data.replace(b"\\\\", b"__").replace(b'\\"', b"__")
    a = np.frombuffer(data, dtype=np.uint8)
    tokens = a[_SPECIAL[a]]  # only quotes and brackets, in order
    quote = tokens == 34
    outside = (np.cumsum(quote, dtype=np.int64) % 2 == 0) & ~quote
    t = tokens[outside]
    opens = (t == 91) | (t == 123)
    step = opens.astype(np.int8).astype(np.int64) - ((t == 93) | (t == 125))
    depth = int(np.cumsum(step).max()) if len(step) else 0
    return max(depth, 0), int(np.count_nonzero(opens))


# ------------------------------------------------------------------------------- field checks
class Fields:
    """Typed access to a parsed document's fields; every failure is an InputError naming the
    field's path. Subclasses add a format's own records."""

    error = InputError

    def __init__(self, source: str):
        self.source = str(source)

    def fail(self, field: str, problem: str):
        raise self.error(self.source, field or "<root>", problem)

    def obj(self, v: Any, where: str) -> dict:
        if not isinstance(v, dict):
            self.fail(where, f"must be a JSON object, got {show(v)}")
        return v

    def get(self, d: Any, key: str, where: str = "", default: Any = ...) -> Any:
        self.obj(d, where)
        if key not in d:
            if default is ...:
                self.fail(join(where, key), "missing")
            return default
        return d[key]

    def string(self, d: Any, key: str, where: str = "", default: Any = ..., choices=None,
               max_len: int = 4096, kind: str = "value") -> str:
        v = self.get(d, key, where, default)
        return self.check_string(v, join(where, key), choices, max_len, kind)

    def check_string(self, v: Any, where: str, choices=None, max_len: int = 4096, kind: str = "value") -> str:
        if not isinstance(v, str) or not v:
            self.fail(where, f"must be a non-empty string, got {show(v)}")
        if len(v) > max_len:
            self.fail(where, f"a string of {len(v)} characters, more than {max_len}")
        if choices is not None and v not in choices:
            self.fail(where, f"unknown {kind} {show(v)}; expected one of {', '.join(map(str, choices))}")
        return v

    def number(self, d: Any, key: str, where: str = "", default: Any = ..., **limits) -> float:
        return self.check_number(self.get(d, key, where, default), join(where, key), **limits)

    def check_number(self, v: Any, where: str, *, lo: float | None = None, hi: float | None = None,
                     positive: bool = False, unit: str = "") -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(where, f"must be a number, got {show(v)}")
        if isinstance(v, int) and abs(v) > MAX_ABS_NUMBER:
            self.fail(where, f"{show(v)} is out of range (at most {MAX_ABS_NUMBER:g} in size)")
        if not math.isfinite(v) or abs(v) > MAX_ABS_NUMBER:
            self.fail(where, f"must be a finite number of at most {MAX_ABS_NUMBER:g} in size, got {show(v)}")
        v = float(v)
        if positive and v <= 0:
            self.fail(where, f"must be positive, got {v:g}{unit}")
        if lo is not None and v < lo:
            self.fail(where, f"must be >= {lo:g}{unit}, got {v:g}{unit}")
        if hi is not None and v > hi:
            self.fail(where, f"must be <= {hi:g}{unit}, got {v:g}{unit}")
        return v

    def integer(self, d: Any, key: str, where: str = "", default: Any = ..., lo: int | None = None,
                hi: int | None = None) -> int:
        return self.check_integer(self.get(d, key, where, default), join(where, key), lo, hi)

    def check_integer(self, v: Any, where: str, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(where, f"must be an integer, got {show(v)}")
        if lo is not None and v < lo:
            self.fail(where, f"must be >= {lo}, got {show(v)}")
        if hi is not None and v > hi:
            self.fail(where, f"must be <= {hi}, got {show(v)}")
        return int(v)

    def boolean(self, d: Any, key: str, where: str = "", default: Any = ...) -> bool:
        v = self.get(d, key, where, default)
        if not isinstance(v, bool):
            self.fail(join(where, key), f"must be true or false, got {show(v)}")
        return v

    def array(self, d: Any, key: str, where: str = "", default: Any = ..., min_len: int = 0,
              max_len: int | None = None) -> list:
        return self.check_array(self.get(d, key, where, default), join(where, key), min_len, max_len)

    def check_array(self, v: Any, where: str, min_len: int = 0, max_len: int | None = None) -> list:
        if not isinstance(v, list):
            self.fail(where, f"must be a JSON array, got {show(v)}")
        if len(v) < min_len:
            self.fail(where, f"must hold at least {min_len} item(s), has {len(v)}")
        if max_len is not None and len(v) > max_len:
            self.fail(where, f"holds {len(v)} items, more than the {max_len} allowed")
        return v

    def vec(self, d: Any, key: str, n: int, where: str = "", **limits) -> tuple[float, ...]:
        return self.check_vec(self.get(d, key, where), join(where, key), n, **limits)

    def check_vec(self, v: Any, where: str, n: int, **limits) -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            self.fail(where, f"must be a list of {n} numbers, got {show(v)}")
        return tuple(self.check_number(x, f"{where}[{k}]", **limits) for k, x in enumerate(v))

    def format(self, d: Any, expected: str, family: str) -> str:
        """The ``format`` field: ``expected`` exactly; another version of ``family`` is named as such."""
        v = self.get(d, "format", "")
        if v == expected:
            return v
        if isinstance(v, str) and v.startswith(family + "/"):
            self.fail("format", f"unknown format version {show(v)}; this dipp reads {expected!r}")
        self.fail("format", f"must be {expected!r}, got {show(v)}")
        return v  # unreachable


MAX_CONFIG_INT = 100_000  # no count or size of a stored config is larger (channels, steps, tokens)
MAX_CONFIG_ITEMS = 64  # entries of a tuple field


def check_config_fields(p: Fields, d: Any, cls: type, where: str) -> Any:
    """Check a stored config section against its dataclass, generically: every key a field of
    ``cls``, every value of the field's annotated type (int, float, bool, str, tuples of those,
    ``X | None``), numbers finite and bounded, counts >= 1 (>= 0 where the default is 0), numbers
    >= 0 where the default is; then the dataclass's own checks. Returns the built config."""
    from dipp.config import from_dict  # here: the config module need not load for plain reading

    p.obj(d, where)
    hints = typing.get_type_hints(cls)
    defaults = cls()
    names = {f.name for f in dataclasses.fields(cls)}
    for key, value in d.items():
        if key not in names:
            p.fail(join(where, key), f"unknown field of {cls.__name__}")
        _check_typed(p, value, hints[key], getattr(defaults, key), join(where, key))
    try:
        return from_dict(cls, d)
    except (TypeError, ValueError) as e:
        p.fail(field_in_message(str(e), d, where), str(e))


def field_in_message(message: str, d: dict, where: str) -> str:
    """The field of section ``d`` a library's error message is about: the first field name it
    mentions, else the first field whose text value it quotes; ``where`` itself when neither."""
    hits = [(m.start(), k) for k in d for m in [re.search(rf"\b{re.escape(str(k))}\b", message)] if m]
    if not hits:
        hits = [(message.find(v), k) for k, v in d.items() if isinstance(v, str) and v and v in message]
    return join(where, min(hits)[1]) if hits else where


def check_field_type(p: Fields, v: Any, cls: type, name: str, where: str) -> None:
    """Refuse a value ``v`` of another type than field ``name`` of dataclass ``cls`` is annotated
    with (int, float, bool, str, tuples of those, ``X | None``), or a number that is not finite;
    ranges are left to the caller."""
    _check_typed(p, v, typing.get_type_hints(cls)[name], None, where, bounded=False)


def _check_typed(p: Fields, v: Any, tp: Any, default: Any, where: str, bounded: bool = True) -> None:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            _check_typed(p, v, rest[0], default, where, bounded)
        return
    if tp is bool:
        if not isinstance(v, bool):
            p.fail(where, f"must be true or false, got {show(v)}")
    elif tp is int:
        if not bounded:
            p.check_integer(v, where, -int(MAX_ABS_NUMBER), int(MAX_ABS_NUMBER))
            return
        lo = 1 if isinstance(default, int) and default >= 1 else (0 if isinstance(default, int) and default >= 0
                                                                   else -MAX_CONFIG_INT)
        p.check_integer(v, where, lo, MAX_CONFIG_INT)
    elif tp is float:
        p.check_number(v, where, lo=0.0 if bounded and isinstance(default, (int, float)) and default >= 0 else None)
    elif tp is str:
        p.check_string(v, where, max_len=1000)
    elif origin is tuple:
        items = p.check_array(v, where, 0, MAX_CONFIG_ITEMS)
        if len(args) == 2 and args[1] is Ellipsis:
            item_types = [args[0]] * len(items)
        else:
            if len(items) != len(args):
                p.fail(where, f"must be a list of {len(args)} items, got {len(items)}")
            item_types = list(args)
        example = default[0] if isinstance(default, tuple) and default else None
        for k, (x, t) in enumerate(zip(items, item_types)):
            _check_typed(p, x, t, example, f"{where}[{k}]", bounded)


# ------------------------------------------------------------------------------------- the lock
LOCK_NAME = ".dipp.lock"


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, command: str, error: type[InputError] = InputError) -> Iterator[Path]:
    """Hold an advisory lock on ``folder`` (created if needed) for the ``with`` block: one writer
    per result or dataset folder. A second writer gets a LockError naming the holder's pid; a
    folder that cannot be made raises ``error``. The kernel drops the lock when the holder exits,
    also when it is killed, so a resume is never blocked by a stale lock."""
    folder = Path(folder)
    path = folder / LOCK_NAME
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as e:
        if folder.exists() and not folder.is_dir():
            raise error(str(folder), "<folder>", "exists and is not a folder") from None
        raise error(str(folder), "<folder>", f"output folder is not writable ({e.strerror or e})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            raise LockError(str(folder), LOCK_NAME, f"in use by another writer ({_holder(fd)}); wait for it "
                            "to finish or choose another output folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} {command} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # closing releases the lock


def _holder(fd: int) -> str:
    for _ in range(20):  # the holder writes its pid just after taking the lock
        text = os.pread(fd, 200, 0).decode(errors="replace").strip()
        if text:
            return text
        time.sleep(0.01)
    return "pid unknown"


def refuse_existing(path: str | os.PathLike, overwrite: bool) -> None:
    """An output file that exists is kept unless the command was told ``--overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError(str(path), "<file>", "exists; pass --overwrite to replace it")


def check_output_file(path: str | os.PathLike) -> None:
    """Refuse an output file that could not be written once the work is done: a name that is a
    folder, or a folder that cannot be made or written in. Nothing is created: a command refused
    later leaves no empty folders behind."""
    path = Path(path)
    if path.is_dir():
        raise InputError(str(path), "<file>", "is a folder; give a file name")
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(str(path), "<file>", f"cannot be made: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):  # atomic writes need the folder, not the file
        raise InputError(str(path), "<file>", f"cannot be written: no permission to write in {ancestor}")


# ------------------------------------------------------------------------------ system errors
_OS_PROBLEMS = {
    errno.EEXIST: "exists already",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOENT: "no such file or folder",
    errno.ENOTDIR: "a part of the path is not a folder",
    errno.EISDIR: "is a folder, not a file",
    errno.ENOTEMPTY: "the folder is not empty",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is used up",
    errno.EROFS: "on a read-only file system",
    errno.ENAMETOOLONG: "the name is too long",
}


def os_error_line(e: OSError) -> str:
    """An OSError in one line as ``PATH: what is wrong`` (not ``[Errno 17] File exists: 'PATH'``);
    one raised with a message of its own, naming no file, keeps its message."""
    if e.filename is None:
        return one_line(str(e))
    problem = _OS_PROBLEMS.get(e.errno) or one_line(e.strerror or type(e).__name__).lower()
    where = f"{e.filename} -> {e.filename2}" if e.filename2 is not None else str(e.filename)
    return f"{where}: {problem}"


class Interrupted(Exception):
    """A run stopped by Ctrl-C: its message says in one line what was kept and how to resume."""
