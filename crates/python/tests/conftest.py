"""Fixtures: the repository, the opde binary (built by `cargo build --release`), the shipped
object-2 model, and one small synthetic bin made with `opde synth`."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]


def opde_binary() -> Path:
    path = Path(os.environ.get("OPDE_BIN", REPO / "target" / "release" / "opde"))
    if not path.exists():
        pytest.fail(f"{path} is missing: build it first (cargo build --release -p opde)")
    return path


def run_opde(*args: str) -> str:
    out = subprocess.run(
        [str(opde_binary()), *args], capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture(scope="session")
def model_dir() -> Path:
    return REPO / "models" / "object-2"


@pytest.fixture(scope="session")
def model(model_dir):
    import opde

    return opde.Model(model_dir)


@pytest.fixture(scope="session")
def bin_scene(tmp_path_factory):
    """A bin of 8 × object-2 seen by the Zivid-like camera the shipped model is certified for (a
    view from the small camera is outside its envelope: every pose would be refused), the depth
    PNG, its camera file, and one initial pose per part (the truth, every other one turned half a
    revolution)."""
    root = tmp_path_factory.mktemp("bin")
    run_opde(
        "synth", "--object", "builtin:object-2", "--scenes", "1", "--test-fraction", "1",
        "--instances", "8", "--seed", "31", "--out", str(root / "data"),
    )
    scene = root / "data" / "test" / "000000"
    gt = json.loads((scene / "scene_gt.json").read_text())["0"]
    poses = []
    for i, g in enumerate(gt):
        m = np.eye(4, dtype=np.float32)
        m[:3, :3] = np.array(g["cam_R_m2c"], dtype=np.float32).reshape(3, 3)
        m[:3, 3] = np.array(g["cam_t_m2c"], dtype=np.float32)
        if i % 2:
            m[:3, :3] = m[:3, :3] @ np.diag([-1.0, -1.0, 1.0]).astype(np.float32)
        poses.append(m)
    poses = np.stack(poses)
    poses_file = root / "poses.json"
    poses_file.write_text(json.dumps([{"cam_from_obj": p.tolist()} for p in poses]))
    return {
        "depth": scene / "depth" / "000000.png",
        "camera": scene / "scene_camera.json",
        "poses": poses,
        "poses_file": poses_file,
    }
