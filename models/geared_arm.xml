<!--
  A geared one-link arm that no example of the paper uses: the robot of the "bring your own
  robot" plant spec experiments/robots/geared_arm.toml (it has no analytic plant).

  Joint `elbow` (hinge about -y, as in one_link_arm.xml): q = qpos = 0 hanging straight
  down, positive counter-clockwise as seen from the `side` camera (the tip swings towards
  +x). LIMITED to [-2, 2] rad (+-115 deg) by a soft joint limit. Gearbox losses: viscous
  damping 0.3 N m s/rad, dry friction 0.2 N m, reflected rotor inertia (armature)
  J_m N^2 = 1.25e-4 * 20^2 = 0.05 kg m^2, all at the joint.

  Link: a 0.6 m aluminium box beam (0.8 kg) carrying a 1.2 kg cylindrical payload at its
  tip; inertia from the geoms. Gravity torque about the joint m g l_c sin q with
  m g l_c = 9.81 (0.8 * 0.3 + 1.2 * 0.6) = 9.42 N m.

  Actuator `elbow_motor`: motor torque (ctrl, N m at the motor shaft) through a gear of
  N = 20, so the joint torque is 20 ctrl; the motor torque is limited to +-2 N m
  (forcerange: MuJoCo clamps the actuator force, here the motor torque, before the gear),
  i.e. +-40 N m at the joint. A spec with a Python DC motor writes the motor
  torque x_3 to ctrl (see fuzzyctl.plants.mujoco.plant).

  Contacts: no moving geom collides (contype = conaffinity = 0).
-->
<mujoco model="geared_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="RK4"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="90" elevation="-10"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.7 0.8" rgb2="0.15 0.15 0.2"
             width="512" height="512"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.24 0.22" rgb2="0.3 0.29 0.27"
             width="512" height="512" mark="edge" markrgb="0.5 0.48 0.45"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.1"/>
    <material name="steel" rgba="0.45 0.47 0.5 1" specular="0.6" shininess="0.6"/>
    <material name="gearbox" rgba="0.15 0.15 0.17 1" specular="0.3" shininess="0.4"/>
    <material name="beam" rgba="0.75 0.78 0.82 1" specular="0.7" shininess="0.7"/>
    <material name="payload" rgba="0.2 0.5 0.85 1" specular="0.5" shininess="0.6"/>
  </asset>

  <worldbody>
    <light name="key" pos="1 -3 4" dir="-0.2 0.6 -1" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <geom name="floor" type="plane" pos="0 0 -1.0" size="0 0 0.1" material="floor"/>
    <geom name="pedestal" type="box" pos="0 0.14 -0.5" size="0.06 0.06 0.5" material="steel"
          contype="0" conaffinity="0"/>
    <geom name="gearbox" type="cylinder" pos="0 0.09 0" euler="1.5707963267948966 0 0"
          size="0.09 0.05" material="gearbox" contype="0" conaffinity="0"/>
    <camera name="side" pos="0 -3.0 -0.1" xyaxes="1 0 0 0 0 1" fovy="45"/>

    <body name="link" pos="0 0 0">
      <joint name="elbow" type="hinge" axis="0 -1 0" range="-2 2" damping="0.3"
             frictionloss="0.2" armature="0.05"/>
      <geom name="beam" type="box" pos="0 0 -0.3" size="0.02 0.02 0.3" mass="0.8"
            material="beam" contype="0" conaffinity="0"/>
      <geom name="payload" type="cylinder" pos="0 0 -0.6" euler="1.5707963267948966 0 0"
            size="0.06 0.04" mass="1.2" material="payload" contype="0" conaffinity="0"/>
      <site name="tip" pos="0 0 -0.6" size="0.01"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="elbow_motor" joint="elbow" gear="20" forcerange="-2 2"/>
  </actuator>
</mujoco>
