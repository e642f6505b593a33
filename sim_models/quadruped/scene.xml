<mujoco model="robotkit_quadruped_scene">
  <include file="robot.xml"/>

  <!-- 5 ms physics; the control period (50 ms) is 10 substeps, set by the twin. -->
  <option timestep="0.005" integrator="implicitfast"/>

  <statistic center="0 0 0.1" extent="0.6"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="135" elevation="-20" offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="256"
             height="256"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="4 4"
              reflectance="0.2"/>
  </asset>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" directional="true"/>
    <!-- 0.25 m checker squares: distance walked can be read off a video -->
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="1"
          conaffinity="2"/>
  </worldbody>
</mujoco>
