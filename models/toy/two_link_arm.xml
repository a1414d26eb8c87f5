<!-- A planar two-link arm and a movable ball: the model of the library's
     docstring examples (ngik_jax.robots.two_link_arm). Both links are 0.3 m
     long and turn about +z; at q = 0 they lie along +x and the tip site is at
     (0.6, 0, 0). The ball is a mocap body (a world object) at (0.5, 0.3, 0),
     clear of the arm at q = 0; it can collide with either link. -->
<mujoco model="two_link_arm">
  <compiler angle="radian"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" axis="0 0 1" range="-2 2"/>
      <geom name="upper" type="capsule" fromto="0 0 0 .3 0 0" size=".02"/>
      <body name="fore" pos=".3 0 0">
        <joint name="elbow" axis="0 0 1"/>
        <geom name="fore" type="capsule" fromto="0 0 0 .3 0 0" size=".02"/>
        <site name="tip" pos=".3 0 0"/>
      </body>
    </body>
    <body name="ball" mocap="true" pos=".5 .3 0">
      <geom name="ball" size=".05"/>
    </body>
  </worldbody>
</mujoco>
