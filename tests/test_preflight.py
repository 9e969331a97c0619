"""launch_scripts/preflight end to end, and its process shell.

- the runner ends a scenario's whole process tree (one process group per scenario) on a
  timeout, on stop() and when a process ignores SIGTERM; nothing marked is left behind;
- a scenario the bridge cannot play stops the preflight with exit 2 and the scenario's name;
- `preflight --quick` on the trained policy: every quick scenario through policy_node and
  sim_bridge over DDS in lockstep (each in its own `unshare -n`), the report, figures and bags,
  in under 2 minutes, and no process left behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
from reemc_tools.preflight import runner as rn

ROOT = Path(__file__).resolve().parent.parent
TRAINED = ROOT / "weights" / "reemc_walk_v1"
PREFLIGHT = ROOT / "launch_scripts" / "preflight"

needs_netns = pytest.mark.skipif(
    not rn.netns_available(), reason="needs `unshare -n` to keep DDS off the network"
)


def procs_with(marker: str) -> list[int]:
    """Live (not zombie) processes whose command line or environment holds `marker`."""
    out = []
    needle = marker.encode()
    for d in os.listdir("/proc"):
        if not d.isdigit() or int(d) == os.getpid():
            continue
        try:
            blob = Path(f"/proc/{d}/cmdline").read_bytes() + Path(f"/proc/{d}/environ").read_bytes()
            state = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in blob and state not in ("Z", "X"):
            out.append(int(d))
    return out


def _tree_job(tmp_path: Path, marker: str, timeout_s: float, ignore_term: bool = False) -> rn.Job:
    """A job whose process tree is three levels deep, every process carrying `marker`."""
    trap = "trap '' TERM; " if ignore_term else ""
    inner = f"{trap}sleep 300 & (sleep 300 & wait) & wait"
    argv = ("env", f"PREFLIGHT_TEST_MARK={marker}", "bash", "-c", inner)
    return rn.Job(0, "tree", tmp_path / "tree", argv, 7, timeout_s)


def _wait_for(pred, within_s: float = 10.0) -> bool:
    end = time.monotonic() + within_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


@needs_netns
@pytest.mark.parametrize("ignore_term", [False, True])
def test_timeout_ends_the_whole_process_tree(tmp_path, ignore_term):
    marker = f"pf-{uuid.uuid4().hex}"
    job = _tree_job(tmp_path, marker, timeout_s=1.5, ignore_term=ignore_term)
    o = rn.Runner(jobs=1).run_job(job)
    assert o.timed_out
    assert o.rc is None
    assert _wait_for(lambda: not procs_with(marker), 5.0), procs_with(marker)


@needs_netns
def test_stop_ends_every_running_scenario(tmp_path):
    marker = f"pf-{uuid.uuid4().hex}"
    jobs = [
        rn.Job(i, f"s{i}", tmp_path / f"s{i}", _tree_job(tmp_path, marker, 600).argv, 10 + i, 600)
        for i in range(3)
    ]
    r = rn.Runner(jobs=2)
    got: list[rn.Outcome] = []
    th = threading.Thread(target=lambda: got.extend(r.run_all(jobs)), daemon=True)
    th.start()
    assert _wait_for(lambda: len(procs_with(marker)) >= 2 * 3), "two trees did not start"
    assert len(r.live_groups()) == 2  # two at a time
    assert os.getpgid(r.live_groups()[0]) != os.getpgid(0)  # their own process groups
    r.stop()
    th.join(timeout=20)
    assert not th.is_alive()
    assert _wait_for(lambda: not procs_with(marker), 5.0), procs_with(marker)
    assert all(o.cancelled for o in got)
    assert len(got) == 2  # the third never started


@needs_netns
def test_jobs_run_in_a_private_namespace_with_their_domain(tmp_path):
    argv = ("bash", "-c", "cat /proc/net/dev | tail -n +3 | cut -d: -f1; echo dom=$ROS_DOMAIN_ID")
    job = rn.Job(0, "ns", tmp_path / "ns", argv, 42, 30)
    o = rn.Runner(jobs=1).run_job(job)
    assert o.rc == 0
    assert o.log_tail.split() == ["lo", "dom=42"]


# ---------------------------------------------------------------------------------------------
# through the real programs


def _env(env: dict | None = None) -> dict:
    e = dict(os.environ, REEMC_SKIP_SETUP="1", REEMC_SKIP_BUILD="1", REEMC_NICE="10")
    e.update(env or {})
    return e


def _preflight(*args: str, timeout: float = 300.0, env: dict | None = None):
    e = _env(env)
    t0 = time.monotonic()
    r = subprocess.run(
        [str(PREFLIGHT), *args], capture_output=True, text=True, timeout=timeout, env=e, cwd=ROOT
    )
    return r, time.monotonic() - t0


@needs_netns
def test_a_scenario_the_bridge_cannot_play_stops_the_run_with_its_name(tmp_path):
    # valid as data, but the bridge refuses it at start (its variant names a joint the MJCF
    # lacks only in a fake model)
    fake = tmp_path / "fakebridge"
    fake.mkdir()
    (fake / "refusing_bridge.py").write_text(
        "import sys\n"
        "if '--help' in sys.argv: print('--scenario --scenario-name'); sys.exit(0)\n"
        "name = sys.argv[sys.argv.index('--scenario-name') + 1]\n"
        "if name == 'refused_one':\n"
        "    print('sim_bridge: cannot play scenario refused_one: boom'); sys.exit(2)\n"
        "from sim_bridge import cli; sys.exit(cli.main(sys.argv[1:]))\n"
    )
    bat = tmp_path / "b.yaml"
    bat.write_text(
        "scenarios:\n  - {name: refused_one, duration_s: 3}\n  - {name: fine_two, duration_s: 5}\n"
    )
    r, _ = _preflight(
        "--battery",
        str(bat),
        "--policy",
        str(TRAINED),
        "--out",
        str(tmp_path / "out"),
        "--jobs",
        "1",
        env={"PYTHONPATH": str(fake), "REEMC_PREFLIGHT_BRIDGE": "refusing_bridge"},
    )
    assert r.returncode == 2, r.stdout + r.stderr
    assert "refused_one" in r.stderr
    assert "boom" in r.stderr
    assert not (tmp_path / "out" / "report.json").exists()


@needs_netns
def test_a_scenario_run_twice_gives_the_same_trajectory(tmp_path):
    import numpy as np

    name = "push:090deg@walk0.5"  # noise, a command change and a push
    runs = []
    for k in range(2):
        out = tmp_path / f"pf{k}"
        r, _ = _preflight(
            "--policy", str(TRAINED), "--only", name, "--bags", "none", "--out", str(out)
        )
        assert r.returncode in (0, 1), r.stderr[-2000:]
        runs.append(np.load(out / "runs" / "push-090deg__walk0.5" / "track.npz"))
    a, b = runs

    def by_stamp(z, key: str, tk: str):
        """One sample per stamp. A tick the bridge re-sent (no answer within its republish
        time, which load decides) is recorded twice: the same snapshot, at whichever tick."""
        t, v = z[tk], z[key]
        stamps, first, count = np.unique(t, return_index=True, return_counts=True)
        for s in stamps[count > 1]:
            same = v[t == s]
            assert all(np.array_equal(same[0], x) for x in same[1:]), (key, s, "re-sent differs")
        return stamps, v[first]

    assert len(np.unique(a["t"])) == len(np.unique(b["t"])) >= 490
    for key, tk in (("pos", "t"), ("quat", "t"), ("lin_vel_base", "t"), ("joint_q", "joint_t")):
        (ta, va), (tb, vb) = by_stamp(a, key, tk), by_stamp(b, key, tk)
        assert np.array_equal(ta, tb), tk
        assert np.array_equal(va, vb), key


@needs_netns
def test_quick_preflight_end_to_end(tmp_path):
    out = tmp_path / "pf"
    marker = f"pf-{uuid.uuid4().hex}"
    r, wall = _preflight(
        "--quick",
        "--policy",
        str(TRAINED),
        "--out",
        str(out),
        env={"PREFLIGHT_TEST_MARK": marker},
    )
    assert r.returncode in (0, 1), r.stdout[-3000:] + r.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    assert md.splitlines()[0] in ("# Preflight: **GO**", "# Preflight: **NO-GO**")
    assert rep["verdict"] == ("GO" if r.returncode == 0 else "NO-GO")
    assert f"preflight: {rep['verdict']}" in r.stdout
    from sim_bridge.scenario import load_battery

    quick = [s.name for s in load_battery(ROOT / rep["battery"]) if s.quick]
    assert [s["name"] for s in rep["scenarios"]] == quick
    for s in rep["scenarios"]:
        assert s["error"] is None, s
        assert s["samples"] >= 0.95 * s["duration_s"] / 0.02 or s["fell"], s
        modes = [t["to"] for t in s["transitions"]]
        assert modes[0] == "STANDING", s
        if not s["fell"]:
            assert modes[1] == "WALKING", s
        assert s["counters"]["ticks"] > 0
        if not s["bridge"]["cut_short_after_fall"]:  # every tick answered: reproducible
            assert s["bridge"]["lockstep_timeouts"] == 0, s
        if s["passed"]:
            assert s["bag"] is None
        else:  # the bags of failed runs stay
            assert (Path(s["bag"]) / "metadata.yaml").exists()
    assert list(out.glob("heatmap_*.png"))
    assert (out / "worst_tracking.png").exists()
    for name in rep["falls"]:
        assert name in md.split("## Criteria")[0]
    assert wall < 120.0, f"--quick took {wall:.0f} s"
    assert not procs_with(marker), "a scenario's process outlived the preflight"


@needs_netns
def test_a_preflight_killed_outright_leaves_nothing_running(tmp_path):
    marker = f"pf-{uuid.uuid4().hex}"
    p = subprocess.Popen(
        [sys.executable, "-m", "reemc_tools.preflight", "--quiet", "--policy", str(TRAINED)]
        + ["--only", "nominal:0@fwd1.0", "nominal:0@side", "--out", str(tmp_path / "pf")],
        env=_env({"PREFLIGHT_TEST_MARK": marker}),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # both scenarios running: bridge and node of each (and their starters)
        assert _wait_for(
            lambda: sum("policy_node" in _cmd(q) for q in procs_with(marker)) >= 2, 60.0
        ), [_cmd(q) for q in procs_with(marker)]
    finally:
        p.kill()  # SIGKILL: no cleanup of its own runs
        p.wait()
    assert _wait_for(lambda: not procs_with(marker), 10.0), [_cmd(q) for q in procs_with(marker)]


@needs_netns
def test_ctrl_c_stops_every_scenario_and_exits_130(tmp_path):
    marker = f"pf-{uuid.uuid4().hex}"
    # Ctrl-C at a terminal reaches a preflight whose SIGINT is at its default. A suite started
    # where SIGINT is ignored (in the background by a shell without job control, some CI
    # agents) would hand that on, and the preflight would rightly ignore the signal sent here:
    # a handler of ours while it starts, reset to the default at its exec.
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        p = subprocess.Popen(
            [sys.executable, "-m", "reemc_tools.preflight", "--quiet", "--policy", str(TRAINED)]
            + ["--only", "nominal:0@fwd1.0", "nominal:0@side", "--out", str(tmp_path / "pf")],
            env=_env({"PREFLIGHT_TEST_MARK": marker}),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        signal.signal(signal.SIGINT, old)
    try:
        assert _wait_for(
            lambda: sum("policy_node" in _cmd(q) for q in procs_with(marker)) >= 2, 60.0
        )
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert "interrupted" in err
    assert _wait_for(lambda: not procs_with(marker), 10.0), [_cmd(q) for q in procs_with(marker)]


def _cmd(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""
