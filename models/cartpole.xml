<!--
  Example 1 of Ho, Wong & Rad (2008): Wang's inverted pendulum on a cart.

  Cart: 1 kg on the frictionless slider `cart_slide` (along +x, qpos = cart position, m).
  Pole: uniform rod, m = 0.1 kg, length 2 l = 1 m (l = 0.5 m, the paper's HALF length),
  on the frictionless hinge `pole_hinge` at the top of the cart.

  Sign conventions (no hidden flips):
    x_1 = qpos[pole_hinge]  (rad, 0 = upright). The hinge axis is -y, so a positive angle
          tips the pole towards -x: counter-clockwise as seen from the `side` camera,
          which looks along +y with +x to the right. This is the direction a positive
          cart force tips the pole, as Wang's model requires (g_2 > 0).
    x_2 = qvel[pole_hinge]  (rad/s).
    u   = ctrl[cart_force]  (N): force on the cart along +x (motor, gear 1, no ctrlrange:
          the paper's force is unbounded and silent clipping would hide it).

  Mass properties are given by explicit <inertial> elements, not derived from the geoms:
  the pole's inertia about its centre, perpendicular to the rod, is m (2 l)^2 / 12 =
  m l^2 / 3 = 0.1 * 0.25 / 3 kg m^2, i.e. (4/3) m l^2 about its end: the 4/3 of Wang's
  x_2' = [g sin x_1 - m l x_2^2 cos x_1 sin x_1 / (m_c + m) + cos x_1 u / (m_c + m)]
         / [l (4/3 - m cos^2 x_1 / (m_c + m))].
  The cart is free: its position and velocity never enter x_2' (no friction, no damping).
  (The rod's inertia about its own axis, 2e-5, never acts on the hinge.)

  Contacts: the cart's geom has contype 2 / conaffinity 0, the pole's and the rail's
  contype = conaffinity = 0, the floor contype = conaffinity = 1, so nothing touches
  anything. The rail end stops (`stop_left`, `stop_right`, at x = -/+2.4 m, hidden in geom
  group 3) have contype = conaffinity = 0: a variant enables them by setting their
  conaffinity to 2 (e.g. spec.geom("stop_left").conaffinity = 2 on a mujoco.MjSpec).
-->
<mujoco model="cartpole">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.8"/>

  <visual>
    <global offwidth="1280" offheight="720" azimuth="90" elevation="-10"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25"
             width="512" height="512"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.25 0.3" rgb2="0.28 0.31 0.36"
             width="512" height="512" mark="edge" markrgb="0.45 0.48 0.52"/>
    <material name="floor" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.15"/>
    <material name="rail" rgba="0.55 0.58 0.62 1" specular="0.6" shininess="0.6"/>
    <material name="cart" rgba="0.2 0.45 0.8 1" specular="0.4" shininess="0.5"/>
    <material name="pole" rgba="0.95 0.55 0.15 1" specular="0.4" shininess="0.5"/>
    <material name="stop" rgba="0.8 0.2 0.2 1"/>
  </asset>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="0 0 0.1" material="floor"
          contype="1" conaffinity="1"/>
    <geom name="rail" type="box" pos="0 0 0.5" size="50 0.015 0.015" material="rail"
          contype="0" conaffinity="0"/>
    <geom name="stop_left" type="box" pos="-2.4 0 0.5" size="0.03 0.1 0.12" material="stop"
          group="3" contype="0" conaffinity="0"/>
    <geom name="stop_right" type="box" pos="2.4 0 0.5" size="0.03 0.1 0.12" material="stop"
          group="3" contype="0" conaffinity="0"/>

    <body name="cart" pos="0 0 0.5">
      <joint name="cart_slide" type="slide" axis="1 0 0" limited="false"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.2 0.1 0.08" material="cart"
            contype="2" conaffinity="0"/>
      <light name="key" mode="track" pos="0.5 -2.5 4" dir="-0.1 0.5 -1" diffuse="0.7 0.7 0.7"
             castshadow="true"/>
      <camera name="side" mode="track" pos="0 -3.6 0.75" xyaxes="1 0 0 0 0.12 1" fovy="45"/>
      <body name="pole" pos="0 -0.13 0.08">
        <joint name="pole_hinge" type="hinge" axis="0 -1 0" limited="false"/>
        <inertial pos="0 0 0.5" mass="0.1"
                  diaginertia="0.008333333333333333 0.008333333333333333 2e-5"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 1" size="0.02" material="pole"
              contype="0" conaffinity="0"/>
        <site name="pole_tip" pos="0 0 1" size="0.01"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="cart_force" joint="cart_slide" gear="1"/>
  </actuator>
</mujoco>
