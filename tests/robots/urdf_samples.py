"""Small URDFs written by the tests (box geometry, no mesh files)."""


def jaw_arm_urdf(jaw_name: str, spacing_m: float = 0.1) -> str:
    """Five revolute joints `spacing_m` apart, then a gripper body with a fixed jaw and one moving jaw (boxes)."""
    def link(name, box="0.04 0.04 0.1", xyz="0 0 0.05"):
        return (f'<link name="{name}"><visual><origin xyz="{xyz}"/><geometry><box size="{box}"/></geometry></visual>'
                '<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link>')

    def joint(name, parent, child, xyz=f"0 0 {spacing_m}", axis="0 0 1", kind="revolute", lo=-3.0, hi=3.0):
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="{lo}" upper="{hi}" effort="1" velocity="1"/></joint>')

    parts = [link("base")]
    names = ["base", "l1", "l2", "l3", "l4", "wrist"]
    for i in range(1, 6):
        parts += [link(names[i]), joint(f"j{i}", names[i - 1], names[i], axis="0 0 1" if i % 2 else "0 1 0")]
    # the gripper body carries the fixed jaw (a box along +z at y = 0); the moving jaw hinges at y = 12 mm
    parts += [link("gripper_body", box="0.01 0.01 0.06", xyz="0 0 0.03"),
              joint("wrist_to_gripper", "wrist", "gripper_body", kind="fixed"),
              link(jaw_name, box="0.01 0.01 0.06", xyz="0 0 0.03"),
              joint(f"{jaw_name}_joint", "gripper_body", jaw_name, xyz="0 0.012 0", axis="-1 0 0", lo=0.0, hi=1.0)]
    return '<?xml version="1.0"?><robot name="jaw_arm">' + "".join(parts) + "</robot>"
