<mujoco model="icub_upper_body_box">
  <!-- A large box (24 cm wide) in front of the chest, to hold between both hands. World objects are mocap bodies: move them with data.mocap_pos / mocap_quat, no recompilation. -->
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
    <body name="box" mocap="true" pos="0.26 0 0.23">
      <geom name="box_geom" type="box" size="0.08 0.12 0.06" pos="0 0 0" contype="0" conaffinity="0" group="1" rgba="0.85 0.6 0.3 1" />
    </body>
  </worldbody>
  <contact>
    <!-- robot versus world objects (46 pairs) -->
    <pair geom1="l_upper_arm_col" geom2="box_geom" />
    <pair geom1="l_elbow_col" geom2="box_geom" />
    <pair geom1="l_forearm_col" geom2="box_geom" />
    <pair geom1="l_palm_a_col" geom2="box_geom" />
    <pair geom1="l_palm_b_col" geom2="box_geom" />
    <pair geom1="l_thumb_0_col" geom2="box_geom" />
    <pair geom1="l_thumb_1_col" geom2="box_geom" />
    <pair geom1="l_thumb_2_col" geom2="box_geom" />
    <pair geom1="l_thumb_3_col" geom2="box_geom" />
    <pair geom1="l_index_1_col" geom2="box_geom" />
    <pair geom1="l_index_2_col" geom2="box_geom" />
    <pair geom1="l_index_3_col" geom2="box_geom" />
    <pair geom1="l_middle_1_col" geom2="box_geom" />
    <pair geom1="l_middle_2_col" geom2="box_geom" />
    <pair geom1="l_middle_3_col" geom2="box_geom" />
    <pair geom1="l_ring_1_col" geom2="box_geom" />
    <pair geom1="l_ring_2_col" geom2="box_geom" />
    <pair geom1="l_ring_3_col" geom2="box_geom" />
    <pair geom1="l_little_1_col" geom2="box_geom" />
    <pair geom1="l_little_2_col" geom2="box_geom" />
    <pair geom1="l_little_3_col" geom2="box_geom" />
    <pair geom1="r_upper_arm_col" geom2="box_geom" />
    <pair geom1="r_elbow_col" geom2="box_geom" />
    <pair geom1="r_forearm_col" geom2="box_geom" />
    <pair geom1="r_palm_a_col" geom2="box_geom" />
    <pair geom1="r_palm_b_col" geom2="box_geom" />
    <pair geom1="r_thumb_0_col" geom2="box_geom" />
    <pair geom1="r_thumb_1_col" geom2="box_geom" />
    <pair geom1="r_thumb_2_col" geom2="box_geom" />
    <pair geom1="r_thumb_3_col" geom2="box_geom" />
    <pair geom1="r_index_1_col" geom2="box_geom" />
    <pair geom1="r_index_2_col" geom2="box_geom" />
    <pair geom1="r_index_3_col" geom2="box_geom" />
    <pair geom1="r_middle_1_col" geom2="box_geom" />
    <pair geom1="r_middle_2_col" geom2="box_geom" />
    <pair geom1="r_middle_3_col" geom2="box_geom" />
    <pair geom1="r_ring_1_col" geom2="box_geom" />
    <pair geom1="r_ring_2_col" geom2="box_geom" />
    <pair geom1="r_ring_3_col" geom2="box_geom" />
    <pair geom1="r_little_1_col" geom2="box_geom" />
    <pair geom1="r_little_2_col" geom2="box_geom" />
    <pair geom1="r_little_3_col" geom2="box_geom" />
    <pair geom1="torso_col" geom2="box_geom" />
    <pair geom1="chest_col" geom2="box_geom" />
    <pair geom1="chest_top_col" geom2="box_geom" />
    <pair geom1="head_col" geom2="box_geom" />
  </contact>
</mujoco>
