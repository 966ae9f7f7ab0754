"""ttimpact_ros: insect-inspired, contrast-independent time-to-impact estimation.

Layers (data flows one way, lower layers never import higher ones; docs/architecture.md,
checked by test/test_architecture.py)::

    core <- optics <- sim <- io <- processing <- evaluate <- tuning <- nodes <- tools

``core`` is the pure-numpy pipeline, ``processing`` the ROS-free frame -> estimate logic,
``nodes`` the only rclpy code (with the ``tools`` CLI).
"""
__version__ = "0.1.0"
