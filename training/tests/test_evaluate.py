"""The evaluator's measurements, verdicts and README summary, on constructed traces and reports,
and one quick evaluation of the untrained policy from its exported files."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest

from reemc_train import evaluate as ev

REPO = Path(__file__).resolve().parents[2]


def trace(n: int = 200, dt: float = 0.02, vx: float = 0.45, cmd_vx: float = 0.5) -> ev.Trace:
    tr = ev.Trace()
    for k in range(n):
        t = k * dt
        tr.t.append(t)
        tr.cmd.append([cmd_vx, 0.0, 0.0])
        # first second: standing still (the settling time is excluded from `err_*`)
        v = vx if t >= ev.SETTLE_S else 0.0
        tr.vel.append([v, 0.0, 0.0])
        tr.base.append([vx * max(t - ev.SETTLE_S, 0.0), 0.0, 0.8])
        left_down = (k // 25) % 2 == 0
        tr.contact.append([left_down, True])
        tr.stance.append([True, True])
        tr.foot_speed.append([0.0, 0.3])
        tr.contact_slip.append([0.0, 0.1])
    return tr


def test_summary_measures_errors_contact_slip_and_drift() -> None:
    s = ev.summarize(trace())
    assert s["err_vx"] == pytest.approx(0.05) and s["err_vy"] == 0.0
    # the full-run error includes the 2 s standing start
    assert s["err_vx_full"] == pytest.approx((0.5 * 100 + 0.05 * 100) / 200)
    assert s["mean_vx"] == pytest.approx(0.45)
    assert s["contact_match_left"] == pytest.approx(0.5) and s["contact_match_right"] == 1.0
    # the left foot leaves the floor twice in the judged 2 s (every second, for half a second)
    assert (s["liftoffs_left"], s["liftoffs_right"]) == (2, 0)
    assert s["contact_share_left"] == pytest.approx(0.5) and s["contact_share_right"] == 1.0
    # slip is measured at the contact points, only for feet in contact
    assert s["stance_slip_m_s"] == pytest.approx(0.1 * 100 / 150)
    assert s["stance_site_speed_m_s"] == pytest.approx(0.3 * 100 / 150)
    assert s["drift_xy_m"] == pytest.approx(0.45 * (199 * 0.02 - ev.SETTLE_S))
    assert s["max_excursion_xy_m"] == pytest.approx(s["drift_xy_m"])
    assert s["base_height_mean"] == pytest.approx(0.8)
    # the grid judges the whole run: 2 s of standing at a 0.5 m/s command cost 0.05 of the mean
    assert not ev.grid_pass(s)
    assert ev.grid_pass(ev.summarize(trace(cmd_vx=0.0, vx=0.0)))
    assert not ev.grid_pass(ev.summarize(trace(cmd_vx=0.0, vx=0.3)))  # 0.15 m/s over 4 s


def test_standing_excursion_counts_a_walk_away_and_back() -> None:
    tr = trace(cmd_vx=0.0, vx=0.0)
    for k, b in enumerate(tr.base):
        b[0] = 0.3 * math.sin(math.pi * k / (len(tr.base) - 1))  # out 0.3 m and back
    s = ev.summarize(tr)
    assert s["drift_xy_m"] < 0.01 and s["max_excursion_xy_m"] == pytest.approx(0.3, abs=1e-3)
    rep = report()
    for part in ("dr_off", "dr_on"):
        rep[part]["standing"] = dict(s, command=[0.0, 0.0, 0.0])
    missed = [c for c, _, ok in ev.verdicts(rep) if not ok]
    assert len(missed) == 2 and all("standing" in c for c in missed)


def report(drift: float = 0.1, falls: int = 0, slip: float = 0.05) -> dict:
    """A report of 20 grid commands that meets every target unless told otherwise."""
    row = dict(
        ev.summarize(trace()),
        err_vx_full=0.05,
        stance_slip_m_s=slip,
        contact_match_left=0.9,
        contact_match_right=0.9,
    )
    stand = dict(row, command=[0.0, 0.0, 0.0], drift_xy_m=drift, max_excursion_xy_m=drift)
    fwd = dict(row, command=[1.0, 0.0, 0.0], err_vx_full=0.08)
    rows = [fwd, stand] + [dict(row) for _ in range(18)]
    for i in range(falls):
        rows[2 + i] = dict(row, fell=True, fall_time_s=1.0)
    part = {
        "grid": rows,
        "no_fall_share": sum(not r["fell"] for r in rows) / len(rows),
        "tracking_pass_share": sum(ev.grid_pass(r) for r in rows) / len(rows),
        "forward_1ms": fwd,
        "standing": stand,
        "push_50N_0.2s": {"trials": [{}] * 20, "survival_share": 0.8},
    }
    return {"dr_off": part, "dr_on": copy.deepcopy(part)}


def test_verdicts_apply_the_issue_thresholds() -> None:
    v = {c: ok for c, _, ok in ev.verdicts(report())}
    assert len(v) == 16 and all(v.values())
    # sliding feet miss the gait criterion
    missed = [c for c, _, ok in ev.verdicts(report(slip=0.15)) if not ok]
    assert len(missed) == 2 and all("slip" in c for c in missed)
    # one fall in 20 commands is 95 %: still met; tracking 19/20 passes too
    v = {c: ok for c, _, ok in ev.verdicts(report(falls=1))}
    assert all(v.values())
    # two falls (90 %) and 0.2 m of standing drift miss, DR off and on; 18/20 still tracks
    v = {c: ok for c, _, ok in ev.verdicts(report(drift=0.2, falls=2))}
    missed = sorted(c for c, ok in v.items() if not ok)
    assert len(missed) == 4
    assert all("standing" in c or "without a fall" in c for c in missed)


def test_summary_block_in_a_readme_is_replaced_from_the_report(tmp_path: Path) -> None:
    policy = REPO / "weights" / "random_init"
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{ev.SUMMARY_START}\nold numbers\n{ev.SUMMARY_END}\n\nrest\n")
    ev.write_summary_into(readme, policy, report(drift=0.3))
    text = readme.read_text()
    assert text.startswith("# title\n") and text.endswith("\n\nrest\n")
    assert "old numbers" not in text and "meets 14 of 16 targets" in text
    assert "0.300 m" in text  # the missed standing figure is quoted from the report
    ev.write_summary_into(readme, policy, report())  # idempotent: the block is found again
    assert readme.read_text().count(ev.SUMMARY_START) == 1
    assert "all of them" in readme.read_text()
    (tmp_path / "bare.md").write_text("# no block\n")
    with pytest.raises(SystemExit, match="policy-summary"):
        ev.write_summary_into(tmp_path / "bare.md", policy, report())


def test_quick_evaluation_of_the_untrained_policy_does_not_pass(tmp_path: Path) -> None:
    """From the exported files only: an untrained policy (it stands on the servos' default pose)
    must not pass as walking."""
    rep = ev.evaluate(REPO / "weights" / "random_init", tmp_path, quick=True, pictures=False)
    assert json.loads((tmp_path / "report.json").read_text()) == rep
    for key in ("dr_off", "dr_on"):
        assert len(rep[key]["grid"]) == 3
        assert rep[key]["forward_1ms"]["command"] == [1.0, 0.0, 0.0]
        assert len(rep[key]["push_50N_0.2s"]["trials"]) == 6
        fwd = rep[key]["forward_1ms"]
        assert fwd["err_vx"] > 0.5 and fwd["mean_vx"] < 0.5  # it does not walk
    verdict = {c: ok for c, _, ok in ev.verdicts(rep)}
    assert not verdict["DR off: 1.0 m/s forward, mean vx error <= 0.15 m/s over 20 s, no fall"]
    assert not verdict["DR on: 1.0 m/s forward, mean vx error <= 0.15 m/s over 20 s, no fall"]


def test_contact_slip_is_the_sole_speed_at_the_contact_points() -> None:
    import mujoco

    e = ev.Evaluator(REPO / "weights" / "random_init")
    m = e.robot.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "stand"))
    mujoco.mj_forward(m, d)
    assert d.ncon > 0
    assert e.contact_slip(m, d) == pytest.approx([0.0, 0.0], abs=1e-9)  # standing still
    d.qvel[0:2] = (0.3, 0.4)  # the whole robot sliding at 0.5 m/s
    mujoco.mj_forward(m, d)
    assert e.contact_slip(m, d) == pytest.approx([0.5, 0.5], rel=1e-6)
    # turning on the spot about the base: the soles slide, each at its distance from the axis
    d.qvel[:] = 0.0
    d.qvel[5] = 1.0
    mujoco.mj_forward(m, d)
    slip = e.contact_slip(m, d)
    assert all(0.05 < v < 0.3 for v in slip)


def test_compare_reads_arms_from_their_reports(tmp_path: Path) -> None:
    """The A/B table comes from the evaluator's own files (v1's, shipped in the repository)."""
    from reemc_train.evaluate import compare

    v1 = Path(__file__).resolve().parents[2] / "weights" / "reemc_walk_v1" / "eval"
    out = tmp_path / "ab.md"
    compare.main([f"v1={v1}", f"again={v1}", "--out", str(out), "--baseline", str(v1)])
    rows = json.loads(out.with_suffix(".json").read_text())
    box = json.loads((v1 / "box_report.json").read_text())["box"]
    assert [r["arm"] for r in rows] == ["v1", "again"]
    assert rows[0]["box_falls"] == box["falls"] and rows[0]["box_runs"] == box["runs"]
    assert rows[0]["targets"] == 16 and rows[0]["targets_met"] == 16
    assert f"| v1 | {box['runs'] - box['falls']} / {box['runs']} |" in out.read_text()
    assert rows[0]["dr_on_mirror"]["pairs"] == 16  # 4 speeds x 4 mirrored (vy, yaw) pairs
    assert (rows[0]["release_met"], rows[0]["release"]) == (3, 3)  # v1 against itself
    assert rows[0]["dr_off_vx_at_05ms"] == pytest.approx(0.530, abs=5e-4)


def test_policy_readme_states_the_terminations_and_release_targets(tmp_path: Path) -> None:
    """The README takes the fall thresholds from the policy's own provenance, and with a
    comparison lists issue 22's release targets against it."""
    import shutil

    from reemc_train.evaluate.report import write_readme

    v1 = REPO / "weights" / "reemc_walk_v1"
    pol = tmp_path / "pol"
    shutil.copytree(v1, pol)
    prov = json.loads((pol / "provenance.json").read_text())
    prov["env_config"]["min_feet_distance"] = 0.123
    prov["env_config"]["dr"]["kp_scale"] = [0.5499999999999999, 1.6]
    prov["changes"].append(dict(prov["changes"][-1]))  # logged twice (both arms of an A/B)
    (pol / "provenance.json").write_text(json.dumps(prov))
    rep = json.loads((pol / "eval" / "report.json").read_text())
    write_readme(pol, rep, pol / "eval", v1 / "eval")
    text = (pol / "README.md").read_text()
    assert "soles closer than 0.123 m sideways" in text
    assert "kp x[0.55, 1.6]" in text
    last = prov["changes"][-1]
    assert text.count(f"| {last['at_env_steps']:,} |") == sum(
        c["at_env_steps"] == last["at_env_steps"] for c in prov["changes"][:-1]
    )
    assert "| DR off: 0.5 m/s forward, mean vx within 0.05 m/s, no fall | 0.530 m/s" in text
    assert "grid tracking share >= the baseline's 91.7% | 91.7% | met |" in text

    # --baseline, not --compare, is what the release targets are judged against when given
    better = tmp_path / "better"
    better.mkdir()
    brep = json.loads(json.dumps(rep))
    brep["dr_off"]["tracking_pass_share"] = 1.0
    (better / "report.json").write_text(json.dumps(brep))
    write_readme(pol, rep, pol / "eval", None, better)
    text = (pol / "README.md").read_text()
    assert "grid tracking share >= the baseline's 100.0% | 91.7% | **missed** |\n" in text
    write_readme(pol, rep, pol / "eval", v1 / "eval", better)
    assert "the baseline's 100.0% | 91.7% | **missed** | – |" in (pol / "README.md").read_text()


def test_release_targets_judge_speed_and_tracking_against_the_baseline() -> None:
    """Issue 22: a successor's forward speed within 0.05 m/s at 1.0 and 0.5 m/s (DR off), and
    grid tracking no worse than the policy it replaces."""
    v1 = json.loads((REPO / "weights" / "reemc_walk_v1" / "eval" / "report.json").read_text())
    assert all(ok for _, _, ok in ev.release_verdicts(v1, v1))
    rep = copy.deepcopy(v1)
    part = rep["dr_off"]
    half = next(r for r in part["grid"] if r["command"] == [0.5, 0.0, 0.0])
    half["mean_vx"] = 0.555  # 0.055 over
    part["tracking_pass_share"] -= 1 / len(part["grid"])
    part["forward_1ms"]["mean_vx"] = 1.049  # within, but it fell
    part["forward_1ms"]["fell"] = True
    got = {c: (shown, ok) for c, shown, ok in ev.release_verdicts(rep, v1)}
    assert len(got) == 3 and not any(ok for _, ok in got.values())
    half_c = next(c for c in got if "0.5 m/s" in c)
    assert got[half_c][0].startswith("0.555 m/s")
    assert any("91.7%" in c for c in got)  # the baseline's own figure, in the criterion
    part["forward_1ms"]["fell"] = False
    half["mean_vx"] = 0.549
    met = [c for c, _, ok in ev.release_verdicts(rep, v1) if ok]
    assert len(met) == 2 and not any("tracking" in c for c in met)


def test_one_sided_pairs_a_command_with_its_mirror() -> None:
    from reemc_train.evaluate.compare import one_sided

    def row(cmd, err):
        return {
            "command": cmd,
            "fell": False,
            "err_vx_full": 0.02,
            "err_vy_full": err,
            "err_yaw_full": 0.03,
        }

    grid = [
        row([0.0, 0.0, 0.0], 0.01),  # its own mirror
        row([0.5, 0.3, 0.5], 0.05),
        row([0.5, -0.3, -0.5], 0.15),  # fails where its mirror passes
        row([0.5, 0.0, 0.5], 0.06),
        row([0.5, 0.0, -0.5], 0.04),
        row([1.0, 0.3, 0.0], 0.05),  # no mirror on this grid
    ]
    m = one_sided(grid)
    assert m["pairs"] == 2 and m["one_sided"] == [[0.5, -0.3, -0.5]]
    assert m["mean_gap"] == pytest.approx((0.10 + 0.02) / 2)


def test_dr_on_plays_the_policy_s_own_draw() -> None:
    """ "DR on" is the draw the policy trained on, per episode: for a policy trained on the
    box-shaped mixture, latency, IMU mount and noise sit at the scenario its physics variant
    followed (within the per-episode jitter), not each drawn across its whole range; v1's
    independent draw keeps its uniform latency."""
    import dataclasses

    import jax.numpy as jnp
    import numpy as np

    from reemc_train import box_draw, mdp

    e = ev.Evaluator(REPO / "weights" / "random_init")
    e.cfg = dataclasses.replace(e.cfg, dr=mdp.BOX_MIXTURE_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S)
    rg = box_draw.training_ranges(mdp.BOX_MIXTURE_DR, e.robot.mass)
    j = box_draw.JOINT_JITTER
    nominal = 0
    for seed in range(24):
        draw = e.run((0.0, 0.0, 0.0), 0.04, dr=True, seed=seed).draw
        p = np.asarray(draw["scenario"])
        nominal += int(np.all(np.abs(p) <= box_draw.NOMINAL_REACH))
        for axis, key in (
            ("latency_periods", "latency_substeps"),
            ("noise_scale", "noise_scale"),
            ("imu_roll_deg", "imu_roll_deg"),
            ("imu_pitch_deg", "imu_pitch_deg"),
        ):
            k = box_draw.IDX[axis]
            ends = sorted(
                float(box_draw.value(rg, jnp.asarray(x), axis))
                for x in np.clip((p[k] - j, p[k] + j), -1, 1)
            )
            slack = 1.0 if axis == "latency_periods" else 1e-3  # latency is floored
            assert ends[0] - slack <= draw[key] <= ends[1] + 1e-3, (seed, axis, p[k], draw)
    assert 0 < nominal < 24  # the mixture's nominal share shows, and not only it
    # v1's draw: no scenario, latency uniform over its range
    v1 = ev.Evaluator(REPO / "weights" / "random_init")
    lo, hi = v1.cfg.dr.latency_substeps
    lats = [v1.run((0.0, 0.0, 0.0), 0.04, dr=True, seed=s).draw for s in range(24)]
    assert {d["latency_substeps"] for d in lats} == set(range(lo, hi + 1))
    assert all(d["scenario"] == [0.0] * len(box_draw.AXES) for d in lats)


def test_falls_are_judged_alike_whatever_the_training_ended_episodes_on() -> None:
    # v1 trained with the sideways distance alone ending an episode; the evaluator judges every
    # policy's feet crossed only while the soles overlap fore-aft
    v1 = REPO / "weights" / "reemc_walk_v1"
    trained = json.loads((v1 / "provenance.json").read_text())["env_config"]
    assert not trained.get("feet_cross_needs_overlap", False)
    assert ev.Evaluator(v1).cfg.feet_cross_needs_overlap
