<!-- A three-joint arm as models from other packages often come: no model
     name, no camera, unnamed geoms and one unnamed keyframe. The tests of
     tests/test_any_model.py load it. At q = 0 the arm lies along +x at
     height 0.4 m and the forearm passes through the unnamed block (the zero
     posture is in collision); the keyframe raises the shoulder (-0.6 rad)
     and levels the forearm (elbow 0.6 rad), clear of the block. -->
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <geom type="plane" size="1 1 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom type="box" pos="0.36 0 0.4" size="0.04 0.04 0.04" rgba="0.6 0.3 0.2 1"/>
    <body name="base" pos="0 0 0.3">
      <joint name="yaw" axis="0 0 1" range="-2 2"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.04"/>
      <body name="upper" pos="0 0 0.1">
        <joint name="shoulder" axis="0 1 0" range="-2 2"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.03"/>
        <body name="fore" pos="0.25 0 0">
          <joint name="elbow" axis="0 1 0" range="-2.5 2.5"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.025"/>
          <site name="tip" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <key qpos="0 -0.6 0.6"/>
  </keyframe>
</mujoco>
