"""Ray for ``uavswarm sweep``: the environment that keeps a local Ray on 127.0.0.1, importing and
starting it, and one sweep's Ray session from its start to its end.

Ray is an optional dependency (the ``ray`` extra), imported only inside :func:`import_ray`, once
:func:`ray_environment` has set ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (Ray reads it when it is
imported).  How a local Ray session ends is Ray's own business:

- normally, or stopped by Ctrl-C or SIGTERM: ``ray.shutdown(wait_for_processes=True)`` stops every
  process that ``ray.init`` started (raylet, GCS, dashboard and runtime-env agents, workers) and
  returns once they have exited;
- when the sweep itself is killed (SIGKILL, a crash): Ray's processes share the driver's fate
  (Ray starts them with the kernel's parent-death signal on Linux), so they end with it, and
  the dashboard and runtime-env agents that the raylet started within about a minute (they
  notice that the raylet is gone; measured: 30 to 60 s).

What this module does itself is its own files: a fresh temp folder per local Ray session (Ray's
``RAY_TMPDIR`` and its token), recorded in ``OUT/.ray-session.json`` and removed at the end, or by
the next sweep into the same ``OUT`` when a killed one left it; and an exclusive lock on
``OUT/.sweep.lock``, one sweep at a time.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import ipaddress
import json
import logging
import os
import secrets
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .sweep_spec import SweepError

LOOPBACK_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Set to 0, Ray takes 127.0.0.1 as this node's address: every process it starts binds and
connects there only (``ray._private.services.get_node_ip_address``)."""
NICENESS_VAR = "RAY_worker_niceness"
"""What Ray adds to its workers' niceness (read by the raylet a local ``ray.init`` starts)."""
INSTALL_HINT = ('uavswarm sweep needs Ray Tune, an optional dependency: pip install -e ".[ray]" '
                '(or pip install "ray[tune]>=2.50")')
SESSION = ".ray-session.json"
"""In OUT while a local sweep runs: its Ray temp folder (what a killed sweep leaves behind)."""
SESSION_PREFIX = "uavswarm-ray-"
"""The name of every local Ray session's temp folder begins so (directly in the temp directory)."""


def is_loopback(address: str) -> bool:
    """Whether a Ray address (``HOST:PORT``, ``ray://HOST:PORT``) names this machine's
    loopback interface."""
    host = address.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@contextlib.contextmanager
def ray_environment(address: str | None, tmp: str | None) -> Iterator[None]:
    """The environment a sweep's Ray runs in, restored afterwards.  Local or on a loopback
    address: ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (unless set).  Always: no usage
    statistics sent (``RAY_USAGE_STATS_ENABLED=0`` unless set), Tune's own output off (the
    progress line replaces it).  Local: Ray's temporary files in ``tmp`` (``RAY_TMPDIR``), and
    its token authentication kept on with a fresh token in ``tmp`` instead of
    ``~/.ray/auth_token`` (unless a token or mode is set), and the cells (Ray's workers) at
    the command's own niceness (``RAY_worker_niceness=0`` unless set: Ray's default, 15, makes
    every cell yield to any other process on the machine, so that a sweep beside other work
    barely runs; ``nice -n 10 uavswarm sweep ...`` lowers the whole sweep)."""
    saved = dict(os.environ)
    try:
        if address is None or is_loopback(address):
            os.environ.setdefault(LOOPBACK_VAR, "0")
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # verbose=0 then prints nothing
        if tmp is not None:
            os.environ["RAY_TMPDIR"] = tmp
            os.environ.setdefault(NICENESS_VAR, "0")
            if not {"RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_AUTH_MODE"} & set(os.environ):
                token = Path(tmp, "auth_token")
                token.write_text(secrets.token_hex(32))
                token.chmod(0o600)
                os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def import_ray(loopback: bool) -> Any:
    """``ray`` (with Tune), or the one-line error saying how to install it; on a loopback run,
    refused when Ray was imported before ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` was set."""
    try:
        import ray
        importlib.import_module("ray.tune")  # the extra's half that a bare ray lacks
    except ImportError:
        raise SweepError(INSTALL_HINT) from None
    from ray._private import ray_constants
    if loopback and getattr(ray_constants, "ENABLE_RAY_CLUSTER", False):
        raise SweepError(f"Ray would bind this machine's network address: set {LOOPBACK_VAR}=0 "
                         "before Ray is imported (or join a cluster with --address)")
    return ray


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


@contextlib.contextmanager
def connected(address: str | None, cpus: int | None, tmp: str | None) -> Iterator[Any]:
    """``ray`` connected for one sweep, inside :func:`ray_environment`: a new local Ray on
    this machine (``address`` None: ``cpus`` cores or all usable ones, its files in ``tmp``)
    or the cluster at ``address``.  On the way out ``ray.shutdown(wait_for_processes=True)``:
    a local Ray's processes have all ended when it returns (a cluster's keep running)."""
    with ray_environment(address, tmp):
        ray = import_ray(loopback=address is None or is_loopback(address))
        quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
        if address is not None:
            ray.init(address=address, **quiet)
        else:
            ray.init(address="local", num_cpus=cpus or usable_cores(), _temp_dir=tmp,
                     include_dashboard=False, **quiet)
        try:
            yield ray
        finally:
            ray.shutdown(wait_for_processes=True)


@contextlib.contextmanager
def sigterm_stops_tune() -> Iterator[list[int]]:
    """SIGTERM becomes Ctrl-C while Tune runs, which stops the trials, saves the experiment's
    state and returns; yields the list the signal's number is appended to."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():  # no signals there
        yield received
        return

    def on_term(signum, frame):
        received.append(signum)
        signal.raise_signal(signal.SIGINT)

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def is_session_folder(path: str) -> bool:
    """Is ``path`` a temp folder that :func:`local_session` makes (``uavswarm-ray-*`` directly
    in the temp directory)?  A record naming anything else (copied, edited, stale) is ignored,
    so that cleaning up never removes files outside such a folder."""
    p = Path(path)
    return (p.name.startswith(SESSION_PREFIX) and p.parent == Path(tempfile.gettempdir())
            and p.is_dir() and not p.is_symlink())


def remove_folder(tmp: str, tries: int = 20) -> None:
    """Remove a Ray session's temp folder, again while processes that are ending (a
    killed Ray session's, which end with its driver) still write their last lines into it."""
    for _ in range(tries):
        shutil.rmtree(tmp, ignore_errors=True)
        if not os.path.exists(tmp):
            return
        time.sleep(0.1)


@contextlib.contextmanager
def local_session(out: Path, local: bool) -> Iterator[str | None]:
    """One sweep at a time in ``out`` (an exclusive ``flock`` on ``out/.sweep.lock``, released
    by the kernel however the sweep ends); for a local Ray, a fresh temp folder (yielded; None
    for a cluster), recorded in ``out/.ray-session.json`` so that the next sweep removes it
    after a killed one, and removed at the end."""
    fh = open(out / ".sweep.lock", "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise SweepError(f"another sweep is running into {out}") from None
    record, tmp = out / SESSION, None
    try:
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            left = json.loads(record.read_text())["tmp"]
            if is_session_folder(left):  # never act on a record pointing anywhere else
                remove_folder(left)
        if local:
            tmp = tempfile.mkdtemp(prefix=SESSION_PREFIX)
            record.write_text(json.dumps({"tmp": tmp, "pid": os.getpid()}) + "\n")
        yield tmp
    finally:
        if tmp is not None:
            remove_folder(tmp)
        record.unlink(missing_ok=True)
        fh.close()
