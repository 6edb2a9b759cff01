"""opde in Python against `opde predict`, bad inputs, threads and every cloud format."""

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import opde
from conftest import REPO, run_opde


def cli_predict(model_dir, bin_scene, *extra):
    return json.loads(
        run_opde(
            "predict", "--json", "--model", str(model_dir), "--cloud", str(bin_scene["depth"]),
            "--intrinsics", str(bin_scene["camera"]), "--poses", str(bin_scene["poses_file"]),
            *extra,
        )
    )


def test_the_same_probabilities_and_decisions_as_opde_predict(model, model_dir, bin_scene):
    points, normals = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    results = model.predict(points, bin_scene["poses"], normals=normals, seed=0)
    doc = cli_predict(model_dir, bin_scene)
    assert len(results) == len(doc["poses"]) == len(bin_scene["poses"])
    scored = 0
    for r, p in zip(results, doc["poses"]):
        if "result" not in p:
            assert r.probabilities is None and r.no_decision == p["no_decision"]
            continue
        scored += 1
        want = np.array(p["result"]["probs"], dtype=np.float32).reshape(2, -1)
        assert r.probabilities.shape == (2, model.revolutions)
        np.testing.assert_allclose(r.probabilities, want, atol=1e-6, rtol=0)
        np.testing.assert_allclose(r.reflection_mass, p["result"]["reflection_mass"], atol=1e-6)
        assert r.action == p["result"]["action"]
        np.testing.assert_allclose(
            r.cam_from_obj, np.array(p["result"]["cam_from_obj_most_likely"]), atol=1e-4
        )
    assert scored >= 4, "most parts of the bin should be scored"


def test_another_rule_and_a_given_tau_decide_as_the_cli(model, model_dir, bin_scene):
    points, normals = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    results = model.predict(points, bin_scene["poses"], normals=normals, policy="reflection")
    doc = cli_predict(model_dir, bin_scene, "--policy", "reflection")
    for r, p in zip(results, doc["poses"]):
        assert r.action == p.get("result", {}).get("action")
        assert r.decision("reflection")[0] == r.action
    loose = model.predict(points, bin_scene["poses"], normals=normals, tau=0.5)
    doc = cli_predict(model_dir, bin_scene, "--tau", "0.5")
    assert [r.action for r in loose] == [p.get("result", {}).get("action") for p in doc["poses"]]


def test_float32_float64_and_a_reused_scene_give_the_same(model, bin_scene):
    points, normals = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    poses = bin_scene["poses"][:3]
    a = model.predict(points, poses, normals=normals)
    b = model.predict(points.astype(np.float64), poses.astype(np.float64), normals=normals)
    scene = opde.Scene(points, normals)
    c = model.predict(scene, poses)
    for x, y, z in zip(a, b, c):
        if x.probabilities is None:
            assert y.probabilities is None and z.probabilities is None
            continue
        np.testing.assert_array_equal(x.probabilities, y.probabilities)
        np.testing.assert_array_equal(x.probabilities, z.probabilities)


def test_threads_predict_at_once_with_the_same_answers(model, bin_scene):
    points, normals = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    scene = opde.Scene(points, normals)
    poses = bin_scene["poses"]
    one = [r.probabilities for r in model.predict(scene, poses)]
    with ThreadPoolExecutor(max_workers=4) as pool:
        runs = list(pool.map(lambda _: model.predict(scene, poses), range(4)))
    for run in runs:
        for r, want in zip(run, one):
            if want is None:
                assert r.probabilities is None
            else:
                np.testing.assert_array_equal(r.probabilities, want)


def test_a_pose_far_from_the_cloud_gets_no_decision_not_an_exception(model, bin_scene):
    points, _ = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    far = np.eye(4)
    far[:3, 3] = [5000.0, 0.0, 400.0]
    [r] = model.predict(points, far)
    assert r.action is None and r.probabilities is None
    assert "far from the cloud" in r.no_decision
    assert r.decision("reflection") == (None, r.no_decision)


@pytest.mark.parametrize(
    "points, poses, says",
    [
        (np.zeros((10, 2)), np.eye(4), "(N, 3)"),
        (np.ones((10, 3), dtype=np.int64), np.eye(4), "float32 or float64"),
        (np.full((10, 3), np.nan), np.eye(4), "NaN or infinite"),
        (np.random.default_rng(1).random((100, 3)) * 0.2, np.eye(4), "metres"),
        (None, np.diag([2.0, 1.0, 1.0, 1.0]), "pose 0"),
        (None, np.full((4, 4), np.nan), "pose 0"),
        (None, np.eye(3), "shape"),
    ],
)
def test_bad_input_raises_a_value_error_with_opdes_message(model, bin_scene, points, poses, says):
    if points is None:
        points, _ = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    with pytest.raises(opde.OpdeError) as e:
        model.predict(points, poses)
    assert isinstance(e.value, ValueError)
    assert says in str(e.value), str(e.value)


def test_unreadable_files_and_folders_raise_with_the_path(tmp_path):
    bad = tmp_path / "cloud.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(opde.OpdeError, match="cloud.ply"):
        opde.read_cloud(bad)
    with pytest.raises(opde.OpdeError, match="missing.pcd"):
        opde.read_cloud(tmp_path / "missing.pcd")
    with pytest.raises(opde.OpdeError, match="intrinsics"):
        opde.read_cloud(tmp_path / "depth.png", intrinsics=42)
    with pytest.raises(opde.OpdeError):
        opde.Model(tmp_path)


def _cube_points():
    g = np.linspace(-20.0, 20.0, 6, dtype=np.float32)
    x, y = np.meshgrid(g, g)
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, 400.0, dtype=np.float32)], axis=1)


def test_read_cloud_reads_ply_pcd_npy_and_a_depth_png(tmp_path, bin_scene):
    pts = _cube_points()
    np.save(tmp_path / "c.npy", pts)
    header = f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    (tmp_path / "c.ply").write_text(header + "".join(f"{a} {b} {c}\n" for a, b, c in pts))
    pcd = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n"
    )
    (tmp_path / "c.pcd").write_text(pcd + "".join(f"{a} {b} {c}\n" for a, b, c in pts))
    for name in ["c.npy", "c.ply", "c.pcd"]:
        points, normals = opde.read_cloud(tmp_path / name)
        assert points.dtype == np.float32 and points.shape == (len(pts), 3)
        np.testing.assert_allclose(points, pts, atol=1e-4)
        assert normals is None
    points, normals = opde.read_cloud(bin_scene["depth"], intrinsics=bin_scene["camera"])
    assert points.shape[1] == 3 and normals.shape == points.shape
    camera = json.loads(Path(bin_scene["camera"]).read_text())["0"]
    same, _ = opde.read_cloud(bin_scene["depth"], intrinsics=camera)
    np.testing.assert_array_equal(points, same)


def _shared(rel):
    path = REPO.parent / "shared" / "data" / rel
    if not path.exists():
        pytest.skip(f"{path} is absent (the real test data sits in ../shared/data beside the repository)")
    return path


def test_read_cloud_reads_the_real_zivid_image_and_pcd_scene():
    depth = _shared("zivid-bin-wrs14/depth.png")
    camera = _shared("zivid-bin-wrs14/camera_and_bin.json")
    points, normals = opde.read_cloud(depth, intrinsics=camera, depth_scale=0.1)
    assert points.shape[0] > 100_000 and normals.shape == points.shape
    assert 300.0 < float(np.median(points[:, 2])) < 2000.0, "a bin about a metre away, in mm"
    points, _ = opde.read_cloud(_shared("keymatchnet-scene/point_cloud.pcd"))
    assert points.shape[0] > 1000 and np.isfinite(points).all()


def test_evaluate_and_calibrate_entry_points(model_dir, tmp_path):
    import shutil

    run_opde(
        "synth", "--object", "builtin:object-2", "--scenes", "2", "--test-fraction", "0.5",
        "--val-scenes", "1", "--cal-scenes", "1", "--camera", "small", "--instances", "6",
        "--seed", "8", "--out", str(tmp_path / "data"),
    )
    m = opde.Model(model_dir)
    report = m.evaluate(tmp_path / "data", limit=5)
    assert report["cases"] == 5 and [r["task"] for r in report["rows"]] == ["reflection", "pose"]
    assert "| reflection |" in report["markdown"] or "reflection" in report["markdown"]
    copy = tmp_path / "model"
    shutil.copytree(model_dir, copy)
    run = opde.calibrate(copy, tmp_path / "data", limit=8, dry_run=True)
    assert run["written"] is False and "certification on cal" in run["certification"]
    with pytest.raises(opde.OpdeError, match="refusing to certify"):
        opde.calibrate(copy, tmp_path / "data", cal_split="test", dry_run=True)
