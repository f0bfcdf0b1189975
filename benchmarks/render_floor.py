"""The floor of the camera's render cost: a minimal moderngl program drawing the default room.

The same room as the camera sees it (every perception geometry of the default scenario's scene
graph: floor, walls, ceiling, obstacles, target plate, with the same texture files), the same
three directional lights (``hapticnav.systems.camera.LIGHTS``), trilinear mipmapped textures,
752 x 480, colour read back into a numpy array. One shader program, one vertex array per
object, no engine around it: what a frame costs at least with OpenGL on this machine (Mesa's
llvmpipe through EGL here). Drake is used at setup only, to list the room's geometry.

``FloorRenderer(width, height).render(X_WC)`` draws one frame; ``benchmarks/bench_render.py``
times it side by side with the camera's engines. Run alone: python benchmarks/render_floor.py.
"""

from __future__ import annotations

import time

import cv2
import moderngl
import numpy as np

_VS = """
#version 330
uniform mat4 clip_from_world;
uniform mat4 world_from_object;
in vec3 in_position; in vec3 in_normal; in vec2 in_uv;
out vec3 n_W; out vec2 uv;
void main() {
    n_W = mat3(world_from_object) * in_normal; uv = in_uv;
    gl_Position = clip_from_world * world_from_object * vec4(in_position, 1.0);
}
"""
_FS = """
#version 330
uniform sampler2D tex;
uniform vec3 light_dir[3];
uniform vec3 light_rgb[3];
in vec3 n_W; in vec2 uv;
out vec4 color;
void main() {
    vec3 n = normalize(n_W), e = vec3(0.0);
    for (int l = 0; l < 3; ++l) e += light_rgb[l] * max(0.0, -dot(n, light_dir[l]));
    color = vec4(clamp(texture(tex, uv).rgb * e, 0.0, 1.0), 1.0);
}
"""


def _room_geometry():
    """(mesh, X_WG 4x4, texture path) of each perception geometry of the default room."""
    from pydrake.geometry import Box, Cylinder, Role
    from pydrake.systems.framework import DiagramBuilder

    from hapticnav.config.scenario import load_scenario
    from hapticnav.render.meshes import box_mesh, cylinder_mesh
    from hapticnav.systems.quadrotor import AddQuadrotorPlant

    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, load_scenario())
    inspector = quad.scene_graph.model_inspector()
    world = inspector.world_frame_id()
    out = []
    for gid in inspector.GetAllGeometryIds(Role.kPerception):
        if inspector.GetFrameId(gid) != world:
            continue  # the vehicle's own geometry (the camera hides it)
        shape = inspector.GetShape(gid)
        if isinstance(shape, Box):
            mesh = box_mesh(shape.width(), shape.depth(), shape.height())
        elif isinstance(shape, Cylinder):
            mesh = cylinder_mesh(shape.radius(), shape.length())
        else:
            raise ValueError(f"unexpected shape {shape} in the default room")
        props = inspector.GetPerceptionProperties(gid)
        texture = props.GetPropertyOrDefault("phong", "diffuse_map", "")
        out.append((mesh, inspector.GetPoseInFrame(gid).GetAsMatrix4(), texture))
    return out


class FloorRenderer:
    """The minimal renderer (see the module); ``fx, fy`` px from the paper's 71 x 49 deg."""

    def __init__(self, width: int = 752, height: int = 480):
        from hapticnav.perception.camera_model import CameraIntrinsics
        from hapticnav.systems.camera import LIGHTS

        self.width, self.height = width, height
        k = CameraIntrinsics.from_fov(width, height)
        n, f = 0.05, 30.0
        P = np.zeros((4, 4))
        P[0, 0], P[0, 2] = 2 * k.fx / width, 2 * (k.cx + 0.5) / width - 1
        P[1, 1], P[1, 2] = 2 * k.fy / height, 2 * (k.cy + 0.5) / height - 1
        P[2, 2], P[2, 3], P[3, 2] = (f + n) / (f - n), -2 * f * n / (f - n), 1.0
        self.P = P  # camera frame x right, y down, z forward; image row 0 = GL row 0
        self.ctx = moderngl.create_standalone_context(backend="egl", require=330)
        with self.ctx:
            self.prog = self.ctx.program(vertex_shader=_VS, fragment_shader=_FS)
            self.fbo = self.ctx.framebuffer(
                [self.ctx.renderbuffer((width, height), 4)],
                self.ctx.depth_renderbuffer((width, height)),
            )
            textures, self.objects = {}, []
            for mesh, X_WG, path in _room_geometry():
                if path not in textures:
                    rgb = cv2.cvtColor(cv2.imread(path), cv2.COLOR_BGR2RGB)[::-1].copy()
                    tex = self.ctx.texture((rgb.shape[1], rgb.shape[0]), 3, rgb.tobytes())
                    tex.build_mipmaps()
                    tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
                    tex.repeat_x = tex.repeat_y = False
                    textures[path] = tex
                vbo = self.ctx.buffer(mesh.interleaved().tobytes())
                ibo = self.ctx.buffer(mesh.triangles.astype(np.uint32).tobytes())
                vao = self.ctx.vertex_array(
                    self.prog, [(vbo, "3f 3f 2f", "in_position", "in_normal", "in_uv")], ibo
                )
                self.objects.append((vao, textures[path], X_WG.T.astype(np.float32).copy()))
            dirs = np.array([lt.direction for lt in LIGHTS], dtype=float)
            self.d_C = dirs[0] / np.linalg.norm(dirs[0])  # the headlight (camera frame)
            self.dirs = (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).astype(np.float32)
            rgb = np.array([lt.intensity * lt.color.rgba[:3] for lt in LIGHTS], np.float32)
            self.prog["light_rgb"].write(rgb.tobytes())
        self.image = np.empty((height, width, 4), dtype=np.uint8)

    def render(self, X_WC: np.ndarray) -> np.ndarray:
        """One frame from the camera pose ``X_WC`` (4x4); returns the (H, W, 4) image."""
        X_CW = np.linalg.inv(X_WC)
        with self.ctx:
            self.fbo.use()
            self.ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            self.ctx.front_face = "cw"
            self.fbo.clear(0.0, 0.0, 0.0, 1.0)
            self.prog["clip_from_world"].write((self.P @ X_CW).T.astype(np.float32).tobytes())
            self.dirs[0] = X_WC[:3, :3] @ self.d_C
            self.prog["light_dir"].write(self.dirs.tobytes())
            for vao, tex, model in self.objects:
                self.prog["world_from_object"].write(model)
                tex.use(0)
                vao.render()
            self.fbo.read_into(self.image, components=4)
        return self.image


if __name__ == "__main__":
    floor = FloorRenderer()
    X_WC = np.eye(4)
    X_WC[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # looking along +x
    wall, cpu = [], []
    for i in range(43):
        X_WC[:3, 3] = [-1.45, -2.3 + 0.01 * i, 1.0]
        t, c = time.perf_counter(), time.process_time()
        floor.render(X_WC)
        if i >= 3:
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    print(
        f"floor 752 x 480: {1e3 * np.median(wall):.1f} ms wall, {1e3 * np.median(cpu):.1f} ms CPU"
    )
