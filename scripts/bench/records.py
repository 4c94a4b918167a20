"""Small readers of vti's files for the bench_*.sh scripts, so that no Python lives in bash strings.

Usage: .deps/venv/bin/python scripts/bench/records.py COMMAND ARGS...

  duration GT_JSON        the last frame's time of a synthetic tour's ground truth, in seconds
  camera GT_JSON          its camera intrinsics as fx,fy,cx,cy (COLMAP's PINHOLE parameters)
  keyframes RECORDS       the number of keyframes of the first record of a JSON Lines file
  track-report TRUTH GOT MODE DURATION WALL RSS
                          one line comparing `vti track`'s actions (GOT) with the true ones
                          (TRUTH), with its speed (DURATION s of video in WALL s) and peak
                          memory (RSS KiB)
  heading-error GT_JSON POSES
                          the heading error of `vti track --poses` against a synthetic tour's
                          truth over the frames: mean / median / max / final, degrees
"""

import argparse
import json
import math


def duration(args):
    print(json.load(open(args.gt))["frames"][-1]["t"])


def camera(args):
    c = json.load(open(args.gt))["camera"]
    print(f"{c['fx']},{c['fy']},{c['cx']},{c['cy']}")


def keyframes(args):
    with open(args.records) as f:
        print(len(json.loads(f.readline())["keyframes"]))


def actions(path):
    with open(path) as f:
        return [s["action"] for s in json.loads(f.readline())["steps"]]


def events(acts):
    """The turns between moves, in degrees (left positive), each run of turns summed."""
    ev, turn = [], 0
    for x in acts:
        if x in (2, 3):
            turn += 30 if x == 2 else -30
        elif turn:
            ev.append(turn)
            turn = 0
    return ev


def track_report(args):
    t, g = actions(args.truth), actions(args.got)
    duration, wall, rss = float(args.duration), float(args.wall), int(args.rss)
    print(f"{args.mode:5}: {duration:.1f} s of video in {wall:.2f} s = {duration / wall:.1f}x real time, "
          f"peak memory {rss / 1024:.0f} MiB; forward {g.count(1) * 0.25:.2f} m of {t.count(1) * 0.25:.2f} m "
          f"({100 * (g.count(1) / t.count(1) - 1):+.0f}%), turns {events(g)} vs true {events(t)}")


def yaw_deg(q):
    """The heading (about y, y up) of quaternion [x, y, z, w], degrees."""
    x, y, z, w = q
    return math.degrees(math.atan2(2 * (w * y + x * z), 1 - 2 * (x * x + y * y)))


def wrap(a):
    return (a + 180) % 360 - 180


def heading_error(args):
    frames = json.load(open(args.gt))["frames"]
    y0 = yaw_deg(frames[0]["pose"]["q"])
    truth = {round(f["t"], 3): wrap(yaw_deg(f["pose"]["q"]) - y0) for f in frames}
    errors = []
    for line in open(args.poses):
        p = json.loads(line)
        t = round(p["t"], 3)
        if t in truth:
            errors.append(abs(wrap(yaw_deg(p["pose"]["q"]) - truth[t])))
    if not errors:
        raise SystemExit(f"records.py: no pose in {args.poses} at a time of {args.gt}")
    final = errors[-1]
    errors.sort()
    print(f"{sum(errors) / len(errors):.1f} / {errors[len(errors) // 2]:.1f} / {errors[-1]:.1f} / {final:.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("duration", help="the last frame's time of a tour's ground truth")
    p.add_argument("gt", metavar="GT_JSON")
    p.set_defaults(run=duration)
    p = sub.add_parser("camera", help="a tour's camera intrinsics as fx,fy,cx,cy")
    p.add_argument("gt", metavar="GT_JSON")
    p.set_defaults(run=camera)
    p = sub.add_parser("keyframes", help="the number of keyframes of the first record")
    p.add_argument("records", metavar="RECORDS")
    p.set_defaults(run=keyframes)
    p = sub.add_parser("track-report", help="`vti track`'s actions against the truth, with its speed")
    for name in ("truth", "got", "mode", "duration", "wall", "rss"):
        p.add_argument(name, metavar=name.upper())
    p.set_defaults(run=track_report)
    p = sub.add_parser("heading-error", help="`vti track --poses` headings against a tour's truth")
    p.add_argument("gt", metavar="GT_JSON")
    p.add_argument("poses", metavar="POSES")
    p.set_defaults(run=heading_error)
    args = ap.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
