"""Data components (read back by the stock parser), Euler angles, markers and the versioned XML."""

from __future__ import annotations

import math
import struct
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from qtm_rt.packet import QRTPacket

from twin.errors import ProtocolError, ScenarioError
from twin.paths import DEFAULT_SCENARIO
from twin.qtm import protocol as qp
from twin.qtm.components import (
    LEGACY_LAYOUT,
    SUPPORTED_COMPONENTS,
    encode_data,
    euler_deg,
    legacy_components,
    parse_components,
)
from twin.qtm.markers import (
    KHEPERA_CAP_MM,
    MarkerModel,
    MarkerNoise,
    marker_sets_for,
)
from twin.qtm.params import ParameterSource, parameters_xml, requested_sections
from twin.qtm.pose_noise import PoseNoise, noisy_body, rotation_rpy
from twin.robot.mocap import MocapConfig, MocapSensor
from twin.scenario import load_scenario

BODIES = ("khepera", "target")


def _model(**noise) -> MarkerModel:
    return MarkerModel(marker_sets_for(BODIES), MarkerNoise(**noise))


def _frame(occluded: bool = False) -> qp.QtmFrame:
    robot = qp.occluded_body() if occluded else qp.pose_to_body6d(0.5, -0.25, 0.058, 2.5)
    return qp.QtmFrame(1_230_000, 124, (robot, qp.pose_to_body6d(0.0, 0.0, 0.0, 0.0)))


def _rotation(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    return tuple((rx(roll) @ ry(pitch) @ rz(yaw)).flatten(order="F"))


@pytest.mark.parametrize("angles", [(0.0, 0.0, 143.0), (10.0, -20.0, 30.0), (-170.0, 5.0, -90.0)])
def test_euler_is_qualisys_standard_rx_ry_rz(angles):
    rotation = _rotation(*(math.radians(a) for a in angles))
    assert euler_deg(rotation) == pytest.approx(angles, abs=1e-9)


def test_every_component_parsed_by_the_stock_client():
    model = _model(occlusion_p=0.0)
    frame = _frame()
    markers = model.measure(7, frame.bodies)
    packet = QRTPacket(encode_data(frame, SUPPORTED_COMPONENTS, lambda: markers)[8:])
    assert (packet.timestamp, packet.framenumber, len(packet.components)) == (1_230_000, 124, 8)
    (position, rotation), _ = packet.get_6d()[1]
    (_, angles, residual), _ = packet.get_6d_euler_residual()[1]
    assert angles.a3 == pytest.approx(math.degrees(2.5), abs=1e-4)
    assert math.degrees(math.atan2(rotation.matrix[1], rotation.matrix[0])) == pytest.approx(
        angles.a3, abs=1e-4)
    assert residual.residual == pytest.approx(markers.body_residuals_mm[0], rel=1e-6)
    labelled = packet.get_3d_markers()[1]
    assert len(labelled) == 7
    for marker, offset in zip(labelled[:4], KHEPERA_CAP_MM, strict=True):
        distance = math.dist((marker.x, marker.y, marker.z), (position.x, position.y, position.z))
        assert distance == pytest.approx(math.hypot(*offset), abs=1.5)
    front = labelled[0]  # on the heading, 50 mm ahead
    assert math.atan2(front.y - position.y, front.x - position.x) == pytest.approx(2.5, abs=0.02)
    assert [m.id for m in packet.get_3d_markers_no_label()[1]] == list(range(1, 8))


def test_an_occluded_body_loses_its_markers():
    markers = _model(occlusion_p=0.0).measure(3, _frame(occluded=True).bodies)
    assert all(math.isnan(p[0]) for p in markers.positions_mm[:4])
    assert markers.visible == (4, 5, 6)
    assert math.isnan(markers.body_residuals_mm[0])
    packet = QRTPacket(encode_data(_frame(True), ("3dnolabels", "6dres"), lambda: markers)[8:])
    assert len(packet.get_3d_markers_no_label()[1]) == 3


def test_markers_are_deterministic_and_have_their_own_noise():
    bodies = _frame().bodies
    a, b = _model(seed=5), _model(seed=5)
    assert a.measure(10, bodies) == b.measure(10, bodies)
    assert a.measure(10, bodies) != a.measure(11, bodies)
    assert _model(seed=6).measure(10, bodies) != a.measure(10, bodies)
    lost = [math.isnan(r) for n in range(2000) for r in
            _model(seed=1, occlusion_p=0.05).measure(n, bodies).residuals_mm]
    assert 0.04 < sum(lost) / len(lost) < 0.06
    residuals = [r for n in range(500) for r in _model(noise_m=0.001).measure(n, bodies)
                 .residuals_mm if not math.isnan(r)]
    assert np.mean(residuals) == pytest.approx(1.0 * math.sqrt(8 / math.pi), rel=0.1)  # Maxwell


@pytest.mark.parametrize(("words", "message"), [
    (["2d"], "2d is not available"), (["6d", "force"], "force is not available"),
    ([], "a component is needed")])
def test_components_refused(words, message):
    with pytest.raises(ProtocolError, match=message):
        parse_components(words)


SOURCE = ParameterSource(100.0, 30.0, True, marker_sets_for(BODIES))


@pytest.mark.parametrize("minor", [4, 7, 8, 12, 14, 15, 16, 19, 20, 21, 23, 24, 25])
def test_parameters_in_the_layout_of_each_version(minor):
    root = ET.fromstring(parameters_xml(requested_sections(("all",)), SOURCE, (1, minor)))
    assert root.tag == f"QTM_Parameters_Ver_1.{minor}"
    assert [n.text for n in root.findall("*/Body/Name")] == list(BODIES)
    six, three, general = root.find("The_6D"), root.find("The_3D"), root.find("General")
    assert general.find("Frequency").text == "100"
    assert general.find("Start_On_External_Trigger").text == "True"
    assert (general.find("Start_On_Trigger_Software") is not None) == (minor >= 15)
    assert (general.find("EulerAngles") is not None) == (minor >= 21)
    assert int(three.find("Labels").text) == len(three.findall("Label")) == 7
    assert three.find("Label/Name").text == "khepera - 1"
    assert three.find("CalibrationTime") is not None  # the C++ SDK requires it at any version
    assert general.find("External_Time_Base/Enabled").text == "False"
    blocks = [b.tag for b in general if b.tag.lower().endswith("processing_actions")]
    assert len(blocks) == (3 if minor >= 14 else 1)
    assert (general.find("Processing_Actions/PreProcessing2D") is not None) == (minor >= 14)
    assert (general.find("Processing_Actions/ExportAviFile") is not None) == (minor >= 12)
    assert general.find("RealTime_Processing_Actions/SplineFill") is None
    assert len(general.findall("Camera")) == 4
    assert (six.find("Euler") is not None) == (minor >= 16)
    body = six.find("Body")
    if minor <= 20:
        assert six.find("Bodies").text == "2" and body.find("RGBColor") is not None
        assert len(body.findall("Point")) == 4 and body.find("Point/X").text == "50.000000"
    else:
        assert six.find("Bodies") is None and body.find("Color").get("R") == "255"
        points = body.findall("Points/Point")
        assert len(points) == 4 and points[0].get("Name") == "khepera - 1"
        assert body.find("Data_orientation").get("R11") == "1.000000"
        assert (body.find("Enabled") is not None) == (minor >= 24)


def test_parameters_before_6d_existed():
    root = ET.fromstring(parameters_xml(("general", "3d", "6d"), SOURCE, (1, 3)))
    assert root.find("The_6D") is None and root.find("The_3D/AxisUpwards").text == "+Z"


@pytest.mark.parametrize("section", ["analog", "force", "image", "gazevector", "eyetracker",
                                     "skeleton", "skeleton:global"])
def test_sections_without_data_are_valid_xml_without_it(section):
    text = parameters_xml(requested_sections((section,)), SOURCE, (1, 19))
    root = ET.fromstring(text)
    assert root.tag == "QTM_Parameters_Ver_1.19"
    assert [child.tag for child in root if isinstance(child.tag, str)] == []
    assert "khepera-twin" in text  # the twin names itself in a comment, nowhere else


def test_parameter_sections():
    assert requested_sections(()) == ("general", "3d", "6d")
    assert requested_sections(("6d", "6d")) == ("6d",)
    assert requested_sections(("6d", "analog")) == ("6d", "analog")
    with pytest.raises(ProtocolError, match="Parameters not available: calibration"):
        requested_sections(("calibration",))
    with pytest.raises(ProtocolError, match="unknown parameter section banana"):
        requested_sections(("banana",))


def _pose_std(bodies) -> np.ndarray:
    """Standard deviations of (x, y, z [m], roll, pitch, yaw [rad]) over 6D bodies."""
    rows = [(*(v / 1000.0 for v in b.position_mm), *np.radians(euler_deg(b.rotation)))
            for b in bodies]
    return np.std(np.asarray(rows), axis=0, ddof=1)


def test_static_6d_frames_have_the_configured_noise_on_every_axis_before_the_start():
    noise = PoseNoise(position_m=0.0004, yaw_rad=0.003, z_m=0.0006, tilt_rad=0.005, seed=3)
    bodies = [noisy_body(1.0, -0.5, 0.058, 0.7, noise, n, planar=True) for n in range(1, 4001)]
    configured = np.array([0.0004, 0.0004, 0.0006, 0.005, 0.005, 0.003])
    std = _pose_std(bodies)
    assert np.all(np.abs(std / configured - 1.0) < 0.10), std / configured
    again = noisy_body(1.0, -0.5, 0.058, 0.7, noise, 17, planar=True)
    assert again == bodies[16]  # frame n's noise depends on (seed, n) alone


def test_static_6d_frames_after_the_start_add_z_roll_pitch_to_the_plants_noise():
    """After the clock starts x, y, yaw come from the scenario's MoCap model, the rest from
    the stand-in: together the same six standard deviations."""
    config = MocapConfig(rate_hz=100.0, position_noise_m=0.0003, yaw_noise_rad=math.radians(0.1),
                         latency_s=0.006, dropout_rate=0.0, dropout_burst_s=0.05, blackouts_s=(),
                         z_noise_m=0.0003, tilt_noise_rad=math.radians(0.2))
    sensor = MocapSensor(config, 40 * 10**9, np.random.default_rng(1), np.random.default_rng(2))
    noise = PoseNoise(config.position_noise_m, config.yaw_noise_rad, config.z_noise_m,
                      config.tilt_noise_rad, seed=1)
    bodies = []
    for n in range(4000):
        frame = sensor.measure(n, 0.5, 0.25, 1.0)
        bodies.append(noisy_body(frame.x_m, frame.y_m, 0.058, frame.yaw_rad, noise, n + 7,
                                 planar=False))
    configured = np.array([0.0003, 0.0003, 0.0003, *[math.radians(0.2)] * 2, math.radians(0.1)])
    std = _pose_std(bodies)
    assert np.all(np.abs(std / configured - 1.0) < 0.10), std / configured


def test_pose_rotation_is_qtms_euler_convention():
    rotation = rotation_rpy(0.01, -0.02, 2.5)
    roll, pitch, yaw = np.radians(euler_deg(rotation))
    assert (roll, pitch, yaw) == pytest.approx((0.01, -0.02, 2.5), abs=1e-12)
    m = np.asarray(rotation).reshape(3, 3).T  # column-major
    assert m @ m.T == pytest.approx(np.eye(3), abs=1e-12)


def test_pre_1_8_layout_is_float64_and_padded():
    frame = qp.QtmFrame(0, 1, (qp.pose_to_body6d(1.0, 2.0, 0.058, 0.3),
                               qp.pose_to_body6d(-1.0, 0.5, 0.0, 0.0)))
    markers = MarkerModel(marker_sets_for(BODIES), MarkerNoise(occlusion_p=0.0)).measure(
        1, frame.bodies)
    old = legacy_components(("3d", "3dres", "3dnolabels", "6d", "6dres", "6deuler"), (1, 7))
    assert old[0] == LEGACY_LAYOUT and legacy_components(old[1:], (1, 8)) == old[1:]
    packet = encode_data(frame, old, lambda: markers)
    sizes = []
    offset = 8 + 16
    for _ in range(6):
        size, kind = struct.unpack_from("<II", packet, offset)
        count = struct.unpack_from("<I", packet, offset + 8)[0]
        sizes.append((kind, (size - 16) // count))
        if kind == 5:  # the SDK's Get6DOFBody before 1.8: doubles at +16 + i * 96
            x, y = struct.unpack_from("<2d", packet, offset + 16 + 96)
            assert (x, y) == (-1000.0, 500.0)
        offset += size
    assert sizes == [(1, 24), (9, 32), (2, 32), (5, 96), (11, 104), (6, 48)]
    assert offset == len(packet)


def test_six_axis_noise_keys_default_and_refuse_negative_values():
    scenario = load_scenario(DEFAULT_SCENARIO)
    assert scenario.mocap.z_noise_m == 0.0003
    assert scenario.mocap.tilt_noise_rad == pytest.approx(math.radians(0.2))
    for key in ("mocap.z_noise_m", "mocap.tilt_noise_deg"):
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            load_scenario(DEFAULT_SCENARIO, {key: -0.1})
