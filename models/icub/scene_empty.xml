<mujoco model="icub_upper_body_empty">
  <!-- The iCub upper body alone. World objects are mocap bodies: move them with data.mocap_pos / mocap_quat, no recompilation. -->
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
  </worldbody>
</mujoco>
