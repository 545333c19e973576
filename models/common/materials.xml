<!-- Materials shared by every hetpg model. -->
<mujoco>
  <asset>
    <texture name="water" type="2d" builtin="checker" rgb1=".12 .32 .52" rgb2=".10 .28 .47"
             width="400" height="400" mark="edge" markrgb=".25 .45 .65"/>
    <texture name="sand" type="2d" builtin="flat" rgb1=".55 .5 .38" rgb2=".45 .4 .3"
             width="400" height="400" mark="random" random="0.05" markrgb=".6 .55 .45"/>
    <material name="water" texture="water" texrepeat="15 15" reflectance="0.1"/>
    <material name="seabed" texture="sand" texrepeat="30 30"/>
    <material name="hull" rgba=".9 .5 .1 1"/>
    <material name="hull_dark" rgba=".2 .2 .25 1"/>
    <material name="deck" rgba=".92 .92 .88 1"/>
    <material name="glass" rgba=".35 .5 .6 1" specular="0.8" shininess="0.9"/>
    <material name="lamp" rgba="1 1 .85 1" emission="0.8"/>
    <material name="thruster" rgba=".1 .1 .1 1"/>
    <material name="beacon" rgba="1 .9 0 1" emission="0.5"/>
    <material name="goal" rgba=".1 .9 .2 .6" emission="0.5"/>
    <material name="transponder" rgba="1 0 0 1" emission="0.5"/>
  </asset>
</mujoco>
