<!-- exo_mj scene: the exoskeleton + wearer of exo.xml on a floor, with lights and cameras. -->
<mujoco model="exo scene">
  <include file="exo.xml"/>

  <statistic center="0 0 0.9" extent="2.0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-90" elevation="-15"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
      markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light name="key" pos="1 -2 3.5" dir="-0.3 0.5 -1" directional="true"/>
    <light name="fill" pos="-2 2 3" dir="0.5 -0.5 -1" diffuse="0.3 0.3 0.3"/>
    <!-- floor: contype 1 collides with the feet/hands collision geoms (conaffinity 1) only; friction ~1 -->
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane" contype="1" conaffinity="0"
      condim="3" friction="1 0.005 0.0001" solref="0.004 1"/>
    <!-- side: looks along +y at the model, following its centre of mass -->
    <camera name="side" mode="trackcom" pos="0 -3.2 1.0" xyaxes="1 0 0 0 0 1"/>
    <!-- front: looks along -x, following the centre of mass -->
    <camera name="front" mode="trackcom" pos="3.2 0 1.0" xyaxes="0 1 0 0 0 1"/>
    <!-- three_quarter: fixed, aimed at the pelvis -->
    <camera name="three_quarter" mode="targetbody" target="pelvis" pos="2.3 -2.3 1.6"/>
  </worldbody>
</mujoco>
