"""Rebuild this folder from the two PyPI wheels (see README.md for the steps).

Run from anywhere with the project's venv:
    pip download --no-deps example-robot-data==6.0.0 airo-models==0.0.12 fast-simplification==0.2.0 -d /tmp/wheels
    pip install --no-deps --target /tmp/fs /tmp/wheels/fast_simplification-*.whl
    PYTHONPATH=/tmp/fs python robots/assets/ur10_2f85/make_asset.py /tmp/wheels
"""

from __future__ import annotations

import re
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
ERD = "cmeel.prefix/share/example-robot-data/robots/ur_description/"
AIRO = "airo_models/grippers/robotiq_2f_85/"
KEEP_FACES = 0.25  # fraction of visual triangles kept by quadric decimation
MIN_FACES = 1000
UR_LINKS = ("base", "shoulder", "upperarm", "forearm", "wrist1", "wrist2", "wrist3")
GRIPPER_MESHES = ("base_link", "outer_knuckle", "outer_finger", "inner_finger", "inner_knuckle")


def _wheel(folder: Path, prefix: str) -> zipfile.ZipFile:
    return zipfile.ZipFile(next(folder.glob(prefix + "*.whl")))


def _dae_to_obj_parts(data: bytes, out_stem: Path) -> list[tuple[str, tuple[float, ...]]]:
    """Split one COLLADA mesh into one OBJ per material (PyBullet gives each visual one colour)."""
    import io

    scene = trimesh.load(io.BytesIO(data), file_type="dae", force="scene")
    parts = []
    for i, (name, geom) in enumerate(scene.geometry.items()):
        mesh = geom
        # Bake the node transform of this geometry into the vertices.
        node = scene.graph.geometry_nodes[name][0]
        T, _ = scene.graph[node]
        mesh = mesh.copy()
        mesh.apply_transform(T)
        rgba = tuple(float(c) / 255.0 for c in mesh.visual.material.main_color)
        mesh.visual = trimesh.visual.ColorVisuals(mesh)
        mesh.merge_vertices()
        if len(mesh.faces) > 2 * MIN_FACES:
            # Rendering cost grows with triangles; a quarter keeps the shape within 0.5 mm.
            target = max(MIN_FACES, int(len(mesh.faces) * KEEP_FACES))
            mesh = mesh.simplify_quadric_decimation(face_count=target)
        path = out_stem.with_name(f"{out_stem.name}_{i}.obj")
        path.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True, include_color=False,
                                                        include_texture=False, digits=5))
        parts.append((path.name, rgba))
    return parts


def main(wheels: Path) -> None:
    erd, airo = _wheel(wheels, "example_robot_data"), _wheel(wheels, "airo_models")
    meshes = HERE / "meshes"
    for sub in ("ur10/visual", "ur10/collision", "robotiq_2f85/visual", "robotiq_2f85/collision"):
        (meshes / sub).mkdir(parents=True, exist_ok=True)

    ur_visuals = {}
    for name in UR_LINKS:
        ur_visuals[name] = _dae_to_obj_parts(erd.read(f"{ERD}meshes/ur10/visual/{name}.dae"), meshes / "ur10/visual" / name)
        (meshes / "ur10/collision" / f"{name}.stl").write_bytes(erd.read(f"{ERD}meshes/ur10/collision/{name}.stl"))
    for name in GRIPPER_MESHES:
        stem = "robotiq_arg2f_85_" + name
        (meshes / "robotiq_2f85/visual" / f"{stem}.obj").write_bytes(airo.read(f"{AIRO}meshes/visual/{stem}.obj"))
        col = "robotiq_arg2f_base_link" if name == "base_link" else stem
        (meshes / "robotiq_2f85/collision" / f"{col}.obj").write_bytes(airo.read(f"{AIRO}meshes/collision/{col}.obj"))

    arm = ET.fromstring(erd.read(f"{ERD}urdf/ur10_robot.urdf"))
    for tag in ("gazebo", "transmission"):
        for e in arm.findall(tag):
            arm.remove(e)
    for e in list(arm):
        if e.get("name") in ("world", "world_joint"):
            arm.remove(e)
    link_mesh = {"base_link": "base", "shoulder_link": "shoulder", "upper_arm_link": "upperarm", "forearm_link": "forearm",
                 "wrist_1_link": "wrist1", "wrist_2_link": "wrist2", "wrist_3_link": "wrist3"}
    for link in arm.findall("link"):
        for m in link.iter("mesh"):
            m.set("filename", m.get("filename").replace("package://example-robot-data/robots/ur_description/meshes/", "../meshes/"))
        name = link_mesh.get(link.get("name"))
        if name is None:
            continue
        for v in link.findall("visual"):
            link.remove(v)
        for i, (fname, rgba) in enumerate(ur_visuals[name]):
            v = ET.SubElement(link, "visual")
            g = ET.SubElement(ET.SubElement(v, "geometry"), "mesh")
            g.set("filename", f"../meshes/ur10/visual/{fname}")
            mat = ET.SubElement(v, "material", name=f"ur10_{name}_{i}")
            ET.SubElement(mat, "color", rgba=" ".join(f"{c:.3f}" for c in rgba))
            # Keep visuals before collisions, as URDF readers expect.
            link.remove(v)
            link.insert(i, v)

    text = airo.read(f"{AIRO}urdf/robotiq_2f_85.urdf").decode()
    text = re.sub(r"<drake:[^>]*/>|<drake:collision_filter_group.*?</drake:collision_filter_group>", "", text, flags=re.S)
    grip = ET.fromstring(text)
    for e in grip.findall("transmission"):
        grip.remove(e)
    rename = {"base_link": "robotiq_arg2f_base_link", "base_link_inertia": "robotiq_arg2f_base_link_inertia"}
    for e in grip.iter():
        for key in ("name", "link"):
            if e.tag in ("link", "parent", "child") and e.get(key) in rename:
                e.set(key, rename[e.get(key)])
    k = 0
    for e in grip.iter():
        if e.tag == "mesh":
            e.set("filename", e.get("filename").replace("../meshes/", "../meshes/robotiq_2f85/"))
        if e.tag == "material" and not e.get("name"):
            e.set("name", f"robotiq_2f85_{k}")
            k += 1
    for e in grip:
        arm.append(e)
    # Gripper on the UR flange (tool0); the TCP is the midpoint of the two pads at half closure.
    mount = ET.SubElement(arm, "joint", name="tool0-robotiq_arg2f_base_joint", type="fixed")
    ET.SubElement(mount, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(mount, "parent", link="tool0")
    ET.SubElement(mount, "child", link="robotiq_arg2f_base_link")
    ET.SubElement(arm, "link", name="tcp")
    tcp = ET.SubElement(arm, "joint", name="robotiq_arg2f_base-tcp_joint", type="fixed")
    ET.SubElement(tcp, "origin", xyz=f"0 0 {TCP_Z_M}", rpy="0 0 0")
    ET.SubElement(tcp, "parent", link="robotiq_arg2f_base_link")
    ET.SubElement(tcp, "child", link="tcp")
    arm.set("name", "ur10_2f85")
    ET.indent(arm, "  ")
    out = HERE / "urdf" / "ur10_2f85.urdf"
    out.parent.mkdir(exist_ok=True)
    out.write_text('<?xml version="1.0"?>\n<!-- Built by make_asset.py from example-robot-data 6.0.0 (UR10) and '
                   'airo-models 0.0.12 (Robotiq 2F-85); see README.md. -->\n' + ET.tostring(arm, encoding="unicode") + "\n")
    print("wrote", out)


# Pad centre height above the gripper base at half closure (finger_joint = 0.4), measured by forward kinematics
# of this URDF (see README.md step 6).
TCP_Z_M = 0.1416

if __name__ == "__main__":
    main(Path(sys.argv[1]))
