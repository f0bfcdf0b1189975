"""The lean renderer without Drake: meshes, the projection and what one frame draws.

Each property is checked against a hand computation: the pinhole projection of Drake's
``CameraInfo`` convention, Lambert's cosine law under the directional lights, the camera-frame
depth of a face, labels."""

import numpy as np
import pytest

from hapticnav.perception.camera_model import look_at
from hapticnav.render.gl import (
    DirectionalLight,
    DrawItem,
    GlRenderer,
    PinholeView,
    projection_matrix,
)
from hapticnav.render.meshes import box_mesh, cylinder_mesh


def _outward_and_ccw(mesh):
    a, b, c = (mesh.positions[mesh.triangles[:, k]] for k in range(3))
    face_normal = np.cross(b - a, c - a)
    mid = (a + b + c) / 3.0
    return np.all(np.einsum("ij,ij->i", face_normal, mid) > 0.0)  # convex, centred at 0


def test_box_mesh_faces_are_outward_and_textures_fill_each_face():
    mesh = box_mesh(0.8, 0.6, 2.0)
    assert np.allclose(np.abs(mesh.positions).max(axis=0), [0.4, 0.3, 1.0])
    assert _outward_and_ccw(mesh)
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    # Each face's four corners take the four corners of the image.
    uv = mesh.uvs.reshape(6, 4, 2)
    assert np.allclose(uv, [[0, 0], [1, 0], [1, 1], [0, 1]])
    # The +x face: u along +y, v along +z (Drake's RenderEngineVtk layout).
    plus_x = mesh.positions.reshape(6, 4, 3)[0]
    assert np.allclose(plus_x[:, 0], 0.4)
    assert np.allclose(np.sign(plus_x[:, 1]), 2 * uv[0, :, 0] - 1)
    assert np.allclose(np.sign(plus_x[:, 2]), 2 * uv[0, :, 1] - 1)


def test_cylinder_mesh_lies_on_its_radius():
    mesh = cylinder_mesh(0.3, 2.4, segments=50)
    side = np.abs(mesh.normals[:, 2]) < 0.5
    assert np.allclose(np.hypot(*mesh.positions[side, :2].T), 0.3)
    assert np.allclose(sorted(set(np.abs(mesh.positions[:, 2]).round(9))), [1.2])
    assert _outward_and_ccw(mesh)
    assert mesh.uvs[side].min() >= 0.0 and mesh.uvs[side].max() <= 1.0
    with pytest.raises(ValueError, match="radius"):
        cylinder_mesh(-1.0, 1.0)


def test_projection_matches_the_pinhole_model():
    view = PinholeView(752, 480, 527.9, 526.4, 375.5, 239.5, 0.05, 30.0)
    P = projection_matrix(view)
    rng = np.random.default_rng(0)
    p_C = np.column_stack((rng.uniform(-2, 2, 50), rng.uniform(-1, 1, 50), rng.uniform(1, 9, 50)))
    clip = np.column_stack((p_C, np.ones(50))) @ P.T
    ndc = clip[:, :3] / clip[:, 3:]
    # Drake's convention: the continuous pixel coordinate u spans [0, width] across the image.
    u = (ndc[:, 0] + 1.0) / 2.0 * view.width
    v = (ndc[:, 1] + 1.0) / 2.0 * view.height  # GL row 0 is image row 0 (drawn upside down)
    assert np.allclose(u, view.fx * p_C[:, 0] / p_C[:, 2] + view.cx)
    assert np.allclose(v, view.fy * p_C[:, 1] / p_C[:, 2] + view.cy)
    # Depth: near plane -> -1, far plane -> +1.
    for z, expected in ((view.near, -1.0), (view.far, 1.0)):
        c = P @ [0.0, 0.0, z, 1.0]
        assert c[2] / c[3] == pytest.approx(expected)


@pytest.fixture(scope="module")
def renderer():
    lights = [
        DirectionalLight((0.0, 0.0, 1.0), (0.4, 0.4, 0.4), "camera"),
        DirectionalLight((1.0, 1.0, -1.2), (0.6, 0.6, 0.6)),
    ]
    return GlRenderer(lights=lights)


def _box_item(renderer, diffuse, label=7.0):
    mesh = renderer.mesh(("box", 1.0), lambda: box_mesh(1.0, 1.0, 1.0))
    item = DrawItem(mesh, renderer.texture(None), np.array(diffuse, np.float32), label)
    item.set_pose(np.eye(4))
    return item


def test_a_face_is_shaded_by_lamberts_law(renderer):
    """The centre pixel of a face seen head on: the headlight (0.4) at cos 1 plus the world
    light (0.6, direction d = (1, 1, -1.2) / |d|) at ``max(0, -n . d)``: ``1 / |d|`` for the
    -x face, 0 for the +y face (the light goes towards +y, away from it)."""
    view = PinholeView(64, 48, 50.0, 50.0, 31.5, 23.5, 0.1, 10.0)
    out = np.zeros((48, 64, 4), np.uint8)
    diffuse = [0.9, 0.5, 0.25, 1.0]
    d_norm = np.linalg.norm([1.0, 1.0, -1.2])
    for p_WC, irradiance in (([-3.0, 0.0, 0.0], 0.4 + 0.6 / d_norm), ([0.0, 3.0, 0.0], 0.4)):
        X_WC = look_at(p_WC, [0.0, 0.0, 0.0])
        renderer.render_color([_box_item(renderer, diffuse)], view, X_WC, out)
        assert np.allclose(out[24, 32, :3], 255 * np.array(diffuse[:3]) * irradiance, atol=1.5)
        assert out[0, 0, :3].tolist() == [0, 0, 0] and np.all(out[..., 3] == 255)


def test_depth_and_labels_of_a_face(renderer):
    view = PinholeView(64, 48, 50.0, 50.0, 31.5, 23.5, 0.1, 10.0)
    X_WC = look_at([-3.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    item = _box_item(renderer, [1, 1, 1, 1], label=7.0)
    depth = np.zeros((48, 64, 1), np.float32)
    renderer.render_depth([item], view, X_WC, 0.1, 9.0, depth)
    assert depth[24, 32, 0] == pytest.approx(2.5, abs=1e-4)  # the face at x = -0.5
    assert np.isinf(depth[0, 0, 0])  # nothing seen
    renderer.render_depth([item], view, X_WC, 2.6, 9.0, depth)
    assert depth[24, 32, 0] == 0.0  # closer than the range
    renderer.render_depth([item], view, X_WC, 0.1, 2.4, depth)
    assert np.isinf(depth[24, 32, 0])  # beyond the range
    labels = np.zeros((48, 64, 1), np.int16)
    renderer.render_label([item], view, X_WC, labels)
    assert labels[24, 32, 0] == 7 and labels[0, 0, 0] == 32766
    # The face spans 1 m at 2.5 m: 50 * 1 / 2.5 = 20 px wide.
    assert (labels[24, :, 0] == 7).sum() == pytest.approx(20, abs=1)


def test_bad_lights_and_missing_textures_are_named(renderer, tmp_path):
    with pytest.raises(ValueError, match="light direction"):
        DirectionalLight((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="light frame"):
        DirectionalLight((0.0, 0.0, 1.0), frame="body")
    with pytest.raises(ValueError, match="cannot read the texture image .*nothing.png"):
        renderer.texture(tmp_path / "nothing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(ValueError, match="bad.png"):
        renderer.texture(bad)


def test_a_render_from_another_thread_raises(renderer):
    """The GL context is current in its creator's thread only: a render from Drake's
    background camera thread (or any other) must fail loudly, not draw nothing."""
    import threading

    view = PinholeView(64, 48, 50.0, 50.0, 31.5, 23.5, 0.1, 10.0)
    out = np.zeros((48, 64, 4), np.uint8)
    errors = []

    def render():
        try:
            renderer.render_color([], view, np.eye(4), out)
        except RuntimeError as error:
            errors.append(str(error))

    thread = threading.Thread(target=render)
    thread.start()
    thread.join()
    assert len(errors) == 1 and "thread" in errors[0]
