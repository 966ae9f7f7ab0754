# All receptive fields' estimates for one input image.
# Published once per processed image and never otherwise: while the input is stale (the
# camera stopped, every frame rejected) nothing is published -- no estimate claims a fresher
# time than the image it answers -- and /diagnostics reports ERROR "input stale". Judge an
# estimate's age by header.stamp; the first estimates after a gap longer than the processor's
# max_frame_gap_s come from a restarted pipeline (confidence ramping up from 0 again).
# header: the input image's stamp (when the light hit the sensor) and frame_id.
std_msgs/Header header
TimeToImpact[] estimates
