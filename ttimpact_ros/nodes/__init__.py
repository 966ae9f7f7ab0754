"""ROS 2 nodes: thin rclpy wrappers around the ROS-free layers; only this package (and the CLI
in :mod:`ttimpact_ros.tools`) imports rclpy.

- :mod:`.processor_node` -- ``processor_node``: ``camera/image_raw`` ->
  :class:`ttimpact_ros.processing.FrameProcessor` -> ``tti/estimate``, ``tti/lptc``,
  ``/diagnostics`` (decoding, timing, rejections and estimates all live in the processor)
- :mod:`.camera_node` -- ``camera_node``: OpenCV/V4L2 device or the simulator ->
  ``camera/image_raw``
- :mod:`.replay_node` -- ``replay_node``: any frame source (recording, bag, video) ->
  ``camera/image_raw``
- :mod:`.composed` -- ``ttimpact_composed``: camera (or replay) + processor in one process
- :mod:`.node_params` -- the camera and replay nodes' parameters (the processor's are
  :mod:`ttimpact_ros.processing.processor_schema`); :mod:`.param_bridge` turns a schema into
  ROS parameters; :mod:`.param_load` sets a parameter file on a running node
- :mod:`.qos` -- the QoS profiles (topic names: :mod:`ttimpact_ros.io.topics`); :mod:`.spin`
  -- the one ``main`` of every node
- :mod:`.harness` -- nodes as child processes and an in-process probe, for the tests, the
  demo and :mod:`.node_bench` (the latency benchmark)
"""

import os as _os

# One BLAS thread per node process unless the user says otherwise: the per-frame matrix
# products are small, and OpenBLAS worker threads that spin while the executor, DDS and source
# threads compete for two cores slowed the full-resolution unwrap from ~2 ms to > 100 ms.
# (Effective when this package is imported before numpy, as in every node entry point.)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
