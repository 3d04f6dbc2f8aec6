<mujoco model="mv_arena">
  <!-- A plain room for fast CPU rendering: no skybox, no image textures, one
       directional light, no shadows. A small procedural checker on the floor keeps
       perspective and motion readable in 64x48 images. -->
  <asset>
    <texture name="floor_checker" type="2d" builtin="checker" width="32" height="32" rgb1="0.55 0.55 0.52" rgb2="0.47 0.47 0.44"/>
    <material name="floor_mat" texture="floor_checker" texrepeat="6 6" reflectance="0" specular="0" shininess="0"/>
    <material name="wall_mat" rgba="0.78 0.80 0.82 1" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <!-- a finite plane with a coarse render grid (the third size): a fine grid or an infinite plane costs the rasteriser -->
    <geom name="floor" type="plane" pos="0 0 0" size="4 4 0.5" material="floor_mat" condim="3" group="1"/>
    <geom name="wall_front_visual" type="box" pos="2.4 0 1.5" size="0.01 4 1.5" material="wall_mat" contype="0" conaffinity="0" group="1"/>
    <geom name="wall_left_visual" type="box" pos="0 2.4 1.5" size="4 0.01 1.5" material="wall_mat" contype="0" conaffinity="0" group="1"/>
    <geom name="wall_right_visual" type="box" pos="0 -2.4 1.5" size="4 0.01 1.5" material="wall_mat" contype="0" conaffinity="0" group="1"/>
    <light name="sun" pos="0.5 0.5 3.0" dir="0.1 -0.2 -1" directional="true" castshadow="false" diffuse="0.75 0.75 0.75" specular="0.1 0.1 0.1" ambient="0.35 0.35 0.35"/>
    <camera name="frontview" mode="fixed" pos="2.0 0 1.6" xyaxes="0 1 0 -0.5 0 0.866"/>
  </worldbody>
</mujoco>
