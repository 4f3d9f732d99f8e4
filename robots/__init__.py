"""Embodiments and geometry: URDF loading, IK, rendering, retargeting, base placement, compositing.

The pipeline's entry points are collected in `embodiswap.robots.api` (see its docstring for the
whole hand-to-composite sequence). Modules:

- `urdf`: resolve and check any URDF (mesh paths, xacro leftovers, tree) -> `URDFError` with the fix.
- `spec`: `RobotSpec` (tool link, hand-to-tool transform, gripper curve, IK and placement settings).
- `robot`: `load_robot(name_or_urdf)` -> `Robot` (arm chain, FK, gripper joint values).
- `retarget`: the paper's hand frame and aperture from 21 keypoints, optional smoothing.
- `placement`: where the base stands for a clip.
- `ik`: `solve_trajectory` (batched restarts + seeded PyBullet tracking), `solve_poses`.
- `render`: `RobotRenderer` (RGB, metric depth, mask from K and a camera pose).
- `composite`: nearer-depth compositing.
- `camera`: `PinholeCamera` from K for PyBullet.
- `geometry`: the pose maths every layer uses (rotations, quaternions, 6D, geodesic angle, rigid
  transforms, relative-pose labels) and the hand keypoint convention; imports nothing of embodiswap.
- `hand`, `hand_body`: the procedural human hand and its PyBullet body; `sim/`: the scene library
  (objects, scenes, scripted actions) shared by the synthetic source and the simulated tasks.

Built-in robots live in `assets/<name>/` (robot.json, README with provenance, LICENSE, CHANGELOG).
"""
