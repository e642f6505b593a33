<!-- robotkit swing-up pendulum: a rotary (Furuta) pendulum on a hobby servo.
     Where each number comes from: sim_models/pendulum/README.md -->
<mujoco model="robotkit_pendulum">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="pendulum">
      <geom contype="0" conaffinity="0"/>
      <default class="visual">
        <geom group="2"/>
      </default>
      <!-- HS-488HB-class hobby servo as a stiff, damped position servo with its stall torque. -->
      <default class="servo">
        <joint armature="0.002" damping="0.01" frictionloss="0.005"/>
        <position kp="2.0" kv="0.2" forcerange="-0.32 0.32" ctrlrange="-1.5708 1.5708"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="servo_base" pos="0 0 0.12" childclass="pendulum">
      <geom name="servo_case" class="visual" type="box" size="0.02 0.01 0.02" pos="0 0 -0.02"
            rgba="0.15 0.15 0.15 1"/>
      <body name="arm">
        <joint name="arm" class="servo" type="hinge" axis="0 0 1" range="-1.5708 1.5708"/>
        <!-- aluminium extrusion, 125 g, 0.45 m to the encoder -->
        <geom name="arm" class="visual" type="box" size="0.225 0.008 0.008" pos="0.225 0 0"
              mass="0.125" rgba="0.75 0.75 0.78 1"/>
        <!-- encoder 17 g + mount 10 g at the arm's end -->
        <geom name="encoder" class="visual" type="cylinder" size="0.015 0.01" pos="0.45 0 0"
              euler="0 1.5708 0" mass="0.027" rgba="0.1 0.3 0.8 1"/>
        <site name="encoder" pos="0.46 0 0"/>
        <body name="pendulum" pos="0.47 0 0">
          <!-- angle 0 = upright: the geometry points up along +z -->
          <joint name="pendulum" type="hinge" axis="1 0 0" damping="0.0015"/>
          <geom name="coupler" class="visual" type="cylinder" size="0.008 0.01" mass="0.015"
                euler="0 1.5708 0" rgba="0.3 0.3 0.3 1"/>
          <geom name="dowel" class="visual" type="capsule" fromto="0 0 0 0 0 0.3"
                size="0.004" mass="0.011" rgba="0.8 0.6 0.3 1"/>
          <geom name="tip" class="visual" type="sphere" size="0.012" pos="0 0 0.3" mass="0.009"
                rgba="0.8 0.1 0.1 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="arm" class="servo" joint="arm"/>
  </actuator>

  <sensor>
    <jointpos name="arm_angle" joint="arm"/>
    <jointpos name="pendulum_angle" joint="pendulum"/>
  </sensor>

  <keyframe>
    <!-- arm centred, pendulum hanging down -->
    <key name="home" qpos="0 3.14159265" ctrl="0"/>
  </keyframe>
</mujoco>
