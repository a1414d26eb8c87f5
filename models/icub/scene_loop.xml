<mujoco model="icub_upper_body_loop">
  <!-- A ring of 8 capsules (radius 5 cm, in a vertical plane facing the robot) in front of the right hand, for a thumb + index grasp through it. World objects are mocap bodies: move them with data.mocap_pos / mocap_quat, no recompilation. -->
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
    <body name="loop" mocap="true" pos="0.28 -0.1 0.22">
      <geom name="loop_0" type="capsule" fromto="0 0.05 0 0 0.035355 0.035355" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_1" type="capsule" fromto="0 0.035355 0.035355 0 0 0.05" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_2" type="capsule" fromto="0 0 0.05 0 -0.035355 0.035355" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_3" type="capsule" fromto="0 -0.035355 0.035355 0 -0.05 0" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_4" type="capsule" fromto="0 -0.05 0 0 -0.035355 -0.035355" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_5" type="capsule" fromto="0 -0.035355 -0.035355 0 0 -0.05" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_6" type="capsule" fromto="0 0 -0.05 0 0.035355 -0.035355" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
      <geom name="loop_7" type="capsule" fromto="0 0.035355 -0.035355 0 0.05 0" size="0.005" contype="0" conaffinity="0" group="1" rgba="0.9 0.75 0.1 1" />
    </body>
  </worldbody>
  <contact>
    <!-- robot versus world objects (80 pairs) -->
    <pair geom1="r_palm_a_col" geom2="loop_0" />
    <pair geom1="r_palm_b_col" geom2="loop_0" />
    <pair geom1="r_thumb_1_col" geom2="loop_0" />
    <pair geom1="r_thumb_2_col" geom2="loop_0" />
    <pair geom1="r_thumb_3_col" geom2="loop_0" />
    <pair geom1="r_index_1_col" geom2="loop_0" />
    <pair geom1="r_index_2_col" geom2="loop_0" />
    <pair geom1="r_index_3_col" geom2="loop_0" />
    <pair geom1="r_middle_2_col" geom2="loop_0" />
    <pair geom1="r_middle_3_col" geom2="loop_0" />
    <pair geom1="r_palm_a_col" geom2="loop_1" />
    <pair geom1="r_palm_b_col" geom2="loop_1" />
    <pair geom1="r_thumb_1_col" geom2="loop_1" />
    <pair geom1="r_thumb_2_col" geom2="loop_1" />
    <pair geom1="r_thumb_3_col" geom2="loop_1" />
    <pair geom1="r_index_1_col" geom2="loop_1" />
    <pair geom1="r_index_2_col" geom2="loop_1" />
    <pair geom1="r_index_3_col" geom2="loop_1" />
    <pair geom1="r_middle_2_col" geom2="loop_1" />
    <pair geom1="r_middle_3_col" geom2="loop_1" />
    <pair geom1="r_palm_a_col" geom2="loop_2" />
    <pair geom1="r_palm_b_col" geom2="loop_2" />
    <pair geom1="r_thumb_1_col" geom2="loop_2" />
    <pair geom1="r_thumb_2_col" geom2="loop_2" />
    <pair geom1="r_thumb_3_col" geom2="loop_2" />
    <pair geom1="r_index_1_col" geom2="loop_2" />
    <pair geom1="r_index_2_col" geom2="loop_2" />
    <pair geom1="r_index_3_col" geom2="loop_2" />
    <pair geom1="r_middle_2_col" geom2="loop_2" />
    <pair geom1="r_middle_3_col" geom2="loop_2" />
    <pair geom1="r_palm_a_col" geom2="loop_3" />
    <pair geom1="r_palm_b_col" geom2="loop_3" />
    <pair geom1="r_thumb_1_col" geom2="loop_3" />
    <pair geom1="r_thumb_2_col" geom2="loop_3" />
    <pair geom1="r_thumb_3_col" geom2="loop_3" />
    <pair geom1="r_index_1_col" geom2="loop_3" />
    <pair geom1="r_index_2_col" geom2="loop_3" />
    <pair geom1="r_index_3_col" geom2="loop_3" />
    <pair geom1="r_middle_2_col" geom2="loop_3" />
    <pair geom1="r_middle_3_col" geom2="loop_3" />
    <pair geom1="r_palm_a_col" geom2="loop_4" />
    <pair geom1="r_palm_b_col" geom2="loop_4" />
    <pair geom1="r_thumb_1_col" geom2="loop_4" />
    <pair geom1="r_thumb_2_col" geom2="loop_4" />
    <pair geom1="r_thumb_3_col" geom2="loop_4" />
    <pair geom1="r_index_1_col" geom2="loop_4" />
    <pair geom1="r_index_2_col" geom2="loop_4" />
    <pair geom1="r_index_3_col" geom2="loop_4" />
    <pair geom1="r_middle_2_col" geom2="loop_4" />
    <pair geom1="r_middle_3_col" geom2="loop_4" />
    <pair geom1="r_palm_a_col" geom2="loop_5" />
    <pair geom1="r_palm_b_col" geom2="loop_5" />
    <pair geom1="r_thumb_1_col" geom2="loop_5" />
    <pair geom1="r_thumb_2_col" geom2="loop_5" />
    <pair geom1="r_thumb_3_col" geom2="loop_5" />
    <pair geom1="r_index_1_col" geom2="loop_5" />
    <pair geom1="r_index_2_col" geom2="loop_5" />
    <pair geom1="r_index_3_col" geom2="loop_5" />
    <pair geom1="r_middle_2_col" geom2="loop_5" />
    <pair geom1="r_middle_3_col" geom2="loop_5" />
    <pair geom1="r_palm_a_col" geom2="loop_6" />
    <pair geom1="r_palm_b_col" geom2="loop_6" />
    <pair geom1="r_thumb_1_col" geom2="loop_6" />
    <pair geom1="r_thumb_2_col" geom2="loop_6" />
    <pair geom1="r_thumb_3_col" geom2="loop_6" />
    <pair geom1="r_index_1_col" geom2="loop_6" />
    <pair geom1="r_index_2_col" geom2="loop_6" />
    <pair geom1="r_index_3_col" geom2="loop_6" />
    <pair geom1="r_middle_2_col" geom2="loop_6" />
    <pair geom1="r_middle_3_col" geom2="loop_6" />
    <pair geom1="r_palm_a_col" geom2="loop_7" />
    <pair geom1="r_palm_b_col" geom2="loop_7" />
    <pair geom1="r_thumb_1_col" geom2="loop_7" />
    <pair geom1="r_thumb_2_col" geom2="loop_7" />
    <pair geom1="r_thumb_3_col" geom2="loop_7" />
    <pair geom1="r_index_1_col" geom2="loop_7" />
    <pair geom1="r_index_2_col" geom2="loop_7" />
    <pair geom1="r_index_3_col" geom2="loop_7" />
    <pair geom1="r_middle_2_col" geom2="loop_7" />
    <pair geom1="r_middle_3_col" geom2="loop_7" />
  </contact>
</mujoco>
