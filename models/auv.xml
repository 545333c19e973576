<!-- hetpg AUV: the paper's Sec. 3.5 six-degree-of-freedom underwater vehicle, positioned by USBL.

  A neutrally buoyant rigid body on a free joint ("root"), body frame x forward, y left, z up
  (world z is up; the beacon sits on the seabed at the origin, the goal far above it).
  Delta = 0.2 s control step = 20 physics steps of 0.01 s (Euler; the yaw damping is stiff,
  d2 = -38, so the physics step is 1/20 of the control step).
  Actions are the paper's accelerations: u_f in [-0.5, 0.5] m/s^2 (surge thruster), u_v in [-1, 1]
  m/s^2 (vertical thruster), u_d in [-0.5, 0.5] rad/s^2 (the yaw moment of the differential pair of
  horizontal thrusters). Each thruster's gear is the mass (or yaw inertia), so ctrl is an
  acceleration.
  The body-frame dynamics are the paper's, with the VideoRay Pro III constants of W. Wang and
  C. M. Clark, "Modeling and Simulation of the VideoRay Pro III Underwater Vehicle" (their
  derivation and the attribution of the paper's [26] to that model, an inference:
  docs/notes/envs.md):
      u_dot = a1 v r + a2 u + a3 u|u| + u_f      a1 = -3.119, a2 = -0.4897, a3 = -3.113
      v_dot = b1 u r + b2 v + b3 v|v|            b1 = 0.3207, b2 = -0.9702, b3 = -5.079
      w_dot = c1 w + c2 w|w| + u_v               c1 = -0.9367, c2 = -6.673
      r_dot = d1 r + d2 r|r| + u_d               d1 = -1.949, d2 = -38.14
  applied by the hetpg.hydrodynamics passive-force plugin with rigidbody="cancel" (its coupling
  terms a1, b1 already hold the rigid-body velocity products, so MuJoCo's are cancelled).
  Roll and pitch are not actuated and nothing excites them: they stay 0, as in the source model.
  Sources of every other constant:
    mass 4 kg, inertia (0.05, 0.08, 0.1) kg m^2   nominal for a micro-ROV of the Pro III's size;
                     every force and moment scales with them, so the motion does not depend on
                     them.
    buoyancy         gravcomp="1": buoyancy equals weight (neutrally buoyant, Sec. 3.5).
    noise            hetpg.usbl alpha_a = 1 m, alpha_x = 1e-4 m^-2 (Sec. 3.1), on x and y only.
  No contacts. -->
<mujoco model="auv">
  <include file="./common/skybox.xml"/>
  <include file="./common/visual.xml"/>
  <include file="./common/materials.xml"/>

  <extension>
    <plugin plugin="hetpg.usbl"/>
    <plugin plugin="hetpg.hydrodynamics"/>
  </extension>

  <option timestep="0.01" integrator="Euler"/>

  <!-- The arena's centre and size, as compiled from beacon, water and goal: MuJoCo scales the
       clip planes and haze of every view by extent, so it is pinned rather than derived from
       whatever the model holds (the goal site's position is a placeholder). -->
  <statistic center="47.745 47.745 38.5" extent="123"/>

  <default>
    <geom contype="0" conaffinity="0"/>
  </default>

  <include file="./common/arena.xml"/>

  <worldbody>
    <geom name="seabed" type="plane" size="200 200 0.1" pos="60 60 -3" material="seabed"/>
    <!-- A placeholder position: the task writes Navigate.GOAL (envs/auv.py) here. -->
    <site name="goal" pos="0 0 0" size="2" type="sphere" material="goal"/>
    <body name="auv" pos="0 0 0" gravcomp="1">
      <inertial pos="0 0 0" mass="4" diaginertia="0.05 0.08 0.1"/>
      <freejoint name="root"/>
      <!-- Visual only (no contacts, and the inertial above sets mass and inertia), after the
           Pro III's look: a dark pressure hull under a bright buoyancy float, a camera port and
           two lamps at the front, skids below, two horizontal thrusters and one vertical. -->
      <geom name="hull" type="box" size="0.19 0.145 0.11" material="hull_dark"/>
      <geom name="float" type="box" pos="0 0 0.13" size="0.17 0.13 0.03" material="hull"/>
      <geom name="camera_port" type="cylinder" fromto="0.19 0 0.02 0.215 0 0.02" size="0.06"
            material="glass"/>
      <geom name="lamp_left" type="box" pos="0.195 0.1 0.06" size="0.006 0.025 0.02"
            material="lamp"/>
      <geom name="lamp_right" type="box" pos="0.195 -0.1 0.06" size="0.006 0.025 0.02"
            material="lamp"/>
      <geom name="skid_left" type="box" pos="0 0.11 -0.125" size="0.18 0.012 0.015"
            material="thruster"/>
      <geom name="skid_right" type="box" pos="0 -0.11 -0.125" size="0.18 0.012 0.015"
            material="thruster"/>
      <geom name="thruster_left" type="cylinder" fromto="-0.12 0.18 0 -0.26 0.18 0" size="0.05"
            material="thruster"/>
      <geom name="thruster_right" type="cylinder" fromto="-0.12 -0.18 0 -0.26 -0.18 0"
            size="0.05" material="thruster"/>
      <geom name="thruster_top" type="cylinder" fromto="0 0 0.16 0 0 0.22" size="0.05"
            material="thruster"/>
      <site name="surge_thruster" pos="-0.19 0 0" size="0.02"/>
      <site name="vertical_thruster" pos="0 0 0" size="0.02"/>
      <site name="yaw_thrusters" pos="0 0 0" size="0.02"/>
      <!-- The USBL transponder at the body origin, so usbl measures the body position. -->
      <site name="transponder" pos="0 0 0" size="0.05" material="transponder"/>
      <camera name="tracking" mode="trackcom" pos="-2.5 -2.5 2" xyaxes="1 -1 0 .4 .4 .8"
              fovy="60"/>
      <plugin plugin="hetpg.hydrodynamics">
        <config key="linear" value="-0.4897 -0.9702 -0.9367 0 0 -1.949"/>
        <config key="quadratic" value="-3.113 -5.079 -6.673 0 0 -38.14"/>
        <config key="coupling" value="-3.119 0.3207"/>
        <config key="rigidbody" value="cancel"/>
      </plugin>
    </body>
  </worldbody>

  <actuator>
    <motor name="u_f" site="surge_thruster" gear="4 0 0 0 0 0" ctrlrange="-0.5 0.5"
           ctrllimited="true"/>
    <motor name="u_v" site="vertical_thruster" gear="0 0 4 0 0 0" ctrlrange="-1 1"
           ctrllimited="true"/>
    <motor name="u_d" site="yaw_thrusters" gear="0 0 0 0 0 0.1" ctrlrange="-0.5 0.5"
           ctrllimited="true"/>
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
