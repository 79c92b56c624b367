#!/usr/bin/env python3
"""Loads an `nrvlm-sim export` with the reader of the format's own toolkit and prints what
it read as JSON, for `sim/tests/export.rs` to compare with the source dataset.

    check_export.py lerobot DIR   # lerobot's LeRobotDataset (pip install lerobot); exit 3 if absent
    check_export.py rlbench DIR   # RLBench's get_stored_demos steps (pickle, PNG, depth decoding)

The RLBench reader needs RLBench itself (CoppeliaSim, PyRep) to import, which pip cannot
install, so this repeats what `rlbench.utils.get_stored_demos` does, with stand-in
`rlbench.demo.Demo` / `rlbench.backend.observation.Observation` classes for the pickle. It
uses numpy and PIL when they are installed and the standard library (a stand-in for numpy's
pickled arrays, a small PNG decoder) when not, so it runs wherever python3 does.
"""
import json
import os
import pickle
import struct
import sys
import types
import zlib

DEPTH_SCALE = 2**24 - 1


def lerobot(root):
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as e:
        print(f"lerobot is not installed: {e}", file=sys.stderr)
        sys.exit(3)
    ds = LeRobotDataset("nrvlm/export", root=root)
    episodes = []
    for e in range(ds.num_episodes):
        meta = ds.meta.episodes[e]
        start, end = meta["dataset_from_index"], meta["dataset_to_index"]
        first = ds[start]
        runs = []
        for i in range(start, end):
            s = ds[i]["subtask"] if i == start or i == end - 1 else None
            if s is None:
                s = ds.meta.subtasks.iloc[int(ds.hf_dataset[i]["subtask_index"])].name
            if not runs or runs[-1] != s:
                runs.append(s)
        episodes.append({
            "id": meta["nrvlm/episode"],
            "length": end - start,
            "task": first["task"],
            "state0": [float(x) for x in first["observation.state"]],
            "action0": [float(x) for x in first["action"]],
            "image_shape": list(first["observation.images.front"].shape) if "observation.images.front" in first else None,
            "subtask_runs": runs,
        })
    return {"frames": len(ds), "fps": ds.fps, "episodes": episodes}


# --- RLBench -------------------------------------------------------------------------

class _StubArray:
    """What numpy's `_reconstruct` + `__setstate__` give, without numpy: shape and values."""

    def __init__(self, *args):
        self.shape, self.values = None, None

    def __setstate__(self, state):
        _, shape, dtype, _, raw = state
        assert dtype.kind == "f8", dtype.kind
        self.shape = list(shape)
        self.values = list(struct.unpack("<%dd" % (len(raw) // 8), raw))

    def tolist(self):
        return self.values


class _StubDtype:
    def __init__(self, kind, *args):
        self.kind = kind

    def __setstate__(self, state):
        pass


def _reconstruct(cls, shape, typecode):
    return _StubArray()


class _Plain:
    pass


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) == ("rlbench.demo", "Demo"):
            return type("Demo", (_Plain,), {"__len__": lambda s: len(s._observations),
                                           "__getitem__": lambda s, i: s._observations[i]})
        if (module, name) == ("rlbench.backend.observation", "Observation"):
            return type("Observation", (_Plain,), {})
        if NUMPY is None:
            if name == "_reconstruct":
                return _reconstruct
            if (module, name) == ("numpy", "ndarray"):
                return _StubArray
            if (module, name) == ("numpy", "dtype"):
                return _StubDtype
        return super().find_class(module, name)


def _png_rgb(path):
    """An 8-bit RGB PNG as rows of (r, g, b) (standard library)."""
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, idat, width, height = 8, b"", 0, 0
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            width, height, depth, color = struct.unpack(">IIBB", body[:10])
            assert (depth, color) == (8, 2), (path, depth, color)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw, stride, rows, prev = zlib.decompress(idat), width * 3, [], bytearray(width * 3)
    for y in range(height):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - 3] if i >= 3 else 0
            b, c = prev[i], prev[i - 3] if i >= 3 else 0
            if f == 1:
                line[i] = (line[i] + a) & 255
            elif f == 2:
                line[i] = (line[i] + b) & 255
            elif f == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append([tuple(line[3 * x:3 * x + 3]) for x in range(width)])
        prev = line
    return rows


def _pixel(path, x, y):
    if PIL is not None:
        return tuple(int(v) for v in NUMPY.array(PIL.Image.open(path))[y, x])
    return _png_rgb(path)[y][x]


def _as_list(v):
    return [float(x) for x in (v.tolist() if hasattr(v, "tolist") else v)]


def rlbench(root):
    episodes = []
    mapping = json.load(open(os.path.join(root, "episodes.json")))
    for entry in mapping["episodes"]:
        path = os.path.join(root, entry["path"])
        with open(os.path.join(path, "low_dim_obs.pkl"), "rb") as f:
            demo = _Unpickler(f).load()
        with open(os.path.join(path, "variation_descriptions.pkl"), "rb") as f:
            descriptions = pickle.load(f)
        n = len(demo)
        # get_stored_demos' own check, over every camera folder.
        counts = {d: len(os.listdir(os.path.join(path, d))) for d in sorted(os.listdir(path))
                  if os.path.isdir(os.path.join(path, d))}
        if any(c != n for c in counts.values()):
            raise RuntimeError("Broken dataset assumption: %s %s" % (n, counts))
        obs = demo[0]
        cx, cy = 64, 64
        # image_to_float_array(..., DEPTH_SCALE), then near + d * (far - near) as PerAct's fork.
        r, g, b = _pixel(os.path.join(path, "front_depth", "0.png"), cx, cy)
        d = (r * 65536 + g * 256 + b) / DEPTH_SCALE
        near, far = obs.misc["front_camera_near"], obs.misc["front_camera_far"]
        r, g, b = _pixel(os.path.join(path, "front_mask", "0.png"), cx, cy)
        episodes.append({
            "path": entry["path"],
            "episode": entry["episode"],
            "frames": n,
            "joint_positions0": _as_list(obs.joint_positions),
            "gripper_pose0": _as_list(obs.gripper_pose),
            "gripper_open": [float(o.gripper_open) for o in demo._observations],
            "extrinsics_shape": list(getattr(obs.misc["front_camera_extrinsics"], "shape", [])),
            "descriptions": list(descriptions),
            "variation_number": demo.variation_number,
            "front_depth_m_center": near + d * (far - near),
            "front_mask_center": r + g * 256 + b * 65536,
        })
    return {"episodes": episodes, "numpy": NUMPY is not None}


try:
    import numpy as NUMPY
    import PIL.Image
    PIL = PIL
except ImportError:
    NUMPY, PIL = None, None

if __name__ == "__main__":
    kind, root = sys.argv[1], sys.argv[2]
    print(json.dumps(lerobot(root) if kind == "lerobot" else rlbench(root)))
