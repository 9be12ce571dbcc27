<!-- exo_mj stand-up scene: the scene of scene.xml plus a seat under the thighs at the 'squat' keyframe.
     The paper's squat (knee 90 deg, thigh horizontal, shank vertical) puts the centre of mass 0.24 m behind the
     heels; the seat carries that until the rise brings the centre of mass over the feet (semi-sitting start). -->
<mujoco model="exo stand-up scene">
  <include file="scene.xml"/>

  <worldbody>
    <!-- under the thighs only (x -0.30 .. -0.08 at 'squat', clear of the trunk and hands); top at z = 0.451 m, the
         underside of the thigh capsules at 'squat' -->
    <geom name="seat" type="box" size="0.11 0.15 0.2255" pos="-0.19 0 0.2255" rgba="0.45 0.32 0.2 1"
      contype="1" conaffinity="0" condim="3" friction="1 0.005 0.0001" solref="0.004 1"/>
  </worldbody>
</mujoco>
