<!-- A plain test robot (no reward): a cart on a rail (slide) carrying a two-link arm (hinges).
     Three 1-DoF joints, two actuated with different gears, one passive; the order of the actuators
     differs from the joint order on purpose, so command order != joint_states order. -->
<mujoco model="cart_arm">
  <option timestep="0.005" gravity="0 0 -9.81"/>
  <default>
    <joint damping="0.5"/>
    <geom contype="0" conaffinity="0" rgba="0.6 0.6 0.8 1"/>
  </default>
  <worldbody>
    <geom name="rail" type="capsule" fromto="-2 0 0 2 0 0" size="0.02"/>
    <body name="cart" pos="0 0 0">
      <joint name="cart_slide" type="slide" axis="1 0 0" range="-1.8 1.8" limited="true"/>
      <geom name="cart" type="box" size="0.1 0.1 0.05" mass="2"/>
      <body name="upper" pos="0 0 0.05">
        <joint name="shoulder" type="hinge" axis="0 1 0"/>
        <geom name="upper" type="capsule" fromto="0 0 0 0 0 0.4" size="0.03" mass="0.5"/>
        <body name="lower" pos="0 0 0.4">
          <joint name="elbow" type="hinge" axis="0 1 0"/>
          <geom name="lower" type="capsule" fromto="0 0 0 0 0 0.3" size="0.025" mass="0.3"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="5" ctrlrange="-1 1" ctrllimited="true"/>
    <motor name="cart_motor" joint="cart_slide" gear="20" ctrlrange="-2 2" ctrllimited="true"/>
  </actuator>
</mujoco>
