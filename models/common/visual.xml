<!-- Visual settings shared by every hetpg model: a 640x480 offscreen buffer and a far clip plane
     that covers the 150 m arena. -->
<mujoco>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient=".4 .4 .4" diffuse=".8 .8 .8" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="2000" haze="0.15"/>
    <quality shadowsize="2048"/>
  </visual>
</mujoco>
