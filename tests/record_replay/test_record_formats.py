"""`wmm record --format foxglove|ros2` (services.ecosystem): every message read back with
decoders that know nothing of this project (mcap_protobuf's and mcap_ros2's factories,
json), checked against the run's own states, and the transforms against the controller's
model (vdc_core.model, built from the parameter table, not from the URDF)."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from record_replay.cli import record_main
from record_replay.record import read_mcap, write_recording
from services import keys
from services.ecosystem.convert import Converter, Frames, Joints, Record
from services.ecosystem.foxglove import message_json
from services.launch import endpoint, free_port_base
from services.messages import PlantState, PlantTruth, Telemetry, decode
from tests.services.conftest import ROOT, unique_robot, wait_until
from tests.services.lockstep_run import lockstep_run
from tests.tf_oracle import ARM, LINKS, WHEELS, compose, foxglove_edges, quat_matrix, ros2_edges
from vdc_core.estimation import NOMINAL_K_F, link_side
from vdc_core.model import build_wmm_model
from vdc_core.robot_params import ROBOT
from vdc_core.urdf import build_urdf

pytestmark = pytest.mark.lockstep  # no wall-clock bound: make test runs it beside another

ROBOT_NAME = "rec"
T0_NS = 1_750_000_000 * 10**9  # the log time of tick 0
LAYOUT = ROOT / "docs" / "foxglove_layout.json"


class JsonDecoders(DecoderFactory):
    """JSON channels with a JSON Schema only (a schemaless JSON channel finds no decoder)."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json" and schema is not None and schema.encoding == "jsonschema" and schema.data:
            return json.loads
        return None


def _read(path: Path) -> tuple[dict, list]:
    """(summary info, [(topic, schema, log_time, decoded)]) with the three factories."""
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[ProtobufDecoders(), Ros2Decoders(), JsonDecoders()])
        summ = r.get_summary()
        info = {"profile": r.get_header().profile, "channels": {
            c.topic: (c.message_encoding, summ.schemas[c.schema_id], c.metadata) for c in summ.channels.values()},
            "attachments": {a.name: a.data for a in r.iter_attachments()},
            "metadata": {m.name: m.metadata for m in r.iter_metadata()},
            "counts": {summ.channels[k].topic: v for k, v in summ.statistics.channel_message_counts.items()}}
        msgs = [(ch.topic, schema, m.log_time, d) for schema, ch, m, d in r.iter_decoded_messages(log_time_order=True)]
    return info, msgs


def _matches(schema: dict, v) -> bool:
    """The JSON Schema subset the recordings use: type, properties, items, min/maxItems."""
    types = schema.get("type")
    types = [types] if isinstance(types, str) else (types or [])
    kinds = {"object": dict, "array": list, "string": str, "boolean": bool}
    ok = not types or any(
        (t == "null" and v is None) or (t in ("number", "integer") and isinstance(v, int | float)
                                        and not isinstance(v, bool) and (t == "number" or isinstance(v, int)))
        or (t in kinds and isinstance(v, kinds[t])) for t in types)
    if not ok:
        return False
    if isinstance(v, dict):
        return all(_matches(schema.get("properties", {}).get(k, {}), x) for k, x in v.items())
    if isinstance(v, list):
        if not schema.get("minItems", 0) <= len(v) <= schema.get("maxItems", len(v)):
            return False
        return all(_matches(schema.get("items", {}), x) for x in v)
    return True


@pytest.fixture(scope="module")
def run():
    """A 0.4 s in-process lockstep run (dual tracking: the platform moves) with the nodes'
    telemetry every 50 ticks, as `wmm experiment` records it: every message with its key and
    log time, and the plant's own state lists."""
    msgs, plant = lockstep_run(0.4, ROBOT_NAME, T0_NS, telemetry=("platform", "arm"), tel_every=50)
    return {"msgs": msgs, "states": plant.states, "truth": plant.truth_states}


@pytest.fixture(scope="module")
def foxglove(run, tmp_path_factory):
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    counts = write_recording(path, run["msgs"], "foxglove", tf_hz=0)
    return path, counts, *_read(path)


@pytest.fixture(scope="module")
def ros2(run, tmp_path_factory):
    path = tmp_path_factory.mktemp("ros2") / "run.mcap"
    counts = write_recording(path, run["msgs"], "ros2", tf_hz=0)
    return path, counts, *_read(path)


def _truth_by_stamp(run) -> dict[int, object]:
    return {T0_NS + int(round(s.t * 1e9)): s for s in run["truth"]}


@pytest.mark.cpu
def test_foxglove_channels_are_protobuf_or_json_with_schemas_and_every_message_decodes(run, foxglove):
    path, counts, info, msgs = foxglove
    chans = info["channels"]
    for topic, (enc, schema, _) in chans.items():
        assert (enc, schema.encoding) in (("protobuf", "protobuf"), ("json", "jsonschema")), topic
        assert schema.name and schema.data, topic
    assert chans["/tf"][1].name == "foxglove.FrameTransforms"
    assert chans["/joint_states"][1].name == "foxglove.JointStates"
    assert chans["/robot_description"][1].name == "std_msgs/msg/String"
    for suffix in ("plant/state", "sim/truth", "cmd/arm/torque", "cmd/wheels/velocity", "vcp/Pp/velocity",
                   "vcp/Pp/force", "telemetry/arm", "telemetry/platform"):
        assert f"/wmm/{suffix}" in chans, suffix
    assert len(msgs) == sum(info["counts"].values()) == sum(counts.values())  # every message decoded
    schemas = {t: json.loads(s.data) for t, (e, s, _) in chans.items() if e == "json"}
    for topic, _, _, d in msgs:
        if topic in schemas:
            assert _matches(schemas[topic], d), topic
    assert sum(1 for t, *_ in msgs if t == "/wmm/plant/state") == len(run["states"])
    assert info["attachments"]["robot.urdf"].decode() == build_urdf()
    meta = info["metadata"]["wmm"]
    assert meta["robot"] == ROBOT_NAME and meta["format"] == "foxglove" and meta["posed_from"] == "sim/truth"
    assert next(d for t, _, _, d in msgs if t == "/robot_description")["data"] == build_urdf()


@pytest.mark.cpu
def test_foxglove_joint_states_and_json_states_are_the_runs(run, foxglove):
    *_, msgs = foxglove
    truth = _truth_by_stamp(run)
    js = [(ns, d) for t, _, ns, d in msgs if t == "/joint_states"]
    assert len(js) == len(run["truth"])  # the exact state poses it: one per tick
    for ns, d in js:
        s = truth[ns]
        assert [j.name for j in d.joints] == ARM + WHEELS
        assert [j.position for j in d.joints] == list(s.q) + list(s.wheel_angle)
        assert [j.velocity for j in d.joints] == list(s.dq) + list(s.wheel_rate)
        assert [j.effort for j in d.joints[:7]] == list(s.tau_t)
        assert not any(j.HasField("effort") for j in d.joints[7:])
        assert d.timestamp.seconds * 10**9 + d.timestamp.nanos == ns
    states = [d for t, _, _, d in msgs if t == "/wmm/plant/state"]
    for d, s in zip(states, run["states"], strict=True):
        assert d["tick"] == s.tick and d["theta"] == list(s.theta) and d["pose"] == list(s.pose)
        assert d["ee_pose"] == list(s.ee_pose) and d["tau_t"] == list(s.tau_t)
    torques = [d["tau"] for t, _, _, d in msgs if t == "/wmm/cmd/arm/torque"]
    assert torques == [list(m.tau) for k, m, _ in run["msgs"] if k.endswith("cmd/arm/torque")]


@pytest.mark.cpu
def test_foxglove_frame_transforms_pose_the_urdf_as_the_controller_model(run, foxglove):
    *_, msgs = foxglove
    truth = _truth_by_stamp(run)
    wmm = build_wmm_model()
    data = wmm.model.createData()
    tfs = [(ns, d) for t, _, ns, d in msgs if t == "/tf"]
    assert len(tfs) == len(run["truth"])  # tf_hz=0: every state
    worst_model = worst_plant = 0.0
    for ns, d in tfs:
        s = truth[ns]
        edges = foxglove_edges(d)
        assert set(edges) == LINKS
        assert all(t.timestamp.seconds * 10**9 + t.timestamp.nanos == ns for t in d.transforms)
        pin.framesForwardKinematics(wmm.model, data, wmm.q_of(*s.pose, s.q))
        ee = compose(edges, "end_effector_link")
        worst_model = max(worst_model, float(np.abs(ee - data.oMf[wmm.ee_frame].homogeneous).max()),
                          float(np.abs(compose(edges, "base_link") - data.oMf[wmm.pp_frame].homogeneous).max()))
        # the plant's own EE pose (MuJoCo, free-floating chassis): within a millimetre
        worst_plant = max(worst_plant, float(np.abs(ee[:3, 3] - s.ee_pose[:3]).max()))
        w, x, y, z = s.ee_pose[3:]
        assert np.abs(ee[:3, :3] - quat_matrix(x, y, z, w)).max() < 2e-3
        # a wheel: its fixed frame (Rx(-pi/2) at the wheel's position) turned by the wheel angle
        c, sn = math.cos(s.wheel_angle[0]), math.sin(s.wheel_angle[0])
        rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
        parent, H = edges["wheel_fl"]
        assert parent == "platform"
        np.testing.assert_allclose(H[:3, :3], np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]]) @ rz, atol=1e-12)
        np.testing.assert_allclose(H[:3, 3], ROBOT.platform.wheel_positions[0], atol=1e-12)
        np.testing.assert_allclose(compose(edges, "base_footprint")[:3, 3], [s.pose[0], s.pose[1], 0.0], atol=1e-12)
    assert worst_model < 1e-9, worst_model
    assert worst_plant < 1e-3, worst_plant
    assert max(abs(s.pose[1]) for s in run["truth"]) > 1e-3  # the platform moved: the world transform is tested


@pytest.mark.cpu
def test_foxglove_telemetry_has_the_vpf_at_each_cut_errors_and_estimates(run, foxglove):
    *_, msgs = foxglove
    arm = [d for t, _, _, d in msgs if t == "/wmm/telemetry/arm"]
    platform = [d for t, _, _, d in msgs if t == "/wmm/telemetry/platform"]
    sent = {k: m for k, m, _ in run["msgs"] if k.endswith("telemetry/arm")}
    assert len(arm) == sum(1 for k, *_ in run["msgs"] if k.endswith("telemetry/arm")) > 3
    last = sent[keys.telemetry(ROBOT_NAME, "arm")]
    assert arm[-1]["vpf"]["Pp"] == float(last.arrays["vpf/Pp"][0])
    assert {f"B{i}" for i in range(1, 8)} | {f"T{i}" for i in range(2, 8)} | {"TEE", "Pp"} <= set(arm[-1]["vpf"])
    assert {"Pc", "Pp", "A_fl", "W_br", "C_bl"} <= set(platform[-1]["vpf"])
    assert len(arm[-1]["theta_hat"]["link1"]) == 10 and isinstance(arm[-1]["theta_hat"]["all"], list)
    assert len(platform[-1]["e_ee"]) == 3 and len(platform[-1]["e_pose"]) == 3  # dual tracking's errors


@pytest.mark.cpu
def test_telemetry_names_nest_by_slash_and_non_finite_is_null():
    m = Telemetry(tick=3, t=0.003, src="arm", node="arm", arrays={
        "vpf/B1": np.array([1.5]), "theta_hat": np.arange(3.0), "theta_hat/link1": np.array([1.0, np.nan]),
        "M": np.eye(2)})
    d = message_json(m)
    assert d["vpf"] == {"B1": 1.5} and d["theta_hat"]["all"] == [0.0, 1.0, 2.0] and d["M"] == [[1.0, 0.0], [0.0, 1.0]]
    from services.ecosystem.foxglove import dumps

    assert json.loads(dumps(d))["theta_hat"]["link1"] == [1.0, None]


@pytest.mark.cpu
def test_ros2_topics_decode_as_standard_types_and_match_the_run(run, ros2):
    path, counts, info, msgs = ros2
    assert info["profile"] == "ros2"
    types = {t: (e, s.encoding, s.name) for t, (e, s, _) in info["channels"].items()}
    assert types == {
        "/joint_states": ("cdr", "ros2msg", "sensor_msgs/msg/JointState"),
        "/tf": ("cdr", "ros2msg", "tf2_msgs/msg/TFMessage"),
        "/odom": ("cdr", "ros2msg", "nav_msgs/msg/Odometry"),
        "/cmd_vel": ("cdr", "ros2msg", "geometry_msgs/msg/Twist"),
        "/robot_description": ("cdr", "ros2msg", "std_msgs/msg/String"),
    }
    assert all("offered_qos_profiles" in md for _, _, md in info["channels"].values())
    assert len(msgs) == sum(info["counts"].values())
    truth = _truth_by_stamp(run)
    wmm = build_wmm_model()
    data = wmm.model.createData()
    for topic, _, ns, d in msgs:
        if topic in ("/joint_states", "/tf", "/odom"):
            stamp = (d.header.stamp if topic != "/tf" else d.transforms[0].header.stamp)
            assert stamp.sec * 10**9 + stamp.nanosec == ns
        if topic == "/joint_states":
            s = truth[ns]
            assert list(d.name) == ARM + WHEELS
            assert list(d.position) == list(s.q) + list(s.wheel_angle)
            assert list(d.velocity) == list(s.dq) + list(s.wheel_rate)
            assert list(d.effort[:7]) == list(s.tau_t) and all(math.isnan(e) for e in d.effort[7:])
        elif topic == "/tf":
            s = truth[ns]
            edges = ros2_edges(d)
            pin.framesForwardKinematics(wmm.model, data, wmm.q_of(*s.pose, s.q))
            np.testing.assert_allclose(compose(edges, "end_effector_link"), data.oMf[wmm.ee_frame].homogeneous,
                                       atol=1e-9)
        elif topic == "/odom":
            s = truth[ns]
            p, o = d.pose.pose.position, d.pose.pose.orientation
            assert (d.header.frame_id, d.child_frame_id) == ("world", "base_footprint")
            assert (p.x, p.y, p.z) == (s.pose[0], s.pose[1], 0.0)
            assert math.isclose(math.atan2(2 * o.w * o.z, 1 - 2 * o.z * o.z), s.pose[2], abs_tol=1e-12)
            assert (d.twist.twist.linear.x, d.twist.twist.linear.y, d.twist.twist.angular.z) == tuple(s.twist)
        elif topic == "/robot_description":
            assert d.data == build_urdf()
    # /cmd_vel: the platform's required twist V_r at P_p, moved to Pc with the controller's own
    # transformation U = SE3(I, arm_mount).dualAction (V_Pp = U^T V_Pc)
    U = pin.SE3(np.eye(3), np.array(ROBOT.platform.arm_mount)).dualAction
    sent = [m.V_r for k, m, _ in run["msgs"] if k.endswith(keys.VELOCITY)]
    got = [d for t, _, _, d in msgs if t == "/cmd_vel"]
    assert len(got) == len(sent)
    for V_r, d in zip(sent, got, strict=True):
        V_pc = np.linalg.solve(U.T, np.asarray(V_r))
        np.testing.assert_allclose([d.linear.x, d.linear.y, d.linear.z, d.angular.x, d.angular.y, d.angular.z],
                                   V_pc, atol=1e-12)
    assert any(abs(d.linear.y) > 1e-4 for d in got)  # dual tracking asks the platform to move


def _state(tick: int, **over) -> PlantState:
    v = {n: np.zeros(sh) for n, sh in PlantState.ARRAYS.items()}
    # tau_t = 0: the link side estimated from theta is theta itself
    v.update(theta=np.full(7, 0.1 * tick), pose=np.array([0.01 * tick, 0.0, 0.0]), pose_stamp=np.array([-1.0]))
    v.update(over)
    return PlantState.make(tick, tick * 1e-3, "plant", **v)


def _truth(tick: int) -> PlantTruth:
    v = {n: np.zeros(sh) for n, sh in PlantTruth.ARRAYS.items()}
    v.update(q=np.full(7, -0.1 * tick), pose=np.array([-0.01 * tick, 0.0, 0.0]))
    return PlantTruth.make(tick, tick * 1e-3, "plant", **v)


@pytest.mark.cpu
def test_the_measured_state_poses_the_robot_until_an_exact_one_comes():
    c = Converter(tf_hz=0)
    out = []
    for k in range(3):  # a bridge: measured states only, each one held a state back
        out += c.convert("plant/state", _state(k), k)
    out += c.flush()
    joints = [i for i in out if isinstance(i, Joints)]
    assert [i.position[0] for i in joints] == [0.0, 0.1, 0.2] and {i.source for i in joints} == {"plant/state"}
    assert sum(isinstance(i, Frames) for i in out) == 3 and c.used == "plant/state"
    # a simulated plant: the measured state of the tick is replaced by the exact one, for good
    c = Converter(tf_hz=0)
    out = c.convert("plant/state", _state(1), 1) + c.convert("sim/truth", _truth(1), 1)
    out += c.convert("plant/state", _state(2), 2) + c.convert("sim/truth", _truth(2), 2) + c.flush()
    joints = [i for i in out if isinstance(i, Joints)]
    assert [(i.source, i.position[0]) for i in joints] == [("sim/truth", -0.1), ("sim/truth", -0.2)]
    assert sum(isinstance(i, Record) for i in out) == 4  # and every message as itself
    with pytest.raises(ValueError):
        Converter(source="other")


@pytest.mark.cpu
def test_transforms_at_most_tf_hz_joint_states_every_state():
    c = Converter(tf_hz=100)
    out = []
    for k in range(50):
        out += c.convert("sim/truth", _truth(k), k)
    frames = [i for i in out if isinstance(i, Frames)]
    assert len(frames) == 5 and sum(isinstance(i, Joints) for i in out) == 50
    out = c.convert("sim/truth", _truth(0), 99)  # a restart (time goes back): at once
    assert any(isinstance(i, Frames) for i in out)


@pytest.mark.cpu
def test_raw_stays_the_default_and_replayable(run, tmp_path):
    out = tmp_path / "raw.mcap"
    counts = write_recording(out, run["msgs"][:200])
    assert set(counts) == {k for k, _, _ in run["msgs"][:200]}
    back = [(m.topic, m.log_time, decode(m.data)) for m in read_mcap(out)]
    assert sorted((k, ns, m.TYPE, m.tick) for k, ns, m in back) == \
        sorted((k, ns, m.TYPE, m.tick) for k, m, ns in run["msgs"][:200])
    states = [m for k, _, m in back if k.endswith(keys.STATE)]
    assert [list(m.theta) for m in states] == [list(s.theta) for s in run["states"][:len(states)]]
    with open(out, "rb") as f:
        r = make_reader(f)
        assert {c.message_encoding for c in r.get_summary().channels.values()} == {"msgpack"}


@pytest.mark.cpu
def test_wmm_record_from_a_raw_recording(run, tmp_path, capsys):
    raw, out = tmp_path / "raw.mcap", tmp_path / "ros2.mcap"
    write_recording(raw, run["msgs"])
    assert record_main(["--from", str(raw), "--out", str(out), "--format", "ros2", "--tf-hz", "50"]) == 0
    info, msgs = _read(out)
    assert info["profile"] == "ros2" and info["counts"]["/joint_states"] == len(run["truth"])
    assert info["counts"]["/tf"] == 21  # 0.4 s at 50 Hz, tick 0 included
    assert "messages on 5 topics" in capsys.readouterr().out
    assert record_main(["--from", str(tmp_path / "none.mcap"), "--out", str(out), "--format", "foxglove"]) == 2


def _resolve(value, path: str):
    """A Foxglove message path's fields (``.a.b[0].c``) on a decoded message (dict or protobuf)."""
    for name, idx in re.findall(r"\.([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)", path):
        value = value[name] if isinstance(value, dict) else getattr(value, name)
        for i in re.findall(r"\[(\d+)\]", idx):
            value = value[int(i)]
    return value


MODE_DEPENDENT = {"e_q"}  # joint tracking's error: this run tracks dual (e_ee, e_pose)


@pytest.mark.cpu
def test_the_layout_plots_channels_the_recording_has(foxglove):
    *_, info, msgs = foxglove
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    urdf = [x for x in three_d["layers"].values() if x["layerId"] == "foxglove.Urdf"]
    assert urdf and urdf[0]["sourceType"] == "topic" and urdf[0]["topic"] in info["channels"]
    assert three_d["followTf"] == "base_footprint"
    last = {t: d for t, _, _, d in msgs}
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert len(paths) > 40
    for p in paths:
        topic = p.split(".", 1)[0]
        assert topic in info["channels"], p
        if any(f".{m}[" in p for m in MODE_DEPENDENT):
            continue
        assert isinstance(_resolve(last[topic], p[len(topic):]), float | int), p

    def ids(node):
        return [node] if isinstance(node, str) else ids(node["first"]) + ids(node["second"])
    assert sorted(ids(layout["layout"])) == sorted(panels)


@pytest.mark.slow
def test_wmm_record_format_foxglove_of_a_running_set(procs, tmp_path):
    """`wmm record --format foxglove` beside a running set (one process, lockstep at 1x):
    protobuf transforms and JSON states from the live mesh, every message decodes."""
    robot, base, port_r = unique_robot(), free_port_base(1), free_port_base(1)
    log = tmp_path / "service.log"
    with log.open("wb") as err:
        procs.start([sys.executable, "-m", "services.cli", "service", "all", "--robot", robot, "--listen",
                     endpoint(base), "--duration", "0", "--telemetry-hz", "20"], stderr=err)
    assert wait_until(lambda: '"serving"' in log.read_text(errors="replace"), timeout=90, every=0.2), log.read_text()
    out = tmp_path / "live.mcap"
    rec = procs.start([sys.executable, "-m", "services.cli", "record", "--out", str(out), "--robot", robot,
                       "--connect", endpoint(base), "--listen", endpoint(port_r), "--format", "foxglove",
                       "--duration", "4"], stdout=subprocess.PIPE)
    try:
        rec.wait(timeout=90)
    except subprocess.TimeoutExpired:
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=15)
    assert rec.returncode == 0, rec.stderr.read().decode() if rec.stderr else ""
    info, msgs = _read(out)
    chans = info["channels"]
    assert chans["/tf"][1].name == "foxglove.FrameTransforms"
    assert {(e, s.encoding) for e, s, _ in chans.values()} <= {("protobuf", "protobuf"), ("json", "jsonschema")}
    assert len(msgs) == sum(info["counts"].values()) and info["counts"]["/tf"] > 10
    assert "/wmm/telemetry/arm" in chans and "/wmm/sim/truth" in chans
    truth_q = {tuple(d["q"]) for t, _, _, d in msgs if t == "/wmm/sim/truth"}
    # a measured state poses the link side estimated from its motor side (RobotState.q_est)
    measured_q = {tuple(link_side(np.array(d["theta"]), np.array(d["tau_t"]), NOMINAL_K_F).tolist())
                  for t, _, _, d in msgs if t == "/wmm/plant/state"}
    js = [tuple(j.position for j in d.joints[:7]) for t, _, _, d in msgs if t == "/joint_states"]
    # source "auto" (services/ecosystem/convert.py): the measured state poses the robot until the
    # first exact state arrives (a recorder joins a running set between two decimated truths),
    # the exact state from then on, value for value
    first = next(i for i, q in enumerate(js) if q in truth_q)
    assert set(js[:first]) <= measured_q and first <= 25, first  # truth every 20 ticks
    assert len(js) - first > 10 and set(js[first:]) <= truth_q
    assert info["metadata"]["wmm"]["robot"] == robot


def test_an_experiment_records_in_the_foxglove_format(tmp_path):
    """`wmm experiment --record F.mcap --format foxglove`: the same channels, and the arm's
    telemetry (VPFs, errors, estimates) as plottable JSON; every message decodes."""
    from experiments.experiments import run_experiment

    out = tmp_path / "exp.mcap"
    run_experiment("joint", "vdc", duration=0.2, record=str(out), record_format="foxglove")
    info, messages = _read(out)  # decodes every message
    channels = info["channels"]
    assert {"/tf", "/joint_states", "/wmm/telemetry/arm", "/wmm/telemetry/platform"} <= set(channels)
    assert {enc for enc, _, _ in channels.values()} <= {"protobuf", "json"}
    assert channels["/tf"][1].name == "foxglove.FrameTransforms"
    assert len(messages) == sum(info["counts"].values()) > 1000
