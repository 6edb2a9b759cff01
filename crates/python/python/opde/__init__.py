"""opde: the probability distribution over a rotationally symmetric part's revolution and
reflection, from a colourless point cloud and an initial pose, and whether the pose is certain
enough to act on under the task's certified rule.

    import opde
    model = opde.Model("models/object-2")
    points, normals = opde.read_cloud("depth.png", intrinsics="camera.json", depth_scale=0.1)
    for r in model.predict(points, poses, normals=normals):   # poses (K, 4, 4) cam_from_obj, mm
        print(r.action or r.no_decision, r.reflection_mass, r.best_window)

Millimetres and the OpenCV camera frame everywhere. Every refusal is an ``opde.OpdeError``, a
``ValueError`` carrying opde's one-line message.
"""

from ._opde import Model, OpdeError, Result, Scene, calibrate, read_cloud

__all__ = ["Model", "OpdeError", "Result", "Scene", "calibrate", "read_cloud"]
