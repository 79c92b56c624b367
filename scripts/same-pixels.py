#!/usr/bin/env python3
"""Whether two dataset folders hold the same images, pixel for pixel.

    python3 scripts/same-pixels.py DIR_A DIR_B

Decodes every PNG under DIR_A and its namesake under DIR_B (standard library only:
zlib and the five PNG filters; non-interlaced 8-bit RGB and 8/16-bit grayscale, what
nrvlm-sim writes) and compares colour type, bit depth, size and pixel bytes. The files'
bytes may differ (another compression setting); the pixels may not. Exit 1 on any
difference or missing file.
"""
import os
import struct
import sys
import zlib

CHANNELS = {0: 1, 2: 3}  # grayscale, RGB


def decode(path):
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG")
    pos, idat, header = 8, [], None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        pos += 12 + length
    width, height, depth, colour, _, _, interlace = header
    if colour not in CHANNELS or interlace:
        raise ValueError(f"{path}: colour type {colour}, interlace {interlace} not handled")
    bpp = max(1, CHANNELS[colour] * depth // 8)
    stride = width * CHANNELS[colour] * depth // 8
    raw = zlib.decompress(b"".join(idat))
    rows, prev = [], bytearray(stride)
    for y in range(height):
        kind, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride if kind else 0):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            if kind == 1:
                line[i] = (line[i] + a) & 255
            elif kind == 2:
                line[i] = (line[i] + b) & 255
            elif kind == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line))
        prev = line
    return (width, height, depth, colour), b"".join(rows)


def main():
    a, b = sys.argv[1], sys.argv[2]
    n = bad = 0
    for root, dirs, files in os.walk(a):
        dirs.sort()
        for f in sorted(files):
            if not f.endswith(".png"):
                continue
            pa = os.path.join(root, f)
            pb = os.path.join(b, os.path.relpath(pa, a))
            n += 1
            if not os.path.exists(pb) or decode(pa) != decode(pb):
                bad += 1
                print(f"differs: {os.path.relpath(pa, a)}")
    print(f"{n - bad} of {n} PNG files have the same pixels")
    sys.exit(1 if bad or n == 0 else 0)


main()
