<mujoco model="mv_mobile_base">
  <!-- A holonomic mobile base that is placed at reset and then held still.
       The three "mobile" joints (planar: x, y, yaw) carry the base pose in qpos (so sim states and
       robomimic's reset_to restore the view); they have no actuators. Heavy
       damping (integrated implicitly by MuJoCo) plus dry friction hold the base
       still under the arm's reaction and contact forces. The camera is a child
       of the base, so it moves with it. Its orientation is set in Python
       (mv_bench.robots.mv_panda) from a look-at target. -->
  <asset>
    <material name="chassis" rgba="0.18 0.20 0.22 1" specular="0.1"/>
    <material name="column" rgba="0.35 0.37 0.40 1" specular="0.1"/>
    <material name="mast" rgba="0.55 0.55 0.58 1" specular="0.1"/>
    <material name="camera_housing" rgba="0.05 0.05 0.05 1" specular="0.1"/>
  </asset>
  <worldbody>
    <body name="base" pos="0 0 0">
      <inertial pos="0 0 0.2" mass="60" diaginertia="3 3 3"/>
      <joint name="joint_mobile_x" type="slide" axis="1 0 0" pos="0 0 0" limited="false" damping="1e7" armature="100" frictionloss="1e4"/>
      <joint name="joint_mobile_y" type="slide" axis="0 1 0" pos="0 0 0" limited="false" damping="1e7" armature="100" frictionloss="1e4"/>
      <joint name="joint_mobile_yaw" type="hinge" axis="0 0 1" pos="0 0 0" limited="false" damping="1e7" armature="100" frictionloss="1e4"/>
      <!-- chassis, arm column, camera mast and boom: boxes, cheap to render. They are visual
           only: a contact between the base and a fixture would push the base however
           stiff its joints (the contact solver scales its force with the effective
           mass), so tasks keep their fixtures clear of the base's footprint instead. -->
      <geom name="chassis_vis" type="box" pos="-0.10 0 0.17" size="0.32 0.26 0.13" material="chassis" contype="0" conaffinity="0" group="1"/>
      <geom name="column_vis" type="box" pos="-0.02 0 0.57" size="0.09 0.09 0.27" material="column" contype="0" conaffinity="0" group="1"/>
      <!-- mast and boom: placed from the camera position in Python -->
      <geom name="mast_vis" type="box" size="0.02 0.02 0.5" material="mast" contype="0" conaffinity="0" group="1"/>
      <geom name="boom_vis" type="box" size="0.1 0.015 0.01" material="mast" contype="0" conaffinity="0" group="1"/>
      <body name="camera_mount" pos="0 0 1.5">
        <geom name="camera_housing_vis" type="box" size="0.03 0.06 0.02" material="camera_housing" contype="0" conaffinity="0" group="1"/>
        <camera name="basecam" mode="fixed" pos="0 0 0" fovy="70"/>
      </body>
      <body name="support" pos="0 0 0.85">
        <site name="center" type="sphere" pos="0 0 0" size="0.01" group="2" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
