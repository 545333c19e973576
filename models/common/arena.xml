<!-- The world every hetpg robot lives in: lights, the USBL beacon at the origin, an overhead camera
     over the 150 m x 150 m arena. Included inside each model's <worldbody>. -->
<mujoco>
  <worldbody>
    <light name="sun" pos="75 75 200" dir="0 0 -1" directional="true" diffuse=".7 .7 .7"/>
    <!-- USBL beacon: the reference of the hetpg.usbl sensor (attribute beacon="beacon"). -->
    <site name="beacon" pos="0 0 0" size="1.2" material="beacon" type="sphere"/>
    <geom name="beacon_mast" type="cylinder" fromto="0 0 -3 0 0 6" size="0.3" material="beacon"
          contype="0" conaffinity="0"/>
    <camera name="overhead" pos="70 70 230" xyaxes="1 0 0 0 1 0" fovy="45"/>
  </worldbody>
</mujoco>
