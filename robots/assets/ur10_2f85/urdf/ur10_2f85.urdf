<?xml version="1.0"?>
<!-- Built by make_asset.py from example-robot-data 6.0.0 (UR10) and airo-models 0.0.12 (Robotiq 2F-85); see README.md. -->
<robot name="ur10_2f85">
  <link name="base_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/base_0.obj" />
      </geometry>
      <material name="ur10_base_0">
        <color rgba="0.373 0.373 0.373 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/base.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="4.0" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.0061063308908" ixy="0.0" ixz="0.0" iyy="0.0061063308908" iyz="0.0" izz="0.01125" />
    </inertial>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link" />
    <child link="shoulder_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.1273" />
    <axis xyz="0 0 1" />
    <limit effort="330.0" lower="-6.28318530718" upper="6.28318530718" velocity="2.16" />
    <dynamics damping="0.0" friction="0.0" />
  </joint>
  <link name="shoulder_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/shoulder_0.obj" />
      </geometry>
      <material name="ur10_shoulder_0">
        <color rgba="0.224 0.224 0.224 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/shoulder_1.obj" />
      </geometry>
      <material name="ur10_shoulder_1">
        <color rgba="0.392 0.541 0.639 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/shoulder_2.obj" />
      </geometry>
      <material name="ur10_shoulder_2">
        <color rgba="0.463 0.463 0.463 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/shoulder.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="7.778" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.0314743125769" ixy="0.0" ixz="0.0" iyy="0.0314743125769" iyz="0.0" izz="0.021875625" />
    </inertial>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link" />
    <child link="upper_arm_link" />
    <origin rpy="0.0 1.57079632679 0.0" xyz="0.0 0.220941 0.0" />
    <axis xyz="0 1 0" />
    <limit effort="330.0" lower="-6.28318530718" upper="6.28318530718" velocity="2.16" />
    <dynamics damping="0.0" friction="0.0" />
  </joint>
  <link name="upper_arm_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/upperarm_0.obj" />
      </geometry>
      <material name="ur10_upperarm_0">
        <color rgba="0.224 0.224 0.224 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/upperarm_1.obj" />
      </geometry>
      <material name="ur10_upperarm_1">
        <color rgba="0.392 0.541 0.639 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/upperarm_2.obj" />
      </geometry>
      <material name="ur10_upperarm_2">
        <color rgba="0.463 0.463 0.463 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/upperarm_3.obj" />
      </geometry>
      <material name="ur10_upperarm_3">
        <color rgba="0.655 0.655 0.655 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/upperarm.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="12.93" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.306" />
      <inertia ixx="0.421753803798" ixy="0.0" ixz="0.0" iyy="0.421753803798" iyz="0.0" izz="0.036365625" />
    </inertial>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link" />
    <child link="forearm_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1719 0.612" />
    <axis xyz="0 1 0" />
    <limit effort="150.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.15" />
    <dynamics damping="0.0" friction="0.0" />
  </joint>
  <link name="forearm_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/forearm_0.obj" />
      </geometry>
      <material name="ur10_forearm_0">
        <color rgba="0.224 0.224 0.224 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/forearm_1.obj" />
      </geometry>
      <material name="ur10_forearm_1">
        <color rgba="0.392 0.541 0.639 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/forearm_2.obj" />
      </geometry>
      <material name="ur10_forearm_2">
        <color rgba="0.463 0.463 0.463 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/forearm_3.obj" />
      </geometry>
      <material name="ur10_forearm_3">
        <color rgba="0.655 0.655 0.655 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/forearm_4.obj" />
      </geometry>
      <material name="ur10_forearm_4">
        <color rgba="0.078 0.078 0.078 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/forearm.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="3.87" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.28615" />
      <inertia ixx="0.111069694097" ixy="0.0" ixz="0.0" iyy="0.111069694097" iyz="0.0" izz="0.010884375" />
    </inertial>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link" />
    <child link="wrist_1_link" />
    <origin rpy="0.0 1.57079632679 0.0" xyz="0.0 0.0 0.5723" />
    <axis xyz="0 1 0" />
    <limit effort="54.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.2" />
    <dynamics damping="0.0" friction="0.0" />
  </joint>
  <link name="wrist_1_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist1_0.obj" />
      </geometry>
      <material name="ur10_wrist1_0">
        <color rgba="0.224 0.224 0.224 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist1_1.obj" />
      </geometry>
      <material name="ur10_wrist1_1">
        <color rgba="0.392 0.541 0.639 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist1_2.obj" />
      </geometry>
      <material name="ur10_wrist1_2">
        <color rgba="0.463 0.463 0.463 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/wrist1.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="1.96" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.0051082479567" ixy="0.0" ixz="0.0" iyy="0.0051082479567" iyz="0.0" izz="0.0055125" />
    </inertial>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link" />
    <child link="wrist_2_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.1149 0.0" />
    <axis xyz="0 0 1" />
    <limit effort="54.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.2" />
    <dynamics damping="0.0" friction="0.0" />
  </joint>
  <link name="wrist_2_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist2_0.obj" />
      </geometry>
      <material name="ur10_wrist2_0">
        <color rgba="0.224 0.224 0.224 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist2_1.obj" />
      </geometry>
      <material name="ur10_wrist2_1">
        <color rgba="0.392 0.541 0.639 1.000" />
      </material>
    </visual>
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist2_2.obj" />
      </geometry>
      <material name="ur10_wrist2_2">
        <color rgba="0.463 0.463 0.463 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/wrist2.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="1.96" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.0051082479567" ixy="0.0" ixz="0.0" iyy="0.0051082479567" iyz="0.0" izz="0.0055125" />
    </inertial>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link" />
    <child link="wrist_3_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.1157" />
    <axis xyz="0 1 0" />
    <limit effort="54.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.2" />
    <dynamics damping="0.0" friction="0.0" />
  </joint>
  <link name="wrist_3_link">
    <visual>
      <geometry>
        <mesh filename="../meshes/ur10/visual/wrist3_0.obj" />
      </geometry>
      <material name="ur10_wrist3_0">
        <color rgba="0.463 0.463 0.463 1.000" />
      </material>
    </visual>
    <collision>
      <geometry>
        <mesh filename="../meshes/ur10/collision/wrist3.stl" />
      </geometry>
    </collision>
    <inertial>
      <mass value="0.202" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.000526462289415" ixy="0.0" ixz="0.0" iyy="0.000526462289415" iyz="0.0" izz="0.000568125" />
    </inertial>
  </link>
  <joint name="ee_fixed_joint" type="fixed">
    <parent link="wrist_3_link" />
    <child link="ee_link" />
    <origin rpy="0.0 0.0 1.57079632679" xyz="0.0 0.0922 0.0" />
  </joint>
  <link name="ee_link">
    <collision>
      <geometry>
        <box size="0.01 0.01 0.01" />
      </geometry>
      <origin rpy="0 0 0" xyz="-0.01 0 0" />
    </collision>
    <inertial>
      <mass value="0.0" />
      <origin rpy="0 0 0" xyz="0 0 0" />
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0" />
    </inertial>
  </link>
  <link name="base">
    <inertial>
      <mass value="0.0" />
      <origin rpy="0 0 0" xyz="0 0 0" />
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0" />
    </inertial>
  </link>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <origin rpy="0 0 -3.14159265359" xyz="0 0 0" />
    <parent link="base_link" />
    <child link="base" />
  </joint>
  <link name="tool0">
    <inertial>
      <mass value="0.0" />
      <origin rpy="0 0 0" xyz="0 0 0" />
      <inertia ixx="0.0" ixy="0.0" ixz="0.0" iyy="0.0" iyz="0.0" izz="0.0" />
    </inertial>
  </link>
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <origin rpy="-1.57079632679 0 0" xyz="0 0.0922 0" />
    <parent link="wrist_3_link" />
    <child link="tool0" />
  </joint>
  <link name="robotiq_arg2f_base_link">
    <origin rpy="0 0 0" xyz="0 0 0" />
  </link>
  <link name="robotiq_arg2f_base_link_inertia">
    <inertial>
      <origin rpy="0 0 0" xyz="8.625E-08 -4.6583E-06 0.03145" />
      <mass value="0.22652" />
      <inertia ixx="0.00020005" ixy="-4.2442E-10" ixz="-2.9069E-10" iyy="0.00017832" iyz="-3.4402E-08" izz="0.00013478" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_base_link.obj" />
      </geometry>
      <material name="robotiq_2f85_0">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_base_link.obj" />
      </geometry>
    </collision>
  </link>
  <link name="left_outer_knuckle">
    <inertial>
      <origin xyz="-0.000200000000003065 0.0199435877845359 0.0292245259211331" rpy="0 0 0" />
      <mass value="0.00853198276973456" />
      <inertia ixx="2.89328108496468E-06" ixy="-1.57935047237397E-19" ixz="-1.93980378593255E-19" iyy="1.86719750325683E-06" iyz="-1.21858577871576E-06" izz="1.21905238907251E-06" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_outer_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_1">
        <color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_outer_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="left_outer_finger">
    <inertial>
      <origin xyz="0.00030115855001899 0.0373907951953854 -0.0208027427000385" rpy="0 0 0" />
      <mass value="0.022614240507152" />
      <inertia ixx="1.52518312458174E-05" ixy="9.76583423954399E-10" ixz="-5.43838577022588E-10" iyy="6.17694243867776E-06" iyz="6.78636130740228E-06" izz="1.16494917907219E-05" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_outer_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_2">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_outer_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="left_inner_finger">
    <inertial>
      <origin xyz="0.000299999999999317 0.0160078233491243 -0.0136945669206257" rpy="0 0 0" />
      <mass value="0.0104003125914103" />
      <inertia ixx="2.71909453810972E-06" ixy="1.35402465472579E-21" ixz="-7.1817349065269E-22" iyy="7.69100314106116E-07" iyz="6.74715432769696E-07" izz="2.30315190420171E-06" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_inner_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_3">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_inner_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="left_inner_finger_pad">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <box size="0.022 0.00635 0.0375" />
      </geometry>
      <material name="robotiq_2f85_4">
        <color rgba="0.9 0.9 0.9 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <box size="0.022 0.00635 0.0375" />
      </geometry>
      <material name="robotiq_2f85_5">
        <color rgba="0.9 0.0 0.0 1" />
      </material>
    </collision>
  </link>
  <link name="left_inner_knuckle">
    <inertial>
      <origin xyz="0.000123011831763771 0.0507850843201817 0.00103968640075166" rpy="0 0 0" />
      <mass value="0.0271177346495152" />
      <inertia ixx="2.61910379223783E-05" ixy="-2.43616858946494E-07" ixz="-6.37789906117123E-09" iyy="2.8270243746167E-06" iyz="-5.37200748039765E-07" izz="2.83695868220296E-05" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_inner_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_6">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_inner_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="right_outer_knuckle">
    <inertial>
      <origin xyz="-0.000200000000003065 0.0199435877845359 0.0292245259211331" rpy="0 0 0" />
      <mass value="0.00853198276973456" />
      <inertia ixx="2.89328108496468E-06" ixy="-1.57935047237397E-19" ixz="-1.93980378593255E-19" iyy="1.86719750325683E-06" iyz="-1.21858577871576E-06" izz="1.21905238907251E-06" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_outer_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_7">
        <color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_outer_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="right_outer_finger">
    <inertial>
      <origin xyz="0.00030115855001899 0.0373907951953854 -0.0208027427000385" rpy="0 0 0" />
      <mass value="0.022614240507152" />
      <inertia ixx="1.52518312458174E-05" ixy="9.76583423954399E-10" ixz="-5.43838577022588E-10" iyy="6.17694243867776E-06" iyz="6.78636130740228E-06" izz="1.16494917907219E-05" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_outer_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_8">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_outer_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="right_inner_finger">
    <inertial>
      <origin xyz="0.000299999999999317 0.0160078233491243 -0.0136945669206257" rpy="0 0 0" />
      <mass value="0.0104003125914103" />
      <inertia ixx="2.71909453810972E-06" ixy="1.35402465472579E-21" ixz="-7.1817349065269E-22" iyy="7.69100314106116E-07" iyz="6.74715432769696E-07" izz="2.30315190420171E-06" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_inner_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_9">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_inner_finger.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <link name="right_inner_finger_pad">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <box size="0.022 0.00635 0.0375" />
      </geometry>
      <material name="robotiq_2f85_10">
        <color rgba="0.9 0.9 0.9 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <box size="0.022 0.00635 0.0375" />
      </geometry>
      <material name="robotiq_2f85_11">
        <color rgba="0.9 0.0 0.0 1" />
      </material>
    </collision>
  </link>
  <link name="right_inner_knuckle">
    <inertial>
      <origin xyz="0.000123011831763771 0.0507850843201817 0.00103968640075166" rpy="0 0 0" />
      <mass value="0.0271177346495152" />
      <inertia ixx="2.61910379223783E-05" ixy="-2.43616858946494E-07" ixz="-6.37789906117123E-09" iyy="2.8270243746167E-06" iyz="-5.37200748039765E-07" izz="2.83695868220296E-05" />
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/visual/robotiq_arg2f_85_inner_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
      <material name="robotiq_2f85_12">
        <color rgba="0.1 0.1 0.1 1" />
      </material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="../meshes/robotiq_2f85/collision/robotiq_arg2f_85_inner_knuckle.obj" scale="0.001 0.001 0.001" />
      </geometry>
    </collision>
  </link>
  <joint name="base_link_to_base_link_inertia" type="fixed">
    <origin rpy="0 0 -1.57" xyz="0 0 0" />
    <parent link="robotiq_arg2f_base_link" />
    <child link="robotiq_arg2f_base_link_inertia" />
  </joint>
  <joint name="finger_joint" type="revolute">
    <origin rpy="0 0 3.141592653589793" xyz="0 -0.0306011 0.054904" />
    <parent link="robotiq_arg2f_base_link_inertia" />
    <child link="left_outer_knuckle" />
    <axis xyz="1 0 0" />
    <limit effort="1000" lower="0" upper="0.8" velocity="2.0" />
  </joint>
  <joint name="left_outer_finger_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0.0315 -0.0041" />
    <parent link="left_outer_knuckle" />
    <child link="left_outer_finger" />
    <axis xyz="1 0 0" />
  </joint>
  <joint name="left_inner_knuckle_joint" type="revolute">
    <origin rpy="0 0 3.141592653589793" xyz="0 -0.0127 0.06142" />
    <parent link="robotiq_arg2f_base_link_inertia" />
    <child link="left_inner_knuckle" />
    <axis xyz="1 0 0" />
    <limit effort="1000" lower="0" upper="0.8757" velocity="2.0" />
    <mimic joint="finger_joint" multiplier="1" offset="0" />
  </joint>
  <joint name="left_inner_finger_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.0061 0.0471" />
    <parent link="left_outer_finger" />
    <child link="left_inner_finger" />
    <axis xyz="1 0 0" />
    <limit effort="1000" lower="-0.8757" upper="0" velocity="2.0" />
    <mimic joint="finger_joint" multiplier="-1" offset="0" />
  </joint>
  <joint name="left_inner_finger_pad_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 -0.0220203446692936 0.03242" />
    <parent link="left_inner_finger" />
    <child link="left_inner_finger_pad" />
    <axis xyz="0 0 1" />
  </joint>
  <joint name="right_outer_knuckle_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.0306011 0.054904" />
    <parent link="robotiq_arg2f_base_link_inertia" />
    <child link="right_outer_knuckle" />
    <axis xyz="1 0 0" />
    <limit effort="1000" lower="0" upper="0.81" velocity="2.0" />
    <mimic joint="finger_joint" multiplier="1" offset="0" />
  </joint>
  <joint name="right_outer_finger_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0.0315 -0.0041" />
    <parent link="right_outer_knuckle" />
    <child link="right_outer_finger" />
    <axis xyz="1 0 0" />
  </joint>
  <joint name="right_inner_knuckle_joint" type="revolute">
    <origin rpy="0 0 0.0" xyz="0 0.0127 0.06142" />
    <parent link="robotiq_arg2f_base_link_inertia" />
    <child link="right_inner_knuckle" />
    <axis xyz="1 0 0" />
    <limit effort="1000" lower="0" upper="0.8757" velocity="2.0" />
    <mimic joint="finger_joint" multiplier="1" offset="0" />
  </joint>
  <joint name="right_inner_finger_joint" type="revolute">
    <origin rpy="0 0 0" xyz="0 0.0061 0.0471" />
    <parent link="right_outer_finger" />
    <child link="right_inner_finger" />
    <axis xyz="1 0 0" />
    <limit effort="1000" lower="-0.8757" upper="0" velocity="2.0" />
    <mimic joint="finger_joint" multiplier="-1" offset="0" />
  </joint>
  <joint name="right_inner_finger_pad_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 -0.0220203446692936 0.03242" />
    <parent link="right_inner_finger" />
    <child link="right_inner_finger_pad" />
    <axis xyz="0 0 1" />
  </joint>
  <joint name="tool0-robotiq_arg2f_base_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0" />
    <parent link="tool0" />
    <child link="robotiq_arg2f_base_link" />
  </joint>
  <link name="tcp" />
  <joint name="robotiq_arg2f_base-tcp_joint" type="fixed">
    <origin xyz="0 0 0.1416" rpy="0 0 0" />
    <parent link="robotiq_arg2f_base_link" />
    <child link="tcp" />
  </joint>
</robot>
