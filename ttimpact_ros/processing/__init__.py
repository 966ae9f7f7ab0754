"""The ROS-free processing layer: how a frame becomes an estimate, for the live node and for
offline tools alike.

- :mod:`.frame_processor` -- :class:`FrameProcessor`: a native image (or an Image-like
  message) -> working image -> pipeline step -> one estimate per receptive field; timing
  rules (restarts, rejected stamps) and every bad-input rejection (:class:`FrameRejected`)
- :mod:`.estimation` -- motion energy -> seconds, level and confidence (calibration per
  receptive field)
- :mod:`.processor_schema` -- the processor's parameters (the core schema plus its own), their
  defaults per algorithm, cross-parameter rules and ROS parameter-file reading
- :mod:`.offline` -- a whole frame source through the same processor into a bag (and CSV)

``ttimpact_ros.nodes`` wraps this layer in rclpy nodes; nothing here imports rclpy.
"""
from .estimation import LEVEL_NAMES, Estimate, Estimator, estimators_for
from .frame_processor import FrameProcessor, FrameRejected, FrameResult
from .offline import OfflineProcessor, process_source
from .processor_schema import (PROCESSOR_PARAMS, PROCESSOR_SCHEMA, processor_values,
                               read_parameter_file)

__all__ = ["Estimate", "Estimator", "FrameProcessor", "FrameRejected", "FrameResult",
           "LEVEL_NAMES", "OfflineProcessor", "PROCESSOR_PARAMS", "PROCESSOR_SCHEMA",
           "estimators_for", "process_source", "processor_values", "read_parameter_file"]
