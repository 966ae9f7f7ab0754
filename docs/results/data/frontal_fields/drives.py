"""A study script (not package code): the head-on and 45 deg drives of
``ttimpact_ros.evaluate.frontal_drives`` at brightness 1, every field through the whole
``FrameProcessor``, and for each field the benchmark controller considers (``ahead``, the
22.5 and 45 deg fields) the true time at its first WARNING; then the frames on which any of
them warned while the truth ahead was over 4 s (standing still included).

    python docs/results/data/frontal_fields/drives.py SEED TEXTURES [NAME:=VALUE ...]

e.g. ``python docs/results/data/frontal_fields/drives.py 10 fabric,uniform,bark,photo
interp_skip_horizontal_edges:=False``. The logs beside it (``seed<S>_<before|after>.log``)
are its output; "before" is the readout without ``interp_skip_horizontal_edges`` (the
logs made before the parameter existed ran that code, the same readings as ``:=False``).
About a minute a drive.
"""
from __future__ import annotations

import ast
import sys

import numpy as np

from ttimpact_ros.evaluate import frontal_drives as fd
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.processor_schema import processor_values

CONSIDERED = ("right45", "right22", "left22", "left45", "ahead")


def main(argv: list[str]) -> None:
    seed, textures = int(argv[0]), argv[1].split(",")
    over = {}
    for a in argv[2:]:
        k, v = a.split(":=")
        over[k] = ast.literal_eval(v)
    for tex in textures:
        for ang in fd.ANGLES_DEG:
            rec = fd.render_drive(fd.wall_world(tex, ang, 1.0, seed))
            fp = FrameProcessor(processor_values(over))
            fp.warm_up()
            levels = []
            names: list[str] = []
            for t, raw in zip(rec.t_s, rec.frames):
                res = fp.process(float(t), raw, yaw_rad=0.0)
                names = [e["receptive_field"] for e in res.estimates]
                levels.append([e["level"] for e in res.estimates])
            lv = np.array(levels)
            cons = [names.index(n) for n in CONSIDERED]
            moving = rec.t_s >= fd.STILL_S
            first = []
            for i in cons:
                warned = moving & (lv[:, i] >= 3)
                first.append(f"{names[i]}:{rec.truth_s[warned][0]:.2f}" if warned.any()
                             else f"{names[i]}:-")
            warn_any = (lv[:, cons] >= 3).any(axis=1)
            false = (~moving | (rec.truth_s > 4.0)) & warn_any
            anyw = moving & warn_any
            print(tex, ang, "first warning truth by field", " ".join(first), "| any",
                  f"{rec.truth_s[anyw][0]:.2f}" if anyw.any() else "-",
                  "| false frames", int(false.sum()), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
