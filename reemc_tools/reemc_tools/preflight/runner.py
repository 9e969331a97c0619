"""The preflight's process shell: each scenario in its own `unshare -n` namespace, two at a time.

Every scenario run is one process tree (`unshare` → bash → `run_one` → sim_bridge, policy_node)
started in a new session (`start_new_session=True`), so it is one process group: on a timeout,
a failure elsewhere, Ctrl-C or the end of the preflight the whole group is ended with
`reemc_tools.proctree` (its tree and groups SIGTERM, then SIGKILL; then `os.killpg` of what is
left in its group), and nothing is left behind. The tree is started with `PR_SET_PDEATHSIG`
(SIGKILL) at each level, so even a preflight killed outright leaves nothing running.
"""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from reemc_tools import proctree


@dataclass(frozen=True)
class Job:
    index: int
    scenario: str
    out: Path
    argv: tuple[str, ...]  # what runs inside the namespace
    domain_id: int
    timeout_s: float


@dataclass
class Outcome:
    job: Job
    rc: int | None  # None: killed on timeout / cancelled
    wall_s: float
    timed_out: bool = False
    cancelled: bool = False
    log_tail: str = ""


def netns_available() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True, check=False)
    return r.returncode == 0


def netns_argv(argv: Sequence[str], domain_id: int, nice: int = 0) -> list[str]:
    """`argv` inside a fresh network namespace with lo up and its own ROS_DOMAIN_ID."""
    prefix = f"nice -n {int(nice)} " if nice else ""
    script = (
        "set -e; ip link set lo up; "
        f"export ROS_DOMAIN_ID={int(domain_id)} REEMC_NETNS=1; unset CYCLONEDDS_URI; "
        f"exec {prefix}" + " ".join(shlex.quote(a) for a in argv)
    )
    return ["unshare", "-n", "bash", "-c", script]


def group_alive(pgid: int) -> bool:
    """Whether a live (not zombie) process is left in the process group."""
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[-1].split()
        if len(fields) > 2 and int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            return True
    return False


def end_group(leader: subprocess.Popen[bytes], grace_s: float = 3.0) -> None:
    """End a scenario's whole tree: its leader, every descendant and their process groups
    (SIGTERM, then SIGKILL after `grace_s`), then whatever is left in its group."""
    if leader.poll() is None:
        proctree.kill_tree(leader.pid, grace_s=grace_s)
    end = time.monotonic() + grace_s
    while group_alive(leader.pid) and time.monotonic() < end:
        time.sleep(0.05)
    proctree.kill_group(leader.pid)  # popen: pgid == pid


@dataclass
class Runner:
    """Runs jobs, at most `jobs` at a time; `stop()` ends every running group."""

    jobs: int = 2
    nice: int = 0
    _groups: dict[int, subprocess.Popen[bytes]] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stopping: threading.Event = field(default_factory=threading.Event)

    def run_job(self, job: Job) -> Outcome:
        job.out.mkdir(parents=True, exist_ok=True)
        log_path = job.out / "run_one.log"
        t0 = time.monotonic()
        if self._stopping.is_set():
            return Outcome(job, None, 0.0, cancelled=True)
        with log_path.open("wb") as log:
            # a session of its own (one process group), killed by the kernel if we die
            p = proctree.popen(
                netns_argv(job.argv, job.domain_id, self.nice),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
            with self._lock:
                self._groups[p.pid] = p
            timed_out = False
            try:
                rc: int | None = p.wait(timeout=job.timeout_s)
            except subprocess.TimeoutExpired:
                timed_out = True
                rc = None
            finally:
                end_group(p)  # the tree as a whole, whatever the leader did
                p.wait()
                with self._lock:
                    self._groups.pop(p.pid, None)
        tail = log_path.read_text(errors="replace")[-3000:]
        cancelled = self._stopping.is_set() and rc != 0
        return Outcome(job, rc, time.monotonic() - t0, timed_out, cancelled, tail)

    def stop(self) -> None:
        self._stopping.set()
        with self._lock:
            leaders = list(self._groups.values())
        for p in leaders:
            end_group(p, grace_s=2.0)

    def live_groups(self) -> list[int]:
        with self._lock:
            return [g for g in self._groups if group_alive(g)]

    def run_all(
        self, jobs: Sequence[Job], should_stop: Callable[[Outcome], bool] | None = None
    ) -> Iterator[Outcome]:
        """Yield outcomes as they finish; `should_stop(outcome)` true ends the rest."""
        pool = ThreadPoolExecutor(max_workers=max(1, self.jobs))
        pending: set[Future[Outcome]] = set()
        it = iter(jobs)
        try:
            for _ in range(max(1, self.jobs)):
                j = next(it, None)
                if j is not None:
                    pending.add(pool.submit(self.run_job, j))
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    o = f.result()
                    yield o
                    if should_stop is not None and should_stop(o):
                        self.stop()
                    if not self._stopping.is_set():
                        j = next(it, None)
                        if j is not None:
                            pending.add(pool.submit(self.run_job, j))
        finally:
            self.stop()
            pool.shutdown(wait=True, cancel_futures=True)


def inner_argv(*args: str) -> list[str]:
    """`python -m reemc_tools.preflight.run_one ARGS` with this interpreter."""
    return [sys.executable, "-m", "reemc_tools.preflight.run_one", *args]
