# Processor parameters for #5's energy readout (the default until the interpolation readout
# replaced it; docs/accuracy.md): every field's seconds are its motion energy through the
# curve shipped for it (calibration_file auto = config/calibration_algorithm5.yaml, fitted in
# closed loop on this ring of the paper's 2 x 8 windows and the frontal looming field).
# Hand-written: the values are schema parameters (ttimpact params). Use:
#   processor_node --ros-args --params-file config/processor_energy.yaml
#   ttimpact process-bag IN OUT --params-file config/processor_energy.yaml
processor_node:
  ros__parameters:
    readout: "energy"
    # the gap its curves were fitted with (the 22.5 deg fields keep no calibrated range)
    min_flow_angle_deg: 30.0
    receptive_fields: [
      "right157:-157.5:0:2:8",
      "right135:-135:0:2:8",
      "right112:-112.5:0:2:8",
      "right:-90:0:2:8",
      "right67:-67.5:0:2:8",
      "right45:-45:0:2:8",
      "right22:-22.5:0:2:8",
      "front:0:0:2:8",
      "left22:22.5:0:2:8",
      "left45:45:0:2:8",
      "left67:67.5:0:2:8",
      "left:90:0:2:8",
      "left112:112.5:0:2:8",
      "left135:135:0:2:8",
      "left157:157.5:0:2:8",
      "rear:180:0:2:8",
      "looming/ahead:0:0:16:8"]
