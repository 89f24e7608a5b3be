"""``import apm`` against the ``apm`` command line: the same replies, the same
messages, the same metrics. ``APM_BIN`` names the binary (the Rust driver,
``python/tests/pytest.rs``, sets it to ``target/release/apm``)."""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import random
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import apm

ROOT = Path(__file__).resolve().parents[2]
APM_BIN = os.environ.get("APM_BIN", str(ROOT / "target" / "release" / "apm"))
CONTROLLERS = sorted(apm.controllers())


def run_apm(*args: str, stdin: str | None = None, ok: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [APM_BIN, *args], input=stdin, capture_output=True, text=True, timeout=600
    )
    if ok:
        assert proc.returncode == 0, proc.stderr
    return proc


def canonical(obj) -> str:
    """The JSON text of a reply, keys sorted: equal texts are equal bits
    for every float (repr is shortest round-trip)."""
    return json.dumps(obj, sort_keys=True, allow_nan=False)


def hover_frame() -> dict:
    return {
        "dt": 0.01,
        "state": {"p": [0.0, 0.0, 1.0], "v": [0.0, 0.0, 0.0], "q": [1.0, 0.0, 0.0, 0.0], "omega": [0.0, 0.0, 0.0]},
        "accel_body": [0.0, 0.0, 9.81],
        "reference": {"p": [0.0, 0.0, 1.0]},
    }


def varied_frames(n: int, seed: int) -> list[dict]:
    """Frames around hover: position and velocity errors, small tilts,
    contact-like forces, a moving arm target, some steps without
    ee_desired or with servo torques."""
    rng = random.Random(seed)
    s = lambda a: rng.uniform(-a, a)  # noqa: E731
    frames = []
    for k in range(n):
        roll, pitch, yaw = s(0.15), s(0.15), s(0.5)
        cr, sr, cp, sp_, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2),
                                   math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2))
        q = [cr * cp * cy + sr * sp_ * sy, sr * cp * cy - cr * sp_ * sy,
             cr * sp_ * cy + sr * cp * sy, cr * cp * sy - sr * sp_ * cy]
        f = {
            "dt": rng.choice([0.01, 0.005, 0.02]),
            "state": {"p": [s(0.3), s(0.3), 1.0 + s(0.3)], "v": [s(0.5), s(0.5), s(0.3)], "q": q,
                      "omega": [s(0.5), s(0.5), s(0.5)]},
            "accel_body": [s(1.5), s(1.5), 9.81 + s(1.5)],
            "reference": {"p": [s(0.2), s(0.2), 1.0], "v": [s(0.1), 0.0, 0.0], "a": [0.0, 0.0, s(0.1)],
                          "yaw": s(0.3)},
        }
        if k % 5 != 4:
            f["ee_desired"] = {"z_e": 0.175 + s(0.03), "theta_e": s(0.5), "psi_e": s(0.5)}
        if k % 7 == 3:
            f["servo_torques_nm"] = [s(0.05), s(0.05), s(0.05)]
        frames.append(f)
    return frames


def with_change(frame: dict, path: str, value) -> dict:
    """A copy of frame with the dotted path (``state.p``, ``reference.p[2]``)
    set to value, or deleted when value is DELETE."""
    f = copy.deepcopy(frame)
    *parents, last = path.split(".")
    node = f
    for p in parents:
        node = node[p]
    if last.endswith("]"):
        key, idx = last[:-1].split("[")
        node[key][int(idx)] = value
    elif value is DELETE:
        del node[last]
    else:
        node[last] = value
    return f


DELETE = object()

# (path, value, the field the error names): bad frames that apm step
# answers `rejected`, each with the field its line names.
BAD_FRAMES = [
    ("dt", DELETE, "dt"),
    ("dt", 0.5, "dt"),
    ("dt", -0.01, "dt"),
    ("state.q", DELETE, "state.q"),
    ("state.q", [2.0, 0.0, 0.0, 0.0], "state.q"),
    ("state.zz", 1.0, "state.zz"),
    ("reference.p[2]", "one", "reference.p[2]"),
    ("state.omega", [0.0, 0.0, 1e4], "state.omega"),
    ("accel_body", [0.0, 0.0, 1e6], "accel_body"),
    ("ee_desired", {"z_e": 0.175, "theta_e": 0.0}, "ee_desired.psi_e"),
    ("servo_torques_nm", [0.0, 0.0, 90.0], "servo_torques_nm"),
]


@pytest.mark.parametrize("name", CONTROLLERS)
def test_step_equals_apm_step_line_by_line(name):
    """Every controller: a stream of good frames with bad ones among them,
    through `apm step` and through Controller.step. Each good reply is the
    same JSON (every float to the bit); each rejected line is a StepRejected
    with its message and field; and since a rejected frame changes
    nothing, the good replies after it still agree."""
    frames = varied_frames(120, seed=len(name))
    stream = []
    for k, f in enumerate(frames):
        stream.append(f)
        if k % 10 == 5:
            path, value, _ = BAD_FRAMES[(k // 10) % len(BAD_FRAMES)]
            stream.append(with_change(f, path, value))
    text = [apm.frame_line(f) for f in stream]
    assert [json.loads(t) for t in text] == stream
    lines = run_apm("step", "--controller", name,
                    stdin="".join(t + "\n" for t in text)).stdout.splitlines()
    assert len(lines) == len(stream)
    c = apm.Controller(name)
    good = rejected = 0
    for f, line in zip(stream, lines):
        reply = json.loads(line)
        if reply["status"] == "rejected":
            with pytest.raises(apm.StepRejected) as e:
                c.step(f)
            assert e.value.message == reply["error"]
            assert str(e.value) == reply["error"]
            assert e.value.field == reply.get("field")
            rejected += 1
        else:
            assert canonical(c.step(f)) == canonical(reply)
            good += 1
    assert good == len(frames)
    assert rejected == len(stream) - len(frames) == 12


def test_a_setpoint_outside_the_envelope_is_clamped_not_refused():
    # A finite setpoint beyond the input envelope (|v| <= 50 m/s per axis)
    # is clamped into it, as PX4 constrains its setpoints: the step runs,
    # saturated, with the field's bit, and apm step says the same.
    c = apm.Controller("paper-compliant")
    bad = with_change(hover_frame(), "reference.v", [0.0, -1e300, 0.28])
    reply = c.step(bad)
    assert reply["status"] == "saturated"
    assert "setpoint_velocity" in reply["active"]
    assert reply["thrust_n"] <= 2.2 * 3.53 * 9.81 * (1 + 1e-9)
    line = json.loads(run_apm("step", stdin=apm.frame_line(bad) + "\n").stdout)
    assert canonical(line) == canonical(reply)


@pytest.mark.parametrize("path,value,field", BAD_FRAMES)
def test_bad_frame_raises_with_its_field(path, value, field):
    c = apm.Controller("paper-compliant")
    bad = with_change(hover_frame(), path, value)
    with pytest.raises(apm.StepRejected) as e:
        c.step(bad)
    assert e.value.field == field
    text = apm.frame_line(bad)
    line = json.loads(run_apm("step", stdin=text + "\n").stdout)
    # A line the parser refuses (a missing or unknown key, a wrong type)
    # carries the byte column it stopped at, the one its message names; a
    # frame refused by the controller carries none.
    column = line.pop("column", None)
    if column is not None:
        assert 1 <= column <= len(text.encode()), (column, text)
        assert e.value.message.endswith(f"at line 1 column {column}"), e.value.message
    else:
        assert not e.value.message.startswith("bad frame:"), e.value.message
    assert line == {"status": "rejected", "error": e.value.message, "field": field}


def test_non_finite_number_in_a_frame_is_refused_with_its_path():
    # JSON has no NaN, so apm step is never sent one; the dict is refused
    # before it is written as a line.
    c = apm.Controller("paper-compliant")
    with pytest.raises(apm.StepRejected) as e:
        c.step(with_change(hover_frame(), "state.p[1]", float("nan")))
    assert e.value.field == "state.p[1]"
    assert e.value.message == "bad frame: state.p[1]: NaN is not a JSON number"


def test_rejected_frames_leave_the_state_as_it_was():
    a, b = apm.Controller("paper-compliant"), apm.Controller("paper-compliant")
    frames = varied_frames(60, seed=7)
    for k, f in enumerate(frames):
        if k % 4 == 1:
            path, value, _ = BAD_FRAMES[k % len(BAD_FRAMES)]
            with pytest.raises(apm.StepRejected):
                a.step(with_change(f, path, value))
        assert canonical(a.step(f)) == canonical(b.step(f))


def test_step_arrays_equals_step():
    for name in ("paper-compliant", "px4-cascade"):
        c, d = apm.Controller(name), apm.Controller(name)
        for f in varied_frames(50, seed=3):
            s, r = f["state"], f["reference"]
            ee = f.get("ee_desired")
            out = d.step_arrays(
                np.array(s["p"]), np.array(s["v"]), np.array(s["q"]), np.array(s["omega"]),
                np.array(f["accel_body"]), np.array(r["p"]), np.array(r["v"]), np.array(r["a"]),
                r["yaw"], ee=None if ee is None else [ee["z_e"], ee["theta_e"], ee["psi_e"]],
                dt=f["dt"], servo_torques_nm=f.get("servo_torques_nm"),
            )
            ref = c.step(f)
            assert set(out) == set(ref)
            for key, value in ref.items():
                if isinstance(value, list) and value and isinstance(value[0], float):
                    assert isinstance(out[key], np.ndarray) and out[key].dtype == np.float64
                    assert out[key].tolist() == value, key
                else:
                    assert out[key] == value, key


def test_step_arrays_takes_strided_arrays_other_dtypes_and_sequences():
    def plain(reply):
        return canonical({k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in reply.items()})

    c, d = apm.Controller("paper-compliant"), apm.Controller("paper-compliant")
    columns = np.array([[0.1, 9.0], [0.2, 9.0], [1.0, 9.0]])  # column 0: stride 16 bytes
    q = np.array([1.0, 0.0, 0.0, 0.0])
    accel = np.array([0, 0, 9.81], dtype=np.float32)  # float32: widened like any float
    a = c.step_arrays(columns[:, 0], np.zeros(3), q, np.zeros(3, dtype=np.int64), accel,
                      (0, 0, 1), [0, 0, 0], np.zeros(3), 0.0, ee=np.array([0.175, 0.1, 0.0]))
    b = d.step_arrays([0.1, 0.2, 1.0], [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3, [0, 0, float(np.float32(9.81))],
                      [0.0, 0.0, 1.0], [0.0] * 3, [0.0] * 3, 0.0, ee=[0.175, 0.1, 0.0])
    assert plain(a) == plain(b)
    assert 30.0 < a["thrust_n"] < 40.0  # about m g = 34.6 N


def test_step_arrays_refuses_a_wrong_length_with_the_field():
    c = apm.Controller("paper-compliant")
    z = np.zeros(3)
    with pytest.raises(apm.StepRejected) as e:
        c.step_arrays(np.zeros(2), z, np.array([1.0, 0, 0, 0]), z, z, z, z, z, 0.0)
    assert e.value.field == "state.p"
    assert e.value.message == "bad frame: state.p has 2 numbers, not 3"
    with pytest.raises(apm.StepRejected) as e:
        c.step_arrays(z, z, [1.0, 0.0, 0.0], z, z, z, z, z, 0.0)
    assert e.value.field == "state.q"
    with pytest.raises(apm.StepRejected) as e:
        c.step_arrays(z, z, [1.0, 0, 0, 0], z, [0, 0, 9.81], z, z, z, 0.0, dt=0.0)
    assert e.value.field == "dt"


def test_reset_returns_to_a_fresh_controller():
    frames = varied_frames(40, seed=11)
    c = apm.Controller("paper-compliant")
    for f in frames:
        c.step(f)
    c.reset()
    fresh = apm.Controller("paper-compliant")
    for f in frames[:10]:
        assert canonical(c.step(f)) == canonical(fresh.step(f))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_config_round_trips_and_equals_apm_config(name, tmp_path):
    c = apm.Controller(name)
    text = run_apm("config", "--controller", name).stdout
    assert c.config_toml() == text
    assert apm.Controller(name, config=c.config()).config_toml() == text
    assert apm.Controller(name, config=text).config_toml() == text


def _edit(text: str, key: str, new_line: str | None) -> str:
    """text with the first line ``key = ...`` replaced by new_line (or
    deleted when it is None)."""
    lines = text.splitlines()
    k = next(i for i, l in enumerate(lines) if l.split("=")[0].strip() == key)
    if new_line is None:
        del lines[k]
    else:
        lines[k] = new_line
    return "\n".join(lines) + "\n"


def test_bad_config_text_raises_with_the_key_in_python_terms(tmp_path):
    text = apm.Controller("paper-compliant").config_toml()
    cases = [
        (_edit(text, "mass_kg", "mass_kg = -1.0"), "mass_kg", -1.0,
         'invalid config["mass_kg"]: '),
        (_edit(text, "stiffness", 'stiffness = ["stiff", 25.0, 25.0]'),
         "translational_admittance.params.stiffness", ["stiff", 25.0, 25.0],
         'config["translational_admittance"]["params"]["stiffness"][0]: '),
        (_edit(text, "gravity_mps2", 'gravity_mps2 = "g"'), "gravity_mps2", "g",
         'config["gravity_mps2"]: '),
        ("thrust_gain = 2.0\n" + text, "thrust_gain", 2.0, 'config has no key "thrust_gain"'),
        (_edit(text, "max_speed_mps", "max_speed_mps = -5.0"), "input_limits.max_speed_mps", -5.0,
         'invalid config["input_limits"]["max_speed_mps"]: input_limits.max_speed_mps = -5 must be'),
    ]
    for bad, key, value, lead in cases:
        with pytest.raises(apm.ConfigError) as e:
            apm.Controller("paper-compliant", config=bad)
        assert e.value.key == e.value.field == key, e.value.message
        if value is not None:
            assert e.value.value == value
        assert e.value.message.startswith(lead), e.value.message
        assert "--" not in e.value.message and "configuration:" not in e.value.message
        # The command line refuses the same text, naming the same key.
        path = tmp_path / "bad.toml"
        path.write_text(bad)
        proc = run_apm("config", "--controller", "paper-compliant", "--config", str(path), ok=False)
        assert proc.returncode == 2
        assert key.split(".")[-1] in proc.stderr, proc.stderr
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config=text.replace("max_tilt_rad", "max_tilt_deg"))
    assert e.value.field == "thrust.max_tilt_deg"
    assert e.value.message == (
        'config["thrust"] has no key "max_tilt_deg"; did you mean "max_tilt_rad"?'
    )


def test_a_partial_config_dict_sets_its_keys_over_the_default():
    base = apm.Controller("paper-compliant").config()
    c = apm.Controller("paper-compliant",
                       config={"position_pd": {"kp": [30, 30, 40]}, "thrust": {"max_tilt_rad": 0.5}})
    expected = copy.deepcopy(base)
    expected["position_pd"]["kp"] = [[30.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 40.0]]
    expected["thrust"]["max_tilt_rad"] = 0.5
    assert c.config() == expected != base
    # Over a vehicle: its derived configuration, the key set.
    crazyflie = apm.Controller("paper-compliant", vehicle="crazyflie").config()
    c = apm.Controller("paper-compliant", vehicle="crazyflie", config={"thrust": {"max_tilt_rad": 0.5}})
    crazyflie["thrust"]["max_tilt_rad"] = 0.5
    assert c.config() == crazyflie
    assert c.config()["mass_kg"] == 0.03
    # A key deleted from a full text keeps the default.
    text = apm.Controller("paper-compliant").config_toml()
    assert apm.Controller("paper-compliant", config=_edit(text, "gravity_mps2", None)).config() == base
    # A misspelt key is refused as in a full one; the merged whole is
    # validated (a minimum thrust above the Crazyflie's 0.58 N).
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"thrust": {"max_tilt_deg": 0.4}})
    assert e.value.field == "thrust.max_tilt_deg"
    assert e.value.message == (
        'config["thrust"] has no key "max_tilt_deg"; did you mean "max_tilt_rad"?'
    )
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", vehicle="crazyflie", config={"thrust": {"min_thrust_n": 1.0}})
    assert "thrust.min_thrust_n = 1 N is not below the vehicle's maximum" in e.value.message
    # A scenario flies the partial configuration: eq. 10's steady state,
    # the string pull's reference compliance near 1 / K_v.
    for k_v in (25.0, 5.0):
        cfg = {"translational_admittance": {"params": {"stiffness": [k_v] * 3}}}
        m = apm.scenario("string-pull", controller="paper-compliant", config=cfg)["metrics"]
        assert abs(m["reference_compliance_m_per_n"] * k_v - 1.0) < 0.1, m


def test_a_loop_the_attitude_loop_cannot_follow_warns_with_the_numbers():
    import warnings
    fast = {"position_pd": {"kp": [100, 100, 35], "kd": [20, 20, 20]}}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        apm.Controller("paper-compliant", config=fast)
        apm.Controller("paper-compliant")
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert len(messages) == 2, messages  # x and y, from the first only
    assert messages[0].startswith(
        "the x position loop's natural frequency 5.322 rad/s (damping ratio 0.532) is above "
        "the 3.460 rad/s the attitude loop can follow"), messages[0]
    # The CLI prints the same line.
    proc = run_apm("config", "--controller", "paper-compliant",
                   "--set", "position_pd.kp=[100,100,35]", "--set", "position_pd.kd=[20,20,20]")
    assert proc.stderr.splitlines()[0] == f"apm: warning: {messages[0]}"


def test_a_controllers_vehicle_is_the_scenarios():
    c = apm.Controller("px4-cascade", vehicle="crazyflie")
    by_controller = apm.scenario("manoeuvres", c, realism="ideal")["metrics"]
    by_name = apm.scenario("manoeuvres", "px4-cascade", vehicle="crazyflie", realism="ideal")["metrics"]
    paper = apm.scenario("manoeuvres", "px4-cascade", realism="ideal")["metrics"]
    assert by_controller == by_name != paper


def test_bad_config_dict_raises_with_the_key():
    c = apm.Controller("paper-compliant")
    cfg = c.config()
    cfg["mass_kg"] = 0.0
    cfg2 = c.config()
    cfg2["translational_admittance"]["params"]["damping"] = "high"
    cfg3 = c.config()
    cfg3["manipulator"]["torque_cap_nm"] = None
    for bad, field in [(cfg, "mass_kg"), (cfg2, "translational_admittance.params.damping"),
                       (cfg3, "manipulator.torque_cap_nm")]:
        with pytest.raises(apm.ConfigError) as e:
            apm.Controller("paper-compliant", config=bad)
        assert e.value.field == field, e.value.message
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("no-such-controller")
    assert e.value.field == "name"
    assert e.value.message.startswith('unknown controller name="no-such-controller" (known: paper-stiff')
    with pytest.raises(TypeError):
        apm.Controller("paper-compliant", config=3)


@pytest.mark.parametrize("args", [(0.175, 0.0, 0.0), (0.19, 0.3, -0.2), (0.16, -0.4, 0.35)])
@pytest.mark.parametrize("preset", ["default", "authors"])
def test_ik_and_fk_equal_the_cli(args, preset):
    z, th, ps = args
    py = apm.ik(z, th, ps, preset=preset)
    cli = json.loads(run_apm("ik", "--z-e", repr(z), "--theta-e", repr(th), "--psi-e", repr(ps),
                             "--preset", preset, "--json").stdout)
    assert canonical(py) == canonical(cli)
    t1, t2, t3 = py["servo_angles_rad"]
    back = apm.fk(t1, t2, t3, preset=preset)
    cli = json.loads(run_apm("fk", "--theta1", repr(t1), "--theta2", repr(t2), "--theta3", repr(t3),
                             "--preset", preset, "--json").stdout)
    assert canonical(back) == canonical(cli)
    assert abs(back["z_e"] - z) < 1e-9 and abs(back["theta_e"] - th) < 1e-9


def test_kinematics_errors():
    with pytest.raises(apm.KinematicsError) as e:
        apm.ik(0.4, 0.0, 0.0)
    proc = run_apm("ik", "--z-e", "0.4", "--theta-e", "0", "--psi-e", "0", ok=False)
    assert proc.stderr.strip() == f"apm: error: {e.value.message}"
    with pytest.raises(apm.KinematicsError) as e:
        apm.ik(0.175, 0.0, 0.0, preset="nope")
    assert e.value.field == "preset"


SCENARIO_CASES = [
    ("string-pull", "paper-compliant", {}, []),
    ("yaw-shaping", "paper-yaw-shaping", {"k_psi": 2.5}, ["--k-psi", "2.5"]),
    ("wall", "paper-stiff", {"base": "compliant", "arm": "stiff"}, ["--base", "compliant", "--arm", "stiff"]),
    ("workspace-limits", "qp-clarabel", {}, []),
    ("string-pull", "lee-se3", {"fault": "accel-spike", "fault_at": 11.5}, ["--fault", "accel-spike", "--fault-at", "11.5"]),
]


@pytest.mark.parametrize("scenario,controller,options,flags", SCENARIO_CASES)
def test_scenario_equals_apm_scenario_json(scenario, controller, options, flags):
    result = apm.scenario(scenario, controller, seed=3, **options)
    series = result.pop("series")
    cli = json.loads(run_apm("scenario", scenario, "--controller", controller, "--seed", "3",
                             *flags, "--json").stdout)
    assert canonical(result) == canonical(cli)
    assert series, "no time series"
    for label, columns in series.items():
        t = columns["t_s"]
        assert isinstance(t, np.ndarray) and t.dtype == np.float64 and t.size > 100
        assert np.all(np.diff(t) > 0)
        assert all(c.shape == t.shape for c in columns.values())


def test_scenario_series_equal_apm_scenario_csv(tmp_path):
    result = apm.scenario("wall", "paper-compliant")
    run_apm("scenario", "wall", "--controller", "paper-compliant", "--out", str(tmp_path))
    (label, columns), = result["series"].items()
    with open(tmp_path / f"{label}-paper-compliant.csv") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header == list(columns)
    # The CSV has 6 decimals (Rust's `{:.6}`, as exactly rounded as Python's).
    six = lambda x: "NaN" if math.isnan(x) else f"{x:.6f}"  # noqa: E731
    for j, name in enumerate(header):
        assert [r[j] for r in body] == [six(x) for x in columns[name].tolist()], name
        assert columns[name].size == len(body)


def test_scenario_takes_a_controller_with_its_config():
    c = apm.Controller("paper-compliant")
    cfg = c.config()
    cfg["translational_admittance"]["params"]["stiffness"] = [5.0, 5.0, 5.0]
    soft = apm.Controller("paper-compliant", config=cfg)
    a = apm.scenario("string-pull", soft)
    b = apm.scenario("string-pull", "paper-compliant", config=cfg)
    assert a["metrics"] == b["metrics"]
    stiff = apm.scenario("string-pull", "paper-compliant")["metrics"]["steady_displacement_y_m"]
    assert a["metrics"]["steady_displacement_y_m"] > 2 * stiff


def test_scenario_bad_input():
    with pytest.raises(apm.ScenarioError) as e:
        apm.scenario("no-such-scenario", "paper-compliant")
    assert e.value.message.startswith("unknown scenario 'no-such-scenario'")
    with pytest.raises(apm.ScenarioError) as e:
        apm.scenario("wall", "px4-cascade", base="compliant")
    assert e.value.message == "controller 'px4-cascade' has no compliant-base (admittance) option"
    with pytest.raises(apm.ScenarioError):
        apm.scenario("wall", "paper-compliant", no_such_option=1)
    with pytest.raises(apm.ConfigError) as e:
        apm.scenario("wall", "no-such-controller")
    with pytest.raises(apm.ConfigError) as e:
        apm.scenario("wall", "paper-compliant", config={"mass_kg": -1.0})
    assert e.value.field == "mass_kg"


def test_scenario_releases_the_gil():
    """The worker thread holds the GIL from `before` to `after` unless
    scenario() releases it: a stamp the main thread takes strictly
    between them proves the release."""
    span = {}
    started = threading.Event()

    def work():
        started.set()
        span["before"] = time.perf_counter()
        apm.scenario("tracking", "paper-compliant")
        span["after"] = time.perf_counter()

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    stamps = []
    while t.is_alive():
        stamps.append(time.perf_counter())
        time.sleep(0.001)
    t.join()
    inside = [s for s in stamps if span["before"] < s < span["after"]]
    assert len(inside) > 10, (len(stamps), span)


def test_the_listings_iterate_the_registry():
    cli = run_apm("list").stdout
    listings = {"presets": apm.presets(), "scenarios": apm.scenarios(),
                "controllers": apm.controllers(), "faults": apm.faults()}
    for section, items in listings.items():
        assert items, section
        assert f"{section}:" in cli.lower() or section in cli.lower(), section
        for name, description in items.items():
            assert f"  {name}  " in cli or f"  {name} " in cli, (section, name)
            assert description and description in cli, (section, name)
    assert "paper-compliant" in listings["controllers"]
    assert "wall" in listings["scenarios"]
    # `list` (which shadowed the builtin) is gone.
    assert not hasattr(apm, "list")


def test_ros2_style_example_yields_to_the_push():
    """The example's node and fake vehicle: under the 3 N push the
    admittance reference moves by F / K_v = 3 / 25 m (paper eq. 8)."""
    import importlib.util  # noqa: PLC0415

    path = ROOT / "python" / "examples" / "ros2_style_node.py"
    spec = importlib.util.spec_from_file_location("ros2_style_node", path)
    example = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = example  # (dataclasses look their module up)
    spec.loader.exec_module(example)
    node = example.ControllerNode("paper-compliant")
    example.FakeExecutor(node, example.FakeVehicle()).spin(8.0)
    assert node.rejected == 0 and len(node.published) == 800
    last = node.published[-1]
    assert abs(last["reference_p"][1] - 3.0 / 25.0) < 1e-3
    assert abs(last["force_estimate"][1] - 3.0) < 1e-3


def test_vehicle_derives_the_defaults_and_bad_vehicles_are_config_errors():
    paper = apm.Controller("paper-compliant").config()
    sih = apm.Controller("paper-compliant", vehicle="px4-sih").config()
    assert sih["mass_kg"] == 1.0
    # K_p = m ω_n²: the paper's 25 N/m scaled by 1 kg / 3.53 kg.
    assert abs(sih["position_pd"]["kp"][0][0] - 25.0 / 3.53) < 1e-12
    assert paper["position_pd"]["kp"][0][0] == 25.0
    # The paper vehicle (the default) is the preset bit for bit.
    assert apm.Controller("paper-compliant", vehicle="paper").config() == paper
    # A description as a dict, one figure changed.
    desc = {
        "mass_kg": 1.2, "inertia_kg_m2": [0.025, 0.025, 0.03], "rotor_count": 4,
        "arm_length_m": 0.2, "rotor_radius_m": 0.1, "max_thrust_per_rotor_n": 5.0,
        "max_tilt_rad": 0.6, "outer_loop_hz": 100.0, "attitude_loop_hz": 400.0,
        "accel_full_scale_mps2": 160.0, "gyro_full_scale_radps": 35.0,
    }
    assert apm.Controller("qp-dense", vehicle=desc).config()["paper"]["mass_kg"] == 1.2
    bad = dict(desc)
    bad["mass"] = bad.pop("mass_kg")
    with pytest.raises(apm.ConfigError, match="mass"):
        apm.Controller("paper-compliant", vehicle=bad)
    with pytest.raises(apm.ConfigError, match="known: paper, hummingbird, crazyflie, px4-sih"):
        apm.Controller("paper-compliant", vehicle="no-such-vehicle")
    # Derived for the Crazyflie, px4-cascade builds; the paper vehicle's
    # config (minimum thrust 3.46 N) is above a Crazyflie's 0.575 N.
    assert apm.Controller("px4-cascade", vehicle="crazyflie").config()["mass_kg"] == 0.03
    with pytest.raises(apm.ConfigError, match="min_thrust_n"):
        apm.Controller(
            "px4-cascade", config=apm.Controller("px4-cascade").config(), vehicle="crazyflie"
        )
