"""A 20-pose Zivid bin from Python — the model loaded once; per repetition read the depth PNG,
predict all 20 poses and decide — beside the same work through the `opde predict` process.
Reads the bin `cargo bench -p opde-api --bench batch` writes (its temp folder), so run that
first, in the same sitting, for the Rust batch call's number:

    cargo bench -p opde-api --bench batch && python crates/python/bench/bench_bin.py

Prints the medians of 10 repetitions (after one warm-up) in ms.
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import opde

REPO = Path(__file__).resolve().parents[3]
BIN = Path(tempfile.gettempdir()) / "opde-bench-batch"
OPDE = os.environ.get("OPDE_BIN", str(REPO / "target" / "release" / "opde"))
REPS = 10


def median_ms(f):
    f()
    times = []
    for _ in range(REPS):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main():
    if not (BIN / "depth.png").exists():
        sys.exit(f"{BIN} is missing: run `cargo bench -p opde-api --bench batch` first")
    model = opde.Model(REPO / "models" / "object-2")
    poses = np.array([p["cam_from_obj"] for p in json.loads((BIN / "poses.json").read_text())],
                     dtype=np.float32)

    def python_call():
        points, normals = opde.read_cloud(BIN / "depth.png", intrinsics=BIN / "camera.json")
        return [r.action for r in model.predict(points, poses, normals=normals)]

    def python_scene_call():
        scene = opde.Scene.read(BIN / "depth.png", intrinsics=BIN / "camera.json")
        return [r.action for r in model.predict(scene, poses)]

    def process():
        subprocess.run([OPDE, "predict", "--json", "--model", str(REPO / "models" / "object-2"),
                        "--cloud", str(BIN / "depth.png"), "--intrinsics", str(BIN / "camera.json"),
                        "--poses", str(BIN / "poses.json")], check=True, capture_output=True)

    print(f"python, opde.Scene.read + predict (20 poses): median {median_ms(python_scene_call):.1f} ms")
    print(f"python, read_cloud (numpy) + predict:        median {median_ms(python_call):.1f} ms")
    print(f"opde predict process (same work, warm):      median {median_ms(process):.1f} ms")


if __name__ == "__main__":
    main()
