"""The package's Python-side contract: its exceptions, partial
configurations, typed records, stubs and installation (issue #25, part 2).
``APM_BIN`` names the ``apm`` binary, as for ``test_apm.py``."""

from __future__ import annotations

import copy
import json
import os
import pickle
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

import apm

APM_BIN = os.environ.get("APM_BIN", str(Path(__file__).resolve().parents[2] / "target" / "release" / "apm"))


def run_apm(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    proc = subprocess.run([APM_BIN, *args], input=stdin, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc


def hover(**changes) -> dict:
    f = {
        "dt": 0.01,
        "state": {"p": [0.1, -0.2, 0.8], "v": [0.05, 0.0, -0.1], "q": [1.0, 0.0, 0.0, 0.0],
                  "omega": [0.0, 0.0, 0.0]},
        "accel_body": [0.0, 0.0, 9.81],
        "reference": {"p": [0.0, 0.0, 1.0]},
    }
    f.update(changes)
    return f


def diff(a, b, path=""):
    """The dotted paths where two nested dicts differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += diff(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        return out
    return [] if a == b else [path]


# --- errors ---------------------------------------------------------------

def test_the_exceptions_are_value_errors_under_one_base_and_pickle():
    for cls in (apm.StepRejected, apm.ConfigError, apm.ScenarioError, apm.KinematicsError):
        assert issubclass(cls, apm.ApmError) and issubclass(cls, ValueError)
    assert apm.StepError is apm.StepRejected
    e = apm.ConfigError("m", key="a.b", value=[1, 2])
    back = pickle.loads(pickle.dumps(e))
    assert (type(back), back.message, back.key, back.field, back.value) == (apm.ConfigError, "m", "a.b", "a.b", [1, 2])
    s = pickle.loads(pickle.dumps(apm.StepRejected("x", "dt")))
    assert (type(s), s.message, s.field) == (apm.StepRejected, "x", "dt")


def test_a_rejected_step_is_step_rejected_with_its_field():
    c = apm.Controller("paper-compliant")
    with pytest.raises(apm.StepRejected) as e:
        c.step(hover(dt=0.0))
    assert e.value.field == "dt"
    assert isinstance(e.value, ValueError)
    assert str(e.value) == e.value.message == "time step 0.0 s is not in [0.002, 0.04] s"
    with pytest.raises(ValueError):  # catchable as a ValueError
        c.step(hover(state={"p": [0, 0, 1], "v": [0, 0, 0], "q": [1, 0, 0, 0]}))


def test_config_errors_name_the_key_the_value_and_speak_python():
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"position_pd": {"kp": "stiff"}})
    assert e.value.key == e.value.field == "position_pd.kp"
    assert e.value.value == "stiff"
    assert e.value.message.startswith('config["position_pd"]["kp"]: '), e.value.message
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"mass_kg": -1.0})
    assert (e.value.key, e.value.value) == ("mass_kg", -1.0)
    assert e.value.message.startswith('invalid config["mass_kg"]: '), e.value.message
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"manipulator": {"torque_cap_nm": None}})
    assert e.value.key == "manipulator.torque_cap_nm"
    assert e.value.message.startswith('config["manipulator"]["torque_cap_nm"]: None'), e.value.message
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"mass_kg": float("nan")})
    assert e.value.key == "mass_kg" and np.isnan(e.value.value)
    # An unknown controller: the argument and the nearest name.
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliance")
    assert (e.value.key, e.value.value) == ("name", "paper-compliance")
    assert e.value.message.startswith('unknown controller name="paper-compliance"; did you mean "paper-compliant"?')
    with pytest.raises(apm.ConfigError) as e:
        apm.scenario("wall", "px4-cascadee")
    assert e.value.key == "controller"
    assert e.value.message.startswith('unknown controller controller="px4-cascadee"; did you mean "px4-cascade"?')


def test_no_message_names_a_command_line_flag():
    messages = []
    for call in (lambda: apm.scenario("wall", "paper-compliant", k_psi=0.5),
                 lambda: apm.scenario("wall", "paper-compliant", fault_at=3.0),
                 lambda: apm.scenario("wall", "paper-compliant", move="descend-3m"),
                 lambda: apm.Controller("paper-compliant", vehicle="no-such-vehicle"),
                 lambda: apm.Controller("no-such-controller"),
                 lambda: apm.Controller("paper-compliant", config={"thrust": {"max_tilt_deg": 1}})):
        with pytest.raises(apm.ApmError) as e:
            call()
        messages.append(e.value.message)
    assert all("--" not in m for m in messages), messages
    assert messages[0] == "k_psi=0.5 must be finite and > 1"
    assert messages[1] == "fault_at= needs fault="
    assert messages[2].startswith("move= applies to the moves scenario"), messages[2]
    assert "vehicle=" in messages[3]


# --- partial configurations ----------------------------------------------

def _shape(x):
    """A parsed configuration as nested tuples of its keys in order, its
    types and its values (floats to the bit, NaN included)."""
    if isinstance(x, dict):
        return ("dict", tuple((k, _shape(v)) for k, v in x.items()))
    if isinstance(x, list):
        return ("list", tuple(_shape(v) for v in x))
    if isinstance(x, float):
        return ("float", x.hex())
    return (type(x).__name__, x)


def _sorted(x):
    """tomllib's dict in the toml crate's order (a table's keys sorted), as
    the text path of ``config()`` returned it."""
    if isinstance(x, dict):
        return {k: _sorted(x[k]) for k in sorted(x)}
    if isinstance(x, list):
        return [_sorted(v) for v in x]
    return x


def test_config_is_the_config_toml_parsed_for_every_controller():
    """``config()`` is serialised natively, with no text in between: the
    dict equals the TOML text's parse (keys, order, types, values) for
    every registered controller, over a vehicle and a partial config too."""
    import tomllib
    cases = [(name, {}) for name in apm.controllers()]
    cases.append(("paper-compliant", {"vehicle": "crazyflie"}))
    cases.append(("paper-soft", {"config": {"position_pd": {"kp": [30, 30, 40]}, "mass_kg": 3.53}}))
    for name, kw in cases:
        c = apm.Controller(name, **kw)
        d = c.config()
        old = _sorted(tomllib.loads(c.config_toml()))
        assert _shape(d) == _shape(old), (name, kw)
        # Built back from its dict, the same configuration.
        again = apm.Controller(name, vehicle=kw.get("vehicle"), config=d)
        assert again.config_toml() == c.config_toml(), (name, kw)
    assert len(cases) == len(apm.controllers()) + 2


def test_a_partial_config_changes_exactly_its_gain_and_the_behaviour_with_it():
    base = apm.Controller("paper-compliant")
    c = apm.Controller("paper-compliant", config={"position_pd": {"kp": [30, 30, 40]}})
    assert diff(c.config(), base.config()) == ["position_pd.kp"]
    assert c.config()["position_pd"]["kp"] == [[30.0, 0, 0], [0, 30.0, 0], [0, 0, 40.0]]
    assert base.config()["position_pd"]["kp"] == [[25.0, 0, 0], [0, 25.0, 0], [0, 0, 35.0]]
    # The step: apm step with the same key set, and not the default's.
    frames = [hover(), hover(reference={"p": [0.3, 0.0, 1.2]})]
    text = "".join(json.dumps(f) + "\n" for f in frames)
    cli = [json.loads(l) for l in run_apm("step", "--controller", "paper-compliant", "--set",
                                          "position_pd.kp=[30,30,40]", stdin=text).stdout.splitlines()]
    mine = [c.step(f) for f in frames]
    assert mine == cli
    default = [base.step(f) for f in frames]
    assert all(m["thrust_n"] != d["thrust_n"] for m, d in zip(mine, default))
    # Through apm.Config too.
    via = apm.Controller("paper-compliant", config=apm.Config({"position_pd": {"kp": [30, 30, 40]}}))
    assert via.config() == c.config()


def test_a_partial_config_is_validated_whole():
    # A bad value in the partial layer: the key, the value, nothing built.
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"position_pd": {"kp": [30, 30]}})
    assert e.value.key == "position_pd.kp" and e.value.value == [30, 30]
    # Each key fine alone, the whole refused: a minimum thrust above the
    # Crazyflie's maximum.
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", vehicle="crazyflie", config={"thrust": {"min_thrust_n": 1.0}})
    assert e.value.key == "thrust.min_thrust_n" and e.value.value == 1.0
    assert e.value.message.startswith('invalid config["thrust"]["min_thrust_n"]: '), e.value.message


def test_an_unknown_key_is_refused_with_a_suggestion():
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"position_pd": {"kpp": [30, 30, 40]}})
    assert e.value.key == "position_pd.kpp"
    assert e.value.value == [30, 30, 40]
    assert e.value.message == 'config["position_pd"] has no key "kpp"; did you mean "kp"?'
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"mass": 3.0})
    assert e.value.message == 'config has no key "mass"; did you mean "mass_kg"?'
    with pytest.raises(apm.ConfigError) as e:
        apm.Controller("paper-compliant", config={"thrust": {"max_tilt_deg": 0.4}})
    assert e.value.message == 'config["thrust"] has no key "max_tilt_deg"; did you mean "max_tilt_rad"?'


# --- typed records ---------------------------------------------------------

def test_a_frame_steps_as_its_dict_and_a_reply_reads_the_dict():
    f = hover(reference={"p": [0.0, 0.1, 1.0], "v": [0.1, 0.0, 0.0], "a": [0.0, 0.0, 0.2], "yaw": None},
              ee_desired={"z_e": 0.18, "theta_e": 0.1, "psi_e": -0.1}, servo_torques_nm=[0.01, 0.0, -0.01])
    frame = apm.Frame.from_dict(f)
    assert frame.yaw is None and frame.ee == [0.18, 0.1, -0.1]
    assert frame.to_dict() == f
    assert apm.Frame.from_dict(frame.to_dict()) == frame
    a, b = apm.Controller("paper-compliant"), apm.Controller("paper-compliant")
    ra, rb = a.step(frame), b.step(f)
    assert ra == rb
    reply = apm.Reply.from_dict(ra)
    assert reply.status == ra["status"] and reply.thrust_n == ra["thrust_n"]
    assert reply.to_dict() == ra
    assert list(reply.to_dict()) == list(ra)
    # A step_arrays reply (numpy arrays) reads the same.
    c = apm.Controller("paper-compliant")
    arrays = c.step_arrays(frame.p, frame.v, frame.q, frame.omega, frame.accel_body, frame.ref_p,
                           frame.ref_v, frame.ref_a, float("nan"), ee=frame.ee, dt=frame.dt,
                           servo_torques_nm=frame.servo_torques_nm)
    assert apm.Reply.from_dict(arrays) == reply
    # Defaults: a hover frame with only the required fields.
    minimal = apm.Frame(p=[0, 0, 1], v=[0, 0, 0], q=[1, 0, 0, 0], omega=[0, 0, 0],
                        accel_body=[0, 0, 9.81], ref_p=[0, 0, 1])
    assert minimal.to_dict()["reference"] == {"p": [0.0, 0.0, 1.0], "v": [0.0] * 3, "a": [0.0] * 3, "yaw": 0.0}
    assert apm.Config.of(a).values == a.config()


def test_reply_keys_are_in_apm_steps_order():
    f = hover()
    line = run_apm("step", "--controller", "paper-compliant", stdin=json.dumps(f) + "\n").stdout
    reply = apm.Controller("paper-compliant").step(f)
    assert list(reply) == list(json.loads(line))
    assert reply == json.loads(line)


def test_ints_tuples_numpy_and_absent_keys_step_as_apm_step_reads_them():
    """The native reading of a frame against `apm step`'s parser of its
    line: ints, tuples, numpy float64 arrays and scalars, absent optional
    keys, None for the optional ones."""
    frames = [
        hover(accel_body=[0, 0, 10]),
        hover(state={"p": (0.1, 0.2, 1), "v": np.array([0.0, 0.1, 0.0]), "q": [1, 0, 0, 0],
                     "omega": [np.float64(0.01), 0, 0]}),
        hover(ee_desired=None, servo_torques_nm=None),
        hover(reference={"p": [0, 0, 1], "yaw": 1}),
        hover(dt=np.float64(0.02)),
    ]
    lines = [apm.frame_line(f) for f in frames]
    cli = [json.loads(l) for l in run_apm("step", "--controller", "paper-compliant",
                                          stdin="".join(l + "\n" for l in lines)).stdout.splitlines()]
    c = apm.Controller("paper-compliant")
    assert [c.step(f) for f in frames] == cli


def _arrays(f: dict) -> tuple:
    st, r = f["state"], f["reference"]
    a = lambda x: np.array(x, dtype=np.float64)  # noqa: E731
    return (a(st["p"]), a(st["v"]), a(st["q"]), a(st["omega"]), a(f["accel_body"]),
            a(r["p"]), a(r.get("v", [0, 0, 0])), a(r.get("a", [0, 0, 0])), r.get("yaw", 0.0))


def test_a_reply_kept_is_never_written_by_a_later_step():
    """The reply's lists and arrays are those of an earlier reply written
    again only when the caller has dropped them: a reply, or any vector,
    view or weak reference of one that is kept, never changes."""
    import weakref
    frames = [hover(reference={"p": [0.0, 0.1 * i, 1.0]}) for i in range(8)]
    keep = apm.Controller("paper-compliant")
    kept = [keep.step(f) for f in frames]
    snapshot = copy.deepcopy(kept)
    c = apm.Controller("paper-compliant")
    r = c.step(frames[0])
    vector = r["thrust_vector"]
    del r
    assert c.step(frames[1]) == snapshot[1]  # its lists may be the dropped reply's
    assert vector == snapshot[0]["thrust_vector"]
    assert [c.step(f) for f in frames[2:]] == snapshot[2:]
    assert kept == snapshot
    # A dropped reply the caller changed (a key added, one removed, a
    # vector replaced or grown): the next one is whole all the same.
    for change in (lambda r: r.update(extra=1), lambda r: r.pop("status"),
                   lambda r: (r.pop("status"), r.update(extra=1)),
                   lambda r: r.update(arm_pose="x"), lambda r: r["thrust_vector"].append(0.0),
                   lambda r: r["active"].append("x")):
        c = apm.Controller("paper-compliant")
        r = c.step(frames[0])
        change(r)
        del r
        assert c.step(frames[1]) == snapshot[1]
    # The keys of a dict read back from JSON are no interned strs.
    again = apm.Controller("paper-compliant")
    assert [again.step(json.loads(json.dumps(f))) for f in frames] == snapshot

    def same(reply, reference):
        return all(np.array_equal(reply[k], reference[k]) if isinstance(reference[k], np.ndarray)
                   else reply[k] == reference[k] for k in reference)

    keep = apm.Controller("paper-compliant")
    kept = [keep.step_arrays(*_arrays(f)) for f in frames]
    snapshot = copy.deepcopy(kept)
    c = apm.Controller("paper-compliant")
    r = c.step_arrays(*_arrays(frames[0]))
    array, view, weak = r["thrust_vector"], r["attitude_rpy"][:2], weakref.ref(r["arm_pose"])
    reshaped = r["reference_p"]
    reshaped.shape = (1, 3)
    r["torque_caps_nm"].flags.writeable = False
    del r, reshaped
    for f, reference in zip(frames[1:], snapshot[1:]):
        reply = c.step_arrays(*_arrays(f))
        assert same(reply, reference)
        assert all(reply[k].shape == (3,) and reply[k].dtype == np.float64 and reply[k].flags.writeable
                   for k in reference if isinstance(reference[k], np.ndarray))
        del reply
    assert np.array_equal(array, snapshot[0]["thrust_vector"])
    assert np.array_equal(view, snapshot[0]["attitude_rpy"][:2])
    # Gone with the pool's reference, or as it was.
    assert weak() is None or np.array_equal(weak(), snapshot[0]["arm_pose"])
    assert all(same(k, s) for k, s in zip(kept, snapshot))
    # Arguments that are no plain float64 vector (a strided column, a
    # view, a big-endian array, a list) step as the plain ones do.
    m = np.stack([_arrays(frames[3])[0]] * 2, axis=1)
    args = list(_arrays(frames[3]))
    args[0], args[1] = m[:, 0], np.concatenate([args[1], [9.0]])[:3]
    args[2], args[3] = list(args[2]), args[3].astype(">f8")
    assert same(apm.Controller("paper-compliant").step_arrays(*args),
                apm.Controller("paper-compliant").step_arrays(*_arrays(frames[3])))


# --- stubs and installation -------------------------------------------------

def test_the_stubs_match_the_module(tmp_path):
    """`python -m mypy.stubtest apm`, no allowlist, exit 0."""
    proc = subprocess.run([sys.executable, "-m", "mypy.stubtest", "apm"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_installed_wheel_is_what_is_tested():
    """apm is imported from the venv's site-packages (not python/apm of the
    source tree), and its extension is the stable-ABI (abi3) build."""
    site = Path(sysconfig.get_paths()["purelib"]).resolve()
    package = Path(apm.__file__).resolve()
    assert site in package.parents, (package, site)
    extension = Path(apm._apm.__file__)
    assert site in extension.resolve().parents
    assert ".abi3." in extension.name, extension.name
    from importlib.metadata import distribution
    assert distribution("apm-shared-compliance").version == apm.__version__


def test_import_apm_leaves_the_typed_records_until_used():
    """`import apm` does not import dataclasses (some 25-40 ms); `apm.Frame`
    does, on first use."""
    code = ("import sys, apm; a = 'apm._types' in sys.modules; "
            "from apm import Frame; print(a, 'apm._types' in sys.modules, Frame.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(sysconfig.get_paths()["purelib"]).parent).stdout.split()
    assert out == ["False", "True", "apm._types"]
    with pytest.raises(AttributeError):
        apm.no_such_name  # noqa: B018
