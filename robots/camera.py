"""A pinhole camera from intrinsics K, in the OpenCV convention, for PyBullet rendering.

Frames: the camera looks along +z, x to the right, y down (OpenCV). `T_world_camera` is the
camera's pose in the world (world_from_camera). PyBullet wants OpenGL matrices, column-major:
the projection below maps K exactly, and the view matrix flips y and z to go from the OpenCV
camera to the OpenGL one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z backward).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics and image size of a pinhole camera.

    Attributes:
        K: (3, 3) intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels.
        width: image width, pixels.
        height: image height, pixels.
        near_m: near clipping plane, metres.
        far_m: far clipping plane, metres.
    """

    K: np.ndarray
    width: int
    height: int
    near_m: float = 0.02
    far_m: float = 10.0
    _k: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "_k", (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_x_deg: float, **kw) -> "PinholeCamera":
        """A camera with square pixels, centred principal point and horizontal field of view."""
        fx = 0.5 * width / np.tan(np.deg2rad(fov_x_deg) / 2)
        K = np.array([[fx, 0, width / 2], [0, fx, height / 2], [0, 0, 1]])
        return cls(K, width, height, **kw)

    def scaled(self, width: int, height: int) -> "PinholeCamera":
        """The same camera with the image resized to width x height (K scaled per axis)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return PinholeCamera(K, width, height, self.near_m, self.far_m)

    def projection_gl(self, tinyrenderer: bool = True) -> list[float]:
        """The OpenGL projection matrix for PyBullet, column-major (16 floats).

        TinyRenderer rasterises with a one-pixel vertical offset; `cy + 1` puts points within
        0.02 px of their K projection (measured, see REFERENCE.md). OpenGL (EGL) samples pixel
        centres at +0.5 while K (OpenCV) puts them at integers: `cx + 0.5, cy + 0.5` (measured:
        without it an EGL render sits 0.5 px up and left of K's projection, with it within 0.1 px).
        """
        fx, fy, cx, cy = self._k
        if tinyrenderer:
            cy = cy + 1.0
        else:
            cx, cy = cx + 0.5, cy + 0.5
        W, H, n, f = self.width, self.height, self.near_m, self.far_m
        P = np.array(
            [
                [2 * fx / W, 0, 1 - 2 * cx / W, 0],
                [0, 2 * fy / H, 2 * cy / H - 1, 0],
                [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0, 0, -1, 0],
            ]
        )
        return P.T.reshape(-1).tolist()

    def depth_from_buffer(self, buffer: np.ndarray) -> np.ndarray:
        """Metric depth along the optical axis (metres) from PyBullet's [0, 1] depth buffer."""
        n, f = self.near_m, self.far_m
        return (f * n / (f - (f - n) * np.asarray(buffer, dtype=np.float64))).astype(np.float32)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of points (..., 3) given in the camera frame (metres)."""
        p = np.asarray(points_camera, dtype=np.float64)
        fx, fy, cx, cy = self._k
        z = p[..., 2]
        return np.stack([fx * p[..., 0] / z + cx, fy * p[..., 1] / z + cy], axis=-1)

    def backproject(self, pixels: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) from pixels (..., 2) and their depth along the axis."""
        uv = np.asarray(pixels, dtype=np.float64)
        z = np.asarray(depth_m, dtype=np.float64)
        fx, fy, cx, cy = self._k
        return np.stack([(uv[..., 0] - cx) / fx * z, (uv[..., 1] - cy) / fy * z, z], axis=-1)


def view_gl(T_world_camera: np.ndarray) -> list[float]:
    """The OpenGL view matrix for PyBullet (column-major) of a camera at `T_world_camera`."""
    T_camera_world = np.linalg.inv(np.asarray(T_world_camera, dtype=np.float64))
    return (_CV_TO_GL @ T_camera_world).T.reshape(-1).tolist()


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """`T_world_camera` (4, 4) of an OpenCV camera at `eye` looking at `target`, world z up."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


LENS_BLUR_PX = 0.8
"""The default `SynthSettings.lens_blur_px`. TinyRenderer's frames are pixel-sharp with stair-cased
edges, as no camera's are (a lens and a sensor's pixels spread a point over a pixel or two), and
MediaPipe's hand landmarker, trained on camera images, fitted them worse: on 20 clips (seeds 0-3,
the five actions, 36 frames, 640x480, each frame through the dataset's JPEG codec as the pipeline
reads it) the hand was tracked in 65% of the frames with it, the mean keypoint error 0.30 hand
sizes; with this blur 74% and 0.24 (1.2 px: 82% and 0.27, the palm normal further off). The palm
normal's median error stayed 24 degrees; supersampling (rendered at twice the size, area-averaged)
did worse (69%, 0.30)."""


def lens_blur(rgb: np.ndarray, sigma_px: float) -> np.ndarray:
    """A colour frame (H, W, 3) uint8 blurred by a Gaussian point spread of `sigma_px` pixels
    (edges mirrored), rounded back to uint8."""
    import cv2

    return cv2.GaussianBlur(rgb, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT_101)


def render(
    client: int,
    camera: PinholeCamera,
    T_world_camera: np.ndarray,
    *,
    egl: bool = False,
    shadow: bool = False,
    light_direction: tuple[float, float, float] | None = None,
    light_color: tuple[float, float, float] | None = None,
    light_ambient: float | None = None,
    light_diffuse: float | None = None,
    light_specular: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render RGB, metric depth and the segmentation buffer of a PyBullet scene.

    Args:
        client: PyBullet physics client id.
        camera: intrinsics and image size.
        T_world_camera: (4, 4) camera pose, OpenCV convention.
        egl: the EGL plugin is loaded in this client (hardware OpenGL renderer).
        shadow: let the renderer cast shadows.
        light_direction: direction towards the light, world frame.
        light_color: RGB colour of the light, 0..1 (TinyRenderer only).
        light_ambient: ambient coefficient (PyBullet's default 0.6; TinyRenderer only).
        light_diffuse: diffuse coefficient (default 0.35; TinyRenderer only).
        light_specular: specular coefficient (default 0.05; TinyRenderer only).

    Returns:
        rgb (H, W, 3) uint8; depth_m (H, W) float32 along the optical axis, `camera.far_m`
        where nothing was hit; seg (H, W) int32 PyBullet object ids (-1 background).
    """
    import pybullet as pb

    kw = {}
    if light_direction is not None:
        kw["lightDirection"] = list(light_direction)
    for key, value in (
        ("lightColor", light_color),
        ("lightAmbientCoeff", light_ambient),
        ("lightDiffuseCoeff", light_diffuse),
        ("lightSpecularCoeff", light_specular),
    ):
        if value is not None:
            kw[key] = list(value) if key == "lightColor" else float(value)
    _, _, rgba, depth_buf, seg = pb.getCameraImage(
        camera.width,
        camera.height,
        viewMatrix=view_gl(T_world_camera),
        projectionMatrix=camera.projection_gl(tinyrenderer=not egl),
        renderer=pb.ER_BULLET_HARDWARE_OPENGL if egl else pb.ER_TINY_RENDERER,
        shadow=int(shadow),
        physicsClientId=client,
        **kw,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
    depth = camera.depth_from_buffer(np.asarray(depth_buf).reshape(camera.height, camera.width))
    seg = np.asarray(seg, dtype=np.int32).reshape(camera.height, camera.width)
    return rgba[..., :3].copy(), depth, seg
