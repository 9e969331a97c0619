"""Start process trees that can be ended whole, whatever happens to the starter (issue 15.2).

A helper that started `unshare -n bash -c 'exec python ...'`, which in turn started the bridge
and the node, used to kill only its direct child on a timeout: the bridge and the node were
reparented to init and ran on. Here every child is

* started in a new session (its own process group), so one `killpg` reaches what it starts
  without starting new sessions itself, and a Ctrl-C in the terminal does not hit it twice;
* tied to its parent's life (`PR_SET_PDEATHSIG` = SIGKILL): if the starter dies, even by
  SIGKILL, the child is killed by the kernel, at every level of the tree;
* ended by `kill_tree`, which collects the process, its descendants (by parent pid, before
  anything is killed, so none is orphaned first) and their process groups, sends SIGTERM,
  waits, then SIGKILL. The caller's own process group is never signalled.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

_PR_SET_PDEATHSIG = 1


_LIBC: Any = None
_SETPRIV = shutil.which("setpriv")


def _die_with_parent() -> None:
    """preexec_fn fallback: the kernel sends SIGKILL to this child when its parent exits.
    libc is loaded before the fork: dlopen in a forked child of a threaded parent may hang."""
    with contextlib.suppress(AttributeError, OSError):
        _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def popen(argv: Sequence[str], **kw: Any) -> subprocess.Popen:
    """`subprocess.Popen` in a new session, killed by the kernel if this process dies.

    `setpriv --pdeathsig KILL` (util-linux) sets the parent-death signal in the child without
    running Python between fork and exec (unsafe in a threaded parent, e.g. one that imported
    JAX); without it a preexec_fn does. Start children from a thread that outlives them: the
    signal follows the parent *thread*."""
    global _LIBC
    kw.setdefault("start_new_session", True)
    if _SETPRIV is not None:
        return subprocess.Popen([_SETPRIV, "--pdeathsig", "KILL", "--", *argv], **kw)
    if _LIBC is None:
        with contextlib.suppress(OSError):
            _LIBC = ctypes.CDLL(None, use_errno=True)
    return subprocess.Popen(list(argv), preexec_fn=_die_with_parent, **kw)


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, pgid) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # the command name may hold spaces
    return fields[0], int(fields[1]), int(fields[2])


def _all_stats() -> dict[int, tuple[str, int, int]]:
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit() and (s := _stat(int(d))) is not None:
            out[int(d)] = s
    return out


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (by parent pid), breadth first."""
    stats = _all_stats()
    children: dict[int, list[int]] = {}
    for p, (_, ppid, _) in stats.items():
        children.setdefault(ppid, []).append(p)
    out, todo = [], list(children.get(pid, []))
    while todo:
        p = todo.pop(0)
        out.append(p)
        todo += children.get(p, [])
    return out


def alive(pids: Sequence[int]) -> list[int]:
    """The pids that still run (zombies count as gone)."""
    return [p for p in pids if (s := _stat(p)) is not None and s[0] not in ("Z", "X")]


def tree(pid: int) -> tuple[list[int], set[int]]:
    """(pid and its descendants, their process groups other than ours)."""
    pids = [pid, *descendants(pid)]
    own = os.getpgrp()
    groups = {s[2] for p in pids if (s := _stat(p)) is not None} - {own, 0, 1}
    return pids, groups


def _signal(pids: Sequence[int], groups: set[int], sig: int) -> None:
    for g in groups:
        with contextlib.suppress(OSError):
            os.killpg(g, sig)
    for p in pids:
        with contextlib.suppress(OSError):
            os.kill(p, sig)


def kill_tree(pid: int, grace_s: float = 5.0) -> list[int]:
    """SIGTERM the process, its descendants and their groups; SIGKILL what is left after
    `grace_s`. Returns the pids that were signalled."""
    pids, groups = tree(pid)
    _signal(pids, groups, signal.SIGTERM)
    end = time.monotonic() + grace_s
    while alive(pids) and time.monotonic() < end:
        time.sleep(0.05)
    if alive(pids):
        pids2, groups2 = tree(pid) if _stat(pid) else ([], set())
        _signal(sorted(set(pids) | set(pids2)), groups | groups2, signal.SIGKILL)
    return pids


def kill_group(pgid: int) -> None:
    """SIGKILL what is left in a process group (a child's own, after it exited). Safe after
    the child was reaped: Linux never hands out an id that is still a live group's."""
    if pgid in (0, 1, os.getpgrp()):
        return
    with contextlib.suppress(OSError):
        os.killpg(pgid, signal.SIGKILL)


def stop(p: subprocess.Popen, timeout_s: float = 10.0, sig: int = signal.SIGTERM) -> int:
    """Ask a child started by `popen` to stop (sig), wait, then end its whole tree."""
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            kill_tree(p.pid, grace_s=2.0)  # not reaped yet, so the pid is still this child's
    kill_group(p.pid)  # what it left behind in its session (popen: pgid == pid)
    return p.wait()


def run(
    argv: Sequence[str],
    timeout: float | None = None,
    capture_output: bool = False,
    check: bool = False,
    **kw: Any,
) -> subprocess.CompletedProcess:
    """`subprocess.run` whose timeout ends the whole tree before raising TimeoutExpired."""
    if capture_output:
        kw["stdout"] = kw["stderr"] = subprocess.PIPE
    p = popen(argv, **kw)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired as e:
        kill_tree(p.pid)
        out, err = p.communicate()
        raise subprocess.TimeoutExpired(p.args, e.timeout, output=out, stderr=err) from None
    except BaseException:
        kill_tree(p.pid)
        p.wait()
        raise
    if check and p.returncode:
        raise subprocess.CalledProcessError(p.returncode, p.args, out, err)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)
