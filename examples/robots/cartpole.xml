<!--
A cart-pole for jaxstl: a cart on a 3 m rail pushed by one motor, a 0.6 m pole on a free
hinge, and a site at the pole's tip read by a frame-position sensor.

  jaxstl envs --xml examples/robots/cartpole.xml          (its signals)
  jaxstl train --xml examples/robots/cartpole.xml --steps 30000 --time-budget-min 5

The spec below is the file's default (the custom text jaxstl_spec): within 100 control
steps (2 s) bring the cart 0.3 m right of the middle, and all the while keep the pole's
tip above 0.55 m (the pole within about 24 degrees of upright) and the cart within 1 m of
the middle. Every name it reads comes from this file: x is the cart's position (the cart
is the model's base, on a slide joint), tip_z the sensor's height. docs/your-robot.md.
-->
<mujoco model="cartpole">
  <compiler angle="radian"/>
  <option timestep="0.01"/>
  <custom>
    <text name="jaxstl_spec"
          data="eventually[0,100](x > 0.3) and always[0,50]((tip_z > 0.55) and (abs(x) &lt; 1))"/>
  </custom>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <camera name="side" pos="0 -3.2 0.4" xyaxes="1 0 0 0 0 1"/>
    <geom name="floor" type="plane" size="3 1 0.1" pos="0 0 -0.12" rgba="0.85 0.9 0.85 1"/>
    <geom name="rail" type="capsule" fromto="-1.5 0 0 1.5 0 0" size="0.015" rgba="0.3 0.3 0.3 1"/>
    <body name="cart">
      <joint name="cart" type="slide" axis="1 0 0" limited="true" range="-1.5 1.5"
             damping="0.05"/>
      <geom name="cart" type="box" size="0.12 0.08 0.05" mass="1" rgba="0.2 0.4 0.8 1"/>
      <body name="pole">
        <joint name="pole" type="hinge" axis="0 1 0" damping="0.005"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 0.6" size="0.025" mass="0.1"
              rgba="0.9 0.5 0.2 1"/>
        <site name="tip" pos="0 0 0.6" size="0.03"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="cart" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <sensor>
    <framepos name="tip" objtype="site" objname="tip"/>
  </sensor>
</mujoco>
