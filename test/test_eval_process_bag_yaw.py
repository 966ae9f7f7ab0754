"""``ttimpact process-bag`` with rotation compensation (``yaw_compensation``): the bag's own
``nav_msgs/Odometry`` yaw rates are integrated as the node does (processing/offline.py), and an
input without odometry is an error, never an uncompensated run."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.io.bag import BagError, BagWriter, read_yaw_rates, stamp_of_seconds
from ttimpact_ros.processing.offline import OfflineProcessor, Rejected, iter_estimates
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import make_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng
from ttimpact_ros.tools.cli import main

FPS, STILL_S, TURN_S, RATE = 100.0, 1.0, 2.0, 0.6     # rad/s: a robot turning on the spot
T0 = 100.0
FIELDS = ["left:90:0:2:8", "right:-90:0:2:8", "left45:45:0:2:8", "right45:-45:0:2:8"]


def _odometry(types, t: float, yaw_rate: float):
    """A nav_msgs/Odometry at ``t`` with only the yaw rate set (what compensation reads)."""
    sec, nsec = stamp_of_seconds(t)
    v3 = types["geometry_msgs/msg/Vector3"]
    return types["nav_msgs/msg/Odometry"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="odom"),
        child_frame_id="base_link",
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.zeros(36)),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=v3(x=0.0, y=0.0, z=0.0),
                                                   angular=v3(x=0.0, y=0.0, z=yaw_rate)),
            covariance=np.zeros(36)))


def _yaw(t: float) -> float:
    return RATE * min(max(t - T0 - STILL_S, 0.0), TURN_S)


@pytest.fixture(scope="module")
def turning_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A camera standing in a benchmark world, still 1 s, then turning on the spot at 0.6 rad/s
    for 2 s; odometry at 50 Hz on /odom, images at 100 Hz."""
    world = make_world(100, 0)
    cam, sensor = PanoramicCamera(), SensorModel()
    path = tmp_path_factory.mktemp("yaw") / "turn"        # a bag directory (MCAP)
    n = int((STILL_S + TURN_S) * FPS)
    with BagWriter(path, storage="mcap") as w:
        w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        w.add_topic("/odom", "nav_msgs/msg/Odometry")
        types = w.typestore.types
        for k in range(n):
            t = T0 + k / FPS
            if k % 2 == 0:
                turning = STILL_S <= t - T0 < STILL_S + TURN_S
                w.write("/odom", _odometry(types, t, RATE if turning else 0.0), t)
            pose = Pose2D(world.start.x_mm, world.start.y_mm, _yaw(t))
            raw = sensor.expose(cam.render(world.scene, pose), frame_rng(7, k))
            w.write_image("/camera/image_raw", t, raw)
    return path


def _energies(bag: Path) -> dict[str, np.ndarray]:
    rows = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
             {e.receptive_field: e.motion_energy for e in m.estimates})
            for _, m in iter_estimates(bag)]
    t = np.array([r[0] for r in rows])
    turning = (t - T0 >= STILL_S + 0.3) & (t - T0 < STILL_S + TURN_S)
    return {name: np.array([r[1][name] for r in rows])[turning] for name in rows[0][1]}


def test_the_bags_odometry_is_read(turning_bag: Path) -> None:
    stamps, rates, reports = read_yaw_rates(turning_bag, "odom")       # either spelling
    assert len(stamps) == 150 and reports == []
    assert stamps[0] == pytest.approx(T0) and max(rates) == RATE and min(rates) == 0.0
    with pytest.raises(BagError, match="no odometry topic '/cmd'"):
        read_yaw_rates(turning_bag, "/cmd")
    with pytest.raises(BagError, match="is sensor_msgs/msg/Image, not nav_msgs/msg/Odometry"):
        read_yaw_rates(turning_bag, "/camera/image_raw")


def test_compensation_removes_the_turn_from_the_energies(turning_bag: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    common = ["--no-progress", "-p", f"receptive_fields:={FIELDS}".replace("'", '"')]
    assert main(["process-bag", str(turning_bag), str(tmp_path / "raw"), *common]) == 0
    assert "rotation compensation" not in capsys.readouterr().err
    assert main(["process-bag", str(turning_bag), str(tmp_path / "comp"), *common,
                 "-p", "yaw_compensation:=true"]) == 0
    err = capsys.readouterr().err
    assert "rotation compensation: 150 odometry samples on /odom, 0 of 300 frames " \
        "uncompensated" in err, err
    raw, comp = _energies(tmp_path / "raw"), _energies(tmp_path / "comp")
    # a turn to the left streams the scene rightwards: the right side reads an approach and
    # the left a recession (the turn's signature: right minus left) -- until it is taken out.
    # Not all of it: the rendered frames alias (texture finer than the 2 deg columns), and the
    # aliased part does not move with the world, so a residual of the other sign is left
    # (measured: 0.044 -> -0.021 and 0.066 -> -0.021; a band-limited scene leaves 0.000)
    for a, b in (("right", "left"), ("right45", "left45")):
        turn_raw = np.mean(raw[a]) - np.mean(raw[b])
        turn_comp = np.mean(comp[a]) - np.mean(comp[b])
        assert turn_raw > 0.03 and abs(turn_comp) < 0.6 * turn_raw, (a, turn_raw, turn_comp)
    assert np.median(raw["right"]) > 0 > np.median(raw["left"])


def test_offline_compensation_is_the_integrated_yaw_of_the_samples_so_far() -> None:
    """Each frame sees only the odometry stamped up to it; a frame past max_odom_age_s of the
    newest sample is processed without compensation and counted."""
    frame = np.full((36, 180), 2000, np.uint16)
    proc = OfflineProcessor({"yaw_compensation": True, "max_odom_age_s": 0.2,
                             "receptive_fields": FIELDS})
    proc.set_odometry([0.0, 0.1, 0.2, math.nan], [1.0, 1.0, 1.0, 1.0])
    assert proc.odometry_rejected == 1
    assert proc._yaw_at(0.1) == 0.0                    # the first frame is the yaw's zero
    assert proc._yaw_at(0.35) == pytest.approx(0.25) and proc.uncompensated == 0
    # not covered: the previous frame's yaw held, as the node does
    assert proc._yaw_at(0.5) == pytest.approx(0.25) and proc.uncompensated == 1
    res = proc.process(0.6, frame)                     # processed, held yaw, counted
    assert not isinstance(res, Rejected) and len(res.estimates) == 4
    assert proc.uncompensated == 2
    with pytest.raises(ValueError, match="yaw_compensation is off"):
        OfflineProcessor().set_odometry([0.0], [0.0])
    # rotation_source: odom and auto read the odometry offline; imu cannot
    assert OfflineProcessor({"rotation_source": "auto"}).yaw is not None
    assert OfflineProcessor({"rotation_source": "odom"}).yaw is not None
    with pytest.raises(ValueError, match="rotation_source 'imu' needs processor_node"):
        OfflineProcessor({"rotation_source": "imu"})


def test_compensation_without_odometry_is_an_error(turning_bag: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    from ttimpact_ros.io.recording import RecordingWriter

    rec = tmp_path / "r.ttrec"
    with RecordingWriter(rec, 180, 36, pixel_format="mono16", fps=100.0) as w:
        for k in range(5):
            w.write(np.full((36, 180), 1000 + k, np.uint16), k / 100.0)
    assert main(["process-bag", str(rec), str(tmp_path / "o1"), "--no-progress",
                 "-p", "yaw_compensation:=true"]) == 2
    assert "only a bag carries it, the input is a binary source" in capsys.readouterr().err
    assert main(["process-bag", str(turning_bag), str(tmp_path / "o2"), "--no-progress",
                 "-p", "yaw_compensation:=true", "-p", "odom_topic:=/wheel_odom"]) == 2
    err = capsys.readouterr().err
    assert "no odometry topic '/wheel_odom'" in err and "odometry on /odom" in err
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()
