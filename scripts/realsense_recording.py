"""Write a librealsense recording (.db3, rosbag2) from a vs3d sequence directory.

usage: .venv-realsense/bin/python scripts/realsense_recording.py SEQUENCE_DIR OUT.db3
           [--colour-format rgb8|y8] [--frames N] [--colour-distortion K1,K2,P1,P2,K3]
           [--no-depth]

Part of the RealSense TEST HARNESS (`scripts/setup --realsense` makes the venv): it lets the
tests play a known sequence back through librealsense (`RealsenseSource::open("playback:…")`)
without a camera. The sequence format is datasets/sequences/README.md: sequence.json, rgb/*.png
(8-bit grey), depth/*.png (16-bit, `depth_scale` metres per unit), optional separate depth
intrinsics and `depth_from_colour`.

What it builds: a pyrealsense2 software device shaped like a D435 — a "Stereo Module" sensor
with a Z16 depth stream (the sequence's depth intrinsics, or the colour ones when there is no
separate depth sensor; read-only option depth_units = depth_scale) and an "RGB Camera" sensor
with an RGB8 (grey replicated to R = G = B) or Y8 colour stream (the sequence's colour
intrinsics) — with the depth-to-colour extrinsics registered (identity, or the inverse of
`depth_from_colour`). Both intrinsics use Brown-Conrady models with zero coefficients, as a
D435 reports. For tests of vs3d's refusals, --colour-distortion puts other coefficients on the
colour stream and --no-depth leaves the depth sensor out; --frames N keeps the first N frames.
Every frame of the sequence is injected into both sensors through rs.recorder
with the sequence's frame index as librealsense frame number and `t` (s) as timestamp (ms,
hardware clock). The recording is compressed losslessly (PNG inside the .db3), about 0.2 MB
for 10 frames of 640x480 grey and depth. Files are not byte-reproducible (the bag stores
arrival times); their decoded contents are.

Only numpy and pyrealsense2 are needed: the PNGs are decoded here (zlib + the five PNG row
filters; 8/16-bit grey, grey+alpha, RGB, RGBA; no interlacing, no palette).
"""
import argparse
import json
import os
import struct
import sys
import time
import zlib

import numpy as np
import pyrealsense2 as rs

# How long to wait for the recorder to have passed every injected frame on (s).
RECORD_TIMEOUT_S = 20.0
# Pause between injected frames (s): the software sensors' frame pools are small, and the
# recorder holds frames until it has written them.
INJECT_PAUSE_S = 0.02


def read_png(path):
    """Decode a PNG to a numpy array: (h, w) for grey, (h, w, c) otherwise; uint8 or uint16."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG file")
    pos, idat, ihdr = 8, [], None
    while pos + 8 <= len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if ihdr is None:
        raise ValueError(f"{path}: no IHDR chunk")
    w, h, depth, colour_type, _, _, interlace = ihdr
    channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(colour_type)
    if channels is None or depth not in (8, 16) or interlace != 0:
        raise ValueError(f"{path}: unsupported PNG (colour type {colour_type}, {depth} bit, "
                         f"interlace {interlace})")
    bpp = channels * depth // 8
    stride = w * bpp
    raw = zlib.decompress(b"".join(idat))
    if len(raw) != h * (stride + 1):
        raise ValueError(f"{path}: {len(raw)} bytes of image data, expected {h * (stride + 1)}")
    out = bytearray(h * stride)
    prev = bytearray(stride)
    for r in range(h):
        start = r * (stride + 1)
        filt = raw[start]
        line = bytearray(raw[start + 1:start + 1 + stride])
        if filt == 1:  # Sub
            for x in range(bpp, stride):
                line[x] = (line[x] + line[x - bpp]) & 255
        elif filt == 2:  # Up
            line = bytearray((np.frombuffer(line, np.uint8) + np.frombuffer(prev, np.uint8)).tobytes())
        elif filt == 3:  # Average
            for x in range(stride):
                a = line[x - bpp] if x >= bpp else 0
                line[x] = (line[x] + ((a + prev[x]) >> 1)) & 255
        elif filt == 4:  # Paeth
            for x in range(stride):
                if x >= bpp:
                    a, c = line[x - bpp], prev[x - bpp]
                else:
                    a = c = 0
                b = prev[x]
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
                line[x] = (line[x] + pred) & 255
        elif filt != 0:
            raise ValueError(f"{path}: bad PNG filter {filt} on row {r}")
        out[r * stride:(r + 1) * stride] = line
        prev = line
    img = np.frombuffer(bytes(out), dtype=">u2" if depth == 16 else np.uint8)
    img = img.astype(np.uint16 if depth == 16 else np.uint8)
    return img.reshape((h, w) if channels == 1 else (h, w, channels))


def grey_of(img):
    """8-bit grey as vs3d reads it: grey as is, colour by BT.601 in OpenCV 4.6's fixed-point form
    (cvtColor RGB2GRAY, 15-bit coefficients; vs3d's source::luma)."""
    if img.dtype != np.uint8:
        raise ValueError("the rgb image is not 8-bit")
    if img.ndim == 2:
        return img
    if img.shape[2] in (1, 2):  # grey (+ alpha)
        return img[..., 0]
    r, g, b = (img[..., i].astype(np.uint32) for i in range(3))
    return ((9798 * r + 19235 * g + 3735 * b + (1 << 14)) >> 15).astype(np.uint8)


def intrinsics(k, model, coeffs=(0.0, 0.0, 0.0, 0.0, 0.0)):
    i = rs.intrinsics()
    i.width, i.height = int(k["width"]), int(k["height"])
    i.fx, i.fy, i.ppx, i.ppy = float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"])
    i.model = model
    i.coeffs = [float(c) for c in coeffs]
    return i


def colour_from_depth(seq):
    """rs2 extrinsics depth -> colour (X_c = R X_d + t; R column-major): the inverse of the
    sequence's depth_from_colour (X_d = T X_c), identity without a separate depth sensor."""
    ex = rs.extrinsics()
    t_dc = np.eye(4)
    if seq.get("depth") and seq["depth"].get("depth_from_colour") is not None:
        t_dc = np.array(seq["depth"]["depth_from_colour"], dtype=float)
    t_cd = np.linalg.inv(t_dc)
    ex.rotation = [float(v) for v in t_cd[:3, :3].flatten(order="F")]
    ex.translation = [float(v) for v in t_cd[:3, 3]]
    return ex


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sequence", help="vs3d sequence directory (with sequence.json)")
    ap.add_argument("out", help="output recording, .db3")
    ap.add_argument("--colour-format", choices=("rgb8", "y8"), default="rgb8")
    ap.add_argument("--frames", type=int, default=None, help="only the first N frames")
    ap.add_argument("--colour-distortion", default="0,0,0,0,0",
                    help="K1,K2,P1,P2,K3 of the colour stream (default zero)")
    ap.add_argument("--no-depth", action="store_true", help="record the colour stream only")
    args = ap.parse_args()

    with open(os.path.join(args.sequence, "sequence.json")) as fh:
        seq = json.load(fh)
    if seq.get("format") != "vs3d-sequence":
        sys.exit(f"{args.sequence}: sequence.json is not a vs3d-sequence")
    coeffs = [float(c) for c in args.colour_distortion.split(",")]
    if len(coeffs) != 5:
        sys.exit("--colour-distortion needs five numbers")
    colour_k = seq["colour"]
    depth_k = (seq.get("depth") or {}).get("intrinsics") or colour_k
    depth_scale = float(seq["depth_scale"])
    fps = max(1, int(round(float(seq.get("fps") or 30))))
    frames = seq["frames"][:args.frames]
    if not frames:
        sys.exit(f"{args.sequence}: no frames")

    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "vs3d software D435 " + os.path.basename(
        os.path.normpath(args.sequence)))
    dev.register_info(rs.camera_info.serial_number, "000000000000")
    with_depth = not args.no_depth
    depth_s = dev.add_sensor("Stereo Module") if with_depth else None
    colour_s = dev.add_sensor("RGB Camera")

    depth_p = None
    if with_depth:
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid = rs.stream.depth, 0, 0
        vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = (
            int(depth_k["width"]), int(depth_k["height"]), fps, 2, rs.format.z16)
        vs.intrinsics = intrinsics(depth_k, rs.distortion.brown_conrady)
        depth_p = depth_s.add_video_stream(vs, True)

    y8 = args.colour_format == "y8"
    cbpp = 1 if y8 else 3
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid = rs.stream.color, 0, 1
    vs.width, vs.height, vs.fps, vs.bpp = int(colour_k["width"]), int(colour_k["height"]), fps, cbpp
    vs.fmt = rs.format.y8 if y8 else rs.format.rgb8
    vs.intrinsics = intrinsics(colour_k, rs.distortion.inverse_brown_conrady, coeffs)
    colour_p = colour_s.add_video_stream(vs, True)

    if with_depth:
        depth_s.add_read_only_option(rs.option.depth_units, depth_scale)
        depth_p.register_extrinsics_to(colour_p, colour_from_depth(seq))
    dev.create_matcher(rs.matchers.default)

    if os.path.exists(args.out):
        os.remove(args.out)
    rec = rs.recorder(args.out, dev, True)  # True: lossless (PNG) compression
    rec_sensors = {s.get_info(rs.camera_info.name): s for s in rec.query_sensors()}
    seen = {"depth": 0, "colour": 0} if with_depth else {"colour": 0}

    def counter(key):
        def on_frame(_f):
            seen[key] += 1
        return on_frame

    streams = [("RGB Camera", colour_s, colour_p, "colour")]
    if with_depth:
        streams.insert(0, ("Stereo Module", depth_s, depth_p, "depth"))
    for name, _, prof, key in streams:
        rec_sensors[name].open(prof)
        rec_sensors[name].start(counter(key))

    keep = []  # the injected buffers must outlive the frames that point at them
    for entry in frames:
        depth = read_png(os.path.join(args.sequence, entry["depth"]))
        grey = grey_of(read_png(os.path.join(args.sequence, entry["rgb"])))
        if depth.dtype != np.uint16 or depth.ndim != 2:
            sys.exit(f"{entry['depth']}: not a 16-bit single-channel image")
        if depth.shape != (int(depth_k["height"]), int(depth_k["width"])) or \
                grey.shape != (int(colour_k["height"]), int(colour_k["width"])):
            sys.exit(f"frame {entry['index']}: image sizes do not match the intrinsics")
        colour = grey if y8 else np.repeat(grey[..., None], 3, axis=2)
        stamp_ms = 1000.0 * float(entry["t"])
        images = {"depth": (depth, 2), "colour": (colour, cbpp)}
        for _, sensor, prof, key in streams:
            img, bpp = images[key]
            buf = np.ascontiguousarray(img)
            keep.append(buf)
            f = rs.software_video_frame()
            f.pixels = buf
            f.stride = buf.shape[1] * bpp
            f.bpp = bpp
            f.timestamp = stamp_ms
            f.domain = rs.timestamp_domain.hardware_clock
            f.frame_number = int(entry["index"])
            f.profile = prof.as_video_stream_profile()
            if prof is depth_p:
                f.depth_units = depth_scale
            sensor.on_video_frame(f)
        time.sleep(INJECT_PAUSE_S)

    deadline = time.time() + RECORD_TIMEOUT_S
    while min(seen.values()) < len(frames) and time.time() < deadline:
        time.sleep(0.02)
    for s in rec_sensors.values():
        s.stop()
        s.close()
    del rec_sensors, rec  # closes the file
    if min(seen.values()) < len(frames):
        sys.exit(f"recorder passed on {seen} frames of {len(frames)}")
    print(f"{args.out}: {len(frames)} frames ({args.colour_format} colour"
          f"{', z16 depth' if with_depth else ''}), "
          f"{os.path.getsize(args.out)} bytes")


if __name__ == "__main__":
    main()
