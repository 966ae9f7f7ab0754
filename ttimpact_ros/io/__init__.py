"""Frame sources and sinks: ttimpact recordings, headerless raw dumps, rosbag2 bags (sqlite3
and MCAP), video files and the simulator, behind one interface
(:class:`~ttimpact_ros.io.sources.FrameSource`, :func:`~ttimpact_ros.io.sources.open_source`).
Pure numpy/OpenCV/rosbags: no rclpy here.

Modules:

- :mod:`.sources` -- the frame-source package: base class, one module per kind, the table of
  kinds with :func:`~ttimpact_ros.io.sources.open_source` and ``detect_kind``;
- :mod:`.sinks` -- :class:`~ttimpact_ros.io.sinks.FrameSink`, writing frame streams to a
  recording, a raw dump or a bag (``ttimpact convert``);
- :mod:`.recording` -- the ``.ttrec`` format: reader, writer, and ``write_simulation``;
- :mod:`.bag` -- rosbag2 bags through ``rosbags``: reader opening, topics, generic writer;
- :mod:`.salvage` -- the complete messages of a damaged bag, from its MCAP or SQLite files;
- :mod:`.image_codec` -- ``sensor_msgs/Image`` <-> numpy (mono8, mono16, 32FC1), and the
  luminance of colour, YUV 4:2:2, Bayer and compressed (JPEG, PNG) images;
- :mod:`.topics` -- the interface's topic names (nodes, bags, tools);
- :mod:`.typestore` -- the ``ttimpact_msgs`` types for rosbags' typestore.

Pixel scaling to [0, 1] is :mod:`ttimpact_ros.core.intensity` (re-exported here).
"""
from ttimpact_ros.io.image_codec import (UnsupportedEncoding, array_to_image_fields,
                                         compressed_to_luminance, image_to_array,
                                         image_to_luminance)
from ttimpact_ros.io.sources import (KINDS, FrameSource, SourceInfo, detect_kind,
                                     intensity_scale, open_source, to_float01)

__all__ = ["KINDS", "FrameSource", "SourceInfo", "UnsupportedEncoding",
           "array_to_image_fields", "compressed_to_luminance", "detect_kind", "image_to_array",
           "image_to_luminance", "intensity_scale",
           "open_source", "to_float01"]
