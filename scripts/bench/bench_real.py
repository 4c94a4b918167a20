"""How `vti track` follows real footage: the shared real sequences against their ground truth.

Usage: .deps/venv/bin/python scripts/bench/bench_real.py [--vti BIN] [--real DIR] [--only NAME]
       [--clips DIR] [--out DIR] [--final] [--modes mono,depth] [--sample FPS]

Each sequence is tracked from its video alone (monocular) and, where it has depth maps, with them,
given its published intrinsics and lens distortion; then `vti eval trajectory` scores the path
(Sim(3) alignment for ATE, the heading counted from the first frame about the truth's up). The
table gives the yaw error (median / max / final), the path length against the truth's, ATE, the
turn legs over 45 degrees (estimate, then truth), the pseudo-actions' turn steps and forward
distance, and the real-time factor (video seconds per wall second). Pictures (--plot) go to
--out. TUM fr3 long office is held out for final numbers: it runs only with --final.

The two CUT3R home walkthroughs (13 and 15 frames, no truth) are tracked at 2 fps with a 75-degree
view and listed with what the data's README says they show.

--clips names a folder with OpenCV's sample cup.mp4 (Debian's opencv-doc: a still camera filming
a hand that turns a cup), where the right answer is no motion at all.

The sequences' times come from their frames (row i of groundtruth.csv is video frame i), so the
truth is re-timed at the video's frame rate before association.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SEQUENCES = {
    "7scenes": dict(
        video="7scenes-tsdf-fusion-1000/video.mp4",
        truth="7scenes-tsdf-fusion-1000/groundtruth.csv",
        fps=30.0,
        intrinsics="585,585,320,240",
        depth="7scenes-tsdf-fusion-1000/depth10fps",
        up=None,
    ),
    "fr1_rpy": dict(
        video="tum-fr1-rpy-gpu-odometry/video.mp4",
        truth="tum-fr1-rpy-gpu-odometry/groundtruth.csv",
        fps=30.0,
        intrinsics="517.3,516.5,318.6,255.3",
        distortion="0.2624,-0.9531,-0.0054,0.0026,1.1633",
        up="0,0,1",
    ),
    "fr3_office": dict(
        video="tum-fr3-long-office-superglue/video_1fps.mp4",
        truth="tum-fr3-long-office-superglue/groundtruth.csv",
        fps=1.0,
        sample=0,
        intrinsics="535.4,539.2,320.1,247.6",
        up="0,0,1",
        final=True,
    ),
}


def retimed_truth(path, fps, out):
    """groundtruth.csv with row i at time i / fps."""
    rows = [l for l in open(path) if l.strip() and not l[0].isalpha()]
    with open(out, "w") as f:
        for i, line in enumerate(rows):
            f.write(",".join([f"{i / fps:.6f}"] + line.strip().split(",")[1:]) + "\n")


def depth_links(folder, out):
    """The 7-Scenes depth maps as vti's --depth-dir wants them: NNNNNN.png by frame index."""
    out.mkdir(parents=True, exist_ok=True)
    for f in sorted(Path(folder).glob("frame-*.depth.png")):
        index = int(f.name[len("frame-"):-len(".depth.png")])
        link = out / f"{index:06d}.png"
        if not link.exists():
            link.symlink_to(f.resolve())
    return out


def track(vti, video, args, poses, record):
    start = time.perf_counter()
    with open(record, "w") as f:
        subprocess.run([vti, "track", "--poses", str(poses), *args, str(video)], stdout=f, check=True)
    return time.perf_counter() - start


def actions(record):
    """Turn steps (signed, left +) and metres forward of the record's pseudo-actions; a video
    split at a shot cut has one record a shot, and its turns are joined by "|"."""
    turns, forward = [], 0.0
    for line in open(record):
        r = json.loads(line)
        # Habitat's action ids: 0 stop, 1 forward, 2 turn left, 3 turn right.
        names = [s.get("action") for s in r.get("steps", [])]
        step = r.get("action_space", {})
        turns.append("".join("L" if a == 2 else "R" for a in names if a in (2, 3)) or "-")
        forward += sum(1 for a in names if a == 1) * step.get("forward_m", 0.25)
    return "|".join(turns), forward


def duration(record):
    segments = [json.loads(line).get("segment", {}) for line in open(record)]
    return max(s.get("end_t", 0.0) for s in segments) - min(s.get("start_t", 0.0) for s in segments)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vti", default=str(ROOT / "target/release/vti"))
    ap.add_argument("--real", default=os.environ.get("VTI_REAL_DIR", str(ROOT.parent / "shared/data/real")))
    ap.add_argument("--clips", default=None)
    ap.add_argument("--only", default=None)
    ap.add_argument("--out", default=str(ROOT / "target/bench-real"))
    ap.add_argument("--final", action="store_true")
    ap.add_argument("--modes", default="mono,depth")
    ap.add_argument("--sample", type=float, default=None,
                    help="sample the tuning sequences at this rate instead of 10 fps (1: as sparse as fr3)")
    ap.add_argument("--ignore-distortion", action="store_true", help="as vti did before it had lens models")
    a = ap.parse_args()
    real, out = Path(a.real), Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, s in SEQUENCES.items():
        if (a.only and a.only != name) or (s.get("final") and not a.final):
            continue
        truth = out / f"{name}.truth.csv"
        retimed_truth(real / s["truth"], s["fps"], truth)
        for mode in a.modes.split(","):
            if mode == "depth" and "depth" not in s:
                continue
            rate = s.get("sample", 10) if s.get("final") or a.sample is None else a.sample
            args = ["--intrinsics", s["intrinsics"], "--fps", str(rate)]
            if "distortion" in s and not a.ignore_distortion:
                args += ["--distortion", s["distortion"]]
            if mode == "depth":
                args += ["--depth-dir", str(depth_links(real / s["depth"], out / f"{name}.depth"))]
            poses, record = out / f"{name}.{mode}.poses.jsonl", out / f"{name}.{mode}.jsonl"
            wall = track(a.vti, real / s["video"], args, poses, record)
            ev = [a.vti, "eval", "trajectory", str(poses), str(truth), "--gt-format", "csv",
                  "--align", "sim3", "--format", "json", "--plot", str(out / f"{name}.{mode}.png")]
            if s["up"]:
                ev += ["--up", s["up"]]
            e = json.loads(subprocess.run(ev, capture_output=True, text=True, check=True).stdout)
            h = e["heading"]
            big = lambda legs: " ".join(f"{l:+.0f}" for l in legs if abs(l) > 45) or "-"
            turns, forward = actions(record)
            rows.append([name, mode,
                         f"{h['error_deg']['median']:.1f} / {h['error_deg']['max']:.1f} / {h['final_deg']:+.1f}",
                         f"{e['estimate_length'] / e['scale'] / e['length']:.2f}x" if e['length'] > 0 else "-",  # as tracked
                         f"{e['ate']['rmse']:.3f}",
                         f"{big(h['estimate_legs_deg'])} ({big(h['truth_legs_deg'])})",
                         f"{turns} {forward:.2f} m",
                         f"{duration(record) / wall:.1f}x"])
    if a.clips:
        for clip in ["cup.mp4"]:
            video = Path(a.clips) / clip
            poses, record = out / f"{clip}.poses.jsonl", out / f"{clip}.jsonl"
            wall = track(a.vti, video, [], poses, record)
            turns, forward = actions(record)
            rows.append([clip, "mono", "-", "-", "-", "- (none)", f"{turns} {forward:.2f} m", f"{duration(record) / wall:.1f}x"])
    # Real walkthroughs without truth (sparse frames, unknown lens: about 75 degrees), with what
    # the shared data's README says they show.
    for name, expected in [("cut3r-home-001", "forward, then right 60-90"),
                           ("cut3r-home-002", "mostly forward, slightly right")]:
        video = real / name / "video_2fps_960x540.mp4"
        if (a.only and a.only != name) or not video.exists():
            continue
        poses, record = out / f"{name}.poses.jsonl", out / f"{name}.jsonl"
        wall = track(a.vti, video, ["--fov", "75", "--fps", "2"], poses, record)
        turns, forward = actions(record)
        rows.append([name, "2 fps", "-", "-", "-", f"- ({expected})", f"{turns} {forward:.2f} m",
                     f"{duration(record) / wall:.1f}x"])
    head = ["sequence", "mode", "yaw err med/max/final (deg)", "length (as tracked)", "ATE sim3 (m)",
            "turns > 45 est (truth)", "actions", "speed"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
