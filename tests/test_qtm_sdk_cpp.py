"""What the ROS drivers built on Qualisys' C++ SDK send and check, replayed at the protocol level.

Written from the SDK's public source (qualisys/qualisys_cpp_sdk, tag ``rt_protocol_1.25``, the
generation the drivers vendor: ``RTProtocol.cpp`` ``Connect``, ``SetVersion``, ``GetState``,
``ReadSettings``, ``ReadGeneralSettings``, ``Read3DSettings``, ``Read6DOFSettings``,
``StreamFrames``, ``GetCurrentFrame``; ``RTPacket.cpp`` ``SetData`` and the ``Get*`` decoders)
and from the drivers' call sequences:

- mocap4r2's qualisys driver: ``Connect(host, 22222, 0, 1, 7)`` (the SDK adds 1 to the base
  port: the little-endian port), ``Read6DOFSettings``, then ``GetCurrentFrame(3D + 6D)`` polled.
- KumarRobotics mocap_qualisys: ``Connect(..., 1, 18)``, ``Read6DOFSettings`` (fatal without
  data), ``ReadCameraSystemSettings`` (fatal if false), ``GetSystemFrequency``,
  ``StreamFrames(AllFrames, [UDP port], 6D)``.
- IMRCLab libmotioncapture: ``Connect(..., 1, 19)``, ``Read6DOFSettings`` (names from it),
  ``StreamFrames(AllFrames, UDP port, 6DEuler + 3DNoLabels)``.

The SDK's XML parser (CMarkup) finds a child element only *after* the previous one it found, so
``SdkXml`` here reads in exactly the SDK's order and fails naming the first element it misses. Data
packets are decoded at the SDK's byte offsets (``pData + 16 + i * 48`` and so on), in the pre-1.8
layout (float64) for a 1.7 client.
"""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from twin.paths import DEFAULT_SCENARIO
from twin.qtm.markers import KHEPERA_CAP_MM
from twin.scenario import load_scenario
from twin.standin.loop_thread import LoopThread
from twin.standin.serve import ServeConfig, TwinServer

WELCOME = b"QTM RT Interface connected"


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """``twin serve`` in process (default scenario, robot and target bodies), clock not started:
    the robot stands at its initial pose, as before any lab run."""
    scenario = load_scenario(DEFAULT_SCENARIO, {"duration_s": 30.0})
    config = ServeConfig(qtm_port=0, robot_port=0, target_body="target", discovery_port=None,
                         save_dir=tmp_path_factory.mktemp("saves"), linger_s=0.0)
    with LoopThread() as loop:
        server = TwinServer(scenario, config)
        loop.run(server.start())
        asyncio.run_coroutine_threadsafe(server.run(), loop.loop)
        yield server
        loop.run(server.close())


class SdkConnection:
    """The blocking client side of ``CRTProtocol`` as far as the drivers use it."""

    def __init__(self, port: int, major: int, minor: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.version = (major, minor)
        kind, payload = self.receive()
        assert kind == 1 and payload.startswith(WELCOME)  # Connect: strncmp on the welcome text
        text = f"Version {major}.{minor}"
        assert self.command(text) == (1, f"Version set to {major}.{minor}".encode())  # strcmp
        state = "GetState" if minor > 9 else "GetLastEvent"  # GetState before 1.10
        self.send(1, state.encode())
        kind, payload = self.receive(skip_events=False)
        assert kind == 6 and len(payload) == 1  # an event packet: the state

    def send(self, kind: int, payload: bytes) -> None:
        data = payload + b"\0"
        self.sock.sendall(struct.pack("<II", 8 + len(data), kind) + data)

    def receive(self, skip_events: bool = True) -> tuple[int, bytes]:
        while True:
            size, kind = struct.unpack("<II", self._exact(8))
            payload = self._exact(size - 8)
            if not (skip_events and kind == 6):
                return kind, payload

    def _exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            assert chunk, "connection closed"
            data += chunk
        return data

    def command(self, text: str) -> tuple[int, bytes]:
        """SendCommand with a response: the first command or error packet."""
        self.send(1, text.encode())
        while True:
            kind, payload = self.receive()
            if kind in (0, 1):
                return kind, payload.split(b"\0", 1)[0]

    def read_settings(self, section: str) -> ET.Element:
        """ReadSettings: GetParameters, then the first XML packet (an error fails)."""
        self.send(1, f"GetParameters {section}".encode())
        while True:
            kind, payload = self.receive()
            assert kind != 0, payload
            if kind == 2:
                return ET.fromstring(payload.split(b"\0", 1)[0])

    def data_packet(self) -> bytes:
        """The next data packet, header included (what ``CRTPacket::SetData`` gets)."""
        while True:
            size, kind = struct.unpack("<II", self._exact(8))
            payload = self._exact(size - 8)
            assert kind != 0, payload
            if kind == 3:
                return struct.pack("<II", size, kind) + payload

    def close(self) -> None:
        self.sock.close()


class SdkXml:
    """CMarkup as the SDK uses it: ``find`` searches the children after the last one found."""

    def __init__(self, element: ET.Element) -> None:
        self.stack = [(element, -1)]

    def find(self, tag: str, required: bool = True) -> ET.Element | None:
        element, position = self.stack[-1]
        children = list(element)
        for i in range(position + 1, len(children)):
            if children[i].tag == tag:
                self.stack[-1] = (element, i)
                return children[i]
        assert not required, f"the SDK's parser misses <{tag}> in <{element.tag}> (in its order)"
        return None

    def data(self, tag: str) -> str:
        return (self.find(tag).text or "").strip()

    def into(self) -> None:
        element, position = self.stack[-1]
        self.stack.append((list(element)[position], -1))

    def out(self) -> None:
        self.stack.pop()


def read_bool(xml: SdkXml, tag: str) -> bool:
    value = xml.data(tag).lower()
    assert value in ("true", "false"), f"{tag}: {value!r}"
    return value == "true"


def read_general_settings(root: ET.Element, minor: int) -> dict:
    """ReadGeneralSettings of rt_protocol_1.25, element by element, in its order."""
    xml = SdkXml(root)
    xml.find("General")
    xml.into()
    settings = {"frequency": int(xml.data("Frequency")),
                "capture_time": float(xml.data("Capture_Time")),
                "external_trigger": read_bool(xml, "Start_On_External_Trigger")}
    if minor > 14:
        for tag in ("Start_On_Trigger_NO", "Start_On_Trigger_NC", "Start_On_Trigger_Software"):
            read_bool(xml, tag)
    xml.find("External_Time_Base")
    xml.into()
    settings["time_base"] = xml.data("Enabled").lower() == "true"
    assert xml.data("Signal_Source").lower() in ("control port", "ir receiver", "smpte", "irig",
                                                 "video sync")
    assert xml.data("Signal_Mode").lower() in ("periodic", "non-periodic")
    for tag in ("Frequency_Multiplier", "Frequency_Divisor", "Frequency_Tolerance"):
        assert xml.data(tag).isdigit(), tag
    nominal = xml.data("Nominal_Frequency").lower()
    assert nominal == "none" or float(nominal) > 0
    assert xml.data("Signal_Edge").lower() in ("negative", "positive")
    assert xml.data("Signal_Shutter_Delay").isdigit()
    float(xml.data("Non_Periodic_Timeout"))
    xml.out()
    if xml.find("External_Timestamp", required=False) is not None:
        xml.into()
        xml.out()
    blocks = ("Processing_Actions", "RealTime_Processing_Actions", "Reprocessing_Actions")
    for i, block in enumerate(blocks[:3 if minor > 13 else 1]):
        xml.find(block)
        xml.into()
        if minor > 13:
            xml.data("PreProcessing2D")
        xml.data("Tracking")
        tags = ["AIM", "Track6DOF", "ForceData"] + (["GazeVector"] if minor > 11 else [])
        if i != 1:
            tags = ["TwinSystemMerge", "SplineFill", *tags, "ExportTSV", "ExportC3D",
                    "ExportMatlabFile"] + (["ExportAviFile"] if minor > 11 else [])
        for tag in tags:
            xml.data(tag)
        xml.out()
    if (euler := xml.find("EulerAngles", required=False)) is not None:
        settings["euler"] = tuple(euler.get(k) for k in ("First", "Second", "Third"))
    settings["cameras"] = []
    while xml.find("Camera", required=False) is not None:
        xml.into()
        settings["cameras"].append(_read_camera(xml, minor))
        xml.out()
    return settings


def _read_camera(xml: SdkXml, minor: int) -> dict:
    camera = {"id": int(xml.data("ID")), "model": xml.data("Model").lower()}
    xml.find("Underwater", required=False)
    xml.find("Supports_HW_Sync", required=False)
    camera["serial"] = int(xml.data("Serial"))
    assert xml.data("Mode").lower() in ("marker", "marker intensity", "video")
    if minor > 11:
        int(xml.data("Video_Frequency"))
    xml.find("Video_Resolution", required=False)
    xml.find("Video_Aspect_Ratio", required=False)
    for block in ("Video_Exposure", "Video_Flash_Time", "Marker_Exposure", "Marker_Threshold"):
        xml.find(block)
        xml.into()
        assert [int(xml.data(t)) >= 0 for t in ("Current", "Min", "Max")] == [True] * 3
        xml.out()
    xml.find("Position")
    xml.into()
    camera["position"] = tuple(float(xml.data(t)) for t in ("X", "Y", "Z"))
    rotation = np.zeros((3, 3))
    for column in range(3):
        for row in range(3):
            rotation[row, column] = float(xml.data(f"Rot_{row + 1}_{column + 1}"))
    camera["rotation"] = rotation
    xml.out()
    int(xml.data("Orientation"))
    for block, tags in (("Marker_Res", ("Width", "Height")), ("Video_Res", ("Width", "Height")),
                        ("Marker_FOV", ("Left", "Top", "Right", "Bottom")),
                        ("Video_FOV", ("Left", "Top", "Right", "Bottom"))):
        xml.find(block)
        xml.into()
        camera[block] = tuple(int(xml.data(t)) for t in tags)
        xml.out()
    for port, block in enumerate(("Sync_Out", "Sync_Out2", "Sync_Out_MT")):
        if xml.find(block, required=False) is None:
            continue
        xml.into()
        if port < 2:
            mode = xml.data("Mode").lower()
            assert mode in ("shutter out", "multiplier", "divisor", "camera independent",
                            "measurement time", "continuous 100hz")
            if mode in ("multiplier", "divisor", "camera independent"):
                xml.data("Value")
                xml.data("Duty_Cycle")
        assert xml.data("Signal_Polarity").lower() in ("negative", "positive")
        xml.out()
    return camera


def read_3d_settings(root: ET.Element) -> dict:
    """Read3DSettings of rt_protocol_1.25 (CalibrationTime required at any version)."""
    xml = SdkXml(root)
    if xml.find("The_3D", required=False) is None:
        return {}
    xml.into()
    assert xml.data("AxisUpwards").lower() in ("+x", "-x", "+y", "-y", "+z", "-z")
    xml.data("CalibrationTime")
    labels = []
    for _ in range(int(xml.data("Labels"))):
        xml.find("Label")
        xml.into()
        labels.append(xml.data("Name"))
        xml.find("RGBColor", required=False)
        xml.out()
    return {"labels": labels}


def read_6dof_settings(root: ET.Element, minor: int) -> list[dict]:
    """Read6DOFSettings of rt_protocol_1.25: the 1.21 layout from minor 21, else the old one."""
    xml = SdkXml(root)
    bodies = []
    if xml.find("The_6D", required=False) is None:
        return bodies
    xml.into()
    if minor > 20:
        while xml.find("Body", required=False) is not None:
            xml.into()
            body = {"name": xml.data("Name")}
            if minor > 23:
                body["enabled"] = xml.data("Enabled") == "true"
            color = xml.find("Color")
            assert all(color.get(c) is not None for c in "RGB")
            for tag in ("MaximumResidual", "MinimumMarkersInBody", "BoneLengthTolerance"):
                float(xml.data(tag))
            assert xml.find("Filter").get("Preset") is not None
            body["points"] = []
            if xml.find("Points", required=False) is not None:
                xml.into()
                while (point := xml.find("Point", required=False)) is not None:
                    body["points"].append(tuple(float(point.get(k)) for k in "XYZ"))
                xml.out()
            origin = xml.find("Data_origin")
            orientation = xml.find("Data_orientation")
            assert origin.text == orientation.text  # the SDK fails when they differ
            assert origin.get("Relative_body") == orientation.get("Relative_body")
            assert all(orientation.get(f"R{r}{c}") for r in "123" for c in "123")
            bodies.append(body)
            xml.out()
        return bodies
    for _ in range(int(xml.data("Bodies"))):
        xml.find("Body")
        xml.into()
        body = {"name": xml.data("Name"), "color": int(xml.data("RGBColor")), "points": []}
        while xml.find("Point", required=False) is not None:
            xml.into()
            body["points"].append(tuple(float(xml.data(t)) for t in "XYZ"))
            xml.out()
        bodies.append(body)
        xml.out()
    if minor > 15 and xml.find("Euler", required=False) is not None:
        xml.into()
        assert [xml.data(t) for t in ("First", "Second", "Third")] == ["Roll", "Pitch", "Yaw"]
        xml.out()
    return bodies


def components(packet: bytes) -> dict[int, int]:
    """CRTPacket::SetData: component type -> offset of its header, from mpData + 24."""
    count = struct.unpack_from("<I", packet, 20)[0]
    found, offset = {}, 24
    for _ in range(count):
        size, kind = struct.unpack_from("<II", packet, offset)
        found[kind] = offset
        offset += size
    assert offset == len(packet) == struct.unpack_from("<I", packet, 0)[0]
    return found


def get_6dof_body(packet: bytes, base: int, i: int, minor: int) -> tuple[np.ndarray, np.ndarray]:
    """CRTPacket::Get6DOFBody: floats at +16 + 48 i from 1.8, doubles at +16 + 96 i before."""
    if minor > 7:
        values = struct.unpack_from("<12f", packet, base + 16 + 48 * i)
    else:
        values = struct.unpack_from("<12d", packet, base + 16 + 96 * i)
    return np.array(values[:3]), np.array(values[3:]).reshape(3, 3).T


def get_3d_marker(packet: bytes, base: int, i: int, minor: int) -> np.ndarray:
    """CRTPacket::Get3DMarker: floats at +16 + 12 i from 1.8, doubles at +16 + 24 i before."""
    if minor > 7:
        return np.array(struct.unpack_from("<3f", packet, base + 16 + 12 * i))
    return np.array(struct.unpack_from("<3d", packet, base + 16 + 24 * i))


def assert_pose_and_cap(position, rotation, markers) -> None:
    """A well-decoded robot: a rotation matrix, at the initial pose's height, and its cap's
    markers where the pose puts them (within the marker noise)."""
    assert rotation @ rotation.T == pytest.approx(np.eye(3), abs=1e-5)
    assert 57.0 < position[2] < 59.0 and np.all(np.abs(position) < 20000.0)
    for marker, offset in zip(markers, KHEPERA_CAP_MM[:len(markers)], strict=True):
        if not np.isnan(marker).any():
            assert np.linalg.norm(marker - (position + rotation @ np.array(offset))) < 3.0


def _bodies_expected(bodies: list[dict]) -> None:
    assert [b["name"] for b in bodies] == ["khepera", "target"]
    assert bodies[0]["points"] == [tuple(p) for p in KHEPERA_CAP_MM]


def test_mocap4r2_protocol_1_7_polls_3d_and_6d_in_the_old_layout(twin):
    sdk = SdkConnection(twin.qtm_port, 1, 7)
    _bodies_expected(read_6dof_settings(sdk.read_settings("6D"), 7))
    numbers = []
    for _ in range(5):  # the driver's 10 Hz timer: GetCurrentFrame(cComponent3d + cComponent6d)
        sdk.send(1, b"GetCurrentFrame 3D 6D ")
        packet = sdk.data_packet()
        found = components(packet)
        assert set(found) == {1, 5}
        count_3d = struct.unpack_from("<I", packet, found[1] + 8)[0]
        assert count_3d == 7  # every labelled marker of both bodies
        assert struct.unpack_from("<I", packet, found[5] + 8)[0] == 2
        position, rotation = get_6dof_body(packet, found[5], 0, 7)
        markers = [get_3d_marker(packet, found[1], i, 7) for i in range(4)]
        assert_pose_and_cap(position, rotation, markers)
        numbers.append(struct.unpack_from("<I", packet, 16)[0])
    assert numbers == sorted(set(numbers))
    sdk.close()


def _general_checks(settings: dict, twin: TwinServer) -> None:
    assert settings["frequency"] == round(twin.scenario.mocap.rate_hz)  # GetSystemFrequency
    assert settings["capture_time"] == pytest.approx(twin.scenario.duration_s)
    assert len(settings["cameras"]) == 4
    for camera in settings["cameras"]:  # each camera looks at the arena from above
        axis = camera["rotation"][:, 2]
        toward_origin = -np.array(camera["position"]) / np.linalg.norm(camera["position"])
        assert axis @ toward_origin == pytest.approx(1.0)
        assert np.linalg.det(camera["rotation"]) == pytest.approx(1.0)


@pytest.mark.parametrize("udp", [False, True], ids=["tcp", "udp"])
def test_kumarrobotics_mocap_qualisys_1_18(twin, udp):
    sdk = SdkConnection(twin.qtm_port, 1, 18)
    bodies = read_6dof_settings(sdk.read_settings("6D"), 18)
    _bodies_expected(bodies)  # "Reading 6DOF body settings failed" is fatal in the driver
    _general_checks(read_general_settings(sdk.read_settings("General"), 18), twin)
    receiver = None
    if udp:
        receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        receiver.bind(("127.0.0.1", 0))
        receiver.settimeout(5.0)
        sdk.send(1, f"StreamFrames AllFrames UDP:{receiver.getsockname()[1]} 6D ".encode())
    else:
        sdk.send(1, b"StreamFrames AllFrames 6D ")
    numbers = []
    for _ in range(20):
        packet = receiver.recv(65536) if udp else sdk.data_packet()
        found = components(packet)
        assert set(found) == {5} and struct.unpack_from("<I", packet, found[5] + 8)[0] == 2
        position, rotation = get_6dof_body(packet, found[5], 0, 18)
        assert_pose_and_cap(position, rotation, [])
        numbers.append(struct.unpack_from("<I", packet, 16)[0])
    assert numbers == list(range(numbers[0], numbers[0] + 20))  # AllFrames: none skipped
    sdk.send(1, b"StreamFrames Stop")
    assert sdk.command("ByteOrder") == (1, b"Byte order is little endian")
    if receiver is not None:
        receiver.close()
    sdk.close()


def test_libmotioncapture_1_19_udp_6deuler_and_3dnolabels(twin):
    sdk = SdkConnection(twin.qtm_port, 1, 19)
    names = [b["name"] for b in read_6dof_settings(sdk.read_settings("6D"), 19)]
    assert names == ["khepera", "target"]  # the library builds its body names from these
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(5.0)
    sdk.send(1, f"StreamFrames AllFrames UDP:{receiver.getsockname()[1]} 6DEuler 3DNoLabels "
             .encode())
    for _ in range(10):
        packet = receiver.recv(65536)
        found = components(packet)
        assert set(found) == {6, 2}
        base = found[6]
        assert struct.unpack_from("<I", packet, base + 8)[0] == 2
        _x, _y, z, roll, pitch, yaw = struct.unpack_from("<6f", packet, base + 16)  # 24 B
        assert 57.0 < z < 59.0 and abs(roll) < 2.0 and abs(pitch) < 2.0 and -180 < yaw <= 180
        count = struct.unpack_from("<I", packet, found[2] + 8)[0]
        ids = [struct.unpack_from("<I", packet, found[2] + 28 + 16 * i)[0] for i in range(count)]
        assert 0 < count <= 7 and ids == sorted(set(ids))  # unlabelled: the visible ones
    sdk.send(1, b"StreamFrames Stop")
    receiver.close()
    sdk.close()


def test_older_libmotioncapture_1_7_polls_6deuler_and_3dnolabels_in_the_old_layout(twin):
    """The older libmotioncapture Qualisys backend (USC-ACTLab): Connect(..., 1, 7),
    Read6DOFSettings, GetQTMVersion(buf, 255), then GetCurrentFrame polled."""
    sdk = SdkConnection(twin.qtm_port, 1, 7)
    assert [b["name"] for b in read_6dof_settings(sdk.read_settings("6D"), 7)] == [
        "khepera", "target"]
    kind, text = sdk.command("QTMVersion")
    assert kind == 1 and text.startswith(b"QTM Version is ")
    for _ in range(3):
        sdk.send(1, b"GetCurrentFrame 6DEuler 3DNoLabels ")
        packet = sdk.data_packet()
        found = components(packet)
        assert set(found) == {6, 2}
        # Get6DOFEulerBody before 1.8: six doubles at +16 + 48 i
        x, y, z, roll, pitch, yaw = struct.unpack_from("<6d", packet, found[6] + 16)
        assert 57.0 < z < 59.0 and abs(roll) < 2.0 and abs(pitch) < 2.0 and -180 < yaw <= 180
        count = struct.unpack_from("<I", packet, found[2] + 8)[0]
        # Get3DNoLabelsMarker before 1.8: three doubles, then the id at +40, 32 B a marker
        ids = [struct.unpack_from("<I", packet, found[2] + 40 + 32 * i)[0] for i in range(count)]
        assert 0 < count <= 7 and ids == sorted(set(ids)) and ids[0] >= 1
        marker = np.array(struct.unpack_from("<3d", packet, found[2] + 16))
        assert np.linalg.norm(marker[:2] - np.array([x, y])) < 120.0  # on the robot's cap
    sdk.close()


@pytest.mark.parametrize("minor", [1, 7, 8, 10, 14, 15, 18, 19, 21, 25])
def test_every_version_negotiates_and_its_settings_parse(twin, minor):
    sdk = SdkConnection(twin.qtm_port, 1, minor)
    assert sdk.command("Version") == (1, f"Version is 1.{minor}".encode())
    settings = read_general_settings(sdk.read_settings("General"), minor)
    assert len(settings["cameras"]) == 4 and ("euler" in settings) == (minor >= 21)
    assert len(read_3d_settings(sdk.read_settings("3D"))["labels"]) == 7  # Read3DSettings
    bodies = read_6dof_settings(sdk.read_settings("6D"), minor)
    assert [b["name"] for b in bodies] == ([] if minor < 4 else ["khepera", "target"])
    for section in ("Analog", "Force", "Image", "GazeVector", "EyeTracker", "Skeleton"):
        root = sdk.read_settings(section)  # valid XML, and no such data
        assert root.tag == f"QTM_Parameters_Ver_1.{minor}"
        assert [c.tag for c in root if isinstance(c.tag, str)] == []
    sdk.close()


def test_versions_the_twin_does_not_speak_are_refused_in_qtms_words(twin):
    sock = socket.create_connection(("127.0.0.1", twin.qtm_port), timeout=5.0)
    sdk = SdkConnection.__new__(SdkConnection)
    sdk.sock = sock
    sdk.receive()
    for text in ("Version 1.0", "Version 1.26", "Version 2.1"):
        assert sdk.command(text) == (0, b"Version NOT supported")
    sock.close()


def test_static_robot_before_the_start_is_noisy_on_all_six_axes(twin):
    sdk = SdkConnection(twin.qtm_port, 1, 25)
    sdk.send(1, b"StreamFrames AllFrames 6DEuler ")
    poses = []
    for _ in range(30):
        packet = sdk.data_packet()
        poses.append(struct.unpack_from("<6f", packet, components(packet)[6] + 16))
    sdk.send(1, b"StreamFrames Stop")
    sdk.close()
    spread = np.std(np.asarray(poses), axis=0)
    assert np.all(spread > 0), spread  # z, roll and pitch included: no axis is constant
    assert spread[2] < 2.0 and spread[3] < 1.0 and spread[4] < 1.0
    assert math.isfinite(float(np.mean(np.asarray(poses)[:, 5])))
