<mujoco model="robotkit_pendulum_scene">
  <include file="robot.xml"/>

  <!-- 5 ms physics; the control period (60 ms) is 12 substeps, set by the twin. -->
  <option timestep="0.005" integrator="implicitfast"/>

  <statistic center="0.25 0 0.1" extent="0.8"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20" offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"
              reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="0"
          conaffinity="0"/>
    <camera name="front" pos="0.25 -1.1 0.45" xyaxes="1 0 0 0 0.35 1" mode="fixed"/>
  </worldbody>
</mujoco>
