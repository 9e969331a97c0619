"""The bridge exits promptly, every time (issue 15.1).

The failing case: `sim_bridge` logged `done: ...` and then blocked in Cyclone's
`dds_writer_close` from `Entity.__del__` at interpreter shutdown, while the node it had talked
to was still alive and a third participant (the test's observer, in a process that had imported
JAX) was on the domain. This repeats that cycle: one policy_node and one JAX-importing observer
stay up while the bridge starts, runs a short lockstep walk and exits, `REEMC_EXIT_CYCLES`
times (30; `REEMC_EXIT_TICKS`, `REEMC_EXIT_POLICY` vary the run). Every exit must come within
5 s of the run's end. A slow exit is kept as evidence (a gdb backtrace of every thread) and
then the bridge's process group is killed.

`REEMC_EXIT_BRIDGE_SRC=DIR` runs the bridge from another copy of the package (e.g. the old
code: `git archive HEAD~1 sim_bridge/sim_bridge | tar -x -C /tmp/old`, DIR=/tmp/old/sim_bridge).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _sil

MODULE = "test_bridge_exit"
EXIT_WITHIN_S = 5.0
TICKS = int(os.environ.get("REEMC_EXIT_TICKS", "60"))
POLICY = Path(os.environ.get("REEMC_EXIT_POLICY", str(_sil.RANDOM_POLICY)))
DT_NS = 20_000_000


def _backtrace(pid: int) -> str:
    if shutil.which("gdb") is None:
        return "(gdb is not installed: no backtrace)"
    r = subprocess.run(
        ["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt 25"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    return "\n".join(ln for ln in r.stdout.splitlines() if ln.startswith(("#", "Thread")))


STUCK_CLOSE = Path(__file__).resolve().parent / "stuck_close"


def _one_cycle(
    i: int, obs: _sil.Observer, src: str | None, out: Path, stuck: bool = False
) -> tuple[float, str]:
    """Bridge start -> lockstep run -> exit. Returns (seconds from the run's end to exit, note).
    `stuck`: every DataWriter delete blocks forever (stuck_close/sitecustomize.py)."""
    log_path = out / f"bridge_{i}.log"
    env = dict(os.environ)
    paths = [src] if src else []
    if stuck:
        paths.append(str(STUCK_CLOSE))
        env["REEMC_TEST_STUCK_WRITER_CLOSE"] = "1"
    if paths:
        env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")])
    argv = [sys.executable, "-m", "sim_bridge.cli", "--lockstep", "--ticks", str(TICKS)]
    argv += ["--seed", str(i), "--wait-for-peer", "30", "--policy", str(POLICY)]
    argv += ["--stats-json", str(out / f"stats_{i}.json")]
    with log_path.open("w") as log:
        p = subprocess.Popen(
            argv, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
    last_ns = (TICKS - 1) * DT_NS
    t_end: float | None = None
    deadline = time.monotonic() + 120.0
    try:
        while p.poll() is None:
            now = time.monotonic()
            obs.twist(0.3, 0.0, 0.1)
            obs.poll(0.01)
            if t_end is None:
                seen_last = any(
                    obs.msgs.ns_from_time(m.header.stamp) == last_ns for m in obs.got["js"][-5:]
                )
                if seen_last or "done:" in log_path.read_text():
                    t_end = now
            elif now - t_end > EXIT_WITHIN_S:
                bt = _backtrace(p.pid)
                return now - t_end, f"still running {now - t_end:.1f} s after the run:\n{bt}"
            if now > deadline:
                return float("inf"), "no end of run within 120 s:\n" + log_path.read_text()[-2000:]
        took = time.monotonic() - (t_end if t_end is not None else time.monotonic())
        text = log_path.read_text()
        if p.returncode != 0 or "done:" not in text:
            return took, f"exit status {p.returncode}:\n{text[-2000:]}"
        if not (out / f"stats_{i}.json").exists():
            return took, "no --stats-json written"
        return took, ""
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        obs.got["js"].clear()


def inner_exit_cycles() -> None:
    _sil.assert_netns()
    import jax  # the failing case's observer lived in a process that had imported JAX
    import jax.numpy as jnp

    jax.config.update("jax_platforms", "cpu")
    jax.jit(lambda x: jnp.tanh(x) @ x)(jnp.ones((64, 64))).block_until_ready()

    cycles = int(os.environ.get("REEMC_EXIT_CYCLES", "30"))
    src = os.environ.get("REEMC_EXIT_BRIDGE_SRC") or None
    stuck = os.environ.get("REEMC_EXIT_STUCK") == "1"
    if stuck:
        cycles = int(os.environ.get("REEMC_EXIT_CYCLES", "3"))
    out = Path(tempfile.mkdtemp(prefix="bridge_exit_"))
    obs = _sil.Observer()
    node = _sil.NodeProc(
        POLICY, "lockstep", "stand_ramp_s=0.3", "stand_settle_s=0.1", "cmd_timeout_s=1000"
    )
    times: list[float] = []
    bad: list[str] = []
    try:
        for i in range(cycles):
            took, note = _one_cycle(i, obs, src, out, stuck)
            times.append(took)
            if note:
                bad.append(f"cycle {i}: {note}")
                print(f"cycle {i}: {note}", flush=True)
    finally:
        node_log = node.stop()
    print(
        f"exit cycles: {cycles}{' (stuck close)' if stuck else ''}, bridge from "
        f"{src or 'this tree'}, seconds from the run's end to "
        f"exit: max {max(times):.2f}, mean {sum(times) / len(times):.2f}; {len(bad)} bad"
    )
    assert not bad, "\n\n".join(bad)[-12000:] + "\nnode log tail:\n" + node_log[-1500:]
    print("ok exit cycles")


def test_bridge_exits_within_5s_30_times_beside_node_and_jax_observer():
    out = _sil.run_in_netns("inner_exit_cycles", 85, 900, MODULE)
    print(out.strip().splitlines()[-2])
    assert "ok exit cycles" in out


def test_a_stuck_dds_close_cannot_hang_the_exit(monkeypatch):
    """The hang itself, injected: every DataWriter delete blocks forever. The bridge still
    exits within 5 s, status 0, its statistics written (the close runs on a daemon thread
    with a timeout, then os._exit). The code before the fix hangs here in `Entity.__del__`."""
    monkeypatch.setenv("REEMC_EXIT_STUCK", "1")
    out = _sil.run_in_netns("inner_exit_cycles", 86, 300, MODULE)
    print(out.strip().splitlines()[-2])
    assert "ok exit cycles" in out
