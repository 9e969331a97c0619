"""`launch_scripts/identify BAG [BAG ...] --out DIR` and `identify --sim --variant FILE --out DIR`.

Exit status: 0 identified (the report says inside or outside the box), 2 bad input or setup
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
            # the DDS self-test needs the node to play `excite` (policy_node/src/excitation.rs),
            # which is not wired into the node's tick yet
            raise IdentifyError(
                "--sim: the self-test over DDS is not available yet (the node's excitation is "
                "not wired into its tick); the offline sweep is bench/identify_sweep.py"
            )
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


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        return run(a)
    except IdentifyError as e:
        print(f"identify: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
