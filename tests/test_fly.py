"""``hoverfly fly`` and the onboard stack (runtime/onboard.py, commands/fly.py): a short mission meets loose
bounds, the CLI writes its run folder, a delayed correction moves the present estimate as re-propagation
predicts while the controller keeps its rate, and the stack's parts (attitude smoothing, configs)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hoverfly.cli import app
from hoverfly.config import build_config, preset_config
from hoverfly.control.reference import PathReference, PathReferenceConfig
from hoverfly.messages import AttitudeSample, Command, ImuSample, LaserScan
from hoverfly.pipelines.fly import default_model, run_fly
from hoverfly.runtime.onboard import (
    AttitudeSmoother,
    OnboardConfig,
    OnboardStack,
)
from hoverfly.sim.simulate import simulate_flight
from hoverfly.validation import ConfigError
from hoverfly.world.builtin import builtin_world

ROOM = builtin_world("room")
CFG = preset_config("flight")
METRIC_KEYS = (
    "duration_s",
    "distance_m",
    "pos_error_mean_m",
    "pos_error_max_m",
    "vel_error_mean_mps",
    "vel_error_std_mps",
    "nees_fraction_in_bounds",
    "collisions",
    "reached_waypoints",
    "realtime_factor",
)


def test_a_short_mission_in_room_meets_loose_bounds(tmp_path: Path) -> None:
    m = run_fly(ROOM, tmp_path, CFG, seed=7, duration_s=9.0, quiet=True)
    print({k: m[k] for k in (*METRIC_KEYS, "nees_mean", "keyframes", "poses_gated")})
    assert m["ended"] == "complete" and m["collisions"] == 0
    assert m["duration_s"] == pytest.approx(9.0, abs=0.02) and m["distance_m"] > 2.0
    assert m["pos_error_mean_m"] < 0.03 and m["vel_error_mean_mps"] < 0.03
    assert m["nees_fraction_in_bounds"] > 0.7
    assert m["scan_matches_ok"] >= 0.95 * m["scans"] and m["poses_gated"] < 0.1 * m["scans"]
    assert m["commands"] == round(9.0 * CFG.sim.mocap.rate_hz) + 1


def test_the_cli_writes_the_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["fly", "--world", "room", "--duration", "5", "--seed", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    for name in ("metrics.json", "estimate.tum", "truth.tum", "estimate_vs_truth.png", "config.yaml", "flight.log.gz"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    m = json.loads((out / "metrics.json").read_text())
    assert all(k in m and m[k] is not None for k in METRIC_KEYS), sorted(set(METRIC_KEYS) - set(m))
    assert m["duration_s"] == pytest.approx(5.0, abs=0.02) and m["collisions"] == 0
    assert json.loads(r.stdout.splitlines()[0])["duration_s"] == m["duration_s"]
    # The config written is the one flown: the scan matcher with its flight settings.
    text = (out / "config.yaml").read_text()
    assert "keyframe_min_inlier_fraction: 0.8" in text and "window_xy_m: 0.05" in text
    bad = CliRunner().invoke(app, ["fly", "--controller", "pid", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "onboard.controller = 'pid': must be one of ['lqr', 'proportional']" in bad.output


class _Tap:
    """Forwards every sensor message and control tick to a stack and records them in order; at ``at_s`` it
    applies a correction of ``shift_m`` to the filter's own laser pose at ``stamp_s`` (read when the clock
    passed it), as a SLAM result arriving late would."""

    def __init__(self, stack: OnboardStack, stamp_s: float, at_s: float, shift_m: float) -> None:
        self.stack = stack
        self.events: list[tuple[str, object]] = []
        self.stamp_s, self.at_s, self.shift_m = stamp_s, at_s, shift_m
        self.corr: tuple[float, np.ndarray] | None = None
        self.before: np.ndarray | None = None
        self.result = None
        self.ticks: list[float] = []

    def on_imu(self, s: ImuSample) -> None:
        self.events.append(("imu", s))
        self.stack.on_imu(s)
        ekf = self.stack.estimator.ekf
        if self.corr is None and ekf.stamp_s >= self.stamp_s - 1e-9:
            self.corr = (ekf.stamp_s, ekf.laser_pose_xyt() + np.array([self.shift_m, 0.0, 0.0]))

    def on_attitude(self, a: AttitudeSample) -> None:
        self.events.append(("att", a))
        self.stack.on_attitude(a)

    def on_scan(self, s: LaserScan) -> None:
        self.events.append(("scan", s))
        self.stack.on_scan(s)

    def command(self, t: float) -> Command:
        if self.result is None and t >= self.at_s - 1e-9:
            assert self.corr is not None
            self.before = self.stack.estimator.estimate().position_m
            self.result = self.stack.correction(self.corr[0], self.corr[1], np.diag([0.01**2, 0.01**2, 0.002**2]))
        self.events.append(("cmd", t))
        self.ticks.append(t)
        return self.stack.command(t)


def _stack(onboard: OnboardConfig) -> tuple[OnboardStack, tuple[float, float, float, float]]:
    s = ROOM.start_xyz_yaw
    assert s is not None
    wp = np.array([[s[0], s[1], 1.0], [s[0] + 1.5, s[1] + 0.5, 1.0], [s[0] + 1.0, s[1] - 1.0, 1.0]])
    ref = PathReference(wp, PathReferenceConfig(cruise_speed_mps=0.5), yaw0_rad=s[3])
    start = (s[0], s[1], 1.0, s[3])
    return OnboardStack(CFG, default_model(), ref, start, 0.0, onboard), start


def test_a_correction_two_seconds_late_moves_the_present_as_re_propagation_predicts() -> None:
    # The matcher centres its search on its own constant-velocity prediction here, and places keyframes at
    # its matches, so that its poses do not depend on the filter: a stack that has the correction on time
    # then gets the very same measurements, and re-propagation must give it the same estimate to round-off.
    onboard = dataclasses.replace(CFG.onboard, use_ekf_prediction=False, fuse_keyframes=False)
    stack, start = _stack(onboard)
    # 2.01 s: between two scans' stamps (every 25 ms from 0), so no measurement shares the correction's stamp
    # (inputs with equal stamps keep their arrival order, which differs between late and on time).
    tap = _Tap(stack, stamp_s=2.01, at_s=4.0, shift_m=0.05)
    res = simulate_flight(ROOM, CFG.sim, None, 5.0, 3, start, onboard=tap)
    r = tap.result
    assert r is not None and r.accepted and r.replayed_inputs > 700
    assert res.collision is None
    # The present moved by the correction's 5 cm (it was a translation at 2.0 s, carried to 4.0 s).
    assert tap.before is not None
    after = stack.log.position_m[round(4.0 * CFG.sim.mocap.rate_hz)]
    np.testing.assert_allclose(after[:2] - tap.before[:2], [0.05, 0.0], atol=0.004)
    np.testing.assert_allclose(r.shift_xyt, [0.05, 0.0, 0.0], atol=0.004)
    # The controller issued a command at every control tick, the one with the correction included.
    assert stack.counters.commands == res.mocap_samples == len(tap.ticks)
    assert np.allclose(np.diff(tap.ticks), 1.0 / CFG.sim.mocap.rate_hz, atol=1e-6)
    # Re-propagation predicts: a stack fed the same sensors that had the correction on time holds the same
    # estimate at 4.0 s.
    on_time, _ = _stack(onboard)
    assert tap.corr is not None
    done = False
    for kind, item in tap.events:
        t_event = float(item) if kind == "cmd" else getattr(item, "stamp_s", -math.inf) if kind != "scan" else -math.inf
        if not done and t_event > tap.corr[0] + 1e-9:
            # On time: after every input stamped at or before the correction's stamp, as the history puts it.
            ok = on_time.correction(tap.corr[0], tap.corr[1], np.diag([0.01**2, 0.01**2, 0.002**2]))
            assert ok.accepted and ok.replayed_inputs == 0
            done = True
        if kind == "imu":
            on_time.on_imu(item)  # type: ignore[arg-type]
        elif kind == "att":
            on_time.on_attitude(item)  # type: ignore[arg-type]
        elif kind == "scan":
            on_time.on_scan(item)  # type: ignore[arg-type]
        else:
            on_time.command(float(item))  # type: ignore[arg-type]
            if abs(float(item) - 4.0) < 1e-9:
                k = len(on_time.log.t_s) - 1
                np.testing.assert_allclose(on_time.log.position_m[-1], stack.log.position_m[k], rtol=0.0, atol=1e-9)
                np.testing.assert_allclose(on_time.log.cov_posvel[-1], stack.log.cov_posvel[k], rtol=0.0, atol=1e-12)
    assert done


def test_the_attitude_smoother_averages_the_sample_noise_and_follows_the_gyro() -> None:
    rng = np.random.default_rng(1)
    sm = AttitudeSmoother(0.1)
    assert sm.at(0.0) == (0.0, 0.0)
    errs = []
    for k in range(1, 2001):
        t = 0.005 * k
        roll = 0.2 * math.sin(2.0 * t)
        # Level pitch, roll changing: body rate p = d roll / dt.
        sm.imu(ImuSample(t, np.array([0.0, 0.0, 9.81]), np.array([0.4 * math.cos(2.0 * t), 0.0, 0.0])))
        if k % 2 == 0:
            sm.attitude(AttitudeSample(t, roll + 0.003 * rng.standard_normal(), 0.003 * rng.standard_normal()))
        if k > 200:
            errs.append(sm.at(t)[0] - roll)
    sd = float(np.std(errs))
    assert sd < 0.3 * 0.003 and abs(float(np.mean(errs))) < 0.001
    # The first sample is taken as it is; lookups return the value at or before the stamp.
    sm2 = AttitudeSmoother(0.1)
    sm2.attitude(AttitudeSample(1.0, 0.1, -0.2))
    assert sm2.at(1.0) == (0.1, -0.2) and sm2.at(0.5) == (0.1, -0.2)
    with pytest.raises(ValueError, match=r"AttitudeSmoother: time_constant_s = -1.0: must be >= 0"):
        AttitudeSmoother(-1.0)


def test_the_flight_settings_and_their_validation() -> None:
    # The flight preset: a narrow window around the EKF's prediction, keyframes for overlap only.
    mc, oc, ec = CFG.onboard.match, CFG.onboard.odometry, CFG.onboard.ekf
    assert mc.window_xy_m == 0.05 and oc.keyframe_min_inlier_fraction == 0.8
    assert ec.laser_offset_body_m == CFG.sim.laser.offset_body_m and ec.pose_covariance_scale < 1.0
    assert ec.odom_bias_std_m > 0.0 and ec.odom_keyframe_std_rad > 0.0
    # A user file over the preset changes one value and keeps the rest.
    over = build_config("flight", overrides={"onboard.match.range_max_m": 20.0})
    assert over.onboard.match.range_max_m == 20.0 and over.onboard.match.window_xy_m == 0.05
    with pytest.raises(
        ConfigError, match=r"OnboardConfig.controller = 'pid': must be one of \['lqr', 'proportional'\]"
    ):
        OnboardConfig(controller="pid")
    with pytest.raises(ConfigError, match=r"command line: onboard.controller = 'pid': must be one of"):
        build_config("flight", overrides={"onboard.controller": "pid"})
