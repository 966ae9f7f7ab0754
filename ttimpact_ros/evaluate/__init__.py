"""Evaluation of the pipeline on the paper's experiment (docs/algorithm.md sections 4-5): the
frames each response needs (:mod:`.frames`), batched response sampling and statistics
(:mod:`.fitness`), the DIS optical-flow reference (:mod:`.dis`), small grids for tests
(:mod:`.grids`), the reproduction report and figures (:mod:`.report`, :mod:`.figures`) and
the drifting-texture contrast-invariance check (:mod:`.invariance`); the closed-loop
evaluations (accuracy, the ring's calibration, the avoidance benchmark) are
:mod:`.closed_loop`, and :mod:`.jsonio` writes their reports. No rclpy import; see
docs/evaluation.md. (Offline processing of recorded frames with the processor node's exact
per-frame logic is :mod:`ttimpact_ros.processing.offline`.)
"""
from .fitness import GridEvaluation, Responses, separation, statistics
from .frames import NO_MOTION_WARMUP_S, TARGET_LAG_S, FrameStore, RecordingPlan

__all__ = ["FrameStore", "GridEvaluation", "NO_MOTION_WARMUP_S", "RecordingPlan", "Responses",
           "TARGET_LAG_S", "separation", "statistics"]
