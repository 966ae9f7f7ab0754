"""The camera, replay and unwrap nodes' own parameters, in the form of the core schema (no rclpy
import). The processor's are :mod:`ttimpact_ros.processing.processor_schema`; all go through
:mod:`.param_bridge` into ROS parameter descriptors and through ``ttimpact params`` into the docs.
"""
from __future__ import annotations

from ttimpact_ros.io.topics import ESTIMATE_TOPIC
from ttimpact_ros.processing.processor_schema import NodeParam
from ttimpact_ros.processing.processor_schema import bool_param as _b
from ttimpact_ros.processing.processor_schema import choice_param as _c
from ttimpact_ros.processing.processor_schema import float_param as _f
from ttimpact_ros.processing.processor_schema import int_param as _i
from ttimpact_ros.processing.processor_schema import string_param as _s

CAMERA_PARAMS: tuple[NodeParam, ...] = (
    _s("device", "",
       "OpenCV/V4L2 device: index ('0') or path ('/dev/video0'); '' = the simulator",
       read_only=True),
    _s("frame_id", "ttimpact_camera", "frame_id of the published images (optical frame)"),
    _f("rate_hz", 100.0, 0.1, 1000.0, "Hz", "frame rate (simulator and device request)",
       read_only=True),
    _i("width", 0, 0, 8192, "px", "device frame width request (0 = device default)",
       read_only=True),
    _i("height", 0, 0, 8192, "px", "device frame height request (0 = device default)",
       read_only=True),
    _i("bits", 12, 8, 16, "bit", "significant bits of the published mono16 data",
       read_only=True),
    _f("retry_period_s", 1.0, 0.05, 60.0, "s",
       "period between attempts to (re)open a lost or missing device"),
    _b("autostart", True,
       "configure and activate at start-up (false: wait for lifecycle transitions)",
       read_only=True),
    _c("sim_output", "panoramic", ("panoramic", "annular"),
       "simulator output: 36 x 180 panorama, or full-resolution annular sensor frames",
       read_only=True),
    _s("sim_spec", "posts",
       "simulator when device is '': 'posts' (a robot looping past textured posts) or a "
       "'sim:...' frame-source spec (e.g. 'sim:rail', the paper's rail run)",
       read_only=True),
)

REPLAY_PARAMS: tuple[NodeParam, ...] = (
    _s("source", "", "frame source: binary recording, bag directory/file or video",
       read_only=True),
    _s("bag_topic", "", "image topic to read from a bag ('' = the only image topic)",
       read_only=True),
    _s("frame_id", "", "frame_id of the published images ('' = the source's, else "
       "'ttimpact_camera')"),
    _c("pace", "rate", ("rate", "max", "lockstep"),
       "'rate': recorded rate x rate_factor; 'max': as fast as possible; 'lockstep': each "
       "frame after the processor's estimate for the previous one (as fast as it takes them)"),
    _f("rate_factor", 1.0, 1e-3, 1e3, "", "playback speed relative to the recording (pace "
       "'rate')"),
    _s("lockstep_topic", ESTIMATE_TOPIC, "estimate topic acknowledged in pace 'lockstep'",
       read_only=True),
    _f("lockstep_timeout_s", 1.0, 0.01, 60.0, "s",
       "pace 'lockstep': send the next frame anyway after this long without an estimate"),
    _b("loop", False, "start again at the end of the source"),
    _i("max_frames", 0, 0, 2**31 - 1, "", "stop after publishing this many frames, over all "
       "loops (0 = no limit)", read_only=True),
    _b("restamp", False,
       "stamp frames with the wall clock at publication instead of the recorded time"),
    _b("publish_clock", False, "publish /clock from the frame times (for use_sim_time)",
       read_only=True),
    _f("start_delay_s", 0.5, 0.0, 60.0, "s",
       "wait this long (and for a subscriber) before the first frame", read_only=True),
    _b("wait_for_subscriber", True, "do not publish before camera/image_raw has a subscriber",
       read_only=True),
    _b("shutdown_on_end", False, "exit (code 0) at the end of the source instead of idling",
       read_only=True),
)

UNWRAP_PARAMS: tuple[NodeParam, ...] = (
    _s("lens_file", "", "lens calibration YAML of the annular frames ('' = config/lens.yaml); "
       "give the processor's lens_file the same", read_only=True),
    _i("mono16_bits", 12, 8, 16, "bit",
       "significant bits of mono16 input (12: data in 0..4095, as the camera's 'bits'); data "
       "beyond them are counted as clipped"),
    _i("opencv_threads", 1, 0, 64, "",
       "OpenCV threads of this process (0 = OpenCV's default, one per core): on shared cores "
       "worker threads made the unwrap slower, not faster", read_only=True),
)
