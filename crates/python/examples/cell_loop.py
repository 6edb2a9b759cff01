"""A cell's loop from Python: a synthetic bin made with `opde synth`, the poses a pose estimator
would give (here: the truth with a random half-turn about the axis and a random flip), one
predict call for the whole bin, and the decision per part. Ends by asserting that the decisions
are the ones `opde predict` makes for the same inputs.

    pip install ./crates/python && cargo build --release -p opde
    python crates/python/examples/cell_loop.py

Should print one line per part and "decisions match opde predict for all N parts".
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import opde

REPO = Path(__file__).resolve().parents[3]
OPDE = os.environ.get("OPDE_BIN", str(REPO / "target" / "release" / "opde"))


def estimator_poses(scene_gt, rng):
    """The truth, turned about the part's axis by a random revolution and flipped at random."""
    poses = []
    for g in scene_gt:
        m = np.eye(4)
        m[:3, :3] = np.array(g["cam_R_m2c"]).reshape(3, 3)
        m[:3, 3] = g["cam_t_m2c"]
        a = rng.uniform(0, 2 * np.pi)
        turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        flip = np.diag([1.0, -1.0, -1.0]) if rng.random() < 0.5 else np.eye(3)
        m[:3, :3] = m[:3, :3] @ turn @ flip
        poses.append(m)
    return np.stack(poses)


def main():
    np.set_printoptions(suppress=True, precision=2)
    work = Path(tempfile.mkdtemp(prefix="opde-cell-loop-"))
    subprocess.run([OPDE, "synth", "--scenes", "1", "--test-fraction", "1", "--instances", "12",
                    "--seed", "5", "--out", str(work / "data")], check=True, capture_output=True)
    scene = work / "data" / "test" / "000000"
    depth, camera = scene / "depth" / "000000.png", scene / "scene_camera.json"
    poses = estimator_poses(json.loads((scene / "scene_gt.json").read_text())["0"],
                            np.random.default_rng(5))

    # The cell's loop: the model loaded once; per bin, read, predict every pose, decide.
    model = opde.Model(REPO / "models" / "object-2")
    points, normals = opde.read_cloud(depth, intrinsics=camera)
    results = model.predict(points, poses, normals=normals)
    for i, r in enumerate(results):
        if r.action == "act":
            print(f"part {i:2}: insert at the most likely pose\n{np.round(r.cam_from_obj, 2)}")
        elif r.action == "reorient":
            print(f"part {i:2}: re-orient ({r.reason}; reflection {r.reflection_mass.max():.3f})")
        else:
            print(f"part {i:2}: skip ({r.no_decision})")

    (work / "poses.json").write_text(json.dumps([{"cam_from_obj": p.astype(np.float32).tolist()}
                                                 for p in poses]))
    cli = json.loads(subprocess.run(
        [OPDE, "predict", "--json", "--model", str(REPO / "models" / "object-2"), "--cloud",
         str(depth), "--intrinsics", str(camera), "--poses", str(work / "poses.json")],
        check=True, capture_output=True, text=True).stdout)
    ours = [r.action for r in results]
    theirs = [p.get("result", {}).get("action") for p in cli["poses"]]
    assert ours == theirs, f"python {ours} != opde predict {theirs}"
    assert any(a is not None for a in ours), "no part was scored"
    print(f"decisions match opde predict for all {len(ours)} parts")
    return 0


if __name__ == "__main__":
    sys.exit(main())
