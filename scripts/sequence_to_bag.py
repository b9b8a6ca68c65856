#!/usr/bin/env python3
"""Convert a vs3d sequence directory into a rosbag2 bag (MCAP storage) of realsense2_camera's
topics, written by an independent writer: the PyPI package `rosbags` (its rosbag2 Writer and
its CDR serialiser over the ROS 2 type store). Run it with the venv of `scripts/setup --ros2`:

    .venv-ros2/bin/python scripts/sequence_to_bag.py SEQUENCE OUT [options]

OUT is the bag directory (metadata.yaml + OUT_0.mcap), or with --single-mcap the one .mcap file.
Per frame of sequence.json: PREFIX/color/image_raw (sensor_msgs/msg/Image, --colour encoding),
PREFIX/aligned_depth_to_color/image_raw (sensor_msgs/msg/Image, --depth encoding) and
PREFIX/color/camera_info (sensor_msgs/msg/CameraInfo, plumb_bob, zero distortion), all with
header.stamp = --stamp0 + the frame's t (rounded to the nanosecond) and that as log time.
The target view and the poses are not written: a bag has neither.

Depth: 16UC1 is the sequence's raw 16-bit values, which must be millimetres (depth_scale 0.001);
32FC1 is float32(raw * depth_scale) metres, with 0 (no depth) written as NaN, as the
realsense2_camera driver does not but depth_image_proc does.

The remaining options break the bag on purpose, for the tests of vs3d's error messages.
"""

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore


def read_grey(path: Path) -> np.ndarray:
    im = Image.open(path)
    if im.mode == "L":
        return np.asarray(im, dtype=np.uint8)
    if im.mode in ("RGB", "RGBA"):
        return np.asarray(im.convert("RGB"), dtype=np.uint8)
    sys.exit(f"{path}: mode {im.mode}, expected 8-bit grey or colour")


def read_u16(path: Path) -> np.ndarray:
    im = Image.open(path)
    # Pillow reads a 16-bit grey PNG as mode I;16 (or I on older versions): both are exact.
    if im.mode not in ("I;16", "I;16B", "I"):
        sys.exit(f"{path}: mode {im.mode}, expected 16-bit grey")
    a = np.asarray(im)
    if a.min() < 0 or a.max() > 65535:
        sys.exit(f"{path}: values outside 16 bits")
    return a.astype(np.uint16)


def colour_pixels(img: np.ndarray, encoding: str) -> np.ndarray:
    """Pixels for `encoding` (rgb8, bgr8, mono8) from a grey (h, w) or RGB (h, w, 3) array."""
    if img.ndim == 2:
        rgb = np.stack([img, img, img], axis=-1)
    else:
        rgb = img
    if encoding == "rgb8":
        return rgb
    if encoding == "bgr8":
        return rgb[:, :, ::-1]
    if encoding == "mono8":
        if img.ndim != 2:
            sys.exit("mono8 needs a grey sequence")
        return img
    # Any other name (a test of unknown encodings): the RGB bytes under that name.
    return rgb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--single-mcap", action="store_true", help="write OUT as one .mcap file")
    ap.add_argument("--colour", default="rgb8", help="colour encoding: rgb8, bgr8 or mono8")
    ap.add_argument("--depth", default="16UC1", choices=["16UC1", "32FC1"])
    ap.add_argument("--prefix", default="/camera/camera")
    ap.add_argument("--stamp0", type=int, default=1_700_000_000, help="stamp (s) of t = 0")
    ap.add_argument("--distro", default="humble", choices=["humble", "jazzy"])
    # Faults, for the error tests.
    ap.add_argument("--no-info", action="store_true", help="omit the camera_info topic")
    ap.add_argument("--info-as-image", action="store_true", help="camera_info topic of type Image")
    ap.add_argument("--half-depth", action="store_true", help="depth at half the colour size")
    ap.add_argument("--drop-depth", type=int, action="append", default=[], help="omit frame K's depth")
    ap.add_argument("--distortion", default="plumb_bob", help="distortion model of camera_info")
    ap.add_argument("--d", default="0,0,0,0,0", help="distortion coefficients, comma-separated")
    ap.add_argument("--storage", default="mcap", choices=["mcap", "sqlite3"])
    a = ap.parse_args()

    manifest = json.loads((a.sequence / "sequence.json").read_text())
    if "depth" in manifest:
        sys.exit("the sequence has a separate depth sensor: depth must be registered to colour")
    k = manifest["colour"]
    scale = float(manifest["depth_scale"])
    if a.depth == "16UC1" and scale != 0.001:
        sys.exit(f"16UC1 is millimetres, the sequence's depth_scale is {scale}")

    store = get_typestore(Stores.ROS2_HUMBLE if a.distro == "humble" else Stores.ROS2_JAZZY)
    T = store.types
    ImageMsg = T["sensor_msgs/msg/Image"]
    InfoMsg = T["sensor_msgs/msg/CameraInfo"]
    Header = T["std_msgs/msg/Header"]
    Time = T["builtin_interfaces/msg/Time"]
    Roi = T["sensor_msgs/msg/RegionOfInterest"]

    if a.out.exists():
        sys.exit(f"{a.out} exists")
    tmp = Path(tempfile.mkdtemp(prefix="vs3d-bag-"))
    bag_dir = tmp / "bag" if a.single_mcap else a.out
    plugin = StoragePlugin.MCAP if a.storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(bag_dir, version=9, storage_plugin=plugin) as w:
        c_colour = w.add_connection(f"{a.prefix}/color/image_raw", ImageMsg.__msgtype__, typestore=store)
        c_depth = w.add_connection(
            f"{a.prefix}/aligned_depth_to_color/image_raw", ImageMsg.__msgtype__, typestore=store
        )
        c_info = None
        if a.info_as_image:
            c_info = w.add_connection(f"{a.prefix}/color/camera_info", ImageMsg.__msgtype__, typestore=store)
        elif not a.no_info:
            c_info = w.add_connection(f"{a.prefix}/color/camera_info", InfoMsg.__msgtype__, typestore=store)
        for f in manifest["frames"]:
            ns = a.stamp0 * 1_000_000_000 + round(float(f["t"]) * 1e9)
            sec, nanosec = divmod(ns, 1_000_000_000)

            def header(frame_id: str):
                return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)

            grey = read_grey(a.sequence / f["rgb"])
            px = colour_pixels(grey, a.colour)
            h, wd = px.shape[:2]
            ch = 1 if px.ndim == 2 else px.shape[2]
            img = ImageMsg(
                header=header("camera_color_optical_frame"),
                height=h,
                width=wd,
                encoding=a.colour,
                is_bigendian=0,
                step=wd * ch,
                data=np.ascontiguousarray(px, dtype=np.uint8).reshape(-1),
            )
            w.write(c_colour, ns, store.serialize_cdr(img, ImageMsg.__msgtype__))

            if f["index"] not in a.drop_depth:
                raw = read_u16(a.sequence / f["depth"])
                if a.half_depth:
                    raw = np.ascontiguousarray(raw[::2, ::2])
                if a.depth == "16UC1":
                    data, bpp = raw.astype("<u2").view(np.uint8).reshape(-1), 2
                else:
                    z = (raw.astype(np.float64) * scale).astype(np.float32)
                    z[raw == 0] = np.nan
                    data, bpp = z.astype("<f4").view(np.uint8).reshape(-1), 4
                dh, dw = raw.shape
                dimg = ImageMsg(
                    header=header("camera_color_optical_frame"),
                    height=dh,
                    width=dw,
                    encoding=a.depth,
                    is_bigendian=0,
                    step=dw * bpp,
                    data=data,
                )
                w.write(c_depth, ns, store.serialize_cdr(dimg, ImageMsg.__msgtype__))

            if a.info_as_image:
                w.write(c_info, ns, store.serialize_cdr(img, ImageMsg.__msgtype__))
            elif c_info is not None:
                fx, fy, cx, cy = k["fx"], k["fy"], k["cx"], k["cy"]
                info = InfoMsg(
                    header=header("camera_color_optical_frame"),
                    height=k["height"],
                    width=k["width"],
                    distortion_model=a.distortion,
                    d=np.array([float(x) for x in a.d.split(",") if x], dtype=np.float64),
                    k=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64),
                    r=np.array([1, 0, 0, 0, 1, 0, 0, 0, 1], dtype=np.float64),
                    p=np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64),
                    binning_x=0,
                    binning_y=0,
                    roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
                )
                w.write(c_info, ns, store.serialize_cdr(info, InfoMsg.__msgtype__))

    if a.single_mcap:
        mcaps = sorted(bag_dir.glob("*.mcap"))
        if len(mcaps) != 1:
            sys.exit(f"expected one .mcap in {bag_dir}, found {len(mcaps)}")
        shutil.move(str(mcaps[0]), a.out)
    shutil.rmtree(tmp, ignore_errors=True)
    print(a.out)


if __name__ == "__main__":
    main()
