<!-- Sky and ground textures shared by every hetpg model (after dm_control's suite/common). -->
<mujoco>
  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1=".55 .7 .85" rgb2="0 0 0"
             width="800" height="800"/>
  </asset>
</mujoco>
