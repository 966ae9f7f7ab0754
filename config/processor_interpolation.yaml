# Processor parameters for the interpolation readout (ours, not the paper's: docs/accuracy.md,
# "The interpolation readout"): each field's seconds are |sin(azimuth)| / its image speed,
# measured by gradient interpolation on the log of the photoreceptor's input -- no fitted curve. The ring
# of 6 x 12 windows is the readout's choice (by the fit drives' score). These are the processor's
# defaults for #5 since this readout became the default; the file spells them out for tools and
# launch files that should not change with a default. Hand-written: the values are schema
# parameters (ttimpact params). Use:
#   processor_node --ros-args --params-file config/processor_interpolation.yaml
#   ttimpact process-bag IN OUT --params-file config/processor_interpolation.yaml
processor_node:
  ros__parameters:
    readout: "interpolation"
    min_flow_angle_deg: 20.0
    receptive_fields: [
      "right157:-157.5:0:6:12",
      "right135:-135:0:6:12",
      "right112:-112.5:0:6:12",
      "right:-90:0:6:12",
      "right67:-67.5:0:6:12",
      "right45:-45:0:6:12",
      "right22:-22.5:0:6:12",
      "front:0:0:6:12",
      "left22:22.5:0:6:12",
      "left45:45:0:6:12",
      "left67:67.5:0:6:12",
      "left:90:0:6:12",
      "left112:112.5:0:6:12",
      "left135:135:0:6:12",
      "left157:157.5:0:6:12",
      "rear:180:0:6:12",
      "looming/ahead:0:0:16:8"]
