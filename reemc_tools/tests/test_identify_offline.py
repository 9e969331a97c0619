"""The identification without DDS: synthetic recordings from the bridge's own `Sim`."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from sim_bridge.variant import Variant

from reemc_tools.identify import segments
from reemc_tools.identify.cli import main
from reemc_tools.identify.mount_fit import RestSegment, SoleKinematics, fit_mount, rpy_matrix, rz
from reemc_tools.identify.recording import IdentifyError, StateSample
from reemc_tools.identify.replay import Replay, ServoParams, windows_over
from reemc_tools.identify.synthetic import record, write_bag


def test_replay_plays_the_bridges_robot_exactly() -> None:
    """The replay with the variant's own values reproduces the bridge's joint trajectory (no
    noise), at a latency between physics steps too; the nominal model does not."""
    v = Variant(name="t", kp_scale=0.7, kd_scale=1.3, latency_periods=1.5)
    r = record(v, excite_s=6.0)
    rp = Replay(r.joints, r.commands, r.joint_names, windows_over(r.joints.t, 1.0, 7.0, 3.0, 0.6))
    truth, nominal, off = rp.simulate(
        [ServoParams(0.03, 0.7, 1.3), ServoParams(), ServoParams(0.0325, 0.7, 1.3)]
    )
    meas = rp.measured()
    assert np.sqrt(np.mean((truth - meas) ** 2)) < 1e-5
    assert np.sqrt(np.mean((nominal - meas) ** 2)) > 1e-3
    # half a physics step later sits between the steps' costs: continuous in latency
    e_off = np.sqrt(np.mean((off - meas) ** 2))
    assert 1e-5 < e_off < np.sqrt(np.mean((nominal - meas) ** 2))


def test_identify_finds_the_variant(tmp_path: Path) -> None:
    """Harness bag + standing bag → latency, kp, kd and the IMU mount within the tolerances."""
    v = Variant(
        name="t",
        kp_scale=0.9,
        kd_scale=1.2,
        latency_periods=1.0,
        imu_rpy_deg=(2.0, -1.5, 0.0),
        noise_scale=0.5,
        payload_kg=8.0,
    )
    write_bag(record(v, harness=True, excite_s=12.0), tmp_path / "harness")
    write_bag(record(v, harness=False, excite_s=0.0, rest_s=8.0, after_s=0.0), tmp_path / "stand")
    out = tmp_path / "out"
    assert main([str(tmp_path / "harness"), str(tmp_path / "stand"), "--out", str(out)]) == 0
    ident = json.loads((out / "identification.json").read_text())
    assert abs(ident["latency_s"] - 0.020) <= 0.005
    assert abs(ident["kp_scale"] / 0.9 - 1) <= 0.10
    assert abs(ident["kd_scale"] / 1.2 - 1) <= 0.10
    assert abs(ident["imu_rpy_deg"][0] - 2.0) <= 0.3
    assert abs(ident["imu_rpy_deg"][1] + 1.5) <= 0.3
    assert ident["imu_rpy_deg"][2] is None
    for k in ("latency_sigma_s", "kp_scale_sigma", "kd_scale_sigma", "imu_sigma_deg"):
        assert ident[k] is not None
    text = (out / "report.md").read_text()
    assert "Inside the box" in text
    assert "joints_fit.png" in text
    assert (out / "joints_fit.png").stat().st_size > 10_000


def test_mount_fit_separates_a_floor_slope_from_the_mount() -> None:
    """Two rests 180 deg apart on a sloped floor: the slope (world) and the mount (body)
    come apart; one rest alone reads the slope as mount error, and says so."""
    kin = SoleKinematics(_names())
    q = _default_pose()
    left, _ = kin.soles_in_base(q)
    mount = rpy_matrix(math.radians(1.2), math.radians(-0.8), 0.0)
    floor = rpy_matrix(math.radians(1.5), math.radians(1.0), 0.0)
    segs = []
    for h in (0.3, 0.3 + math.pi):
        base = floor @ rz(h) @ left.T  # soles flat on the floor, heading h
        imu = Rotation.from_matrix(base @ mount).as_quat()
        quat = np.tile([imu[3], imu[0], imu[1], imu[2]], (50, 1))
        segs.append(RestSegment(0.0, 5.0, np.tile(q, (50, 1)), quat, label=f"h={h:.1f}"))
    both = fit_mount(segs, kin)
    assert abs(both.roll_deg - 1.2) < 0.01
    assert abs(both.pitch_deg + 0.8) < 0.01
    assert both.floor_roll_deg is not None
    assert "separated" in both.method
    one = fit_mount(segs[:1], kin)
    assert "level floor assumed" in one.method
    assert abs(one.roll_deg - 1.2) > 0.5  # the slope leaks into the mount


def _names() -> tuple[str, ...]:
    return record(Variant(), excite_s=0.0, rest_s=0.04, after_s=0.0).joint_names


def _default_pose() -> np.ndarray:
    return record(Variant(), excite_s=0.0, rest_s=0.04, after_s=0.0).joints.q[0]


@pytest.fixture(scope="module")
def short() -> object:
    return record(Variant(name="s"), harness=True, excite_s=5.0, rest_s=0.5, after_s=0.3)


def _bad(rec: object, tmp: Path, drop: tuple[str, ...] = ()) -> str:
    write_bag(rec, tmp / "bag", drop=drop)  # type: ignore[arg-type]
    out = tmp / "out"
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main([str(tmp / "bag"), "--out", str(out)])
    assert rc == 2
    assert not out.exists(), "nothing is written on bad input"
    return err.getvalue()


def test_bad_input_no_joint_commands(tmp_path: Path, short: object) -> None:
    assert "/joint_commands" in _bad(short, tmp_path, drop=("/joint_commands",))


def test_bad_input_no_excitation(tmp_path: Path, short: object) -> None:
    rec = dataclasses.replace(
        short,  # type: ignore[type-var]
        states=tuple(dataclasses.replace(s, excitation={"state": "idle"}) for s in short.states),  # type: ignore[attr-defined]
    )
    assert "no excitation" in _bad(rec, tmp_path)


def test_bad_input_walking(tmp_path: Path, short: object) -> None:
    st = list(short.states)  # type: ignore[attr-defined]
    st[-3] = dataclasses.replace(st[-3], mode="WALKING", excitation={"state": "done"})
    rec = dataclasses.replace(short, states=tuple(st))  # type: ignore[type-var]
    assert "WALKING" in _bad(rec, tmp_path)


def test_bad_input_fall(tmp_path: Path, short: object) -> None:
    st = list(short.states)  # type: ignore[attr-defined]
    st[100] = StateSample(st[100].log_t, "DAMPING", {"state": "aborted"}, "fall")
    rec = dataclasses.replace(short, states=tuple(st[:101]))  # type: ignore[type-var]
    assert "fell" in _bad(rec, tmp_path)


def test_bad_input_too_short(tmp_path: Path) -> None:
    rec = record(Variant(name="s"), harness=True, excite_s=2.0, rest_s=0.3, after_s=0.3)
    msg = _bad(rec, tmp_path)
    assert "too short" in msg
    assert str(segments.MIN_EXCITATION_S) in msg


def test_bad_input_non_finite(tmp_path: Path, short: object) -> None:
    q = short.joints.q.copy()  # type: ignore[attr-defined]
    q[120, 3] = np.nan
    rec = dataclasses.replace(short, joints=dataclasses.replace(short.joints, q=q))  # type: ignore[type-var,attr-defined]
    assert "non-finite" in _bad(rec, tmp_path)


def test_bad_input_no_bag_and_existing_out(tmp_path: Path) -> None:
    assert main([str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    (tmp_path / "o").mkdir()
    with pytest.raises(SystemExit):
        main(["--out"])
    assert main([str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2


def test_excitation_interval_errors_name_the_abort() -> None:
    rec = record(Variant(name="s"), harness=True, excite_s=5.0, rest_s=0.5, after_s=0.3)
    st = list(rec.states)
    st[60] = StateSample(st[60].log_t, "DAMPING", {"state": "aborted"}, "stale_joints")
    rec = dataclasses.replace(rec, states=tuple(st[:61]))
    with pytest.raises(IdentifyError, match="did not complete"):
        segments.excitations(rec, None)


def test_sim_bad_arguments_are_named_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`--sim` judges its arguments before any namespace, process or DDS participant exists:
    exit 2, the message names what, nothing written."""
    good = tmp_path / "v.yaml"
    good.write_text("name: v\nkp_scale: 1.1\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: b\nkp_scale: -1\n")
    out = tmp_path / "out"
    for args, word in [
        (["--sim", "--out", str(out)], "--variant"),
        (["--sim", "--variant", str(tmp_path / "none.yaml"), "--out", str(out)], "no such file"),
        (["--sim", "--variant", str(bad), "--out", str(out)], "kp_scale"),
        (["--sim", str(tmp_path), "--variant", str(good), "--out", str(out)], "no BAG"),
        (["--sim", "--variant", str(good), "--excite-s", "1", "--out", str(out)], "excite-s"),
        (["--sim", "--variant", str(good), "--policy", str(tmp_path), "--out", str(out)], "policy"),
        (["--sim", "--variant", str(good), "--out", str(tmp_path)], "exists"),
        ([str(tmp_path), "--variant", str(good), "--out", str(out)], "--variant is for --sim"),
    ]:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert word in err, (args, err)
    assert not out.exists()
