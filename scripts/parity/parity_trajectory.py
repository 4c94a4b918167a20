"""evo's numbers for an estimate against ground truth, for vti's parity test of `vti eval
trajectory`: APE (translation) and RPE (translation, rotation in degrees) under each alignment,
as evo_ape and evo_rpe compute them, as one JSON object on stdout.

Usage: .deps/venv/bin/python scripts/parity/parity_trajectory.py GT.tum EST.tum [--max-diff 0.01]
       [--offset 0] [--delta 1] [--delta-unit frames|metres]
Needs evo (scripts/setup.sh installs it into .deps/venv).
"""

import argparse
import copy
import json

from evo.core import metrics, sync
from evo.main_ape import ape
from evo.main_rpe import rpe
from evo.tools import file_interface

ALIGN = {"none": (False, False, False), "se3": (True, False, False), "sim3": (True, True, False),
         "origin": (False, False, True)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("gt")
    ap.add_argument("est")
    ap.add_argument("--max-diff", type=float, default=0.01)
    ap.add_argument("--offset", type=float, default=0.0)
    ap.add_argument("--delta", type=float, default=1)
    ap.add_argument("--delta-unit", choices=["frames", "metres"], default="frames")
    a = ap.parse_args()
    ref = file_interface.read_tum_trajectory_file(a.gt)
    est = file_interface.read_tum_trajectory_file(a.est)
    ref, est = sync.associate_trajectories(ref, est, max_diff=a.max_diff, offset_2=a.offset)
    out = {"pairs": ref.num_poses}
    unit = metrics.Unit.frames if a.delta_unit == "frames" else metrics.Unit.meters
    delta = int(a.delta) if a.delta_unit == "frames" else a.delta
    for name, (align, scale, origin) in ALIGN.items():
        ape_t = ape(copy.deepcopy(ref), copy.deepcopy(est), metrics.PoseRelation.translation_part,
                    align=align, correct_scale=scale, align_origin=origin)
        rpe_t = rpe(copy.deepcopy(ref), copy.deepcopy(est), metrics.PoseRelation.translation_part, delta=delta,
                    delta_unit=unit, all_pairs=False, align=align, correct_scale=scale,
                    align_origin=origin)
        rpe_r = rpe(copy.deepcopy(ref), copy.deepcopy(est), metrics.PoseRelation.rotation_angle_deg, delta=delta,
                    delta_unit=unit, all_pairs=False, align=align, correct_scale=scale,
                    align_origin=origin)
        out[name] = {"ate": ape_t.stats, "rpe_translation": rpe_t.stats, "rpe_rotation_deg": rpe_r.stats}
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
