"""`sim_bridge`: run the MuJoCo REEM-C stand-in on ROS 2 / DDS, or ROS 1 with `--transport ros1`
(loopback by default either way)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

from sim_bridge import cli_variant

log = logging.getLogger("sim_bridge")


def _pose(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        if "=" not in item:
            raise argparse.ArgumentTypeError(f"pose item {item!r}: expected joint=angle")
        k, v = item.split("=", 1)
        out[k.strip()] = float(v)
    return out


def _window(text: str) -> tuple[float, float]:
    t, sep, d = text.partition(":")
    if not sep or float(d) <= 0:
        raise SystemExit(f"--sensor-dropout {text!r}: expected T:D with D > 0 (seconds)")
    return float(t), float(d)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim_bridge",
        description=(
            "MuJoCo REEM-C stand-in speaking ROS 2 over DDS. Publishes /joint_states, /imu/data, "
            "/left_ankle_ft, /right_ankle_ft, /clock, /sim/ground_truth; applies position targets "
            "from /joint_commands by joint name. DDS stays on loopback unless "
            "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET."
        ),
    )
    g = p.add_argument_group("mode")
    g.add_argument(
        "--lockstep",
        action="store_true",
        help="deterministic: publish tick k, wait for the command stamped t_k, step",
    )
    g.add_argument(
        "--lockstep-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="lockstep: wait at most S for the command of a tick (default 0.5)",
    )
    g.add_argument(
        "--lockstep-republish",
        type=float,
        default=0.1,
        metavar="S",
        help="lockstep: re-send a tick's sensors after S without answer (0: never)",
    )
    g.add_argument(
        "--wait-for-peer",
        type=float,
        default=10.0,
        metavar="S",
        help="lockstep: wait up to S for a /joint_commands writer before tick 0",
    )
    g.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds of sim time (default: run until Ctrl-C)",
    )
    g.add_argument("--ticks", type=int, default=None, help="stop after this many control ticks")
    g.add_argument(
        "--control-period",
        type=float,
        default=None,
        metavar="S",
        help="control period (default: --policy's control_period_s, else 0.02)",
    )
    g.add_argument(
        "--policy",
        type=Path,
        default=None,
        help="weights/<policy>/ or its policy.json: take the control period from it "
        "and check its joint set against the MJCF",
    )
    g.add_argument(
        "--rt-chunk",
        type=float,
        default=0.005,
        metavar="S",
        help="real-time: physics chunk between command polls (default 0.005)",
    )

    g = p.add_argument_group("robot and world")
    g.add_argument("--model", type=Path, default=None, help="MJCF (default: the project's)")
    g.add_argument("--seed", type=int, default=None, help="default 0 (a scenario's seed)")
    g.add_argument(
        "--init-pose",
        type=_pose,
        default=None,
        metavar="J=A,...",
        help="initial joint angles overriding the 'stand' keyframe",
    )
    g.add_argument(
        "--init-yaw-deg",
        type=float,
        default=0.0,
        metavar="DEG",
        help="initial heading of the base (a robot turned on the spot)",
    )
    g.add_argument(
        "--harness",
        type=float,
        default=None,
        metavar="CLEARANCE_M",
        help="hang the robot in a harness: base held fixed, feet this far above the floor",
    )
    g.add_argument("--friction", type=float, default=None, help="floor sliding friction")
    g.add_argument(
        "--push",
        action="append",
        default=[],
        metavar="T:D:FX,FY,FZ[:BODY]",
        help="external force (N, world) from T for D seconds; repeatable",
    )

    g = p.add_argument_group("sensor noise and faults")
    g.add_argument(
        "--sensor-dropout",
        action="append",
        default=[],
        metavar="T:D",
        help="real time: publish no sensors (clock and ground truth go on) for D seconds of "
        "sim time from T; repeatable (lockstep: a scenario's dropouts)",
    )
    g.add_argument("--gyro-noise", type=float, default=0.0, metavar="STD")
    g.add_argument("--acc-noise", type=float, default=0.0, metavar="STD")
    g.add_argument("--orientation-noise", type=float, default=0.0, metavar="STD")
    g.add_argument("--joint-pos-noise", type=float, default=0.0, metavar="STD")
    g.add_argument("--joint-vel-noise", type=float, default=0.0, metavar="STD")
    g.add_argument("--ft-noise", type=float, default=0.0, metavar="STD")
    g.add_argument(
        "--joint-offset",
        type=_pose,
        default=None,
        metavar="J=RAD,...",
        help="constant bias on reported joint positions (encoder offset fault)",
    )
    g.add_argument(
        "--command-latency",
        type=float,
        default=0.0,
        metavar="S",
        help="apply valid commands S seconds (sim time) after they arrive",
    )
    g.add_argument(
        "--drop-commands",
        type=float,
        default=0.0,
        metavar="P",
        help="discard each valid command with probability P",
    )

    g = p.add_argument_group("ROS 2 / DDS, ROS 1")
    g.add_argument(
        "--transport",
        choices=("dds", "ros1"),
        default="dds",
        help="dds: ROS 2 over Cyclone DDS (default); ros1: ROS 1 through Debian's rospy, "
        "registered with the master in $ROS_MASTER_URI (loopback unless "
        "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET); the same topics, types and lockstep",
    )
    g.add_argument(
        "--master-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="ros1: wait up to S for the master at start-up (default 10)",
    )
    g.add_argument(
        "--domain", type=int, default=None, help="DDS domain (default $ROS_DOMAIN_ID or 0)"
    )
    g.add_argument("--node-name", default="sim_bridge")
    g.add_argument("--namespace", default="/")
    g.add_argument(
        "--profile",
        default="default",
        metavar="NAME",
        help="robot interface: default (ours: /imu/data in base_link, /joint_commands) or pal "
        "(PAL REEM-C: IMU on /base_imu in the flipped imu_link frame, legs also through "
        "/left_leg_controller/command and /right_leg_controller/command JointTrajectory); "
        "--remap applies after it",
    )
    g.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="rename a topic, e.g. /joint_states:=/robot/joint_states",
    )
    g.add_argument(
        "--sensor-reliable",
        action="store_true",
        help="publish sensors reliable instead of best effort",
    )
    g.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    g.add_argument("--no-ground-truth", action="store_true")
    g.add_argument("--no-rosout", action="store_true")

    g = p.add_argument_group("output")
    g.add_argument(
        "--viewer", action="store_true", help="MuJoCo's interactive viewer (needs DISPLAY)"
    )
    g.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="OUT.mp4",
        help="render offscreen to a video (MUJOCO_GL=egl by default)",
    )
    g.add_argument("--record-fps", type=float, default=25.0)
    g.add_argument("--record-size", default="640x480", metavar="WxH")
    g.add_argument("--stats-json", type=Path, default=None, help="write run statistics here")
    g.add_argument("-v", "--verbose", action="count", default=0)
    cli_variant.add_arguments(p)
    return p


def _scenario_and_variant(args: argparse.Namespace) -> tuple[Any, Any]:
    """(ScenarioPlay or None, the Variant in force) from the options; raises ValueError."""
    from sim_bridge.play import ScenarioPlay
    from sim_bridge.scenario import CommandRanges, find_scenario, load_battery

    if args.scenario is None:
        if args.scenario_name is not None:
            raise ValueError("--scenario-name needs --scenario BATTERY.yaml")
        return None, cli_variant.variant_from_args(args)
    if args.scenario_name is None:
        raise ValueError("--scenario needs --scenario-name NAME")
    if args.policy is None:
        raise ValueError("--scenario needs --policy: the command ranges are the contract's")
    if args.variant is not None:
        raise ValueError("--scenario brings its own variant; --variant cannot be combined")
    model = None
    if args.model is not None:  # validate the variants against the MJCF that will play them
        import mujoco

        model = mujoco.MjModel.from_xml_path(str(args.model))
    scenario = find_scenario(load_battery(args.scenario, model), args.scenario_name)
    play = ScenarioPlay(scenario, CommandRanges.from_contract(args.policy))
    return play, cli_variant.variant_from_args(args, base=scenario.variant)


def contract_period(path: Path, joint_names: tuple[str, ...]) -> float:
    """control_period_s from a policy contract; exits if its joint set differs from the MJCF's."""
    f = path / "policy.json" if path.is_dir() else path
    c = json.loads(f.read_text())
    names = [j["name"] for j in c.get("joints", [])]
    if set(names) != set(joint_names) or len(names) != len(joint_names):
        missing = sorted(set(joint_names) - set(names))
        extra = sorted(set(names) - set(joint_names))
        raise SystemExit(f"{f}: joints disagree with the MJCF: missing {missing}, unknown {extra}")
    period = float(c["control_period_s"])
    if not period > 0:
        raise SystemExit(f"{f}: control_period_s={period} must be > 0")
    return period


class Recorder:
    """Offscreen video of the sim, one frame every `every` control ticks."""

    def __init__(self, sim: Any, path: Path, fps: float, size: str) -> None:
        import imageio.v2 as imageio
        import mujoco

        w, h = (int(x) for x in size.lower().split("x"))
        self.mujoco = mujoco
        self.renderer = mujoco.Renderer(sim.model, height=h, width=w)
        self.cam: Any = (
            "track"
            if mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0
            else -1
        )
        self.every = max(1, round(1.0 / (fps * sim.control_period_s)))
        fps_eff = 1.0 / (self.every * sim.control_period_s)
        self.writer = imageio.get_writer(
            str(path), fps=fps_eff, codec="libx264", quality=7, macro_block_size=8
        )
        self.frames = 0
        self.path = path

    def __call__(self, sim: Any) -> None:
        if sim.tick % self.every:
            return
        sim.ensure_forward()  # derived quantities for rendering (draws no noise)
        self.renderer.update_scene(sim.data, camera=self.cam)
        self.writer.append_data(self.renderer.render())
        self.frames += 1

    def close(self) -> None:
        self.writer.close()
        self.renderer.close()
        log.info("recorded %d frames to %s", self.frames, self.path)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose > 1 else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if args.viewer and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        print(
            "sim_bridge: --viewer needs a display (DISPLAY is not set); use --record",
            file=sys.stderr,
        )
        return 2
    if args.record is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco creates a GL context

    from sim_bridge import dds
    from sim_bridge import profile as profiles

    try:
        prof = profiles.get(args.profile)
    except ValueError as e:
        print(f"sim_bridge: --profile: {e}", file=sys.stderr)
        return 2
    from sim_bridge.bridge import Bridge, BridgeIO, BridgeOptions, Topics, Transport
    from sim_bridge.play import scenario_sim_config
    from sim_bridge.sim import FaultConfig, NoiseConfig, Push, Sim, SimConfig

    domain = 0
    description = ""
    if args.transport == "dds":
        try:
            description = dds.configure_cyclone()
            domain = args.domain if args.domain is not None else dds.domain_id_from_env()
        except dds.DdsConfigError as e:
            print(f"sim_bridge: {e}", file=sys.stderr)
            return 2

    try:
        play, variant = _scenario_and_variant(args)
    except (ValueError, OSError) as e:  # VariantError, ScenarioError, a missing file
        print(f"sim_bridge: {e}", file=sys.stderr)
        return 2
    if play is not None:
        args.lockstep = True
        if args.duration is None and args.ticks is None:
            args.duration = play.scenario.duration_s

    base = SimConfig() if args.model is None else SimConfig(model_path=args.model)
    cfg = SimConfig(
        model_path=base.model_path,
        control_period_s=args.control_period,
        noise=NoiseConfig(
            args.gyro_noise,
            args.acc_noise,
            args.orientation_noise,
            args.joint_pos_noise,
            args.joint_vel_noise,
            args.ft_noise,
        ),
        faults=FaultConfig(args.command_latency, args.drop_commands),
        pushes=tuple(Push.parse(x) for x in args.push),
        # --friction and --joint-offset are folded into the variant (cli_variant)
        variant=variant,
        harness_clearance_m=args.harness,
    )
    if play is not None:
        cfg = scenario_sim_config(play.scenario, cfg)
    try:
        sim = Sim(cfg)
    except ValueError as e:  # a variant naming what this MJCF lacks
        print(f"sim_bridge: {e}", file=sys.stderr)
        return 2
    if args.policy is not None and args.control_period is None:
        period = contract_period(args.policy, sim.joint_names)
        cfg = dataclasses.replace(cfg, control_period_s=period)
        sim = Sim(cfg, model=sim.base_model)

    topics = Topics().remap(prof.remap_rules() + args.remap)
    io: Transport
    if args.transport == "ros1":
        from sim_bridge import ros1
        from sim_bridge.ros1_io import Ros1BridgeIO

        try:
            io = Ros1BridgeIO(
                topics,
                node_name=args.node_name,
                namespace=args.namespace,
                rosout=not args.no_rosout,
                cmd_vel=play is not None,
                profile=prof,
                joint_names=sim.joint_names,
                master_timeout_s=args.master_timeout,
            )
        except (ros1.Ros1Unavailable, ros1.Ros1ConfigError, TimeoutError) as e:
            print(f"sim_bridge: {e}", file=sys.stderr)
            return 2
        description = io.description
    else:
        io = BridgeIO(
            domain,
            topics,
            node_name=args.node_name,
            namespace=args.namespace,
            sensor_reliable=args.sensor_reliable,
            rosout=not args.no_rosout,
            cmd_vel=play is not None,
            profile=prof,
            joint_names=sim.joint_names,
        )
    opts = BridgeOptions(
        lockstep=args.lockstep,
        lockstep_timeout_s=args.lockstep_timeout,
        lockstep_republish_s=args.lockstep_republish,
        wait_for_peer_s=args.wait_for_peer,
        rt_chunk_s=args.rt_chunk,
        publish_clock=not args.no_clock,
        publish_ground_truth=not args.no_ground_truth,
        sensor_dropouts=tuple(_window(x) for x in args.sensor_dropout),
    )
    bridge = Bridge(sim, io, opts, play=play)
    seed = play.scenario.seed if play is not None and args.seed is None else args.seed or 0
    bridge.reset(seed=seed, pose=args.init_pose, base_yaw=math.radians(args.init_yaw_deg))
    bridge.publish_variant()
    if play is not None:
        log.info("scenario %r (%.1f s)", play.scenario.name, play.scenario.duration_s)
    if not sim.variant.is_nominal():
        log.info("robot variant %r: %s", sim.variant.name, sim.variant.to_json())
    log.info(
        "%s: %s, %s; %d joints, control period %.4f s (%d x %.4f s physics)",
        args.node_name,
        "lockstep" if args.lockstep else "real time",
        f"domain {domain}, DDS {description}"
        if args.transport == "dds"
        else f"ROS 1 {description}",
        len(sim.joint_names),
        sim.control_period_s,
        sim.substeps,
        sim.model.opt.timestep,
    )

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        log.info("signal %d: stopping", signum)
        bridge.stop_event.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    recorder: Recorder | None = None
    viewer: Any = None
    try:
        if args.record is not None:
            recorder = Recorder(sim, args.record, args.record_fps, args.record_size)
            bridge.hooks.append(recorder)
        if args.viewer:
            import mujoco.viewer

            viewer = mujoco.viewer.launch_passive(sim.model, sim.data)

            def sync(s: Any) -> None:
                if not viewer.is_running():
                    bridge.stop_event.set()
                    return
                s.ensure_forward()
                viewer.sync()

            bridge.hooks.append(sync)
        if args.lockstep:
            bridge.wait_for_peer()
        stats = bridge.run(max_ticks=args.ticks, duration_s=args.duration)
    finally:
        if recorder is not None:
            recorder.close()
        if viewer is not None:
            viewer.close()
            # join the viewer's render thread: exiting while it is still in simulate.destroy()
            # races glfw.terminate (atexit) and segfaults
            for t in threading.enumerate():
                if t is not threading.current_thread():
                    t.join(timeout=5.0)
        closed = io.close(CLOSE_TIMEOUT_S)
        if not closed and sys.exc_info()[0] is not None:
            log.exception("sim_bridge failed")
            _hard_exit(1)
    log.info(
        "done: %d ticks, %.2f s sim in %.2f s wall (real-time factor %.3f); commands %d "
        "accepted, %s rejected, %d dropped, %d lockstep timeouts",
        stats.ticks,
        stats.sim_time_s,
        stats.wall_time_s,
        stats.real_time_factor,
        stats.commands_accepted,
        stats.commands_rejected or 0,
        stats.commands_dropped,
        stats.lockstep_timeouts,
    )
    if args.stats_json is not None:
        args.stats_json.write_text(stats.to_json())
    if not closed:
        _hard_exit(0)  # the run itself succeeded
    return 0


CLOSE_TIMEOUT_S = 3.0


def _hard_exit(status: int) -> None:
    """Leave without interpreter shutdown: a DDS entity that would not close in time would
    block `Entity.__del__` there (issue 15.1). Output is flushed first."""
    log.error(
        "DDS entities did not close within %.1f s (Cyclone blocked); exiting %d without "
        "interpreter shutdown",
        CLOSE_TIMEOUT_S,
        status,
    )
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


if __name__ == "__main__":
    sys.exit(main())
