# Processor parameters for the energy readout on a ring of 10 x 12 windows and its calibration (an
# option: docs/accuracy.md, "Wider windows"). Hand-written: the values are schema parameters
# (ttimpact params), only four of them set here. Use:
#   processor_node --ros-args --params-file config/processor_ring10x12.yaml
#   ttimpact process-bag IN OUT --params-file config/processor_ring10x12.yaml
processor_node:
  ros__parameters:
    readout: "energy"
    # the gap its curves were fitted with (the 22.5 deg fields keep no calibrated range)
    min_flow_angle_deg: 30.0
    receptive_fields: [
      "right157:-157.5:0:10:12",
      "right135:-135:0:10:12",
      "right112:-112.5:0:10:12",
      "right:-90:0:10:12",
      "right67:-67.5:0:10:12",
      "right45:-45:0:10:12",
      "right22:-22.5:0:10:12",
      "front:0:0:10:12",
      "left22:22.5:0:10:12",
      "left45:45:0:10:12",
      "left67:67.5:0:10:12",
      "left:90:0:10:12",
      "left112:112.5:0:10:12",
      "left135:135:0:10:12",
      "left157:157.5:0:10:12",
      "rear:180:0:10:12",
      "looming/ahead:0:0:16:8"]
    calibration_file: "config/calibration_algorithm5_ring10x12.yaml"
