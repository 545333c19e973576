<!-- hetpg point robot: the paper's Sec. 3.3 double integrator, in the plane, positioned by USBL.

  State s = (x, x_dot, y, y_dot); actions a = (u_x, u_y), the velocity change per control step.
  Delta = 0.5 s control step = 20 physics steps of 0.025 s (Euler). The paper's dynamics are
  x_dot' = x_dot + u_x: we realise them exactly with a constant force over the control step,
  F = m u / Delta (motor gear = mass / Delta = 2), so the velocity change is exactly u. The
  position then integrates that constant acceleration with MuJoCo's semi-implicit Euler:
      x' = x + Delta x_dot + Delta u (n + 1) / (2 n),   n = 20 substeps  ->  x + 0.5 x_dot + 0.2625 u
  instead of the paper's forward-Euler x' = x + Delta x_dot (the paper's form is recovered as the
  state after the step minus the 0.2625 u term; envs/point.py documents and tests it).
  Sources of every constant:
    mass 1 kg        arbitrary: the paper's point robot is kinematic; gear = mass / Delta.
    ctrlrange +-10   the paper leaves u unconstrained; a finite, wide range (+-10 m/s per 0.5 s
                     step, 20 m/s^2) keeps dm_env's spec tools working. The initial policy's
                     actions stay below 1.3, but the heteroscedastic runs of Fig. 2 learn
                     policies that saturate at +-10 (docs/results.md), so the bound does bind.
    noise            hetpg.usbl alpha_a = 1 m, alpha_x = 1e-4 m^-2 (Sec. 3.1).
  No joint damping, armature or friction, no contacts: nothing but the motors moves the robot. -->
<mujoco model="point">
  <include file="./common/skybox.xml"/>
  <include file="./common/visual.xml"/>
  <include file="./common/materials.xml"/>

  <extension>
    <plugin plugin="hetpg.usbl"/>
  </extension>

  <option timestep="0.025" integrator="Euler"/>

  <!-- The arena's centre and size, as compiled from beacon, water and goal: MuJoCo scales the
       clip planes and haze of every view by extent, so it is pinned rather than derived from
       whatever the model holds (the goal site's position is a placeholder). -->
  <statistic center="47.745 47.745 -0.6" extent="104.51"/>

  <default>
    <joint damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom contype="0" conaffinity="0"/>
  </default>

  <include file="./common/arena.xml"/>

  <worldbody>
    <geom name="water" type="plane" size="200 200 0.1" pos="60 60 -0.6" material="water"/>
    <!-- A placeholder position: the task writes Navigate.GOAL (envs/point.py) here. -->
    <site name="goal" pos="0 0 0" size="2 2 0.05" type="cylinder" material="goal"/>
    <body name="robot" pos="0 0 0">
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <!-- Passive, undamped, unactuated: the point robot has no heading; kept so every planar
           robot shares the joint names x, y, yaw. Nothing applies a torque, so it stays at 0. -->
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="body" type="sphere" size="1.0" material="hull"/>
      <geom name="nose" type="box" pos="0.9 0 0" size="0.4 0.2 0.2" material="hull_dark"/>
      <site name="transponder" pos="0 0 0.6" size="0.3" material="transponder"/>
      <camera name="tracking" mode="trackcom" pos="-12 -12 14" xyaxes="1 -1 0 .5 .5 .7" fovy="60"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="u_x" joint="x" gear="2" ctrlrange="-10 10" ctrllimited="true"/>
    <motor name="u_y" joint="y" gear="2" ctrlrange="-10 10" ctrllimited="true"/>
  </actuator>

  <sensor>
    <plugin name="usbl" plugin="hetpg.usbl" objtype="site" objname="transponder">
      <config key="alpha_a" value="1"/>
      <config key="alpha_x" value="1e-4"/>
      <config key="seed" value="0"/>
      <config key="beacon" value="beacon"/>
    </plugin>
  </sensor>
</mujoco>
