"""Loading any URDF: mesh paths of every kind, and a clear error for each broken kind."""

from pathlib import Path

import numpy as np
import pytest

from embodiswap.robots.robot import auto_tool_link, load_robot
from embodiswap.robots.urdf import URDFError, resolve_urdf
from urdf_samples import jaw_arm_urdf


@pytest.mark.parametrize(
    "name, problem, fix",
    [
        ("missing_mesh.urdf", "mesh file(s) missing", "--package-path"),
        ("xacro_find.urdf", "leftover xacro '$(find robotiq_3f_gripper_visualization)'", "xacro"),
        ("xacro_expr.urdf", "leftover xacro '${palm_height}'", "xacro"),
        ("two_parents.urdf", "not a tree: link 'b' has two parent joints", "remove one of the joints"),
        ("cycle.urdf", "not a tree", "remove the joint that closes the loop"),
    ],
)
def test_broken_urdf_names_file_problem_and_fix(fixtures, name, problem, fix):
    with pytest.raises(URDFError) as e:
        load_robot(fixtures / name)
    msg = str(e.value)
    assert str(fixtures / name) in msg
    assert problem in msg
    assert "fix:" in msg and fix in msg


def test_no_movable_chain(fixtures):
    with pytest.raises(URDFError) as e:
        load_robot(fixtures / "no_movable.urdf")
    assert "no movable joint" in str(e.value) and "no_movable.urdf" in str(e.value)
    # A tool link given by hand on a fixed-only branch fails the same way, naming the auto choice.
    with pytest.raises(URDFError, match="no movable chain to the tool"):
        load_robot(fixtures / "mini_arm.urdf", tool_link="base")


def test_unknown_tool_link_lists_links(fixtures):
    with pytest.raises(URDFError, match="(?s)tool link 'nope' is not in the URDF.*hand"):
        load_robot(fixtures / "mini_arm.urdf", tool_link="nope")


def far_urdf(fixtures, tmp_path):
    """elsewhere/needs_search_path.urdf copied more than `MESH_SEARCH_LEVELS` folders below anything
    named pkg_demo: only a package search path finds its meshes."""
    import shutil

    from embodiswap.robots.urdf import MESH_SEARCH_LEVELS

    far = tmp_path.joinpath(*[f"d{i}" for i in range(MESH_SEARCH_LEVELS)])
    far.mkdir(parents=True)
    return Path(shutil.copy(fixtures / "elsewhere" / "needs_search_path.urdf", far))


def test_an_unknown_package_names_the_file_problem_and_fix(fixtures, tmp_path):
    path = far_urdf(fixtures, tmp_path)
    with pytest.raises(URDFError) as e:
        load_robot(path)
    msg = str(e.value)
    assert str(path) in msg and "ROS package 'pkg_demo', which was not found" in msg and "fix:" in msg and "--package-path" in msg


def test_a_package_without_package_xml_is_found_near_the_urdf(fixtures, tmp_path, caplog):
    import shutil

    # beside a folder above the URDF (fixtures/pkg_demo next to fixtures/elsewhere/)
    r = resolve_urdf(fixtures / "elsewhere" / "needs_search_path.urdf")
    assert r.meshes == ((fixtures / "pkg_demo" / "meshes" / "link.stl").resolve(),)
    # a package downloaded under another name (GitHub's NAME-main), no package.xml: SUB under it
    repo = tmp_path / "robot_description-main"
    (repo / "urdf").mkdir(parents=True)
    (repo / "meshes").mkdir()
    shutil.copy(fixtures / "pkg_demo" / "meshes" / "link.stl", repo / "meshes" / "link.stl")
    text = (fixtures / "elsewhere" / "needs_search_path.urdf").read_text().replace("package://pkg_demo/", "package://robot_description/")
    (repo / "urdf" / "r.urdf").write_text(text)
    with caplog.at_level("WARNING", logger="embodiswap.robots.urdf"):
        assert load_robot(repo / "urdf" / "r.urdf").urdf.meshes == ((repo / "meshes" / "link.stl").resolve(),)
    said = [r.getMessage() for r in caplog.records if "robot_description" in r.getMessage()]
    assert len(said) == 1 and str(repo) in said[0]  # once, naming the folder that stood in


def test_unknown_name(tmp_path):
    with pytest.raises(URDFError, match="neither a built-in robot nor a file"):
        load_robot("no_such_robot")


def test_package_found_by_package_xml_above_urdf(fixtures):
    r = resolve_urdf(fixtures / "pkg_demo" / "urdf" / "pkg_demo.urdf")
    assert r.meshes == ((fixtures / "pkg_demo" / "meshes" / "link.stl").resolve(),)


@pytest.mark.parametrize("search", ["pkg_demo", "."])
def test_package_found_by_search_path(fixtures, tmp_path, search):
    """A search path may be the package folder itself or a folder of packages."""
    robot = load_robot(far_urdf(fixtures, tmp_path), package_paths=[fixtures / search])
    assert robot.dof == 2
    assert all(p.is_file() for p in robot.urdf.meshes)


def test_file_uri_and_absolute_paths(fixtures, tmp_path):
    text = (fixtures / "mini_arm.urdf").read_text()
    text = text.replace('filename="meshes/box.stl"', f'filename="file://{fixtures}/meshes/box.stl"')
    text = text.replace('filename="meshes/box.obj"', f'filename="{fixtures}/meshes/box.obj"')
    text = text.replace('filename="meshes/box_mm.dae"', f'filename="file://{fixtures}/meshes/box_mm.dae"')
    (tmp_path / "moved.urdf").write_text(text)
    r = resolve_urdf(tmp_path / "moved.urdf")
    assert {p.name for p in r.meshes} == {"box.stl", "box.obj", "box_mm.dae"}


def test_joint_types_mimic_and_auto_tool(fixtures):
    robot = load_robot(fixtures / "mini_arm.urdf")
    assert robot.tool_link == "hand"  # end of the longest movable chain: where the fingers branch
    assert robot.joint_names == ["j1", "j2", "j3", "j4", "j5", "j6"]
    types = [j.type for j in robot.arm_joints]
    assert types[:3] == ["continuous", "revolute", "prismatic"]
    # Continuous joints get one turn each way; prismatic keeps its metres.
    np.testing.assert_allclose(robot.joint_limits[0], [-2 * np.pi, 2 * np.pi])
    np.testing.assert_allclose(robot.joint_limits[2], [0.0, 0.15])
    # Gripper auto-calibrated from the URDF: distance between the fingers = 2 x the prismatic value.
    assert robot.gripper_joints == ["finger_left_joint"]
    lo, hi = robot.gripper.aperture_range_m
    assert lo == pytest.approx(0.0, abs=1e-9) and hi == pytest.approx(0.06, abs=1e-9)
    vals = robot.gripper_joint_values(0.03)
    assert vals["finger_left_joint"] == pytest.approx(0.015)
    assert vals["finger_right_joint"] == pytest.approx(0.015)  # the mimic joint follows


def test_builtin_auto_tool_link_is_gripper_base(robots):
    """Without the spec's tool link, detection stops where the gripper's fingers branch."""
    ur = robots("ur10_2f85")
    assert auto_tool_link(ur.urdf) == "robotiq_arg2f_base_link_inertia"
    assert auto_tool_link(robots("panda").urdf) == "panda_hand"


def test_resolved_copy_names_empty_materials_and_is_pretty(robots, tmp_path):
    src = robots("ur10_2f85").urdf.source
    text = src.read_text().replace('name="robotiq_2f85_0"', 'name=""')
    (tmp_path / "u.urdf").write_text(text.replace("../meshes/", str(src.parent.parent / "meshes") + "/"))
    out = resolve_urdf(tmp_path / "u.urdf").path.read_text()
    assert 'name=""' not in out
    assert out.count("\n") > 500  # one element per line, not one long line


def test_mesh_scales_are_applied(fixtures):
    """STL scaled (2, 2, 1) and a millimetre COLLADA box scaled (0.001, 0.001, 0.007) render at their metric size."""
    from embodiswap.robots.camera import PinholeCamera, look_at
    from embodiswap.robots.render import RobotRenderer

    robot = load_robot(fixtures / "mini_arm.urdf")
    cam = PinholeCamera(np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]]), 640, 480)
    T_world_camera = look_at([2.0, 0.0, 0.3], [0.0, 0.0, 0.3])
    with RobotRenderer(robot, cam) as rr:
        _, _, mask, link = rr.render(np.zeros(6), 0.0, np.eye(4), T_world_camera, return_links=True)
    T_camera_world = np.linalg.inv(T_world_camera)

    def rows_cols(name):
        ys, xs = np.nonzero(link == rr.link_names.index(name))
        return ys.min(), ys.max(), xs.min(), xs.max()

    def project(p):
        return cam.project((T_camera_world @ np.append(p, 1.0))[:3])

    # l2's box: 0.04 x 0.04 x 0.28 m centred 0.15 m above the j2 origin (z = 0.15) -> z in [0.16, 0.44].
    top, bottom = project([0.02, 0, 0.44])[1], project([0.02, 0, 0.16])[1]
    r0, r1, c0, c1 = rows_cols("l2")
    assert abs(r0 - top) < 2 and abs(r1 - bottom) < 2
    assert abs((c1 - c0 + 1) - 2 * (project([0.02, 0.02, 0.3])[0] - 320)) < 3
    # The base's 0.04 m STL cube scaled 2 x 2 x 1: 0.08 m wide, 0.04 m high (centred on z = 0).
    r0, r1, c0, c1 = rows_cols("base")
    assert abs((c1 - c0 + 1) - 2 * (project([0.04, 0.04, 0])[0] - 320)) < 3
    # Seen from above its top face: from the far top edge down to the near bottom edge.
    assert abs((r1 - r0 + 1) - (project([0.04, 0, -0.02])[1] - project([-0.04, 0, 0.02])[1])) < 3


def test_parts_the_kinematics_does_not_need_do_not_stop_the_chain(fixtures, tmp_path):
    # a transmission whose reduction is a leftover name (as in pybullet_data's xarm6), a joint's
    # <dynamics> with a non-number: yourdfpy reads past them, pytorch-kinematics' parser did not
    text = (fixtures / "mini_arm.urdf").read_text()
    extra = (
        '<transmission name="t1"><type>transmission_interface/SimpleTransmission</type>'
        '<joint name="j1"><hardwareInterface>PositionJointInterface</hardwareInterface></joint>'
        '<actuator name="m1"><mechanicalReduction>reduction</mechanicalReduction></actuator></transmission>'
        '<gazebo reference="hand"><material>Gazebo/Grey</material></gazebo>'
    )
    text = text.replace("</robot>", extra + "</robot>")
    text = text.replace('<joint name="j2" type="revolute">', '<joint name="j2" type="revolute"><dynamics damping="d"/>', 1)
    assert '<dynamics damping="d"/>' in text
    (tmp_path / "mini_arm.urdf").write_text(text)
    (tmp_path / "meshes").symlink_to(fixtures / "meshes")
    robot, plain = load_robot(tmp_path / "mini_arm.urdf"), load_robot(fixtures / "mini_arm.urdf")
    q = plain.sample_joints(16, np.random.default_rng(0))
    np.testing.assert_allclose(robot.fk(q), plain.fk(q), atol=1e-12)


def test_the_kinematic_copy_moves_the_tool_as_the_whole_urdf_does(robots):
    # FK from the links-and-joints copy against pytorch-kinematics on the whole resolved file
    import pytorch_kinematics as pk
    import torch

    for name in ("ur10_2f85", "panda"):
        robot = load_robot(name)
        whole = pk.build_serial_chain_from_urdf(robot.urdf.path.read_bytes(), end_link_name=robot.tool_link,
                                                root_link_name=robot.base_link).to(dtype=torch.float64)
        q = robot.sample_joints(32, np.random.default_rng(1))
        expected = whole.forward_kinematics(torch.from_numpy(q)).get_matrix().numpy()
        np.testing.assert_allclose(robot.fk(q), expected, atol=1e-12)


def test_a_robot_spec_file_brings_a_urdf_with_its_calibration(fixtures, tmp_path):
    import json

    (tmp_path / "arm").mkdir()
    (tmp_path / "arm" / "mini_arm.urdf").write_text((fixtures / "mini_arm.urdf").read_text())
    (tmp_path / "arm" / "meshes").symlink_to(fixtures / "meshes")
    T = [[0, 1, 0, 0], [0, 0, 1, -0.02], [1, 0, 0, 0.1], [0, 0, 0, 1]]
    spec = tmp_path / "arm" / "robot.json"
    spec.write_text(json.dumps({"urdf": "mini_arm.urdf", "tool_link": "hand", "T_tool_hand": T}))  # relative to the spec
    robot = load_robot(spec)
    assert robot.tool_link == "hand" and robot.joint_names == load_robot(fixtures / "mini_arm.urdf").joint_names
    np.testing.assert_allclose(robot.T_tool_hand, T)


@pytest.mark.parametrize("text, problem", [
    ("{not json", "not a robot spec"),
    ('{"urdf": "mini_arm.urdf", "T_tool_hand": 3}', "T_tool_hand"),
    ('{"tool_link": "hand"}', "no 'urdf' field"),
])
def test_a_bad_robot_spec_file_names_the_problem(tmp_path, text, problem):
    spec = tmp_path / "robot.json"
    spec.write_text(text)
    with pytest.raises(URDFError) as e:
        load_robot(spec)
    assert str(spec) in str(e.value) and problem in str(e.value) and "fix:" in str(e.value)


def test_single_moving_jaw_is_the_gripper_not_an_arm_joint(tmp_path):
    """An arm whose gripper has one moving jaw (SO-100/101, Unitree Z1): the arm ends at the
    gripper body and the jaw opens with the aperture, measured on its meshes from the closed end."""
    (tmp_path / "jaw.urdf").write_text(jaw_arm_urdf("moving_jaw"))
    robot = load_robot(tmp_path / "jaw.urdf")
    assert robot.tool_link == "gripper_body"
    assert robot.joint_names == ["j1", "j2", "j3", "j4", "j5"]
    assert robot.gripper_joints == ["moving_jaw_joint"]
    lo, hi = robot.gripper.aperture_range_m
    # the jaw's far corner (60 mm along the jaw, 5 mm to each side) swings 1 rad about the hinge:
    # a chord of 2 r sin(0.5)
    r = np.sqrt(0.06**2 + 0.005**2 + 0.005**2)
    assert lo == pytest.approx(0.0, abs=1e-9) and hi == pytest.approx(2 * r * np.sin(0.5), abs=2e-3)
    assert robot.gripper_joint_values(0.0)["moving_jaw_joint"] == pytest.approx(0.0, abs=1e-6)  # closed at the limit by the fixed jaw
    values = [robot.gripper_joint_values(a)["moving_jaw_joint"] for a in np.linspace(0, hi, 5)]
    assert np.all(np.diff(values) > 0) and values[-1] == pytest.approx(1.0)


def test_a_last_joint_not_named_as_a_jaw_stays_in_the_arm(tmp_path):
    (tmp_path / "arm.urdf").write_text(jaw_arm_urdf("flange"))
    robot = load_robot(tmp_path / "arm.urdf")
    assert robot.tool_link == "flange" and robot.dof == 6 and robot.gripper_joints == []


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_hand_calibration_read_off_the_gripper_matches_the_hand_made_one(name):
    """A URDF without a spec gets its hand-to-tool transform from its gripper's meshes; on the
    built-in robots' own URDFs that lands on their hand-made calibrations (robot.json)."""
    from embodiswap.robots.geometry import geodesic_deg
    from embodiswap.robots.robot import builtin_robots, read_spec_file

    builtin = load_robot(name)
    _, urdf = read_spec_file(builtin_robots()[name] / "robot.json")
    bare = load_robot(urdf, tool_link=builtin.tool_link)
    assert builtin.hand_calibration == {"source": "spec"}
    assert bare.hand_calibration["source"] == "auto" and not bare.hand_calibration["one_moving_jaw"]
    assert geodesic_deg(bare.T_tool_hand[None, :3, :3], builtin.T_tool_hand[None, :3, :3])[0] < 1.0
    assert np.linalg.norm(bare.T_tool_hand[:3, 3] - builtin.T_tool_hand[:3, 3]) < 0.03


def test_hand_calibration_of_a_single_jaw_and_of_an_arm_without_gripper(tmp_path):
    (tmp_path / "jaw.urdf").write_text(jaw_arm_urdf("moving_jaw"))
    robot = load_robot(tmp_path / "jaw.urdf")
    cal = robot.hand_calibration
    assert cal["source"] == "auto" and cal["one_moving_jaw"]
    # the jaw runs along +z from its hinge and opens towards +y: approach +z, palm normal +y
    np.testing.assert_allclose(robot.T_tool_hand[:3, 0], [0, 0, 1], atol=0.05)
    np.testing.assert_allclose(robot.T_tool_hand[:3, 2], [0, 1, 0], atol=0.05)
    np.testing.assert_allclose(robot.T_tool_hand[:3, :3] @ robot.T_tool_hand[:3, :3].T, np.eye(3), atol=1e-9)
    assert 0.04 < cal["grasp_point_m"][2] < 0.07  # at the jaws' far end
    (tmp_path / "arm.urdf").write_text(jaw_arm_urdf("flange"))
    bare = load_robot(tmp_path / "arm.urdf")
    assert bare.hand_calibration == {"source": "spec"} and np.allclose(bare.T_tool_hand, np.eye(4))


def _two_arm_urdf() -> str:
    """A torso with two five-joint arms (0.1 m between joints), each ending in a two-finger gripper."""
    def link(name):
        return f'<link name="{name}"><visual><geometry><box size="0.02 0.02 0.02"/></geometry></visual></link>'

    def joint(name, parent, child, xyz="0 0 0.1", kind="revolute", axis="0 0 1", lo=-3.0, hi=3.0):
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><origin xyz="{xyz}"/>'
                f'<axis xyz="{axis}"/><limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/></joint>')

    parts = [link("torso")]
    for side in ("left", "right"):
        prev = "torso"
        for i in range(1, 6):
            parts += [link(f"{side}_l{i}"), joint(f"{side}_j{i}", prev, f"{side}_l{i}")]
            prev = f"{side}_l{i}"
        parts += [link(f"{side}_hand"), joint(f"{side}_hand_mount", prev, f"{side}_hand", kind="fixed")]
        for k, y in (("a", "0.01"), ("b", "-0.01")):
            parts += [link(f"{side}_finger_{k}"),
                      joint(f"{side}_finger_{k}_joint", f"{side}_hand", f"{side}_finger_{k}", xyz=f"0 {y} 0.02",
                            kind="prismatic", axis=f"0 {y[0] == '-' and '-1' or '1'} 0", lo=0.0, hi=0.04)]
    return '<?xml version="1.0"?><robot name="two_arms">' + "".join(parts) + "</robot>"


def test_two_arms_ask_which_one_and_fingers_do_not(tmp_path):
    """Equally deep branches that are arms (tens of centimetres long) leave the choice to the user,
    naming each arm's hand; a gripper's fingers (centimetres) are where the arm ends."""
    (tmp_path / "two.urdf").write_text(_two_arm_urdf())
    with pytest.raises(URDFError) as e:
        load_robot(tmp_path / "two.urdf")
    msg = str(e.value)
    assert "several limbs (arms or legs) branch at 'torso'" in msg and "left_j1" in msg and "right_j1" in msg
    assert "tool_link" in msg and "robot.json" in msg and "'left_hand'" in msg and "'right_hand'" in msg
    robot = load_robot(tmp_path / "two.urdf", tool_link="right_hand")
    assert robot.joint_names == [f"right_j{i}" for i in range(1, 6)]
    # only the chosen arm's fingers are its gripper, not the other arm's
    assert robot.gripper_joints == ["right_finger_a_joint", "right_finger_b_joint"]


def test_a_urdf_with_only_collision_shapes_is_calibrated_on_them(tmp_path):
    """PyBullet draws a URDF's collision shapes when it has no visual ones; the gripper calibration
    and the placement's silhouettes read the same shapes."""
    from embodiswap.robots.placement import silhouette_model

    (tmp_path / "vis.urdf").write_text(jaw_arm_urdf("moving_jaw"))
    (tmp_path / "col.urdf").write_text(jaw_arm_urdf("moving_jaw").replace("visual>", "collision>"))
    vis, col = load_robot(tmp_path / "vis.urdf"), load_robot(tmp_path / "col.urdf")
    assert col.hand_calibration["source"] == "auto"
    np.testing.assert_allclose(col.T_tool_hand, vis.T_tool_hand, atol=1e-9)
    assert col.gripper.aperture_range_m == pytest.approx(vis.gripper.aperture_range_m)
    assert silhouette_model(col) is not None


def test_a_base_link_below_a_moving_joint_is_refused_when_loaded(tmp_path):
    from embodiswap.robots.spec import RobotSpec

    (tmp_path / "two.urdf").write_text(_two_arm_urdf())
    with pytest.raises(URDFError, match=r"base link 'left_l2' sits below the movable joint\(s\) left_j1, left_j2(?s:.*)'torso'"):
        load_robot(tmp_path / "two.urdf", RobotSpec(base_link="left_l2"), tool_link="left_hand")


def test_a_spec_file_finds_packages_relative_to_itself(fixtures, tmp_path, monkeypatch):
    """`embodiswap run` has no --package-path: a robot.json's package_paths give it, read from the file's folder."""
    import json
    import shutil

    shutil.copytree(fixtures, tmp_path / "fx")
    urdf = far_urdf(fixtures, tmp_path / "fx").relative_to(tmp_path / "fx")  # no pkg_demo near it
    (tmp_path / "fx" / "robot.json").write_text(json.dumps({"urdf": str(urdf), "package_paths": ["."]}))
    monkeypatch.chdir(tmp_path)  # not the spec's folder
    robot = load_robot(tmp_path / "fx" / "robot.json")
    assert robot.dof == 2 and all(p.is_file() for p in robot.urdf.meshes)


def test_nul_bytes_after_the_root_element_are_read_as_pybullet_reads_them(tmp_path):
    """pybullet_data's humanoid.urdf ends in a NUL byte after </robot>: not XML, but PyBullet loads it."""
    (tmp_path / "jaw.urdf").write_text(jaw_arm_urdf("moving_jaw") + "\r\n\x00\x00")
    robot = load_robot(tmp_path / "jaw.urdf")
    assert robot.joint_names == ["j1", "j2", "j3", "j4", "j5"]
    # a NUL inside the document is still refused, with the position
    (tmp_path / "bad.urdf").write_text(jaw_arm_urdf("moving_jaw").replace("<link", "\x00<link", 1))
    with pytest.raises(URDFError, match="not valid XML"):
        load_robot(tmp_path / "bad.urdf")
