#!/usr/bin/env python3
"""An independent DDS publisher for vs3d's ROS 2 tests: plays a vs3d sequence (sequence.json,
rgb/*.png, depth/*.png in depth units) as realsense2_camera would, on ROS 2 topics through
the PyPI `cyclonedds` binding: PREFIX/color/image_raw (rgb8), PREFIX/aligned_depth_to_color/
image_raw (16UC1, mm) and PREFIX/color/camera_info (plumb_bob, zero distortion), each pair with
the same header stamp (the frame's time).

The message types are declared in scripts/ros2_msgs.py from the official ROS 2 definitions
with ROS 2's DDS names (`pkg::msg::dds_::Name_`); the ROS topic `/a/b` is the DDS topic `rt/a/b`.

Network rule: it refuses to run unless CYCLONEDDS_URI is set (the tests pass
ros2/loopback.xml: loopback only, no multicast). It waits (bounded) for a subscriber on every
topic, publishes the frames at --fps, and exits.

--fault makes the stream bad on purpose, for vs3d's bad-input tests: `encoding` labels the
colour image yuv422, `size` publishes depth at half the colour size, `no-info` never publishes
camera_info, `distortion` publishes camera_info with a non-zero distortion.

Run with the venv of `scripts/setup --ros2`: .venv-ros2/bin/python scripts/ros2_camera_pub.py
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image as PILImage
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros2_msgs import CameraInfo, Header, Image, RegionOfInterest, Time, require_loopback_config


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequence", type=Path, help="a vs3d sequence directory")
    ap.add_argument("--prefix", default="/camera/camera")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--wait", type=float, default=30.0, help="wait this long for subscribers (s)")
    ap.add_argument("--encoding", default="rgb8", choices=["rgb8", "bgr8", "mono8"])
    ap.add_argument("--depth-encoding", default="16UC1", choices=["16UC1", "32FC1"])
    ap.add_argument("--frames", type=int, default=0, help="publish only the first N frames")
    ap.add_argument("--fault", default="none", choices=["none", "encoding", "size", "no-info",
                                                        "distortion"])
    a = ap.parse_args()
    if not require_loopback_config("ros2_camera_pub"):
        return 2
    seq = json.loads((a.sequence / "sequence.json").read_text())
    c = seq["colour"]
    scale_mm = seq.get("depth_scale", 0.001) * 1000.0
    prefix = a.prefix.rstrip("/").lstrip("/")
    dp = DomainParticipant(a.domain)
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
              Policy.Durability.Volatile)
    writers = {}
    for key, name, ty in [("colour", "color/image_raw", Image),
                          ("depth", "aligned_depth_to_color/image_raw", Image),
                          ("info", "color/camera_info", CameraInfo)]:
        writers[key] = DataWriter(dp, Topic(dp, f"rt/{prefix}/{name}", ty), qos=qos)
    # Bounded wait for a subscriber on every topic.
    t0 = time.monotonic()
    while time.monotonic() - t0 < a.wait:
        if all(w.get_matched_subscriptions() for w in writers.values()):
            break
        time.sleep(0.02)
    else:
        print("ros2_camera_pub: no subscriber within --wait", file=sys.stderr)
        return 3
    # Discovery is symmetric only eventually: give the readers' side time to match the writers.
    time.sleep(0.5)
    k = [c["fx"], 0.0, c["cx"], 0.0, c["fy"], c["cy"], 0.0, 0.0, 1.0]
    frame_id = "camera_color_optical_frame"
    frames = seq["frames"][: a.frames] if a.frames > 0 else seq["frames"]
    for f in frames:
        t = float(f["t"])
        sec = int(np.floor(t))
        stamp = Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)
        hdr = Header(stamp=stamp, frame_id=frame_id)
        rgb = np.asarray(PILImage.open(a.sequence / f["rgb"]).convert("RGB"), dtype=np.uint8)
        if a.encoding == "bgr8":
            pix = rgb[:, :, ::-1]
        elif a.encoding == "mono8":
            pix = np.asarray(PILImage.open(a.sequence / f["rgb"]).convert("L"), dtype=np.uint8)
        else:
            pix = rgb
        pix = np.ascontiguousarray(pix)
        raw = np.asarray(PILImage.open(a.sequence / f["depth"]), dtype=np.float64)
        if a.depth_encoding == "32FC1":
            # Metres as float32, the way vs3d reads a depth unit: (u16 * scale) rounded to f32.
            dep = (raw * seq.get("depth_scale", 0.001)).astype("<f4")
        else:
            dep = np.clip(np.round(raw * scale_mm), 0, 65535).astype("<u2")
        if a.fault == "size":
            dep = np.ascontiguousarray(dep[::2, ::2])
        h, w = dep.shape
        if a.fault != "no-info":
            d = [0.1 if a.fault == "distortion" else 0.0] + [0.0] * 4
            writers["info"].write(CameraInfo(
                header=hdr, height=c["height"], width=c["width"], distortion_model="plumb_bob",
                d=d, k=k, r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                p=[c["fx"], 0, c["cx"], 0, 0, c["fy"], c["cy"], 0, 0, 0, 1.0, 0],
                binning_x=0, binning_y=0,
                roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0,
                                     do_rectify=False)))
        writers["colour"].write(Image(
            header=hdr, height=pix.shape[0], width=pix.shape[1],
            encoding="yuv422" if a.fault == "encoding" else a.encoding, is_bigendian=0,
            step=pix.shape[1] * (1 if pix.ndim == 2 else 3), data=pix.tobytes()))
        writers["depth"].write(Image(
            header=hdr, height=h, width=w, encoding=a.depth_encoding, is_bigendian=0,
            step=w * dep.itemsize, data=dep.tobytes()))
        time.sleep(1.0 / a.fps)
    print(json.dumps({"published": len(frames)}), file=sys.stderr, flush=True)
    time.sleep(0.5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
