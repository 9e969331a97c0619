"""`launch_scripts/identify BAG [BAG ...] --out DIR` and `identify --sim --variant FILE --out DIR`.

Exit status: 0 identified (the report says inside or outside the box; --sim: every value within
the self-test's tolerance), 1 --sim outside a tolerance, 2 bad input or setup
(the message names what; nothing is written).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from reemc_tools.identify.recording import IdentifyError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n\n")[0])
    p.add_argument("bags", nargs="*", type=Path, help="rosbag2 folders (harness, standing, ...)")
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    p.add_argument(
        "--support",
        choices=("harness", "floor"),
        default=None,
        help="where the robot was when the foot force sensors were not recorded",
    )
    p.add_argument(
        "--imu-mount-deg",
        type=lambda s: tuple(float(x) for x in s.split(",")),
        default=(0.0, 0.0, 0.0),
        metavar="R,P,Y",
        help="the node's configured imu_mount in degrees (the box's IMU error is relative to it)",
    )
    p.add_argument("--imu-topic", default=None, help="default /imu/data, else /base_imu")
    p.add_argument("--no-per-joint", dest="per_joint", action="store_false")
    p.add_argument("--sim", action="store_true", help="self-test: bridge + node over DDS")
    p.add_argument("--variant", type=Path, default=None, help="--sim: the robot the bridge plays")
    p.add_argument("--policy", type=Path, default=None, help="--sim: policy folder")
    p.add_argument("--seed", type=int, default=0, help="--sim: bridge seed")
    p.add_argument(
        "--excite-s", type=float, default=12.0, help="--sim: the excitation's length (s)"
    )
    return p


def run(a: argparse.Namespace) -> int:
    import mujoco
    from sim_bridge.model import MODEL_PATH
    from sim_bridge.sim import resolve_control_period

    from reemc_tools.identify import bagio, pipeline, report

    if a.out.exists():
        raise IdentifyError(f"{a.out} exists: give a new folder (nothing is overwritten)")
    if len(a.imu_mount_deg) != 3:
        raise IdentifyError("--imu-mount-deg needs 3 values: roll,pitch,yaw")
    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    names = tuple(
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[i, 0]))
        for i in range(model.nu)
    )
    period, _ = resolve_control_period(model, None)
    bags = list(a.bags)
    tmp = Path(tempfile.mkdtemp(prefix="identify_"))
    try:
        if a.sim:
            return _sim(a, tmp)
        if a.variant is not None:
            raise IdentifyError("--variant is for --sim (the self-test)")
        if not bags:
            raise IdentifyError("no bag given")
        recs = [bagio.load(b, names, a.imu_topic) for b in bags]
        out = pipeline.identify(recs, a.support, a.imu_mount_deg, per_joint=a.per_joint)
        stage = tmp / "out"
        stage.mkdir()
        plots = []
        if out.servo is not None and out.replay is not None:
            from reemc_tools.identify.replay import ServoParams

            report.plot_fit(out.replay, ServoParams(), out.servo.params, stage / "joints_fit.png")
            plots.append("joints_fit.png")
        report.write(stage, out.ident, period, plots)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(stage), str(a.out))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(
        json.dumps(
            {k: out.ident.get(k) for k in ("latency_s", "kp_scale", "kd_scale", "imu_rpy_deg")}
        )
    )
    print(f"identify: wrote {a.out}/identification.json and report.md")
    return 0


def check_sim_args(a: argparse.Namespace) -> None:
    """--sim's arguments, judged before any process or namespace is made."""
    if a.bags:
        raise IdentifyError("--sim records its own bags: give no BAG")
    if a.variant is None:
        raise IdentifyError("--sim needs --variant FILE (the robot the bridge plays)")
    if not a.variant.is_file():
        raise IdentifyError(f"--variant {a.variant}: no such file")
    from sim_bridge.variant import Variant

    try:
        Variant.load(a.variant)
    except (ValueError, OSError) as e:
        raise IdentifyError(f"--variant {a.variant}: {e}") from None
    if not (a.excite_s >= 4.0 and a.excite_s <= 60.0):
        raise IdentifyError(f"--excite-s {a.excite_s}: give 4 to 60 s")
    if a.policy is not None and not (a.policy / "policy.json").is_file():
        raise IdentifyError(f"--policy {a.policy}: no policy.json there")
    if a.out.exists():
        raise IdentifyError(f"{a.out} exists: give a new folder (nothing is overwritten)")


def _sim(a: argparse.Namespace, tmp: Path) -> int:
    from reemc_tools import netns
    from reemc_tools.identify import selftest
    from reemc_tools.topics import default_policy

    check_sim_args(a)
    if not netns.in_private_netns():
        raise IdentifyError(
            "--sim runs DDS participants only inside a private network namespace (unshare -n, "
            "loopback up), and `unshare -n` is not permitted here"
        )
    policy = a.policy or default_policy()
    stage = tmp / "out"
    stage.mkdir()
    s = selftest.selftest(
        a.variant.resolve(), stage, policy.resolve(), a.seed, a.excite_s, a.per_joint
    )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(stage), str(a.out))
    print(json.dumps({k: s[k] for k in ("identified", "error", "pass")}))
    print(f"identify --sim: {'PASS' if s['pass'] else 'FAIL'}; wrote {a.out}/selftest.json")
    return 0 if s["pass"] else 1


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.sim:
        from reemc_tools import netns

        try:
            check_sim_args(a)
        except IdentifyError as e:
            print(f"identify: {e}", file=sys.stderr)
            return 2
        netns.reexec_in_netns()
    try:
        return run(a)
    except IdentifyError as e:
        print(f"identify: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
