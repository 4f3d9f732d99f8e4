"""Render a robot as RGB, metric depth and mask from a video's own camera (K, size, pose).

One `RobotRenderer` owns one PyBullet DIRECT client with the robot loaded once; each frame only
moves the base and the joints and renders, so a clip costs one load. PyBullet holds the GIL
while rendering: parallelise clips across processes, not threads.

TinyRenderer (CPU) always works. The EGL plugin is used when the machine has it (`renderer="auto"`
probes once per process; `egl_status()` says what was found and why).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from embodiswap.robots.geometry import quat_from_matrix
from embodiswap.robots._pybullet import load_urdf, pybullet, quiet_fds
from embodiswap.robots.camera import PinholeCamera, render
from embodiswap.robots.robot import Robot


@dataclass(frozen=True)
class EGLStatus:
    """Whether PyBullet's EGL renderer plugin loads on this machine.

    Attributes:
        available: the plugin loaded in a probe client.
        note: what was found (plugin path, or why it is unavailable and how to get it).
    """

    available: bool
    note: str
    software: bool = False
    """The EGL driver is a software rasteriser (Mesa llvmpipe): usually slower than TinyRenderer."""


@lru_cache(maxsize=1)
def egl_status() -> EGLStatus:
    """Probe once per process whether the EGL plugin loads (it needs libEGL, e.g. Debian libegl1)."""
    import importlib.util

    pb = pybullet()
    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or not spec.origin:
        return EGLStatus(False, "pybullet's eglRenderer plugin is not installed; using TinyRenderer (CPU)")
    client = pb.connect(pb.DIRECT)
    try:
        with quiet_fds():
            plugin = pb.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=client)
        if plugin < 0:
            return EGLStatus(False, "EGL plugin failed to load (no libEGL / GPU driver: apt-get install libegl1 "
                                    "libgl1-mesa-dri for Mesa's software EGL); using TinyRenderer (CPU)")
        # A plugin can load and still have no usable display: render one tiny frame.
        said: list[str] = []
        with quiet_fds(said):
            _, _, rgba, _, _ = pb.getCameraImage(8, 8, renderer=pb.ER_BULLET_HARDWARE_OPENGL, physicsClientId=client)
        if len(np.asarray(rgba).reshape(-1)) != 8 * 8 * 4:
            return EGLStatus(False, "EGL plugin loaded but rendered nothing; using TinyRenderer (CPU)")
        vendor = next((ln.split("=", 1)[1].strip() for ln in "".join(said).splitlines() if ln.startswith("ven =")), "unknown")
        software = "Mesa/X.org" in vendor or "llvmpipe" in vendor.lower()
        kind = "software rasteriser (no GPU)" if software else "GPU"
        return EGLStatus(True, f"EGL available: vendor {vendor}, {kind}", software)
    except Exception as e:  # the plugin aborts in several ways on machines without EGL
        return EGLStatus(False, f"EGL probe failed ({type(e).__name__}: {e}); using TinyRenderer (CPU)")
    finally:
        with quiet_fds():
            pb.disconnect(client)


class RobotRenderer:
    """RGB-D and mask renders of one robot from a pinhole camera.

    Args:
        robot: the robot to draw.
        camera: intrinsics and image size (OpenCV convention).
        renderer: "tiny" (TinyRenderer, CPU), "egl", or "auto": EGL when `egl_status()` finds it
            on a GPU; with only a software EGL (Mesa llvmpipe, slower than TinyRenderer on a
            CPU: 63 against 36 ms at 640x480 in REFERENCE.md) "auto" keeps TinyRenderer.

    Example:
        >>> r = RobotRenderer(robot, PinholeCamera(K, 640, 480))
        >>> rgb, depth_m, mask = r.render(joints, 0.05, T_world_base, T_world_camera)
    """

    def __init__(self, robot: Robot, camera: PinholeCamera, renderer: str = "tiny"):
        if renderer not in ("tiny", "egl", "auto"):
            raise ValueError(f"renderer {renderer!r}: use 'tiny', 'egl' or 'auto'")
        self.robot, self.camera = robot, camera
        self.pb = pb = pybullet()
        status = egl_status() if renderer in ("egl", "auto") else None
        if renderer == "egl" and not status.available:
            raise RuntimeError(f"renderer 'egl' requested but unavailable: {status.note}")
        self.egl = bool(status and status.available and (renderer == "egl" or not status.software))
        self.client = pb.connect(pb.DIRECT)
        if self.egl:
            import importlib.util

            with quiet_fds():
                pb.loadPlugin(importlib.util.find_spec("eglRenderer").origin, "_eglRendererPlugin", physicsClientId=self.client)
        self.body = load_urdf(pb, self.client, str(robot.urdf.path), useFixedBase=True)
        self._rendered = False
        self.joint_index: dict[str, int] = {}
        self.link_names: list[str] = [robot.urdf.root]  # PyBullet link index + 1 -> name
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            self.joint_index[info[1].decode()] = i
            self.link_names.append(info[12].decode())
        self.arm = [self.joint_index[n] for n in robot.joint_names]
        # PyBullet places a body by its base's inertial frame; keep the URDF link frame instead.
        pos, orn = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        self._T_root_com = np.eye(4)
        self._T_root_com[:3, :3] = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        self._T_root_com[:3, 3] = pos
        self._T_base_root = np.linalg.inv(robot.T_root_base)

    @property
    def renderer_name(self) -> str:
        """"egl" or "tiny"."""
        return "egl" if self.egl else "tiny"

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        if self.client is not None and self.pb.isConnected(self.client):
            with quiet_fds():  # the EGL plugin says goodbye on stdout
                self.pb.disconnect(self.client)
        self.client = None

    def __enter__(self) -> "RobotRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_state(self, joints: np.ndarray, aperture_m: float, T_world_base: np.ndarray) -> None:
        """Put the robot at base pose T_world_base (4, 4) with arm joints (J,) and gripper aperture (m)."""
        pb, c = self.pb, self.client
        T_world_com = np.asarray(T_world_base, dtype=np.float64) @ self._T_base_root @ self._T_root_com
        pb.resetBasePositionAndOrientation(self.body, T_world_com[:3, 3].tolist(), quat_from_matrix(T_world_com[:3, :3]).tolist(), physicsClientId=c)
        joints = np.asarray(joints, dtype=np.float64).reshape(-1)
        if len(joints) != len(self.arm):
            raise ValueError(f"{len(joints)} joint values for {len(self.arm)} arm joints {self.robot.joint_names}")
        for idx, v in zip(self.arm, joints):
            pb.resetJointState(self.body, idx, float(v), physicsClientId=c)
        for name, v in self.robot.gripper_joint_values(float(aperture_m)).items():
            pb.resetJointState(self.body, self.joint_index[name], float(v), physicsClientId=c)

    def render(
        self,
        joints: np.ndarray,
        aperture_m: float,
        T_world_base: np.ndarray,
        T_world_camera: np.ndarray,
        return_links: bool = False,
    ):
        """Render the robot.

        Args:
            joints: (J,) arm joint values.
            aperture_m: gripper opening, metres (clamped to the gripper's range).
            T_world_base: (4, 4) robot base pose in the world.
            T_world_camera: (4, 4) camera pose in the world, OpenCV convention (z forward, y down).
            return_links: also return the link index image.

        Returns:
            rgb (H, W, 3) uint8 (black off the robot); depth_m (H, W) float32 along the optical
            axis, +inf off the robot; mask (H, W) bool; and with `return_links`, link (H, W)
            int16: index into `self.link_names`, -1 off the robot.
        """
        self.set_state(joints, aperture_m, T_world_base)
        rgb, depth, seg = self._render(T_world_camera, return_links)
        if return_links:
            # ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX packs uid + ((link + 1) << 24).
            uid = seg & ((1 << 24) - 1)
            mask = (seg >= 0) & (uid == self.body)
            link = np.where(mask, (seg >> 24) & 0xFFFF, -1).astype(np.int16)  # (link + 1): root is 0
        else:
            mask = seg == self.body
        rgb = np.where(mask[..., None], rgb, 0).astype(np.uint8)
        depth = np.where(mask, depth, np.inf).astype(np.float32)
        if return_links:
            return rgb, depth, mask, link
        return rgb, depth, mask

    def _render(self, T_world_camera: np.ndarray, links: bool):
        if self.egl and not self._rendered:
            self._rendered = True
            with quiet_fds():  # the EGL plugin reports its GL vendor on the first frame
                return self._render(T_world_camera, links)
        if not links:
            return render(self.client, self.camera, T_world_camera, egl=self.egl)
        pb = self.pb
        from embodiswap.robots.camera import view_gl

        cam = self.camera
        _, _, rgba, depth_buf, seg = pb.getCameraImage(
            cam.width, cam.height, viewMatrix=view_gl(T_world_camera), projectionMatrix=cam.projection_gl(tinyrenderer=not self.egl),
            renderer=pb.ER_BULLET_HARDWARE_OPENGL if self.egl else pb.ER_TINY_RENDERER,
            flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=self.client,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)
        depth = cam.depth_from_buffer(np.asarray(depth_buf).reshape(cam.height, cam.width))
        seg = np.asarray(seg, dtype=np.int64).reshape(cam.height, cam.width)
        return rgba[..., :3].copy(), depth, seg

    def link_origin_world(self, joints: np.ndarray, aperture_m: float, T_world_base: np.ndarray, link: str) -> np.ndarray:
        """World position (3,) of a link's URDF frame origin in the state given (from PyBullet)."""
        self.set_state(joints, aperture_m, T_world_base)
        idx = self.link_names.index(link) - 1
        if idx < 0:
            pos, orn = self.pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
            T = np.eye(4)
            T[:3, :3] = np.array(self.pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
            T[:3, 3] = pos
            return (T @ np.linalg.inv(self._T_root_com))[:3, 3]
        st = self.pb.getLinkState(self.body, idx, computeForwardKinematics=True, physicsClientId=self.client)
        return np.asarray(st[4], dtype=np.float64)
