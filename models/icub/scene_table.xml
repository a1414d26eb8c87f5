<mujoco model="icub_upper_body_table">
  <!-- A table in front of the robot, its top (z = 0) just below the chest; its front edge is 16 cm in front of the torso axis, so a hand can be above it or under/behind its front edge. The legs are visual only. World objects are mocap bodies: move them with data.mocap_pos / mocap_quat, no recompilation. -->
  <include file="icub_upper_body.xml" />
  <statistic center="0.1 0 0.1" extent="0.8" />
  <visual>
    <global offwidth="1280" offheight="960" azimuth="180" elevation="-20" />
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" />
  </visual>
  <worldbody>
    <light name="key" pos="1.5 -1 2.5" dir="-0.5 0.3 -1" directional="true" diffuse="0.6 0.6 0.6" />
    <camera name="front" pos="0.95 0 0.45" xyaxes="0 1 0 -0.32 0 0.83" fovy="45" />
    <camera name="side" pos="0.25 1.05 0.25" xyaxes="-1 0 0 0 -0.15 1" fovy="45" />
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.05" rgba="0.8 0.82 0.84 1" contype="0" conaffinity="0" group="1" />
    <body name="table" mocap="true" pos="0.38 0 -0.015">
      <geom name="table_top" type="box" size="0.22 0.42 0.015" pos="0 0 0" contype="0" conaffinity="0" group="1" rgba="0.55 0.38 0.22 1" />
      <geom name="table_leg_0" type="box" size="0.02 0.02 0.36" pos="0.19 0.39 -0.375" contype="0" conaffinity="0" group="1" rgba="0.4 0.28 0.16 1" />
      <geom name="table_leg_1" type="box" size="0.02 0.02 0.36" pos="0.19 -0.39 -0.375" contype="0" conaffinity="0" group="1" rgba="0.4 0.28 0.16 1" />
      <geom name="table_leg_2" type="box" size="0.02 0.02 0.36" pos="-0.19 0.39 -0.375" contype="0" conaffinity="0" group="1" rgba="0.4 0.28 0.16 1" />
      <geom name="table_leg_3" type="box" size="0.02 0.02 0.36" pos="-0.19 -0.39 -0.375" contype="0" conaffinity="0" group="1" rgba="0.4 0.28 0.16 1" />
    </body>
  </worldbody>
  <contact>
    <!-- robot versus world objects (46 pairs) -->
    <pair geom1="l_upper_arm_col" geom2="table_top" />
    <pair geom1="l_elbow_col" geom2="table_top" />
    <pair geom1="l_forearm_col" geom2="table_top" />
    <pair geom1="l_palm_a_col" geom2="table_top" />
    <pair geom1="l_palm_b_col" geom2="table_top" />
    <pair geom1="l_thumb_0_col" geom2="table_top" />
    <pair geom1="l_thumb_1_col" geom2="table_top" />
    <pair geom1="l_thumb_2_col" geom2="table_top" />
    <pair geom1="l_thumb_3_col" geom2="table_top" />
    <pair geom1="l_index_1_col" geom2="table_top" />
    <pair geom1="l_index_2_col" geom2="table_top" />
    <pair geom1="l_index_3_col" geom2="table_top" />
    <pair geom1="l_middle_1_col" geom2="table_top" />
    <pair geom1="l_middle_2_col" geom2="table_top" />
    <pair geom1="l_middle_3_col" geom2="table_top" />
    <pair geom1="l_ring_1_col" geom2="table_top" />
    <pair geom1="l_ring_2_col" geom2="table_top" />
    <pair geom1="l_ring_3_col" geom2="table_top" />
    <pair geom1="l_little_1_col" geom2="table_top" />
    <pair geom1="l_little_2_col" geom2="table_top" />
    <pair geom1="l_little_3_col" geom2="table_top" />
    <pair geom1="r_upper_arm_col" geom2="table_top" />
    <pair geom1="r_elbow_col" geom2="table_top" />
    <pair geom1="r_forearm_col" geom2="table_top" />
    <pair geom1="r_palm_a_col" geom2="table_top" />
    <pair geom1="r_palm_b_col" geom2="table_top" />
    <pair geom1="r_thumb_0_col" geom2="table_top" />
    <pair geom1="r_thumb_1_col" geom2="table_top" />
    <pair geom1="r_thumb_2_col" geom2="table_top" />
    <pair geom1="r_thumb_3_col" geom2="table_top" />
    <pair geom1="r_index_1_col" geom2="table_top" />
    <pair geom1="r_index_2_col" geom2="table_top" />
    <pair geom1="r_index_3_col" geom2="table_top" />
    <pair geom1="r_middle_1_col" geom2="table_top" />
    <pair geom1="r_middle_2_col" geom2="table_top" />
    <pair geom1="r_middle_3_col" geom2="table_top" />
    <pair geom1="r_ring_1_col" geom2="table_top" />
    <pair geom1="r_ring_2_col" geom2="table_top" />
    <pair geom1="r_ring_3_col" geom2="table_top" />
    <pair geom1="r_little_1_col" geom2="table_top" />
    <pair geom1="r_little_2_col" geom2="table_top" />
    <pair geom1="r_little_3_col" geom2="table_top" />
    <pair geom1="torso_col" geom2="table_top" />
    <pair geom1="chest_col" geom2="table_top" />
    <pair geom1="chest_top_col" geom2="table_top" />
    <pair geom1="head_col" geom2="table_top" />
  </contact>
</mujoco>
