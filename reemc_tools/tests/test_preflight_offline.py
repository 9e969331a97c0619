"""The preflight without DDS: the default battery covers the box, broken batteries stop the run
with the scenario's name, and the verdict / report logic on synthetic runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from sim_bridge import box
from sim_bridge.scenario import CommandRanges, load_battery

from reemc_tools.preflight import battery as gen
from reemc_tools.preflight import cli
from reemc_tools.preflight import report as rp
from reemc_tools.topics import TRAINED_POLICY

DEFAULT = gen.DEFAULT_BATTERY


# ---------------------------------------------------------------------------------------------
# the default battery


@pytest.fixture(scope="module")
def battery():
    return load_battery(DEFAULT)


def test_shipped_battery_is_what_the_generator_writes():
    assert DEFAULT.read_text() == gen.render(), (
        "sim_bridge/sim_bridge/batteries/default.yaml is stale: "
        "python -m reemc_tools.preflight.battery"
    )


def test_every_battery_variant_fits_the_model(battery):
    cli.check_variants(battery)  # raises SetupError naming the scenario otherwise


def test_battery_has_each_box_axis_at_both_extremes(battery):
    for a in box.AXES:
        values = {s.axis_value for s in battery if s.axis == a.name}
        assert values == {a.lo, a.hi} or values == {round(a.lo, 4), round(a.hi, 4)}, a.name
        labels = {cli.rp.parse_name(s.name)[2] for s in battery if s.axis == a.name}
        assert labels == set(gen.COMMANDS), a.name


def test_battery_variants_play_the_axis_values(battery):
    by = {s.name: s for s in battery}
    assert by["kp_scale:lo@fwd1.0"].variant.kp_scale == 0.6
    assert by["latency_periods:hi@fwd1.0"].variant.latency_periods == 2.0
    assert by["imu_roll_deg:hi@fwd1.0"].variant.imu_rpy_deg == (3.0, 0.0, 0.0)
    assert by["friction:lo@side"].variant.friction == 0.3
    assert by["mass_kg:hi@fwd1.0"].variant.payload_kg == pytest.approx(box.MAX_PAYLOAD_KG, abs=0.01)
    # the other axes stay at the box's nominal (sensor noise 1x training's)
    assert by["kp_scale:lo@fwd1.0"].variant.noise_scale == box.AXIS["noise_scale"].nominal


def test_corners_put_every_axis_half_way_to_an_extreme(battery):
    corners = {s.variant.name: s.variant for s in battery if s.name.startswith("corner:")}
    assert len(corners) == 4
    for v in corners.values():
        kp = box.AXIS["kp_scale"].half()
        assert v.kp_scale in kp
        assert v.kd_scale in box.AXIS["kd_scale"].half()
        assert v.friction in box.AXIS["friction"].half()
        assert v.latency_periods == 1.0
        assert abs(v.imu_rpy_deg[0]) == 1.5
        assert abs(v.imu_rpy_deg[1]) == 1.5
        assert v.noise_scale == 1.5


def test_commands_reach_the_ranges_corners_and_change_randomly(battery):
    ranges = CommandRanges.from_contract(TRAINED_POLICY)
    fwd = [s for s in battery if s.name.endswith("@fwd1.0")]
    assert fwd
    assert all(s.commands.command_at(5.0, ranges) == (1.0, 0.0, 0.0) for s in fwd)
    side = next(s for s in battery if s.name == "nominal:0@side")
    assert side.commands.command_at(4.0, ranges)[1] == 0.3
    assert side.commands.command_at(8.0, ranges)[1] == -0.3
    turn = next(s for s in battery if s.name == "nominal:0@turn")
    assert turn.commands.command_at(4.0, ranges) == (1.0, 0.0, 0.5)
    assert turn.commands.command_at(8.0, ranges) == (1.0, 0.0, -0.5)
    rnd = [s for s in battery if s.name.endswith("@random")]
    assert len({s.commands.random.seed for s in rnd}) == len(rnd)
    for s in rnd:
        assert s.commands.random.every_s == (1.0, 2.0)
        gaps = np.diff(s.commands.change_times(s.duration_s, ranges))
        assert len(gaps) >= 3
        assert all(1.0 - 1e-9 <= g <= 2.0 + 1e-9 for g in gaps)


def test_pushes_from_eight_directions_while_walking(battery):
    pushes = [s for s in battery if s.name.startswith("push:")]
    assert len(pushes) == 8
    angles = set()
    for s in pushes:
        (p,) = s.pushes
        assert p.duration_s == box.PUSH_DURATION_S
        assert math.hypot(*p.force_xy) == pytest.approx(box.PUSH_MAX_N, abs=0.01)
        angles.add(round(math.degrees(math.atan2(p.force_xy[1], p.force_xy[0]))) % 360)
        assert s.commands.steps[0].command == (0.5, 0.0, 0.0)
    assert angles == {0, 45, 90, 135, 180, 225, 270, 315}


def test_one_fault_per_kind(battery):
    kinds = sorted(f.kind for s in battery for f in s.faults)
    assert kinds == ["command_drop", "sensor_dropout"]


def test_durations_and_quick_subset_fit_the_budget(battery):
    assert all(8.0 <= s.duration_s <= 12.0 for s in battery)
    quick = [s for s in battery if s.quick]
    # measured ~3.5-4 s per run, two at a time: the full battery in < 10 min, quick in < 2 min
    assert len(battery) <= 120
    assert 8 <= len(quick) <= 20
    kinds = {rp.parse_name(s.name)[0] for s in quick}
    assert {"nominal", "corner", "push", "fault"} <= kinds


# ---------------------------------------------------------------------------------------------
# broken batteries stop before anything runs, naming the scenario


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "battery.yaml"
    p.write_text(text)
    return p


GOOD = """
  - name: fine
    duration_s: 5
    commands: {steps: [{at_s: 1, command: [0.5, 0, 0]}]}
"""


@pytest.mark.parametrize(
    ("scenario", "needle"),
    [
        ("  - name: broken_duration\n    duration_s: -1\n", "duration_s"),
        (
            "  - name: broken_fault\n    duration_s: 5\n    faults: [{kind: meteor, start_s: 1, "
            "duration_s: 1}]\n",
            "meteor",
        ),
        (
            "  - name: broken_variant\n    duration_s: 5\n    variant: {payload_kg: -3}\n",
            "payload_kg",
        ),
        ("  - name: broken_nan\n    duration_s: 5\n    variant: {kp_scale: .nan}\n", "kp_scale"),
    ],
)
def test_broken_scenario_stops_the_run_with_its_name(tmp_path, capsys, scenario, needle):
    path = _write(tmp_path, "scenarios:\n" + GOOD + scenario)
    rc = cli.main(["--battery", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_BROKEN
    name = scenario.split("name: ")[1].split("\n")[0]
    assert name in err
    assert needle in err
    assert "broken setup" in err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_variant_naming_an_unknown_body_stops_the_run(tmp_path, capsys):
    path = _write(
        tmp_path,
        "scenarios:\n  - name: ghost_payload\n    duration_s: 5\n"
        "    variant: {payload_kg: 2, payload_body: no_such_body}\n",
    )
    assert cli.main(["--battery", str(path)]) == cli.EXIT_BROKEN
    err = capsys.readouterr().err
    assert "ghost_payload" in err
    assert "no_such_body" in err


def test_missing_battery_policy_and_empty_quick_are_broken_setups(tmp_path, capsys):
    assert cli.main(["--battery", str(tmp_path / "nope.yaml")]) == cli.EXIT_BROKEN
    assert "does not exist" in capsys.readouterr().err
    path = _write(tmp_path, "scenarios:\n" + GOOD)
    assert cli.main(["--battery", str(path), "--quick"]) == cli.EXIT_BROKEN
    assert "no scenario selected" in capsys.readouterr().err
    assert cli.main(["--battery", str(path), "--policy", str(tmp_path)]) == cli.EXIT_BROKEN
    assert "no policy.json" in capsys.readouterr().err


def test_an_earlier_preflight_is_not_overwritten(tmp_path, capsys):
    path = _write(tmp_path, "scenarios:\n" + GOOD)
    (tmp_path / "out" / "runs").mkdir(parents=True)
    argv = ["--battery", str(path), "--policy", str(TRAINED_POLICY), "--out", str(tmp_path / "out")]
    assert cli.main(argv) == cli.EXIT_BROKEN
    assert "earlier preflight" in capsys.readouterr().err
    assert cli.main([*argv[:-1], str(tmp_path / "none"), "--rebuild"]) == cli.EXIT_BROKEN
    assert "does not exist" in capsys.readouterr().err


def test_missing_node_binary_is_a_broken_setup(tmp_path, capsys, monkeypatch):
    path = _write(tmp_path, "scenarios:\n" + GOOD)
    monkeypatch.setenv("POLICY_NODE_BIN", str(tmp_path / "no_node"))
    monkeypatch.setattr(
        cli,
        "node_binary",
        lambda: (_ for _ in ()).throw(FileNotFoundError("policy_node not built")),
    )
    assert cli.main(["--battery", str(path), "--policy", str(TRAINED_POLICY)]) == cli.EXIT_BROKEN
    assert "policy_node not built" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# verdict and report on synthetic runs

DT = 0.02


def _quat_yaw(psi: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(psi / 2), 0 * psi, 0 * psi, np.sin(psi / 2)], axis=1)


def synthetic(
    cmd=(0.5, 0.0, 0.0),
    err=(0.0, 0.0, 0.0),
    fall_at: float | None = None,
    yaw0: float = 0.0,
    duration: float = 10.0,
    node_fall: bool = False,
) -> rp.RunData:
    """A robot walking `cmd` + `err` (heading frame) from WALKING at 2.5 s, facing yaw0."""
    t = np.arange(0.0, duration, DT)
    n = len(t)
    command = np.tile(cmd, (n, 1)).astype(float)
    walking = t >= 2.5
    v_head = np.where(walking[:, None], command + np.asarray(err), 0.0)
    psi = yaw0 + np.cumsum(v_head[:, 2]) * DT
    quat = _quat_yaw(psi)
    # base frame = heading frame for an upright base
    lin = np.stack([v_head[:, 0], v_head[:, 1], 0 * t], axis=1)
    ang = np.stack([0 * t, 0 * t, v_head[:, 2]], axis=1)
    z = np.full(n, 0.79)
    if fall_at is not None:
        z[t >= fall_at] = 0.3
    pos = np.stack([0 * t, 0 * t, z], axis=1)
    states = [
        {
            "mode": "STANDING",
            "last_transition": {
                "from": "WAITING",
                "to": "STANDING",
                "reason": {"kind": "sensors_ready"},
                "at": 0.0,
            },
            "counters": {"ticks": 10},
        },
        {
            "mode": "WALKING",
            "last_transition": {
                "from": "STANDING",
                "to": "WALKING",
                "reason": {"kind": "stand_complete"},
                "at": 2.5,
            },
            "counters": {"ticks": 200},
        },
    ]
    if node_fall:
        states.append(
            {
                "mode": "DAMPING",
                "last_transition": {
                    "from": "WALKING",
                    "to": "DAMPING",
                    "reason": {"kind": "fall"},
                    "at": 6.0,
                },
                "counters": {"ticks": 300},
            }
        )
    states.append(dict(states[-1], counters={"ticks": n}))  # repeated: not a new transition
    return rp.RunData(t, pos, quat, lin, ang, command, states)


def meta(name: str = "nominal:0@fwd1.0", **kw) -> rp.ScenarioMeta:
    return rp.ScenarioMeta(name=name, command_label=rp.parse_name(name)[2], **kw)


def test_perfect_tracking_passes_and_counts_transitions_once():
    r = rp.evaluate_run(meta(), synthetic())
    assert not r.fell
    assert r.tracking_ok
    assert r.passed
    assert r.err_vx == pytest.approx(0.0, abs=1e-9)
    assert [tr["to"] for tr in r.transitions] == ["STANDING", "WALKING"]
    assert r.walking_since_s == 2.5
    assert r.counters == {"ticks": 500}


def test_tracking_error_is_measured_in_the_heading_frame_after_the_settle():
    # facing 90 degrees: the world velocity is along +y, the heading-frame error is still 0.1
    r = rp.evaluate_run(meta(), synthetic(err=(0.1, 0.0, 0.0), yaw0=math.pi / 2))
    assert r.err_vx == pytest.approx(0.1, abs=1e-6)
    assert r.err_vy == pytest.approx(0.0, abs=1e-6)
    assert r.tracking_ok
    r = rp.evaluate_run(meta(), synthetic(cmd=(0.0, 0.0, 0.5), err=(0.0, 0.0, -0.2)))
    assert r.err_yaw == pytest.approx(0.2, abs=1e-6)
    assert not r.tracking_ok
    assert not r.fell
    assert not r.passed
    # the first 2 s of walking (2.5 .. 4.5 s: the robot accelerating) do not count
    run = synthetic(err=(0.0, 0.0, 0.0))
    run.lin_vel_base[(run.t >= 2.5) & (run.t < 4.5), 0] = 0.0
    assert rp.evaluate_run(meta(), run).err_vx == pytest.approx(0.0, abs=1e-9)


def test_tracking_is_measured_against_the_command_the_node_applied():
    # the script steps vx 0.5 -> 1.0 at 6 s; the node ramps it at 1 m/s² (0.02 per tick, from
    # the tick of the change) and the robot follows the ramp exactly: no error of the
    # policy's, though it lags the script by 0.5 s
    run = synthetic()
    run.command[run.t >= 6.0 - 1e-9, 0] = 1.0
    ramp = np.clip(0.5 + (run.t - 6.0 + DT) * 1.0, 0.5, 1.0)
    run.lin_vel_base[:, 0] = np.where(run.t >= 2.5, ramp, 0.0)
    r = rp.evaluate_run(meta(), run)
    assert r.err_vx == pytest.approx(0.0, abs=1e-6)
    # against the script it would have been charged the filter's lag: 0.125 m over 5.5 s
    lag = np.abs(run.command[:, 0] - run.lin_vel_base[:, 0])[run.t >= 4.5].mean()
    assert lag == pytest.approx(0.25 * 0.5 / 5.5, rel=0.1)
    # a robot that ignores the ramp and jumps to the script's command is charged the gap
    run.lin_vel_base[:, 0] = np.where(run.t >= 2.5, run.command[:, 0], 0.0)
    assert rp.evaluate_run(meta(), run).err_vx == pytest.approx(lag, rel=0.1)


def test_the_applied_command_is_the_nodes_filter_from_walkings_start():
    t = np.arange(0.0, 3.0, DT)
    cmd = np.tile([1.0, -0.3, 0.5], (len(t), 1))
    a = rp.node_rate_limited(t, cmd, 1.0, DT)
    assert not a[t < 1.0 - 1e-9].any()  # nothing before WALKING
    k = round(1.0 / DT)
    assert a[k] == pytest.approx([0.02, -0.02, 0.04])  # the first WALKING tick steps once
    assert a[k + 9] == pytest.approx([0.2, -0.2, 0.4])
    assert a[-1] == pytest.approx([1.0, -0.3, 0.5])  # then holds what it was sent


def test_fall_from_ground_truth_and_from_the_node():
    r = rp.evaluate_run(meta(), synthetic(fall_at=7.0))
    assert r.fell
    assert r.fall_time_s == pytest.approx(7.0, abs=DT)
    assert "0.7 m" in r.fall_reason
    assert r.min_height_m == pytest.approx(0.3)
    r = rp.evaluate_run(meta(), synthetic(node_fall=True))
    assert r.fell
    assert r.fall_time_s == 6.0
    assert r.fall_reason == "node: fall"


def test_lockstep_republished_ticks_count_once():
    run = synthetic(err=(0.1, 0.0, 0.0))
    dup = rp.RunData(
        *(
            np.concatenate([a, a[:50]])
            for a in (run.t, run.pos, run.quat, run.lin_vel_base, run.ang_vel_base, run.command)
        ),
        states=run.states,
    )
    assert rp.evaluate_run(meta(), dup).samples == len(run.t)


def _results(n_ok: int, n_bad_tracking: int = 0, n_fell: int = 0, n_err: int = 0):
    out = []
    for i in range(n_ok):
        out.append(
            rp.evaluate_run(
                meta(f"kp_scale:lo@ok{i}", axis="kp_scale", axis_value=0.6), synthetic()
            )
        )
    for i in range(n_bad_tracking):
        out.append(
            rp.evaluate_run(
                meta(f"kp_scale:hi@bad{i}", axis="kp_scale", axis_value=1.5),
                synthetic(err=(0.3, 0, 0)),
            )
        )
    for i in range(n_fell):
        out.append(
            rp.evaluate_run(
                meta(f"mass_kg:hi@fwd{i}", axis="mass_kg", axis_value=96.2), synthetic(fall_at=5.0)
            )
        )
    for i in range(n_err):
        out.append(rp.failed_result(meta(f"corner:1@r{i}"), "timed out after 180 s"))
    return out


def test_verdict_go_needs_no_fall_and_95_percent_tracking():
    assert rp.verdict(_results(20)).go
    v = rp.verdict(_results(19, n_bad_tracking=1))  # 95 %: GO
    assert v.go
    assert v.tracking_share == pytest.approx(0.95)
    v = rp.verdict(_results(18, n_bad_tracking=2))  # 90 %: NO-GO
    assert not v.go
    assert v.not_tracking == ["kp_scale:hi@bad0", "kp_scale:hi@bad1"]
    v = rp.verdict(_results(40, n_fell=1))  # one fall is enough
    assert not v.go
    assert v.falls == ["mass_kg:hi@fwd0"]
    assert v.word == "NO-GO"
    v = rp.verdict(_results(40, n_err=1))  # so is a run that did not complete
    assert not v.go
    assert v.errors == ["corner:1@r0"]
    assert not rp.verdict([]).go


def test_report_md_puts_the_verdict_first_and_names_the_falls():
    res = _results(5, n_bad_tracking=1, n_fell=2)
    md = rp.report_markdown(res, {"policy": "weights/x", "battery": "b.yaml", "wall_s": 12.0})
    first = md.splitlines()[0]
    assert first == "# Preflight: **NO-GO**"
    head = md.split("## Criteria")[0]
    assert "`mass_kg:hi@fwd0`" in head
    assert "`mass_kg:hi@fwd1`" in head
    assert "not tracking: `kp_scale:hi@bad0`" in head
    assert "≤ 0.15 on ≥ 95%" in md
    assert "2 s after the node entered WALKING" in md
    md = rp.report_markdown(_results(3), {"policy": "p"})
    assert md.startswith("# Preflight: **GO**")
    d = rp.report_dict(res, {"policy": "weights/x"})
    assert d["verdict"] == "NO-GO"
    assert d["falls"] == ["mass_kg:hi@fwd0", "mass_kg:hi@fwd1"]
    json.dumps(d)  # plain data
    row = next(s for s in d["scenarios"] if s["name"] == "mass_kg:hi@fwd0")
    assert row["fell"]
    assert row["fall_time_s"] == pytest.approx(5.0, abs=DT)
    assert row["passed"] is False
    assert row["transitions"][1]["to"] == "WALKING"


def test_report_md_warns_of_lockstep_timeouts():
    res = _results(2)
    res[1].bridge["lockstep_timeouts"] = 3
    md = rp.report_markdown(res, {"policy": "p"})
    assert "lockstep timeouts" in md
    assert "`kp_scale:lo@ok1`" in md.split("## Scenarios")[0]
    assert "lockstep timeouts" not in rp.report_markdown(_results(2), {"policy": "p"})


def test_fall_phase_is_the_nodes_mode_when_the_robot_fell():
    r = rp.evaluate_run(meta(), synthetic(fall_at=7.0))
    assert r.fall_phase == "WALKING"
    run = synthetic(fall_at=1.5)
    run.states = run.states[:1]  # never reached WALKING
    r = rp.evaluate_run(meta(), run)
    assert r.fall_phase == "STANDING"
    assert "(1.50 s, standing)" in rp.report_markdown([r], {"policy": "p"})


def test_heatmaps_lay_out_axis_value_by_command():
    res = _results(2, n_bad_tracking=1, n_fell=1)
    maps = {h.axis: h for h in rp.heatmaps(res)}
    kp = maps["kp_scale"]
    assert kp.rows == ["lo (0.6)", "hi (1.5)"]
    assert kp.cols == ["ok0", "ok1", "bad0"]
    assert kp.fell[0] == [False, False, None]
    assert kp.fell[1] == [None, None, False]
    assert kp.error[1][2] == pytest.approx(0.3, abs=1e-6)
    assert maps["mass_kg"].fell == [[True]]


def test_worst_run_is_the_earliest_fall_else_the_worst_tracking():
    res = _results(2, n_bad_tracking=1)
    assert rp.worst_run(res).name == "kp_scale:hi@bad0"
    res.append(rp.evaluate_run(meta("mass_kg:lo@x"), synthetic(fall_at=8.0)))
    res.append(rp.evaluate_run(meta("mass_kg:hi@y"), synthetic(fall_at=4.0)))
    assert rp.worst_run(res).name == "mass_kg:hi@y"


def test_figures_render_from_synthetic_results(tmp_path):
    from reemc_tools.preflight import plots

    res = _results(2, n_bad_tracking=1, n_fell=1)
    made = plots.save_all(rp.heatmaps(res), tmp_path)
    assert {p for _, p in made} == {"heatmap_kp_scale.png", "heatmap_mass_kg.png"}
    run = synthetic(fall_at=5.0)
    plots.tracking_png(res[-1], run, tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_run_dir_names_are_plain():
    assert cli.run_dir_name("mass_kg:hi@fwd1.0") == "mass_kg-hi__fwd1.0"
    assert cli.run_dir_name("a b/c") == "a_b_c"


def test_an_interrupt_while_writing_the_report_says_how_to_write_it_again(
    tmp_path, capsys, monkeypatch
):
    path = _write(tmp_path, "scenarios:\n" + GOOD)
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)

    def interrupted(*_a: object, **_k: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "write_report", interrupted)
    argv = ["--battery", str(path), "--policy", str(TRAINED_POLICY), "--out", str(out)]
    assert cli.main([*argv, "--rebuild"]) == 130
    err = capsys.readouterr().err
    assert "interrupted while writing the report" in err
    assert f"--rebuild --out {out}" in err
