"""Local worker processes never outlive the process that started them.

A worker of a local pool is bound to its parent by `bind_to_parent` (the pool's
initializer), in two ways, because a parent killed with SIGKILL runs no cleanup at all:

* **Linux**: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; the kernel kills the worker the moment its
  parent dies, even in the middle of a long C call.
* **Everywhere**: a daemon thread polls ``os.getppid()`` every `PARENT_POLL_S` s and
  ends the process once it has been reparented (the parent is gone).

The workers of a Dask LocalCluster get the same through `watch_parent` once they are up.

A SUMO child started over TraCI quits by itself when its client's socket closes ("peer
shutdown"), but one killed before it accepted the connection would wait for it forever: it
is started through `die_with_this_process`. Workers also ignore SIGINT: Ctrl-C in a
terminal reaches the whole process group, and the parent, which owns the results, is the one
that stops the experiment (and the workers, with `stop_pool`).
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["PARENT_POLL_S", "bind_to_parent", "die_with_this_process", "stop_local_cluster",
           "stop_pool", "watch_parent"]

PARENT_POLL_S = 0.5
"""How often a worker checks that its parent is still alive (s)."""

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _set_parent_death_signal(sig: int) -> bool:
    """Ask the Linux kernel to send ``sig`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)  # the process's own symbols: libc's prctl
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no prctl: the watchdog thread remains
        return False


# Run by a bare interpreter (-S -E: no site, no package import, a few ms) between fork and
# the program: asks for SIGKILL when the parent dies, checks the parent is still the one
# meant, then becomes the program (same pid, so whoever waits for it still can).
_LAUNCHER = f"""import os, sys
if sys.platform.startswith("linux"):
    import ctypes
    ctypes.CDLL(None).prctl({_PR_SET_PDEATHSIG}, {int(signal.SIGKILL)}, 0, 0, 0)
    if os.getppid() != int(sys.argv[1]):
        os._exit(1)
os.execvp(sys.argv[2], sys.argv[2:])
"""


def die_with_this_process(cmd: Sequence[str]) -> list[str]:
    """``cmd`` wrapped so that the program it starts is killed when this process dies.

    For children started by code that is not ours, without a ``preexec_fn`` to hook
    (``traci.start`` runs SUMO with its own ``Popen``): a SUMO that has not yet accepted its
    TraCI connection would otherwise wait for it forever after its client was killed.
    Outside Linux the program just runs (it ends when its TraCI socket closes).
    """
    return [sys.executable, "-S", "-E", "-c", _LAUNCHER, str(os.getpid()), *map(str, cmd)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _watch_parent(ppid: int, poll_s: float) -> None:
    while True:
        time.sleep(poll_s)
        if os.getppid() != ppid:  # reparented: the parent has exited
            os._exit(1)  # no cleanup: the parent that would use any result is gone


def watch_parent(parent_pid: int) -> None:
    """Make this process die with its parent (``parent_pid``); callable from any thread.

    What a Dask LocalCluster's workers run (through ``client.run``) once they are up; should
    the parent already have died (the kernel only signals deaths after the prctl), this
    process exits now.
    """
    _set_parent_death_signal(signal.SIGKILL)
    ppid = os.getppid()
    # With fork and spawn the parent is ``parent_pid`` (with forkserver, the server, which
    # exits with it); a different parent that is not alive means we were orphaned already.
    if ppid != parent_pid and not _alive(parent_pid):
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(ppid, PARENT_POLL_S), daemon=True,
                     name="momentum-parent-watch").start()


def bind_to_parent(parent_pid: int) -> None:
    """Initializer of a local pool's worker: die with the parent, leave Ctrl-C to it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent_pid)


def stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop ``pool`` now: pending work cancelled, running workers killed, no waiting.

    Why not ``shutdown(cancel_futures=True)`` alone: it lets running work finish, and at exit
    the interpreter joins the pool, so an interrupted experiment would hang until every
    running simulation ends (minutes, for a long run).
    """
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        with contextlib.suppress(Exception):
            terminate()
    else:
        # Before 3.14 the pool exposes its processes only as this attribute.
        for proc in list(getattr(pool, "_processes", {}).values()):
            with contextlib.suppress(Exception):
                proc.kill()
    # A worker killed while sending its result leaves half a message in the result pipe, and
    # the pool's manager thread waits for the rest forever (and so does the interpreter's
    # exit, which joins that thread). Once our end of the pipe is closed too, no writer is
    # left: the read ends (EOF), the manager marks the pool broken and exits.
    writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
    if writer is not None:
        with contextlib.suppress(Exception):
            writer.close()
    pool.shutdown(wait=False, cancel_futures=True)


def stop_local_cluster(cluster: Any, grace_s: float = 0.5) -> None:
    """Stop the worker processes of our Dask LocalCluster now (``grace_s`` to end, then killed).

    Why: closing the cluster gives a busy worker 4 s to finish its task before its nanny
    kills it; an interrupted experiment has no use for that result.
    """

    async def close_all() -> None:
        await asyncio.gather(*(nanny.close(timeout=grace_s) for nanny in nannies),
                             return_exceptions=True)

    nannies = list(getattr(cluster, "workers", {}).values())
    with contextlib.suppress(Exception):
        cluster.sync(close_all)
