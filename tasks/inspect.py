"""inspect: one Rerun recording (.rrd) per clip, beside the dataset, of every intermediate output.

Layout of the recording (entity paths), on the `frame` timeline:
- `world/camera` the camera pose (Transform3D) and its Pinhole; under it `image/source`,
  `image/mask`, `image/depth`, `image/keypoints` (2D, with the hand skeleton), `image/render`,
  `image/composite`;
- `world/hand` the 3D keypoints and skeleton in the world frame;
- `world/gripper` the gripper pose as axes; `world/label` an arrow to the future gripper position;
- `world/robot` the robot itself (the URDF, logged once), animated by its joint values.
A blueprint shows the source frame, the composite and the 3D scene side by side.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from embodiswap.robots.geometry import HAND_BONES
from embodiswap.tasks.base import StepContext, make_task

STEP = "inspect"
VERSION = "2"
UPSTREAM = ("blend", "labels")
OUTPUTS = ""  # writes only the .rrd file


def settings_of(settings) -> dict:
    return {**settings.inspect.model_dump(), "robot": settings.robot}


def recording_path(dataset_path: str | Path, clip_id: str) -> Path:
    """Where a clip's recording lives: `<dataset>.rrd/<clip_id>.rrd`, beside the dataset."""
    p = Path(dataset_path)
    return p.parent / f"{p.name.removesuffix('.zarr')}.rrd" / f"{clip_id}.rrd"


def blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="world/camera/image", contents=["$origin/source", "$origin/keypoints/**", "$origin/mask"], name="source + hand"),
                rrb.Spatial2DView(origin="world/camera/image", contents=["$origin/composite"], name="composite"),
            ),
            rrb.Spatial3DView(origin="world", name="3D scene"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="world/camera/image", contents=["$origin/depth"], name="depth"),
                rrb.Spatial2DView(origin="world/camera/image", contents=["$origin/render"], name="robot render"),
            ),
            column_shares=[2, 3, 1],
        ),
        collapse_panels=True,
    )


def compute(ctx: StepContext) -> dict:
    import rerun as rr

    from embodiswap.tasks.robot_io import robot_for

    clip, s = ctx.clip, ctx.settings.inspect
    if not s.enabled:
        return {"recording": None}
    info = clip.info
    W, H = info.size
    K = np.asarray(info.K)
    path = recording_path(clip.dataset.path, clip.id)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("embodiswap", recording_id=clip.id)
    rec.save(str(path), default_blueprint=blueprint())

    # the images are read (and logged) chunk by chunk below; the per-frame vectors are small
    has_mask, has_depth = clip.has_array("segment/mask"), clip.has_array("depth/metric")
    kp2 = ctx.read("hands/keypoints_2d")
    kp3 = ctx.read("hands/keypoints_3d")
    if clip.has_array("retarget/keypoints_3d"):  # the hand where retarget put it (at the measured depth and tilt)
        kp3 = np.where(np.isfinite(moved := ctx.read("retarget/keypoints_3d")), moved, kp3)
    elif clip.has_array("retarget/hand_scale"):  # datasets from before retarget v3: the measured distance only
        kp3 = kp3 * ctx.read("retarget/hand_scale")[:, None, None]
    valid = ctx.read("hands/valid")
    T_world_camera = ctx.read("camera/pose")  # the camera step's poses (labels, upstream, needs them)
    gripper = ctx.read("retarget/gripper_pose")
    joints = ctx.read("ik/joints")
    label = ctx.read("labels/relative_pose")
    label_valid = ctx.read("labels/valid")
    aperture = ctx.read("retarget/aperture")
    T_world_base = np.asarray(clip.attrs.get("ik_base_pose", np.eye(4).tolist()))

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/camera/image", rr.Pinhole(image_from_camera=K, resolution=[W, H], camera_xyz=rr.ViewCoordinates.RDF), static=True)
    rec.log("world/camera/image/mask", rr.AnnotationContext([(0, "background", (0, 0, 0, 0)), (1, "body", (255, 64, 64, 120))]), static=True)
    rec.log("world/camera/image/keypoints", rr.AnnotationContext(rr.ClassDescription(
        info=rr.AnnotationInfo(id=0, label="hand"), keypoint_connections=HAND_BONES)), static=True)
    rec.log("world/hand", rr.AnnotationContext(rr.ClassDescription(
        info=rr.AnnotationInfo(id=0, label="hand"), keypoint_connections=HAND_BONES)), static=True)

    robot = robot_for(ctx.settings.robot)
    urdf_path = str(robot.urdf.path)
    rec.log_file_from_path(urdf_path, entity_path_prefix="world/robot", static=True)
    joint_names = list(robot.joint_names)
    urdf_joints: dict = {}
    root_frame = robot.urdf.root
    try:
        import rerun.urdf as rru

        tree = rru.UrdfTree.from_file_path(urdf_path, entity_path_prefix="world/robot")
        urdf_joints = {j.name: j for j in tree.joints()}
        root_frame = tree.root_link().name
    except Exception:  # a URDF the viewer's parser refuses: the robot render still shows the robot
        pass
    # The URDF's links live in named transform frames; hang its root frame on our world entity
    # (the implicit frame `tf#/world`) at the clip's base placement.
    rec.log("world/robot_base", rr.Transform3D(translation=T_world_base[:3, 3], mat3x3=T_world_base[:3, :3],
                                               parent_frame="tf#/world", child_frame=root_frame), static=True)

    per_frame = SimpleNamespace(T_world_camera=T_world_camera, q=s.jpeg_quality, valid=valid, kp2=kp2, kp3=kp3, gripper=gripper,
                                label_valid=label_valid, label=label, joint_names=joint_names, joints=joints, aperture=aperture,
                                robot=robot, urdf_joints=urdf_joints)
    for sel in ctx.chunks():
        images = {"rgb": ctx.read("source/rgb", frames=sel), "comp": ctx.read("composite/rgb", frames=sel),
                  "render": ctx.read("render/rgb", frames=sel),
                  "mask": ctx.read("segment/mask", frames=sel) if has_mask else None,
                  "depth": ctx.read("depth/metric", frames=sel) if has_depth else None}
        for t in range(sel.start, sel.stop):
            _log_frame(rec, t, t - sel.start, images, per_frame)
        rec.flush()  # the recording grows on disk chunk by chunk
    return {"recording": str(path)}


def _log_frame(rec, t: int, i: int, images: dict, v: SimpleNamespace) -> None:
    """Log frame ``t`` of the clip to the recording: its images are ``images[...][i]`` (the
    chunk read for it), its poses, keypoints, joints and labels ``v``'s whole-clip vectors."""
    import rerun as rr

    T_world_camera, q, valid, kp2, kp3 = v.T_world_camera, v.q, v.valid, v.kp2, v.kp3
    gripper, label_valid, label, joints, aperture, robot = v.gripper, v.label_valid, v.label, v.joints, v.aperture, v.robot
    rgb, comp, render_rgb, mask, depth = images["rgb"], images["comp"], images["render"], images["mask"], images["depth"]
    rec.set_time("frame", sequence=t)
    Tc = T_world_camera[t]
    rec.log("world/camera", rr.Transform3D(translation=Tc[:3, 3], mat3x3=Tc[:3, :3]))
    rec.log("world/camera/image/source", rr.Image(rgb[i]).compress(jpeg_quality=q))
    rec.log("world/camera/image/composite", rr.Image(comp[i]).compress(jpeg_quality=q))
    rec.log("world/camera/image/render", rr.Image(render_rgb[i]).compress(jpeg_quality=q))
    if mask is not None:
        rec.log("world/camera/image/mask", rr.SegmentationImage(mask[i].astype(np.uint8)))
    if depth is not None:
        d = np.where(np.isfinite(depth[i]), depth[i], 0.0).astype(np.float32)
        rec.log("world/camera/image/depth", rr.DepthImage(d, meter=1.0))
    if valid[t]:
        rec.log("world/camera/image/keypoints", rr.Points2D(kp2[t], class_ids=0, keypoint_ids=np.arange(21), radii=2.0, show_labels=False))
        kw = (Tc[:3, :3] @ kp3[t].T).T + Tc[:3, 3]
        rec.log("world/hand", rr.Points3D(kw, class_ids=0, keypoint_ids=np.arange(21), radii=0.004, show_labels=False))
        Tg = Tc @ gripper[t]
        rec.log("world/gripper", rr.Transform3D(translation=Tg[:3, 3], mat3x3=Tg[:3, :3]), rr.TransformAxes3D(0.08))
    else:
        rec.log("world/camera/image/keypoints", rr.Clear(recursive=False))
        rec.log("world/hand", rr.Clear(recursive=False))
    if label_valid[t]:
        Tg = Tc @ gripper[t]
        future = Tg[:3, :3] @ label[t, :3] + Tg[:3, 3]
        rec.log("world/label", rr.Arrows3D(origins=[Tg[:3, 3]], vectors=[future - Tg[:3, 3]], colors=[(255, 200, 0)], radii=0.003))
    else:
        rec.log("world/label", rr.Clear(recursive=False))
    values = dict(zip(v.joint_names, joints[t]))
    if np.isfinite(aperture[t]):
        values.update(robot.gripper_joint_values(float(aperture[t])))
    for name, value in values.items():
        j = v.urdf_joints.get(name)
        if j is not None:
            rec.log("world/robot/transforms", j.compute_transform(float(value), clamp=False))
    rec.log("diagnostics/hand_valid", rr.Scalars(float(valid[t])))
    rec.log("diagnostics/label_valid", rr.Scalars(float(label_valid[t])))


task = make_task(STEP, compute, OUTPUTS)
